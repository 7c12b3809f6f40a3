"""``vidfluid volumize VELOCITY.h5 -o VOLUME.h5``: particles from the bed to the surface."""
from __future__ import annotations

from pathlib import Path

import click

from ..config import load_config
from .options import config_option, input_argument, output_option, overwrite_option


@click.command()
@input_argument("velocity_file")
@output_option("VOLUME.h5 to write.")
@config_option
@click.option("--radius", type=float, default=None,
              help="Particle radius R, px (lattice spacing 2R; paper 1.5). Default: 1.5, "
                   "enlarged to stay within volumize.max_particles.")
@overwrite_option
def volumize(velocity_file: Path, output: Path, config_path, radius, overwrite: bool) -> None:
    """Fill every frame of VELOCITY.h5 with particles from the river bed to the surface."""
    from ..stages.volumize import run
    cfg = load_config(config_path, {"volumize.radius_px": radius})
    res = run(velocity_file, output, cfg, overwrite=overwrite)
    click.echo(str(res.output))
