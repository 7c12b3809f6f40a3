"""``volumize`` stage: VELOCITY.h5 (surface, velocity) -> VOLUME.h5 (particles of every frame).

Chooses the particle radius, counts every frame's particles (so the datasets are written once,
at their final size), then builds and smooths each frame with ``volume/`` and writes it.
"""
from __future__ import annotations

import logging
import math
import time
from pathlib import Path

import numpy as np
from tqdm import tqdm

from ..config import Config, to_dict
from ..errors import InputError
from ..limits import check_allocation
from ..store import StageWriter, describe_inputs, open_stage, require_finite, should_write
from ..store.stagefile import check_clip_memory, read_water_mask
from ..vision.velocity_operators import time_derivative
from ..volume.lattice import column_counts, volume_particles
from ..volume.smoothing import smooth_velocities
from . import StageResult

log = logging.getLogger(__name__)

PAPER_RADIUS_PX = 1.5
#: Bytes per particle while a frame is built and smoothed (lattice, velocities, normals, the
#: smoothing's neighbour lists), measured on the demo clip with a margin.
BYTES_PER_BUILD_PARTICLE = 400


def default_radius(height: np.ndarray, *, meters_per_pixel: float, bed_depth_m: float,
                   max_particles: int, water: np.ndarray | None = None) -> float:
    """The paper's R = 1.5 px, enlarged until no frame needs more than ``max_particles``.

    SPH cost grows with the particle count; a 352x288 clip 0.1 m deep (10 px) gives ~38k
    particles at R = 1.5 px, a deep one would give millions, which 2 cores cannot simulate.
    Only the water counts (``water`` (H, W) bool, None: every pixel): banks hold no particle.
    """
    depth_px = bed_depth_m / meters_per_pixel
    # np.where keeps the (H, W) sum's order, so an all-true mask sums exactly as no mask
    volume_px = max(float(np.sum(depth_px + height[k] if water is None
                                 else np.where(water, depth_px + height[k], 0.0)))
                    for k in range(height.shape[0]))
    r = max(PAPER_RADIUS_PX, 0.5 * (volume_px / max_particles) ** (1.0 / 3.0))
    while max(int(column_counts(height[k], r, meters_per_pixel=meters_per_pixel,
                                bed_depth_m=bed_depth_m, water=water).sum())
              for k in range(height.shape[0])) > max_particles:
        r *= 1.02
    return r


def lattice_drift(mean_u: float, mean_v: float, path: Path) -> tuple[float, float]:
    """The lattice's velocity, px/s along +column and +row: the measured surface current.

    ``mean_u``, ``mean_v`` (px/s) are VELOCITY.h5's ``current_mean_u``/``current_mean_v``, the
    surface current over the water. Moving the lattice so makes the surface particles of frame
    k + 1 the surface water of frame k carried downstream, so the correction's pairing (which
    puts a matched particle on the video's position) no longer pulls the simulated water back
    upstream every frame. The surface speed, not the depth mean: the surface is what the
    footage shows and what floating bodies ride on (docs/current.md "Carried between frames").
    """
    for name, val in (("current_mean_u", mean_u), ("current_mean_v", mean_v)):
        if not math.isfinite(val):
            raise InputError(f"{path}: {name} = {val}: expected a finite current (px/s)")
    return (float(mean_u), float(mean_v))


def run(input_path: Path, output_path: Path, cfg: Config, *, overwrite: bool = False,
        replace_stale: bool = False) -> StageResult:
    """Fill every frame of VELOCITY.h5 with particles and write VOLUME.h5.

    Parameters
    ----------
    input_path : Path
        VELOCITY.h5 (``height``, ``u``, ``v``; attributes ``bed_depth_m``, ``meters_per_pixel``,
        ``fps``).
    output_path : Path
        VOLUME.h5 to write (atomically).
    cfg : Config
        Uses ``cfg.volumize``.
    overwrite : bool
        Compute it again whatever is there (``--overwrite``).
    replace_stale : bool
        Replace an existing output that is not current instead of refusing (``vidfluid run``).
    """
    t0 = time.perf_counter()
    input_path, output_path = Path(input_path), Path(output_path)
    vc = cfg.volumize
    with open_stage(input_path, "velocity") as r:
        s, fps, rows, cols = r.meters_per_pixel, r.fps, r.rows, r.cols
        d = float(r.attrs["bed_depth_m"])
        if not (math.isfinite(d) and d > 0):
            raise InputError(f"{input_path}: bed_depth_m = {d}: expected a depth > 0 m")
        check_clip_memory(r, "height", 32)  # height (float64), u, v and eta_t of every frame
        height = r["height"][()].astype(np.float64)
        u = r["u"][()]
        v = r["v"][()]
        # banks (water_mask false) are walls: no particle in their columns (docs/footage.md);
        # VELOCITY.h5 files without the mask (hand-written, older) are all water
        water = read_water_mask(r, input_path, rows, cols) if "water_mask" in r else None
        # the steady current (docs/current.md): its surface value, for the power-law profile
        current_u = current_v = None
        drift = (0.0, 0.0)  # the lattice's speed, px/s along +column, +row
        expo = float(r.attrs.get("current_profile_exponent", 1.0 / 7.0))
        if "current_u" in r and "current_v" in r:
            current_u = r["current_u"][()].astype(np.float64)
            current_v = r["current_v"][()].astype(np.float64)
            for name, arr in (("current_u", current_u), ("current_v", current_v)):
                if arr.shape != (rows, cols):
                    raise InputError(f"{input_path}: {name} is {arr.shape}, expected "
                                     f"({rows}, {cols})")
                require_finite(arr, input_path, name)
            if not (math.isfinite(expo) and 0 < expo <= 1):
                raise InputError(f"{input_path}: current_profile_exponent = {expo}: expected "
                                 f"0 < e <= 1")
            if bool(r.attrs.get("current_measured", False)):
                drift = lattice_drift(float(r.attrs["current_mean_u"]),
                                      float(r.attrs["current_mean_v"]), input_path)
    for name, arr in (("height", height), ("u", u), ("v", v)):
        for k in range(arr.shape[0]):
            require_finite(arr[k], input_path, name, k)
    if d / s + float(height.min()) <= 0:
        raise InputError(f"{input_path}: height: the deepest trough "
                         f"{-float(height.min()) * s:.4g} m reaches below the bed "
                         f"(bed_depth_m = {d:.4g} m)")
    params = dict(to_dict(vc), bed_depth_m=d, meters_per_pixel=s)
    inputs = describe_inputs({"velocity": input_path})
    if not should_write(output_path, "volumize", params=params, inputs=inputs,
                        overwrite=overwrite, replace_stale=replace_stale):
        return StageResult(output_path, skipped=True, summary="already current")
    T = height.shape[0]
    # the lattice of frame k, moved with the current (docs/current.md "Carried between frames")
    shifts = [(drift[0] * k / fps, drift[1] * k / fps) for k in range(T)]
    radius_px = vc.radius_px if vc.radius_px is not None else default_radius(
        height, meters_per_pixel=s, bed_depth_m=d, max_particles=vc.max_particles, water=water)
    radius_m = radius_px * s
    counts = [int(column_counts(height[k], radius_px, meters_per_pixel=s, bed_depth_m=d,
                                water=water, lattice_offset_px=shifts[k]).sum())
              for k in range(T)]
    if water is not None and max(counts) == 0:
        raise InputError(f"{input_path}: water_mask: no lattice column (spacing 2R = "
                         f"{2 * radius_px:.3g} px) has its centre on a water pixel; give a "
                         f"smaller --radius or a wider mask")
    # --radius is not bound by max_particles: check what it asks for before building a frame
    check_allocation(max(counts), BYTES_PER_BUILD_PARTICLE,
                     what=f"one frame of {max(counts)} particles (R = {radius_px:.3g} px)",
                     where="--radius / volumize.radius_px" if vc.radius_px is not None
                     else "volumize.max_particles",
                     fix="use a larger radius (or leave it out: the default keeps within "
                         "volumize.max_particles)")
    offsets = np.zeros(T + 1, np.int64)
    np.cumsum(counts, out=offsets[1:])
    n = int(offsets[-1])
    eta_t = time_derivative(height, fps)
    z_top = d + float(height.max()) * s
    domain_min = np.array([-0.5 * s, -0.5 * s, 0.0])
    domain_max = np.array([(cols - 0.5) * s, (rows - 0.5) * s, z_top + vc.headroom * d])
    with StageWriter(output_path, "volumize", params=params, inputs=inputs, fps=fps,
                     meters_per_pixel=s, rows=rows, cols=cols) as w:
        w.create_dataset("frame_offsets", (T + 1,), "i8", data=offsets)
        ds_pos = w.create_dataset("position", (n, 3), "f4")
        ds_vel = w.create_dataset("velocity", (n, 3), "f4")
        ds_surf = w.create_dataset("surface", (n,), "bool")
        ds_nrm = w.create_dataset("normal", (n, 3), "f4")
        for k in tqdm(range(T), desc="volumize", unit="frame", disable=None, leave=False):
            p = volume_particles(height[k], eta_t[k], u[k], v[k], radius_px=radius_px,
                                 meters_per_pixel=s, bed_depth_m=d,
                                 surface_velocity_factor=vc.surface_velocity_factor,
                                 water=water, current_u=current_u, current_v=current_v,
                                 current_exponent=expo, lattice_offset_px=shifts[k])
            vel = p["velocity"]
            if vc.smoothing:
                vel = smooth_velocities(p["position"], vel, p["offsets"], p["columns"],
                                        radius_m=radius_m, support_m=vc.smoothing_radius *
                                        radius_m)
            sl = slice(int(offsets[k]), int(offsets[k + 1]))
            assert len(p["position"]) == sl.stop - sl.start
            ds_pos[sl] = p["position"]
            ds_vel[sl] = vel
            ds_surf[sl] = p["surface"]
            ds_nrm[sl] = p["normal"]
        if water is not None:
            w.create_dataset("water_mask", (rows, cols), "bool", data=water)
        w.attrs["particle_radius"] = float(radius_m)
        w.attrs["particle_radius_px"] = float(radius_px)
        w.attrs["domain_min"] = domain_min
        w.attrs["domain_max"] = domain_max
        w.attrs["bed_depth_m"] = d
        w.attrs["lattice_drift_px_s"] = np.asarray(drift, np.float64)
    seconds = time.perf_counter() - t0
    summary = (f"{T} frames, {min(counts)}-{max(counts)} particles per frame, R = "
               f"{radius_px:.3g} px = {radius_m:.3g} m"
               + (f", banks empty ({water.mean():.0%} water)" if water is not None
                  and not water.all() else "")
               + f", {1000 * seconds / T:.1f} ms/frame")
    log.info("volumize: %s -> %s", summary, output_path)
    return StageResult(output_path, seconds=seconds, summary=summary,
                       extra={"radius_px": radius_px, "particles": counts})
