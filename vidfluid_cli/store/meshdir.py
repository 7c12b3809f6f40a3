"""The mesh stage's OUTDIR: ``manifest.json``, skip-or-refuse, atomic folder replacement.

The folder is built under a temporary name beside OUTDIR (``.OUTDIR.<pid>.tmp``, see
:func:`temp_dir`) and moved into place by :func:`replace_dir` once :func:`write_manifest` has
written ``manifest.json`` (last, with ``complete`` true), so a killed or failed run leaves no
OUTDIR (only, at worst, a hidden temporary folder).
"""
from __future__ import annotations

import json
import os
import shutil
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from .. import __version__
from .existing import WRITE, decide, same_inputs
from .stagefile import SCHEMA_VERSION, canonical_json

MANIFEST = "manifest.json"
STAGE = "mesh"


def manifest_staleness(outdir: Path, params: Mapping[str, Any], inputs: Mapping[str, Any]
                       ) -> str | None:
    """None when OUTDIR is a complete mesh output of these inputs and params, else why not."""
    outdir = Path(outdir)
    if not outdir.is_dir():
        return "it is not a folder"
    try:
        m = json.loads((outdir / MANIFEST).read_text())
    except (OSError, ValueError):
        return "it has no readable manifest.json"
    if not isinstance(m, dict) or m.get("vidfluid_stage") != STAGE or not m.get("complete"):
        return "its manifest.json is not a complete mesh output"
    if m.get("params") != json.loads(canonical_json(params)):
        return "it was made with other parameters"
    if not same_inputs(m.get("inputs") or {}, json.loads(canonical_json(inputs))):
        return "it was made from other inputs"
    return None


def should_write_dir(outdir: str | os.PathLike, *, params: Mapping[str, Any],
                     inputs: Mapping[str, Any], overwrite: bool, replace_stale: bool = False
                     ) -> bool:
    """:func:`~vidfluid_cli.store.existing.decide` for OUTDIR: True to (re)write, False to skip."""
    outdir = Path(outdir)
    return decide(outdir, overwrite=overwrite, replace_stale=replace_stale,
                  staleness=lambda: manifest_staleness(outdir, params, inputs)) == WRITE


def temp_dir(outdir: str | os.PathLike) -> Path:
    """A fresh, empty hidden folder beside OUTDIR to build the output in."""
    outdir = Path(outdir)
    tmp = outdir.with_name(f".{outdir.name}.{os.getpid()}.tmp")
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    return tmp


def write_manifest(folder: Path, manifest: Mapping[str, Any], *, params: Mapping[str, Any],
                   inputs: Mapping[str, Any]) -> dict[str, Any]:
    """Write ``manifest.json`` (provenance added, ``complete`` true) into ``folder``; returns it."""
    m = dict(manifest)
    m.update(vidfluid_stage=STAGE, schema_version=SCHEMA_VERSION, vidfluid_version=__version__,
             params=json.loads(canonical_json(params)), inputs=dict(inputs), complete=True)
    tmp = Path(folder) / f".{MANIFEST}.tmp"
    tmp.write_text(json.dumps(m, indent=1, sort_keys=True))
    os.replace(tmp, Path(folder) / MANIFEST)
    return m


def replace_dir(tmp: Path, outdir: Path) -> None:
    """Move the finished ``tmp`` folder to ``outdir``, replacing what is there."""
    tmp, outdir = Path(tmp), Path(outdir)
    old = None
    if outdir.exists() or outdir.is_symlink():
        old = outdir.with_name(f".{outdir.name}.{os.getpid()}.old")
        os.replace(outdir, old)
    os.replace(tmp, outdir)
    if old is not None:
        if old.is_dir() and not old.is_symlink():
            shutil.rmtree(old, ignore_errors=True)
        else:
            old.unlink(missing_ok=True)


def write_ply(path: Path, verts: np.ndarray, faces: np.ndarray, normals: np.ndarray) -> None:
    """Binary little-endian PLY with vertex normals (world m); an empty mesh still gets its file.

    Parameters
    ----------
    path : Path
        The ``.ply`` file.
    verts : (V, 3) float
        Vertices, m.
    faces : (F, 3) int
        Triangles, outward.
    normals : (V, 3) float
        Unit vertex normals.
    """
    import trimesh

    mesh = trimesh.Trimesh(verts, faces, vertex_normals=normals if len(verts) else None,
                           process=False)
    Path(path).write_bytes(trimesh.exchange.ply.export_ply(mesh, encoding="binary",
                                                          include_attributes=True))
