"""``vidfluid velocity RECON.h5 -o VELOCITY.h5``: shallow-water velocity of every frame."""
from __future__ import annotations

from pathlib import Path

import click

from ..config import load_config
from ..vision.methods import VELOCITY_METHODS
from .options import config_option, input_argument, output_option, overwrite_option


@click.command()
@input_argument("recon")
@output_option("VELOCITY.h5 to write.")
@config_option
@click.option("--method", type=click.Choice(list(VELOCITY_METHODS)), default=None,
              help="momentum (default): mass + momentum equations; continuity: the paper's "
                   "eq. 7.")
@click.option("--alpha", type=float, default=None, help="Smoothness weight alpha, px.")
@click.option("--current", type=click.Choice(["none", "velocimetry"]), default=None,
              help="none (default): the waves' velocity; velocimetry: add the steady surface "
                   "current measured from the frames (rivers, docs/current.md).")
@click.option("--bed-depth", type=float, default=None, help="Still-water depth d, m.")
@click.option("--meters-per-pixel", type=float, default=None,
              help="Scene scale s, m/px (default: the input file's).")
@overwrite_option
def velocity(recon: Path, output: Path, config_path, method, alpha, current, bed_depth,
             meters_per_pixel, overwrite: bool) -> None:
    """Estimate the depth-averaged water velocity of every frame of RECON.h5."""
    from ..stages.velocity import run
    overrides = {"velocity.method": method, "velocity.alpha": alpha, "velocity.current": current,
                 "scene.bed_depth_m": bed_depth, "scene.meters_per_pixel": meters_per_pixel}
    cfg = load_config(config_path, overrides)
    res = run(recon, output, cfg, overwrite=overwrite,
              meters_per_pixel=cfg.scene.meters_per_pixel if meters_per_pixel is not None
              else None)
    click.echo(str(res.output))
