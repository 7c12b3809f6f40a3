"""``vidfluid batch``: one ``vidfluid run`` per clip, fanned out over a Dask cluster.

With a scheduler address the clips go to that distributed cluster; otherwise to a LocalCluster
of worker processes on this machine. Each clip runs in its own work folder; a clip that fails is
reported in the summary and does not stop the others.
"""
from __future__ import annotations

import logging
import os
import time
import traceback
from dataclasses import dataclass
from pathlib import Path

from ..errors import InputError
from ..io.video import IMAGE_SUFFIXES

log = logging.getLogger(__name__)

VIDEO_SUFFIXES = (".mp4", ".avi", ".mov", ".mkv")


@dataclass
class ClipOutcome:
    """The result of one clip: ok or the one-line error, the time taken, the work folder."""

    clip: str
    ok: bool
    seconds: float
    workdir: str
    message: str


def find_clips(folder: Path) -> list[Path]:
    """Video files and frame folders directly inside ``folder``, sorted by name."""
    folder = Path(folder)
    if not folder.is_dir():
        raise InputError(f"{folder}: not a folder of clips")
    clips = []
    for p in sorted(folder.iterdir()):
        if p.is_file() and p.suffix.lower() in VIDEO_SUFFIXES:
            clips.append(p)
        elif p.is_dir() and any(q.suffix.lower() in IMAGE_SUFFIXES for q in p.iterdir()):
            clips.append(p)
    if not clips:
        raise InputError(f"{folder}: holds no clips ({', '.join(VIDEO_SUFFIXES)} or frame "
                         f"folders)")
    return clips


def run_clip(config_path: str, clip: str, workdir: str, threads: int | None = None
             ) -> ClipOutcome:
    """Run the whole pipeline on one clip; never raises (the error goes into the outcome).

    Runs inside a Dask worker process, so it imports what it needs and limits numba's threads
    to the worker's share of the cores.
    """
    from ..config import load_config
    from ..errors import VidfluidError
    from .pipeline import run_pipeline

    if threads:
        import numba
        numba.set_num_threads(max(1, min(threads, numba.config.NUMBA_NUM_THREADS)))
    os.environ.setdefault("TQDM_DISABLE", "1")
    t0 = time.perf_counter()
    try:
        cfg = load_config(config_path)
        run_pipeline(cfg, workdir=Path(workdir), input_path=Path(clip))
    except VidfluidError as e:
        return ClipOutcome(clip, False, time.perf_counter() - t0, workdir, str(e))
    except Exception as e:  # a bug in one clip must not stop the batch
        tb = traceback.format_exc(limit=3).strip().splitlines()[-1]
        return ClipOutcome(clip, False, time.perf_counter() - t0, workdir,
                           f"internal error: {type(e).__name__}: {e} ({tb})")
    return ClipOutcome(clip, True, time.perf_counter() - t0, workdir, "ok")


def run_batch(clips_dir: Path, config_path: Path, workdir: Path, *,
              scheduler: str | None = None, n_workers: int | None = None) -> list[ClipOutcome]:
    """Run every clip of ``clips_dir`` with ``config_path`` on a Dask cluster.

    Parameters
    ----------
    clips_dir : Path
        Folder of clips (see :func:`find_clips`).
    config_path : Path
        The base ``vidfluid run`` config; ``input.path`` is replaced per clip.
    workdir : Path
        Each clip gets ``workdir / <clip name>``.
    scheduler : str, optional
        Address of a Dask scheduler (``tcp://host:8786``); default: a LocalCluster.
    n_workers : int, optional
        Workers of the LocalCluster (default: the number of cores, one thread each).
    """
    from dask.distributed import Client, LocalCluster, as_completed

    clips = find_clips(clips_dir)
    workdir = Path(workdir)
    cluster = None
    if scheduler:
        client = Client(scheduler)
        threads = None
    else:
        n = n_workers or min(len(clips), os.cpu_count() or 1)
        cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                               dashboard_address=None)
        client = Client(cluster)
        threads = max(1, (os.cpu_count() or 1) // n)
    try:
        futures = [client.submit(run_clip, str(Path(config_path).resolve()), str(c.resolve()),
                                 str((workdir / c.name).resolve()), threads, pure=False,
                                 key=f"vidfluid-{c.name}-{time.time_ns()}")
                   for c in clips]
        outcomes = []
        for fut in as_completed(futures):
            try:
                o = fut.result()
            except Exception as e:  # the worker died (memory, kill): report, go on
                o = ClipOutcome("?", False, 0.0, "", f"worker failed: {type(e).__name__}: {e}")
            log.info("%s: %s (%.1f s)", Path(o.clip).name, o.message, o.seconds)
            outcomes.append(o)
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
    return sorted(outcomes, key=lambda o: o.clip)


def batch_table(outcomes: list[ClipOutcome]) -> str:
    """Summary table of a batch, one clip per line."""
    rows = [("clip", "status", "seconds", "workdir / error")]
    for o in outcomes:
        rows.append((Path(o.clip).name, "ok" if o.ok else "FAILED", f"{o.seconds:.1f}",
                     o.workdir if o.ok else o.message))
    widths = [max(len(r[i]) for r in rows) for i in range(3)]
    lines = ["  ".join(c.ljust(w) for c, w in zip(r[:3], widths)) + "  " + r[3] for r in rows]
    n_ok = sum(o.ok for o in outcomes)
    lines.append(f"{n_ok} of {len(outcomes)} clip(s) ok")
    return "\n".join(lines)
