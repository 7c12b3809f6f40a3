"""``vidfluid batch CLIPS_DIR --config CONFIG.yaml``: one run per clip on a Dask cluster."""
from __future__ import annotations

from pathlib import Path

import click

from ..config import load_config
from ..errors import RunFailure
from ..stages.batch import batch_table, run_batch


@click.command()
@click.argument("clips_dir", type=click.Path(file_okay=False, path_type=Path))
@click.option("--config", "config_path", required=True,
              type=click.Path(dir_okay=False, path_type=Path),
              help="Base `vidfluid run` config; input.path is replaced by each clip.")
@click.option("--workdir", type=click.Path(file_okay=False, path_type=Path), default=None,
              help="Parent of the per-clip work folders (default: the config's workdir).")
@click.option("--scheduler", default=None, metavar="ADDRESS",
              help="Dask scheduler address (tcp://host:8786); default: a LocalCluster here.")
@click.option("--workers", type=click.IntRange(1, 1024), default=None,
              help="Workers of the LocalCluster (default: one per core).")
def batch(clips_dir: Path, config_path: Path, workdir: Path | None, scheduler: str | None,
          workers: int | None) -> None:
    """Run the whole pipeline on every clip in CLIPS_DIR, in parallel on Dask.

    Each clip (a video file or a folder of frames) gets its own work folder WORKDIR/<clip>; a
    clip that fails is reported in the summary table and does not stop the others. Exit status
    1 when any clip failed.
    """
    cfg = load_config(config_path)  # validate once, before starting any worker
    from ..config import resolve_path
    workdir = workdir if workdir is not None else resolve_path(cfg, cfg.workdir)
    outcomes = run_batch(clips_dir, config_path, workdir, scheduler=scheduler, n_workers=workers)
    click.echo(batch_table(outcomes))
    failed = [o for o in outcomes if not o.ok]
    if failed:
        raise RunFailure(f"{len(failed)} of {len(outcomes)} clip(s) failed; see the table")
