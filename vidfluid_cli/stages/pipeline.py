"""``vidfluid run``: every stage in order inside one work folder, skipping what is current.

Each stage's own skip-or-refuse logic (``store.decide``, with ``replace_stale``) decides whether it
has work to do: an output that is complete and was made from the same inputs and parameters is
skipped, an interrupted ``simulate`` resumes, and anything else in the work folder (which ``run``
owns) is replaced.
``start``/``stop`` (``--from``/``--to``) rerun a part of the chain: the stages from ``start`` on
are forced to run again, the ones before it must already be in the work folder.
"""
from __future__ import annotations

import importlib
import inspect
import logging
import shutil
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from ..config import Config, resolve_path
from ..errors import ConfigError, InputError
from . import StageResult

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Step:
    """One stage of the chain: its name and the name of its output in the work folder."""

    name: str
    output: str


PIPELINE = (
    Step("reconstruct", "RECON.h5"),
    Step("velocity", "VELOCITY.h5"),
    Step("volumize", "VOLUME.h5"),
    Step("simulate", "SIM.h5"),
    Step("mesh", "mesh"),
)
STAGE_NAMES = tuple(s.name for s in PIPELINE)


def stage_function(name: str) -> Callable[..., StageResult]:
    """The ``run`` function of stage ``name`` (``vidfluid_cli.stages.<name>.run``)."""
    return importlib.import_module(f"{__package__}.{name}").run


def _call(fn: Callable[..., StageResult], *args, **kwargs) -> StageResult:
    """Call a stage with the keyword options it accepts (e.g. only simulate takes ``resume``)."""
    accepted = inspect.signature(fn).parameters
    return fn(*args, **{k: v for k, v in kwargs.items() if k in accepted})


def run_pipeline(cfg: Config, *, workdir: Path | None = None, input_path: Path | None = None,
                 start: str | None = None, stop: str | None = None,
                 stage_fn: Callable[[str], Callable[..., StageResult]] = stage_function,
                 on_stage: Callable[[str, StageResult], None] | None = None
                 ) -> list[tuple[str, StageResult]]:
    """Run the stages ``start``..``stop`` of :data:`PIPELINE`.

    Parameters
    ----------
    cfg : Config
        The whole configuration; ``input.path`` and ``workdir`` are resolved against the
        config file's folder unless ``input_path``/``workdir`` are given.
    workdir, input_path : Path, optional
        Overrides of ``workdir`` and ``input.path``.
    start, stop : str, optional
        First and last stage to run (names in :data:`STAGE_NAMES`).
    stage_fn : callable
        Maps a stage name to its ``run`` function (tests inject fakes).
    on_stage : callable, optional
        Called with (name, result) after each stage.

    Returns
    -------
    list of (name, StageResult)
    """
    workdir = Path(workdir) if workdir is not None else resolve_path(cfg, cfg.workdir)
    source = Path(input_path) if input_path is not None else resolve_path(cfg, cfg.input.path)
    first = STAGE_NAMES.index(start) if start else 0
    last = STAGE_NAMES.index(stop) if stop else len(PIPELINE) - 1
    if first > last:
        raise ConfigError(f"--from {start} comes after --to {stop}")
    if first == 0 and source is None:
        raise ConfigError("config: input.path is not set (the video to reconstruct); set it or "
                          "pass --input")
    workdir.mkdir(parents=True, exist_ok=True)
    results: list[tuple[str, StageResult]] = []
    previous = source if first == 0 else workdir / PIPELINE[first - 1].output
    if first > 0 and not previous.exists():
        raise InputError(f"{previous}: --from {start} needs the output of "
                         f"{PIPELINE[first - 1].name} in the work folder; run it first")
    for step in PIPELINE[first:last + 1]:
        out = workdir / step.output
        forced = start is not None  # --from reruns the chain from there, current or not
        if forced and out.exists():
            log.info("--from %s: removing %s to rerun %s", start, out, step.name)
            shutil.rmtree(out) if out.is_dir() else out.unlink()
        log.info("stage %s: %s -> %s", step.name, previous, out)
        t0 = time.perf_counter()
        # run owns the work folder: a stale output is replaced (never --overwrite, which would
        # recompute current outputs and restart an interrupted simulate from frame 0)
        result = _call(stage_fn(step.name), previous, out, cfg, overwrite=False,
                       replace_stale=True, resume=not forced)
        result.seconds = result.seconds or (time.perf_counter() - t0)
        results.append((step.name, result))
        if on_stage is not None:
            on_stage(step.name, result)
        previous = out
    return results


def summary_table(results: list[tuple[str, StageResult]]) -> str:
    """A plain-text table: stage, what happened, seconds, output path, summary."""
    rows = [("stage", "status", "seconds", "output", "")]
    for name, r in results:
        rows.append((name, "skipped" if r.skipped else "done", f"{r.seconds:.1f}", str(r.output),
                     "" if r.skipped else r.summary))
    widths = [max(len(row[i]) for row in rows) for i in range(4)]
    lines = ["  ".join(c.ljust(w) for c, w in zip(row[:4], widths)) + ("  " + row[4] if row[4]
                                                                      else "")
             for row in rows]
    total = sum(r.seconds for _, r in results)
    lines.append(f"total {total:.1f} s")
    return "\n".join(line.rstrip() for line in lines)
