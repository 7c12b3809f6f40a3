"""``vidfluid simulate VOLUME.h5 -o SIM.h5``: SPH fluid (and solids) from a volume file."""
from __future__ import annotations

from pathlib import Path

import click

from ..config import load_config
from .options import config_option, input_argument, output_option, overwrite_option


@click.command()
@input_argument("volume")
@output_option("SIM.h5 to write (written at the end; finished frames wait in "
               "SIM.h5.partial/, see --resume).")
@config_option
@click.option("--scene", "scene_path", type=click.Path(dir_okay=False, path_type=Path),
              default=None, help="Solids YAML, or a CONFIG.yaml whose simulate.scene is used "
                                 "(default: the config's simulate.scene).")
@click.option("--frames", type=click.IntRange(1, 10_000_000), default=None,
              help="Video-frame intervals to simulate (default: all volume frames).")
@click.option("--no-correction", "no_correction", is_flag=True, default=False,
              help="SPH only, from the first volume frame (no correction toward the video).")
@click.option("--resume", is_flag=True, default=False,
              help="Continue an interrupted run (its SIM.h5.partial/) from its last complete "
                   "frame, or extend a finished SIM.h5 to more --frames.")
@overwrite_option
@click.pass_context
def simulate(ctx: click.Context, volume: Path, output: Path, config_path: Path | None,
             scene_path: Path | None, frames: int | None, no_correction: bool, resume: bool,
             overwrite: bool) -> None:
    """Simulate the fluid of VOLUME.h5 with WCSPH into SIM.h5 (one frame per video frame)."""
    from ..stages import simulate as stage

    cfg = load_config(config_path)
    result = stage.run(volume, output, cfg, overwrite=overwrite, resume=resume, frames=frames,
                       correction=False if no_correction else None, scene_path=scene_path,
                       progress=not (ctx.obj or {}).get("quiet", False))
    if not result.skipped:
        click.echo(f"vidfluid: simulate: {result.summary} ({result.seconds:.1f} s) -> "
                   f"{result.output}", err=True)
