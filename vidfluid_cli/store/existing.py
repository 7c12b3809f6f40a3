"""The one rule for an output that already exists: skip it, replace it, resume it or refuse.

Every stage's output (stage files, SIM.h5 with ``--resume``, the mesh folder) goes through
:func:`decide`; docs/contract.md "Files" and its additions note:

1. no output yet (or an empty folder) and no unfinished state of one (simulate's sidecar
   ``SIM.h5.partial/``, :mod:`.simpartial`): write it;
2. ``overwrite`` (``--overwrite``): write it again, always, current or not;
3. current (complete, same inputs by content digest, same parameters): skip it;
4. resumable (simulate's ``--resume``, an interrupted or shorter run of the same inputs and
   parameters): continue it;
5. ``replace_stale`` (``vidfluid run``, which owns its work folder): replace it;
6. otherwise refuse with :class:`~vidfluid_cli.errors.OutputExistsError` (exit 2) saying why and
   that ``--overwrite`` replaces it.
"""
from __future__ import annotations

import json
import logging
from pathlib import Path
from typing import Any, Callable, Mapping

import h5py

from ..errors import OutputExistsError
from .stagefile import _decode, _load_json_attr, canonical_json

log = logging.getLogger(__name__)

WRITE, SKIP, RESUME = "write", "skip", "resume"


def decide(path: str | Path, *, overwrite: bool, staleness: Callable[[], str | None],
           replace_stale: bool = False,
           resumable: Callable[[], str | None] | None = None,
           partial: str | Path | None = None) -> str:
    """Skip, (re)write, resume or refuse an existing output: the rule every stage follows.

    Parameters
    ----------
    path : path-like
        The output (a file or a folder).
    overwrite : bool
        ``--overwrite``: recompute whatever is there.
    staleness : callable
        Returns None when the output is current, else why not (called only when it exists and
        ``overwrite`` is false).
    replace_stale : bool
        Replace an output that is not current instead of refusing (``vidfluid run``).
    resumable : callable, optional
        For outputs that can be continued: returns None when it can, else why not.
    partial : path-like, optional
        Where the output's unfinished state lives, if anywhere (simulate's ``SIM.h5.partial/``
        sidecar, :mod:`.simpartial`): the output counts as existing when either exists, and
        ``staleness``/``resumable`` judge both.

    Returns
    -------
    str
        :data:`WRITE`, :data:`SKIP` or :data:`RESUME`.

    Raises
    ------
    OutputExistsError
        The output exists, is neither current nor resumable, and neither ``overwrite`` nor
        ``replace_stale`` is set.
    """
    path = Path(path)
    unfinished = partial is not None and Path(partial).exists()
    if not unfinished:
        if not path.exists() and not path.is_symlink():
            return WRITE
        if path.is_dir() and not any(path.iterdir()):
            return WRITE
    where = path if path.exists() or path.is_symlink() else Path(partial)
    if overwrite:
        log.info("--overwrite: recomputing %s", where)
        return WRITE
    reason = staleness()
    if reason is None:
        log.warning("%s is complete and was made from the same inputs and parameters: skipping",
                    path)
        return SKIP
    if resumable is not None:
        why = resumable()
        if why is None:
            log.warning("%s: resuming (%s)", where, reason)
            return RESUME
        reason = f"{reason}; cannot resume: {why}"
    if replace_stale:
        log.info("replacing %s (%s)", where, reason)
        return WRITE
    raise OutputExistsError(f"{where}: already exists ({reason}); pass --overwrite to replace "
                            f"it")


# --------------------------------------------------------------------------- staleness
def same_inputs(old: Mapping[str, Any], new: Mapping[str, Any]) -> bool:
    """Whether two ``inputs`` records name the same roles with the same content digests."""
    if set(old) != set(new):
        return False
    return all((old[k] or {}).get("digest") == (new[k] or {}).get("digest") for k in new)


def stage_file_staleness(path: Path, stage: str, params: Mapping[str, Any],
                         inputs: Mapping[str, Any]) -> str | None:
    """None when ``path`` is a complete ``stage`` file of these inputs and params, else why not."""
    path = Path(path)
    if path.is_dir():
        return "it is a folder"
    try:
        with h5py.File(path, "r") as f:
            a = {k: _decode(v) for k, v in f.attrs.items()}
    except OSError:
        return "not a readable HDF5 file"
    if a.get("vidfluid_stage") != stage:
        return f"it is not a {stage} file"
    if not a.get("complete", False):
        return "it is incomplete"
    if _load_json_attr(a.get("params")) != json.loads(canonical_json(params)):
        return "it was made with other parameters"
    if not same_inputs(_load_json_attr(a.get("inputs")), json.loads(canonical_json(inputs))):
        return "it was made from other inputs"
    return None


def should_write(path: str | Path, stage: str, *, params: Mapping[str, Any],
                 inputs: Mapping[str, Any], overwrite: bool, replace_stale: bool = False
                 ) -> bool:
    """:func:`decide` for a stage file written in one go: True to write it, False to skip.

    Raises
    ------
    OutputExistsError
        ``path`` exists, is not current, and neither ``overwrite`` nor ``replace_stale`` is set.
    """
    return decide(path, overwrite=overwrite, replace_stale=replace_stale,
                  staleness=lambda: stage_file_staleness(Path(path), stage, params, inputs)
                  ) == WRITE


def is_current(path: str | Path, stage: str, *, params: Mapping[str, Any],
               inputs: Mapping[str, Any]) -> bool:
    """True when ``path`` is a complete ``stage`` file made from these inputs and parameters."""
    return Path(path).exists() and stage_file_staleness(Path(path), stage, params,
                                                        inputs) is None
