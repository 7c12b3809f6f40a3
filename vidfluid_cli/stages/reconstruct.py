"""``reconstruct`` stage: video -> RECON.h5, a height field per frame (method.md §1-2).

Per frame: grey level -> normalised intensity E -> shape from shading (``reconstruct.method``) ->
height_raw -> statistical outliers -> hole filling -> box smoothing -> mean removal -> height,
plus the colour remap. Frames are decoded and written in order on the main thread and processed on a
pool of ``reconstruct.workers`` threads (the numba kernels release the GIL); at most two frames per
worker are in flight, so memory is a few frames whatever the clip's length. Parallelism is over
frames rather than inside a frame: one hand-off per frame instead of one per kernel, which holds up
on a loaded machine where per-kernel thread launches stall.
"""
from __future__ import annotations

import logging
import math
import os
import time
import zlib
from collections import deque
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from ..config import Config, parse_frame_range, to_dict
from ..errors import InputError
from ..io.video import frame_range, iter_frames, probe_video
from ..store import StageWriter, describe_inputs, should_write
from ..vision.cleanup import box_smooth, fill_holes, remove_mean
from ..vision.light import LOW_SLANT_DEG, estimate_light
from ..vision.methods import SFS_METHODS
from ..vision.outliers import highlight_mask, statistical_outliers
from ..vision.reflectance import light_gradient
from ..vision.remap import colour_remap
from . import StageResult

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Light:
    """The light and albedo a clip is reconstructed with."""

    tilt_deg: float
    slant_deg: float
    albedo: float
    estimated: bool
    anisotropy: float | None = None


def resolve_light(video: Path, start: int, stop: int, cfg: Config) -> Light:
    """The light from the config, estimating whatever the user did not give (method.md §1)."""
    sc, rc = cfg.scene, cfg.reconstruct
    if sc.light_tilt_deg is not None and sc.light_slant_deg is not None and sc.albedo is not None:
        return Light(float(sc.light_tilt_deg), float(sc.light_slant_deg), float(sc.albedo), False)
    n = min(rc.light_frames, stop - start)
    greys = [f.grey for f in iter_frames(video, start, start + n)]
    if not greys:
        raise InputError(f"{video}: no frame could be decoded to estimate the light")
    ambient = rc.ambient if rc.ambient is not None else 0.0
    est = estimate_light(greys, ambient=ambient, albedo=sc.albedo,
                         assumed_slant_deg=(sc.light_slant_deg if sc.light_slant_deg is not None
                                            else rc.assumed_slant_deg))
    tilt = float(sc.light_tilt_deg) if sc.light_tilt_deg is not None else est.tilt_deg
    slant = float(sc.light_slant_deg) if sc.light_slant_deg is not None else est.slant_deg
    albedo = float(sc.albedo) if sc.albedo is not None else est.albedo
    if sc.albedo is None and sc.light_slant_deg is not None:
        mean_lit = float(np.mean([np.mean(g) for g in greys])) - ambient
        albedo = max(mean_lit, 1e-3) / math.cos(math.radians(slant))
    if sc.light_tilt_deg is None:
        log.warning("%s: light tilt estimated as %.1f deg (image anisotropy %.2f); a single image "
                    "fixes the tilt only modulo 180 deg (the height's sign): pass --light-tilt "
                    "if the light comes from the other side", video, tilt, est.anisotropy)
        if est.anisotropy < 0.1:
            log.warning("%s: the frames show almost no shading orientation: the light may be "
                        "close to the viewing axis, or the scene is not water", video)
    if est.slant_assumed and sc.light_slant_deg is None:
        log.warning("%s: light slant unknown and albedo unknown: assuming slant %.0f deg (it "
                    "sets only the height scale); pass --light-slant or scene.albedo", video,
                    slant)
    # light_estimated is about the light direction: an albedo estimated from given angles is not
    # an estimated light
    direction_estimated = sc.light_tilt_deg is None or sc.light_slant_deg is None
    return Light(tilt, slant, albedo, direction_estimated, est.anisotropy)


def stage_params(cfg: Config, light: Light, start: int, stop: int) -> dict[str, Any]:
    """What the file records in ``params`` (and what decides whether it is current)."""
    section = to_dict(cfg.reconstruct)
    section.pop("workers")  # how many threads does not change the result
    return {"reconstruct": section,
            "scene": {"light_tilt_deg": light.tilt_deg, "light_slant_deg": light.slant_deg,
                      "albedo": light.albedo, "light_estimated": light.estimated,
                      "fps": cfg.scene.fps, "meters_per_pixel": cfg.scene.meters_per_pixel},
            "frames": [start, stop]}


@dataclass
class FrameResult:
    """Everything the stage writes for one frame."""

    intensity: np.ndarray
    height_raw: np.ndarray
    outlier_mask: np.ndarray
    height: np.ndarray
    remap: np.ndarray
    ambient: float
    timings: dict[str, float]
    #: pixels whose SFS height was NaN/inf and was repaired (set to 0 before clean-up, which then
    #: treats them like any other pixel); counted per frame into RECON.h5 ``nonfinite_pixels``
    nonfinite: int = 0


def reconstruct_frame(grey: np.ndarray, bgr: np.ndarray, solver, light: Light, cfg: Config
                      ) -> FrameResult:
    """One frame through SFS, clean-up and remap (pure: arrays in, arrays out)."""
    rc = cfg.reconstruct
    t: dict[str, float] = {}
    t0 = time.perf_counter()
    g = np.asarray(grey, dtype=np.float64)
    cos_s = math.cos(math.radians(light.slant_deg))
    # ambient per frame: the level that makes the mean of E the flat surface's R = cos(slant)
    ambient = rc.ambient if rc.ambient is not None else float(g.mean()) - light.albedo * cos_s
    E = (g - ambient) / light.albedo
    glints = None
    if rc.cleanup and rc.highlight_sigma > 0:
        glints = highlight_mask(E, n_sigma=rc.highlight_sigma)
        if glints.any():
            E = fill_holes(E, glints, window=rc.fill_window)
    t1 = time.perf_counter()
    Z = solver(E)
    bad = ~np.isfinite(Z)
    nonfinite = int(bad.sum())
    if nonfinite:
        # a diverging solver (Tsai-Shah on a dark frame): repair, count, and report in the
        # file and the summary rather than let NaN reach the velocity solve
        Z = np.where(bad, 0.0, Z)
    h_raw = remove_mean(Z - Z.min())
    t2 = time.perf_counter()
    t["sfs"] = t2 - t1
    t["normalise"] = t1 - t0
    if rc.cleanup:
        mask = statistical_outliers(h_raw, k=rc.outlier_k, n_std=rc.outlier_std)
        if glints is not None:
            mask |= glints
        t3 = time.perf_counter()
        filled = fill_holes(h_raw, mask, window=rc.fill_window)
        t4 = time.perf_counter()
        height = remove_mean(box_smooth(filled, window=rc.smooth_window))
        t5 = time.perf_counter()
        t.update(outliers=t3 - t2, fill=t4 - t3, smooth=t5 - t4)
    else:
        mask = np.zeros(h_raw.shape, dtype=bool)
        height = h_raw
        t5 = time.perf_counter()
    remap = colour_remap(height, bgr, grey)
    t["remap"] = time.perf_counter() - t5
    return FrameResult(_finite32(E), _finite32(h_raw), mask, _finite32(height), remap,
                       float(ambient), t, nonfinite)


def _finite32(a: np.ndarray) -> np.ndarray:
    """float32 copy with NaN/inf (e.g. a diverging Tsai-Shah run overflowing float32) set to 0:
    the file is guaranteed NaN-free."""
    with np.errstate(over="ignore", invalid="ignore"):
        out = np.asarray(a, dtype=np.float32)
    if not np.all(np.isfinite(out)):
        log.warning("non-finite values in a frame set to 0 (the method diverged there)")
        out = np.nan_to_num(out, nan=0.0, posinf=0.0, neginf=0.0)
    return out


_DATASETS = ("intensity", "height_raw", "outlier_mask", "height", "remap")


def gzip_shuffle_chunk(array: np.ndarray, level: int = 1) -> bytes:
    """One HDF5 chunk as the shuffle + deflate filter pipeline stores it.

    The datasets are made by :func:`~vidfluid_cli.store.create_dataset` (one frame per chunk,
    shuffle, gzip level 1). Compressing a frame here, on the worker thread (zlib releases the GIL),
    and handing HDF5 the finished chunk (``write_direct_chunk``) takes the compression, the
    largest cost of writing, off the single writer thread. The file is the same standard gzip
    file any HDF5 tool reads.
    """
    a = np.ascontiguousarray(array)
    size = a.dtype.itemsize
    raw = a.view(np.uint8).reshape(-1, size).T.tobytes() if size > 1 else a.view(np.uint8).tobytes()
    return zlib.compress(raw, level)


def _process(grey, bgr, solver, light, cfg) -> tuple[FrameResult, dict[str, bytes]]:
    r = reconstruct_frame(grey, bgr, solver, light, cfg)
    t0 = time.perf_counter()
    chunks = {name: gzip_shuffle_chunk(getattr(r, name)) for name in _DATASETS}
    r.timings["compress"] = time.perf_counter() - t0
    return r, chunks


def run(input_path: Path, output_path: Path, cfg: Config, *, overwrite: bool = False,
        progress: bool | None = None, replace_stale: bool = False) -> StageResult:
    """Reconstruct a height field per frame of a video (or frame folder) into RECON.h5.

    Parameters
    ----------
    input_path : Path
        Video file or folder of frames.
    output_path : Path
        RECON.h5 to write (atomically).
    cfg : Config
        Uses ``reconstruct``, ``scene`` (light, albedo, fps, scale) and ``input.frames``.
    overwrite : bool
        Compute it again whatever is there (``--overwrite``).
    replace_stale : bool
        Replace an existing output that is not current instead of refusing (``vidfluid run``).
    progress : bool or None
        Progress bar on stderr (None: only on a terminal).
    """
    t_start = time.perf_counter()
    input_path, output_path = Path(input_path), Path(output_path)
    info = probe_video(input_path, fps=cfg.scene.fps)
    a, b = parse_frame_range(cfg.input.frames, key="input.frames")
    start, stop = frame_range(info, a, b)
    light = resolve_light(input_path, start, stop, cfg)
    if light.slant_deg < LOW_SLANT_DEG:
        log.warning("%s: light slant %.1f deg is close to the viewing axis: the image carries "
                    "almost no first-order slope signal (it scales with sin(slant) = %.2f), so "
                    "the height will be weak and noisy", input_path, light.slant_deg,
                    math.sin(math.radians(light.slant_deg)))
    params = stage_params(cfg, light, start, stop)
    inputs = describe_inputs({"video": input_path})
    if not should_write(output_path, "reconstruct", params=params, inputs=inputs,
                        overwrite=overwrite, replace_stale=replace_stale):
        return StageResult(output_path, skipped=True, summary=f"{output_path} is current")
    ps, qs = light_gradient(light.tilt_deg, light.slant_deg)
    H, W, T = info.rows, info.cols, stop - start
    solver = SFS_METHODS[cfg.reconstruct.method]((H, W), ps, qs, cfg.reconstruct)
    totals: dict[str, float] = {}
    n_outliers = 0
    n_nonfinite = 0
    with StageWriter(output_path, "reconstruct", params=params, inputs=inputs, fps=info.fps,
                     meters_per_pixel=cfg.scene.meters_per_pixel, rows=H, cols=W) as w:
        ds = {name: w.create_dataset(name, (T, H, W), dt) for name, dt in
              (("intensity", "f4"), ("height_raw", "f4"), ("outlier_mask", "bool"),
               ("height", "f4"))}
        ds["remap"] = w.create_dataset("remap", (T, H, W, 3), "u1")
        ambient = w.create_dataset("ambient", (T,), "f4")
        nonfinite = w.create_dataset("nonfinite_pixels", (T,), "i8")
        w.attrs["method"] = cfg.reconstruct.method
        w.attrs["light_tilt_deg"] = light.tilt_deg
        w.attrs["light_slant_deg"] = light.slant_deg
        w.attrs["light_estimated"] = bool(light.estimated)
        w.attrs["albedo"] = light.albedo
        w.attrs["frame_start"] = np.int64(start)
        done = 0
        bar = tqdm(total=T, desc="reconstruct", unit="frame", disable=(None if progress is None
                                                                        else not progress))
        workers = cfg.reconstruct.workers or os.cpu_count() or 1
        direct = {name: (d.chunks == (1,) + d.shape[1:] and d.compression == "gzip"
                         and d.compression_opts == 1 and d.shuffle and not d.fletcher32
                         and d.scaleoffset is None) for name, d in ds.items()}
        pending: deque = deque()

        def write_one() -> None:
            nonlocal done, n_outliers, n_nonfinite
            k, fut = pending.popleft()
            r, chunks = fut.result()
            for name in _DATASETS:
                if direct[name]:
                    ds[name].id.write_direct_chunk((k,) + (0,) * (ds[name].ndim - 1),
                                                   chunks[name])
                else:
                    ds[name][k] = getattr(r, name)
            ambient[k] = r.ambient
            nonfinite[k] = r.nonfinite
            n_nonfinite += r.nonfinite
            n_outliers += int(r.outlier_mask.sum())
            for key, v in r.timings.items():
                totals[key] = totals.get(key, 0.0) + v
            done += 1
            bar.update(1)

        with ThreadPoolExecutor(max_workers=workers) as pool:
            for frame in iter_frames(input_path, start, stop):
                if frame.grey.shape != (H, W):
                    raise InputError(f"{input_path}: frame {frame.index} is "
                                     f"{frame.grey.shape[1]}x{frame.grey.shape[0]}, expected "
                                     f"{W}x{H}")
                pending.append((frame.index - start,
                                pool.submit(_process, frame.grey, frame.bgr, solver, light,
                                            cfg)))
                while len(pending) > 2 * workers:
                    write_one()
            while pending:
                write_one()
        bar.close()
        nonfinite_per_frame = nonfinite[()]
        if done != T:
            raise InputError(f"{input_path}: only {done} of {T} frames could be decoded "
                             f"(truncated video?)")
    seconds = time.perf_counter() - t_start
    summary = (f"{T} frames {W}x{H}, method {cfg.reconstruct.method}, light tilt "
               f"{light.tilt_deg:.1f} slant {light.slant_deg:.1f} deg"
               f"{' (estimated)' if light.estimated else ''}, albedo {light.albedo:.3f}, "
               f"outliers {n_outliers / max(T * H * W, 1):.2%}, {seconds:.1f} s")
    if n_nonfinite:
        summary += (f"; {n_nonfinite} non-finite SFS heights repaired (set to 0) in "
                    f"{int(np.count_nonzero(nonfinite_per_frame))} frames, see nonfinite_pixels")
        log.warning("%s: shape from shading gave NaN/inf at %d pixels; repaired and counted in "
                    "nonfinite_pixels", output_path, n_nonfinite)
    log.info("%s: %s", output_path, summary)
    return StageResult(output_path, seconds=seconds, summary=summary,
                       extra={"timings": {k: v / max(T, 1) for k, v in totals.items()},
                              "light": light, "frames": T,
                              "nonfinite_pixels": n_nonfinite})
