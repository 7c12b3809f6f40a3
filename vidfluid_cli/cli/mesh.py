"""``vidfluid mesh SIM.h5 -o OUTDIR``: PLY surfaces per frame, rendered frames and MP4s."""
from __future__ import annotations

import logging
from pathlib import Path

import click

from ..config import RENDERERS, load_config
from .options import config_option, input_argument, output_option, overwrite_option

log = logging.getLogger(__name__)


@click.command()
@input_argument("sim")
@output_option("Output folder (fluid_%05d.ply, <solid>_%05d.ply, frames/, render.mp4).",
               file=False)
@config_option
@click.option("--render/--no-render", "render_frames", default=None,
              help="Render PNG frames, render.mp4 and side_by_side.mp4 (default: mesh.render).")
@click.option("--renderer", type=click.Choice(RENDERERS), default=None,
              help="preview: vidfluid's rasteriser (needs nothing); blender: Cycles in a "
                   "headless Blender on the PATH (default: mesh.renderer).")
@click.option("--usd/--no-usd", "usd", default=None,
              help="Also write OUTDIR/scene.usdc, the whole animation in one USD file (needs "
                   "vidfluid[usd]; default: mesh.usd).")
@overwrite_option
def mesh(sim: Path, output: Path, config_path: Path | None, render_frames: bool | None,
         renderer: str | None, usd: bool | None, overwrite: bool) -> None:
    """Mesh the fluid and every solid of SIM.h5 per frame into OUTDIR, and render them."""
    from ..stages import mesh as stage  # numba kernels load only when the command runs

    cfg = load_config(config_path)
    result = stage.run(sim, output, cfg, overwrite=overwrite, render_frames=render_frames,
                       renderer=renderer, usd=usd)
    log.info("%s", result.summary)
    click.echo(str(result.output))
