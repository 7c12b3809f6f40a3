"""``vidfluid reconstruct INPUT -o RECON.h5``: height field per frame by shape from shading."""
from __future__ import annotations

from pathlib import Path

import click

from ..config import load_config
from ..vision.methods import SFS_METHODS
from .options import config_option, input_argument, output_option, overwrite_option


@click.command()
@input_argument("input_path")
@output_option("RECON.h5 to write.")
@config_option
@click.option("--method", type=click.Choice(list(SFS_METHODS)), default=None,
              help="Shape-from-shading method (default: reconstruct.method, 'fourier-st'; "
                   "'fourier' is the faster per-frame one).")
@click.option("--light-tilt", type=float, default=None,
              help="Light tilt, degrees from +x (columns) toward +y (rows); default: estimated.")
@click.option("--light-slant", type=float, default=None,
              help="Light slant from the viewing axis, degrees; default: estimated.")
@click.option("--frames", default=None, help="Frame range A:B (0-based, B exclusive).")
@overwrite_option
def reconstruct(input_path: Path, output: Path, config_path: Path | None, method: str | None,
                light_tilt: float | None, light_slant: float | None, frames: str | None,
                overwrite: bool) -> None:
    """Reconstruct a height field per frame of INPUT (video or frame folder) into RECON.h5."""
    from ..stages.reconstruct import run

    cfg = load_config(config_path, {"reconstruct.method": method,
                                    "scene.light_tilt_deg": light_tilt,
                                    "scene.light_slant_deg": light_slant,
                                    "input.frames": frames})
    run(input_path, output, cfg, overwrite=overwrite)
