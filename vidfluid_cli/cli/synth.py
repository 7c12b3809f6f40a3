"""``vidfluid synth OUTDIR --kind NAME``: a synthetic clip with its exact truth."""
from __future__ import annotations

import logging
from pathlib import Path

import click

from ..synthetic import KINDS, make_clip

log = logging.getLogger(__name__)

PRESETS = {
    "paper": dict(rows=288, cols=352, frames=50),   # the paper's CIF video size
    "demo": dict(rows=72, cols=96, frames=40),      # sized for `make demo` on 2 cores
    "tiny": dict(rows=32, cols=40, frames=4),       # tests
}


@click.command()
@click.argument("outdir", type=click.Path(file_okay=False, path_type=Path))
@click.option("--kind", type=click.Choice(KINDS), default="waves", show_default=True,
              help="waves: linear shallow-water plane waves (exact); hump: a released hump "
                   "(nonlinear shallow-water solver).")
@click.option("--preset", type=click.Choice(list(PRESETS)), default="paper", show_default=True,
              help="Frame size and count: paper 352x288x50, demo 96x72x40, tiny 40x32x4.")
@click.option("--rows", type=click.IntRange(8, 4096), default=None, help="Frame height, px.")
@click.option("--cols", type=click.IntRange(8, 4096), default=None, help="Frame width, px.")
@click.option("--frames", type=click.IntRange(1, 100000), default=None, help="Frame count.")
@click.option("--fps", type=click.FloatRange(0, 1000, min_open=True), default=25.0,
              show_default=True, help="Frame rate, 1/s.")
@click.option("--meters-per-pixel", type=click.FloatRange(0, 100, min_open=True), default=0.01,
              show_default=True, help="Scene scale, m/px.")
@click.option("--bed-depth", type=click.FloatRange(0, 1000, min_open=True), default=0.1,
              show_default=True, help="Still-water depth, m.")
@click.option("--light-tilt", type=float, default=30.0, show_default=True,
              help="Light tilt, degrees from +x toward +y.")
@click.option("--light-slant", type=click.FloatRange(0, 89), default=45.0, show_default=True,
              help="Light slant from the viewing axis, degrees.")
@click.option("--albedo", type=click.FloatRange(0, 1, min_open=True), default=0.7,
              show_default=True)
@click.option("--ambient", type=click.FloatRange(0, 1), default=0.1, show_default=True)
@click.option("--noise", type=click.FloatRange(0, 1), default=0.0, show_default=True,
              help="Sensor noise, standard deviation in grey levels / 255.")
@click.option("--glints", type=click.FloatRange(0, 0.5), default=0.0, show_default=True,
              help="Fraction of pixels with specular glints.")
@click.option("--shadows/--no-shadows", default=False, show_default=True,
              help="Cast shadows.")
@click.option("--max-slope", type=click.FloatRange(0, 2, min_open=True), default=0.15,
              show_default=True, help="Largest surface slope the scene aims for.")
@click.option("--container", type=click.Choice(["mp4", "avi", "mov", "mkv", "folder"]),
              default="mkv", show_default=True,
              help="Video container: mkv (FFV1, lossless), mp4/mov (MPEG-4, lossy), avi "
                   "(MJPEG, lossy), or a folder of PNGs.")
@click.option("--codec", type=click.Choice(["h264", "mpeg4"]), default=None,
              help="Encode with the ffmpeg program instead of the container's OpenCV codec: "
                   "h264 (libx264) or mpeg4 (MPEG-4 Part 2); container mp4/mkv/mov/avi.")
@click.option("--bitrate", "bitrate_kbps", type=click.FloatRange(0, 1e6, min_open=True),
              default=None, help="Target bitrate of --codec, kbit/s (default: the encoder's).")
@click.option("--seed", type=int, default=0, show_default=True)
def synth(outdir: Path, kind: str, preset: str, rows, cols, frames, fps, meters_per_pixel,
          bed_depth, light_tilt, light_slant, albedo, ambient, noise, glints, shadows,
          max_slope, container, codec, bitrate_kbps, seed) -> None:
    """Write a synthetic water clip with its exact truth into OUTDIR.

    OUTDIR gets clip.mkv (or clip.mp4, ..., or frames/), truth.h5 (height px, u/v px/s, light) and config.yaml,
    a `vidfluid run` config for the clip.
    """
    size = dict(PRESETS[preset])
    size.update({k: v for k, v in dict(rows=rows, cols=cols, frames=frames).items()
                 if v is not None})
    out = make_clip(outdir, kind, fps=fps, meters_per_pixel=meters_per_pixel,
                    bed_depth_m=bed_depth, tilt_deg=light_tilt, slant_deg=light_slant,
                    albedo=albedo, ambient=ambient, noise=noise, glint_fraction=glints,
                    shadows=shadows, max_slope=max_slope, container=container, seed=seed,
                    codec=codec, bitrate_kbps=bitrate_kbps, **size)
    log.info("wrote %s (%s, %dx%d, %d frames)", out, kind, size["cols"], size["rows"],
             size["frames"])
    click.echo(str(out))
