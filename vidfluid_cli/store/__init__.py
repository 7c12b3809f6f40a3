"""Every file format vidfluid reads or writes, and the one rule for existing outputs.

Modules:

* :mod:`.stagefile`: HDF5 stage files (root attributes, provenance digests, gzip chunking,
  atomic :class:`StageWriter`, validating :func:`open_stage`, :func:`find_upstream`);
* :mod:`.existing`: skip-or-replace-or-resume-or-refuse (:func:`decide`), for every output;
* :mod:`.simfile`: the SIM.h5 layout, resume slots, the solids record;
* :mod:`.simpartial`: simulate's crash-safe progress (the ``SIM.h5.partial/`` sidecar, one file
  per frame) and the assembly of SIM.h5 from it;
* :mod:`.meshdir`: the mesh stage's folder (``manifest.json``, atomic replacement);
* :mod:`.scenefile`: the scene YAML and the mesh files solids name.

The names below are re-exported so that ``from vidfluid_cli.store import X`` keeps working.
"""
from __future__ import annotations

from .existing import RESUME, SKIP, WRITE, decide, is_current, same_inputs, should_write, \
    stage_file_staleness
from .scenefile import load_mesh, read_yaml
from .stagefile import (IMAGE_STAGES, OPTIONAL_ROOT_ATTRS, PARTICLE_STAGES, ROOT_ATTRS,
                        SCHEMA_VERSION, STAGE_ATTRS, STAGE_DATASETS, STAGE_OPTIONAL_ATTRS,
                        STAGE_OPTIONAL_DATASETS, SUPPORTED_SCHEMA_VERSIONS, DatasetSpec,
                        StageReader, StageWriter, canonical_json, create_dataset,
                        default_chunks, describe_inputs, file_digest, find_upstream, iter_frames,
                        open_stage, read_water_mask, remove_dead_temporaries, require_finite,
                        summarize,
                        temporary_path, upstream_attr, write_root_attrs)

__all__ = ["RESUME", "SKIP", "WRITE", "decide", "is_current", "same_inputs", "should_write",
           "stage_file_staleness", "load_mesh", "read_yaml", "IMAGE_STAGES",
           "OPTIONAL_ROOT_ATTRS", "PARTICLE_STAGES", "ROOT_ATTRS", "SCHEMA_VERSION",
           "STAGE_ATTRS", "STAGE_DATASETS", "STAGE_OPTIONAL_ATTRS", "STAGE_OPTIONAL_DATASETS",
           "SUPPORTED_SCHEMA_VERSIONS", "DatasetSpec", "StageReader", "StageWriter",
           "canonical_json", "create_dataset", "default_chunks", "describe_inputs",
           "file_digest", "find_upstream", "iter_frames", "open_stage", "read_water_mask",
           "remove_dead_temporaries", "require_finite", "summarize", "temporary_path",
           "upstream_attr", "write_root_attrs"]
