"""``velocity`` stage: RECON.h5 (heights) -> VELOCITY.h5 (depth-averaged velocity, acceleration).

Reads the height field, checks it against the bed depth, calls one method of
:data:`~vidfluid_cli.vision.methods.VELOCITY_METHODS` (pure functions in
``vision/velocity_*.py``) and writes the contract's datasets.
"""
from __future__ import annotations

import logging
import time
from pathlib import Path

import numpy as np
from tqdm import tqdm

from ..config import Config, to_dict
from ..errors import InputError
from ..sph.constants import G  # m/s^2, one gravity for the whole product
from ..store import StageWriter, describe_inputs, open_stage, require_finite, should_write
from ..store.stagefile import check_clip_memory
from ..vision.methods import VELOCITY_METHODS
from ..vision.velocity_operators import time_derivative
from . import StageResult

log = logging.getLogger(__name__)


def check_depth(height: np.ndarray, depth_px: float, path: Path, bed_depth_m: float,
                meters_per_pixel: float) -> None:
    """Refuse a bed depth that the deepest trough reaches (h = d + eta must stay positive).

    ``bed_depth_m`` > 0 is config's to check (``scene.bed_depth_m``); this is the data's part.
    """
    low = float(np.min(height))
    if depth_px + low <= 0:
        raise InputError(
            f"{path}: height: the deepest trough is {-low * meters_per_pixel:.4g} m below the "
            f"mean surface, deeper than the bed depth {bed_depth_m:.4g} m (--bed-depth / "
            f"scene.bed_depth_m must exceed it)")


def run(input_path: Path, output_path: Path, cfg: Config, *, overwrite: bool = False,
        meters_per_pixel: float | None = None, replace_stale: bool = False) -> StageResult:
    """Estimate the velocity of every frame of RECON.h5 and write VELOCITY.h5.

    Parameters
    ----------
    input_path : Path
        RECON.h5 (``height`` (T, H, W) px and the root attributes).
    output_path : Path
        VELOCITY.h5 to write (atomically).
    cfg : Config
        Uses ``cfg.velocity`` and ``cfg.scene.bed_depth_m``.
    overwrite : bool
        Compute it again whatever is there (``--overwrite``).
    replace_stale : bool
        Replace an existing output that is not current instead of refusing (``vidfluid run``).
    meters_per_pixel : float, optional
        Scene scale s (m/px) overriding the input file's (``--meters-per-pixel``).
    """
    t0 = time.perf_counter()
    input_path, output_path = Path(input_path), Path(output_path)
    vc = cfg.velocity
    with open_stage(input_path, "reconstruct") as r:
        s = float(meters_per_pixel) if meters_per_pixel is not None else r.meters_per_pixel
        d = float(cfg.scene.bed_depth_m)
        params = dict(to_dict(vc), bed_depth_m=d, meters_per_pixel=s)
        inputs = describe_inputs({"recon": input_path})
        if not should_write(output_path, "velocity", params=params, inputs=inputs,
                            overwrite=overwrite, replace_stale=replace_stale):
            return StageResult(output_path, skipped=True, summary="already current")
        # the solves hold the whole clip: height, u, v, their accelerations and CG work arrays
        check_clip_memory(r, "height", 48)
        height = r["height"][()].astype(np.float32, copy=False)
        for k in range(height.shape[0]):
            require_finite(height[k], input_path, "height", k)
        fps, rows, cols = r.fps, r.rows, r.cols
    if min(rows, cols) < 3:
        raise InputError(f"{input_path}: height: frames are {rows}x{cols} px, expected at least "
                         f"3x3")
    depth_px, g_px = d / s, G / s
    check_depth(height, depth_px, input_path, d, s)
    T = height.shape[0]
    passes = 1 + (vc.advection_passes if vc.method == "momentum" else 0)
    with tqdm(total=T * passes, desc="velocity", unit="frame", disable=None,
              leave=False) as bar:
        u, v, info = VELOCITY_METHODS[vc.method](
            height, fps=fps, depth_px=depth_px, g_px=g_px, alpha=vc.alpha, tol=vc.tol,
            maxiter=vc.maxiter, window=vc.window, rest_weight=vc.rest_weight,
            advection_passes=vc.advection_passes, progress=bar.update)
    if not (np.all(np.isfinite(u)) and np.all(np.isfinite(v))):
        raise InputError(f"{input_path}: height: the velocity solve diverged (NaN); check the "
                         f"bed depth and the heights")
    with StageWriter(output_path, "velocity", params=params, inputs=inputs, fps=fps,
                     meters_per_pixel=s, rows=rows, cols=cols) as w:
        shape = (T, rows, cols)
        w.create_dataset("height", shape, "f4", data=height)
        w.create_dataset("u", shape, "f4", data=u)
        w.create_dataset("v", shape, "f4", data=v)
        # du/dt at the frame times, the same differences as h_t (one-sided at the ends)
        w.create_dataset("accel_u", shape, "f4", data=time_derivative(u, fps).astype(np.float32))
        w.create_dataset("accel_v", shape, "f4", data=time_derivative(v, fps).astype(np.float32))
        w.create_dataset("solver_iterations", (T,), "i8", data=info["iterations"])
        w.attrs["alpha"] = float(vc.alpha)
        w.attrs["bed_depth_m"] = d
        w.attrs["method"] = vc.method
        w.attrs["g_px"] = g_px
    seconds = time.perf_counter() - t0
    speed = np.sqrt(u.astype(np.float64) ** 2 + v.astype(np.float64) ** 2)
    summary = (f"{T} frames {cols}x{rows}, method {vc.method}, mean |u| "
               f"{speed.mean() * s:.3g} m/s, {1000 * seconds / T:.1f} ms/frame")
    log.info("velocity: %s -> %s", summary, output_path)
    return StageResult(output_path, seconds=seconds, summary=summary,
                       extra={"iterations": int(np.sum(info["iterations"]))})
