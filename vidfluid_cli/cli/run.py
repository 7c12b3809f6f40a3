"""``vidfluid run CONFIG.yaml``: the whole pipeline in one work folder."""
from __future__ import annotations

import logging
from pathlib import Path

import click

from ..config import load_config
from ..stages.pipeline import STAGE_NAMES, run_pipeline, summary_table

log = logging.getLogger(__name__)


@click.command()
@click.argument("config", type=click.Path(dir_okay=False, path_type=Path))
@click.option("--workdir", type=click.Path(file_okay=False, path_type=Path), default=None,
              help="Work folder for the stage files (default: the config's `workdir`).")
@click.option("--input", "input_path", type=click.Path(path_type=Path), default=None,
              help="Video or frame folder (default: the config's `input.path`).")
@click.option("--from", "start", type=click.Choice(STAGE_NAMES), default=None,
              help="Rerun from this stage on (earlier outputs must be in the work folder).")
@click.option("--to", "stop", type=click.Choice(STAGE_NAMES), default=None,
              help="Stop after this stage.")
def run(config: Path, workdir: Path | None, input_path: Path | None, start: str | None,
        stop: str | None) -> None:
    """Run reconstruct, velocity, volumize, simulate and mesh on the clip of CONFIG.yaml.

    Stages whose output in the work folder is complete and made from the same inputs and
    parameters are skipped; an interrupted simulate resumes. A table of what ran, how long it
    took and where the outputs are is printed at the end (on stdout).
    """
    cfg = load_config(config)
    results = run_pipeline(cfg, workdir=workdir, input_path=input_path, start=start, stop=stop,
                           on_stage=lambda name, r: log.info(
                               "%s %s in %.1f s: %s", name, "skipped" if r.skipped else "done",
                               r.seconds, r.output))
    click.echo(summary_table(results))
