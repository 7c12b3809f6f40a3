"""Synthetic clips with exact truth: the scene, rendered and encoded, plus a truth file.

``make_clip`` writes into a folder:

* ``clip.mkv`` (FFV1, lossless; or lossy ``.mp4``/``.mov``/``.avi``, or ``frames/`` of PNGs): the
  rendered video, encoded by OpenCV's FFmpeg, so every test and benchmark goes through real
  decoding; with ``codec`` (``h264``/``mpeg4``) and ``bitrate_kbps`` encoded by the ffmpeg program
  instead (:mod:`~vidfluid_cli.synthetic.encode`);
* ``truth.h5``: ``height`` (T, H, W) px, ``u``, ``v`` (T, H, W) px/s (depth-averaged, +col/+row),
  ``height_t`` (T, H, W) px/s, ``intensity`` (T, H, W) the noiseless grey level, and attributes
  ``kind``, ``fps``, ``meters_per_pixel``, ``bed_depth_m``, ``light_tilt_deg``,
  ``light_slant_deg``, ``albedo``, ``ambient``, ``noise``, ``glint_fraction``, ``params`` (JSON);
* ``config.yaml``: a ``vidfluid run`` config for the clip with the scene's scale, depth and light.

Kinds: ``waves`` (linear plane waves, exact solution of the linearised shallow-water equations)
and ``hump`` (a released Gaussian hump in a closed box, nonlinear, from
:func:`~vidfluid_cli.synthetic.shallow_water.simulate_shallow_water`).
"""
from __future__ import annotations

import json
import shutil
from dataclasses import asdict
from pathlib import Path
from typing import Any

import cv2
import h5py
import numpy as np
import yaml

from ..errors import InputError
from ..io.video import VideoWriter
from .encode import FFMPEG_CODECS, FFMPEG_CONTAINERS, ffmpeg_available, ffmpeg_encode
from .render import ShadingParams, render_frame
from .shallow_water import simulate_shallow_water
from .waves import G, LinearWaves, Wave

KINDS = ("waves", "hump")


def default_waves(rows: int, cols: int, max_slope: float = 0.15) -> list[Wave]:
    """Three crossing plane waves sized to the frame, each of slope amplitude max_slope / 3."""
    size = max(rows, cols)
    specs = [(size / 2.2, 10.0, 0.0), (size / 3.7, 65.0, 1.3), (size / 5.3, -35.0, 2.6)]
    return [Wave(amplitude=(max_slope / 3) * lam / (2 * np.pi), wavelength=lam,
                 direction_deg=d, phase=ph) for lam, d, ph in specs]


def spread_waves(rows: int, cols: int, *, n: int = 24, seed: int = 0,
                 rms_slope: float = 0.06) -> list[Wave]:
    """Held-out wave field: ``n`` plane waves at uniformly random directions (so some run nearly
    along the light), wavelengths log-uniform in [size / 8, size / 1.5] px (size = max(rows,
    cols)), random phases, equal slope amplitudes giving an RMS slope of ``rms_slope``.

    A scene unlike :func:`default_waves` (three fixed waves, which the reconstruct defaults were
    tuned on), for benchmarks and acceptance tests that should not be tuned to the project's own
    clip.
    """
    rng = np.random.default_rng(seed)
    size = max(rows, cols)
    lam = np.exp(rng.uniform(np.log(size / 8.0), np.log(size / 1.5), n))
    direction = rng.uniform(0.0, 360.0, n)
    phase = rng.uniform(0.0, 2 * np.pi, n)
    slope = rms_slope / np.sqrt(n / 2.0)  # each wave's slope amplitude
    return [Wave(amplitude=float(slope * w / (2 * np.pi)), wavelength=float(w),
                 direction_deg=float(d), phase=float(ph))
            for w, d, ph in zip(lam, direction, phase)]


def linear_ceiling(waves: list[Wave], tilt_deg: float, rows: int, cols: int, *,
                   times: np.ndarray, depth_px: float, g_px: float,
                   min_cos: float = 0.15, stokes: bool = False) -> float:
    """Median over ``times`` of the correlation of the height with its part made of the waves
    whose direction makes |cos| > ``min_cos`` with the light's tilt: what a reconstruction that
    recovers every such wave and none of the others would reach (issue 15's "linear ceiling")."""
    seen = [w for w in waves
            if abs(np.cos(np.deg2rad(w.direction_deg - tilt_deg))) > min_cos]
    full = LinearWaves(waves=waves, depth_px=depth_px, g_px=g_px, stokes=stokes)
    part = LinearWaves(waves=seen, depth_px=depth_px, g_px=g_px, stokes=stokes)
    x, y = full.grid(rows, cols)
    r = []
    for t in times:
        a, b = full.height(t, x, y).ravel(), part.height(t, x, y).ravel()
        r.append(float(np.corrcoef(a, b)[0, 1]) if b.std() > 0 else 0.0)
    return float(np.median(r))


def _truth_waves(rows, cols, times, depth_px, g_px, waves, current_px=(0.0, 0.0),
                 stokes=False):
    model = LinearWaves(waves=waves, depth_px=depth_px, g_px=g_px, current=current_px,
                        stokes=stokes)
    x, y = model.grid(rows, cols)
    for t in times:
        p, q = model.slopes(t, x, y)
        u, v = model.velocity(t, x, y)
        yield model.height(t, x, y), p, q, u, v, model.height_t(t, x, y)


def _truth_hump(rows, cols, times, depth_px, g_px, amplitude, rng):
    y, x = np.mgrid[0:rows, 0:cols].astype(np.float64)
    sigma = min(rows, cols) / 9.0
    cx, cy = cols * rng.uniform(0.35, 0.5), rows * rng.uniform(0.4, 0.55)
    h0 = depth_px + amplitude * np.exp(-((x - cx) ** 2 + (y - cy) ** 2) / (2 * sigma ** 2))
    # integrate one extra sample on each side for a central time derivative of the truth
    dt = 1e-3
    ts = np.maximum(np.repeat(np.asarray(times), 3) + np.tile([-dt, 0.0, dt], len(times)), 0.0)
    h, u, v = simulate_shallow_water(h0, ts, g_px)
    for k in range(len(times)):
        a, b, c = 3 * k, 3 * k + 1, 3 * k + 2
        eta = h[b] - depth_px
        q, p = np.gradient(eta)
        h_t = (h[c] - h[a]) / (ts[c] - ts[a])
        yield eta, p, q, u[b], v[b], h_t


def make_clip(outdir: str | Path, kind: str = "waves", *, rows: int = 288, cols: int = 352,
              frames: int = 50, fps: float = 25.0, meters_per_pixel: float = 0.01,
              bed_depth_m: float = 0.1, tilt_deg: float = 30.0, slant_deg: float = 45.0,
              albedo: float = 0.7, ambient: float = 0.1, noise: float = 0.0,
              glint_fraction: float = 0.0, shadows: bool = False, max_slope: float = 0.15,
              container: str = "mkv", seed: int = 0,
              waves: list[Wave] | None = None, codec: str | None = None,
              bitrate_kbps: float | None = None,
              current_m_s: tuple[float, float] = (0.0, 0.0), texture: float = 0.0,
              stokes: bool = False) -> Path:
    """Generate a synthetic clip with its truth; returns the folder.

    Parameters
    ----------
    outdir : path-like
        Folder to write (created).
    kind : {"waves", "hump"}
    rows, cols, frames : int
        Frame size (px) and count.
    fps : float
        Frame rate, 1/s.
    meters_per_pixel, bed_depth_m : float
        Scene scale s (m/px) and still-water depth d (m).
    tilt_deg, slant_deg, albedo, ambient, noise, glint_fraction, shadows
        Light and sensor, see :class:`~vidfluid_cli.synthetic.render.ShadingParams`.
    max_slope : float
        Largest surface slope the scene aims for (dimensionless).
    container : {"mp4", "avi", "mov", "mkv", "folder"}
        Output container; ``folder`` writes lossless PNG frames.
    seed : int
        Seed of the sensor noise and of the hump's position.
    waves : list of Wave, optional
        Plane waves (amplitude and wavelength in px) for ``kind="waves"``.
    codec : {"h264", "mpeg4"}, optional
        Encode with the ffmpeg program (:mod:`~vidfluid_cli.synthetic.encode`) instead of
        OpenCV's codec for the container: the frames go through lossless PNGs first. Needs a
        container of mp4/mkv/mov/avi.
    bitrate_kbps : float, optional
        Target bitrate of ``codec``, kbit/s (default: the encoder's own).
    current_m_s : (2,) float
        ``kind="waves"``: a uniform current (along +column, +row; m/s) carrying the waves
        (Doppler-shifted) and the texture; the truth's u, v include it.
    texture : float
        Contrast (standard deviation) of a surface texture multiplying the albedo (smooth
        random pattern, 2 px correlation length), carried by the current: the foam and debris
        surface velocimetry follows. 0: none.
    stokes : bool
        ``kind="waves"``: add each wave's second-order Stokes harmonic (sharper crests than
        troughs, :class:`~vidfluid_cli.synthetic.waves.LinearWaves`); the truth's u, v stay
        first order.
    """
    if kind not in KINDS:
        raise InputError(f"--kind {kind!r}: expected one of {', '.join(KINDS)}")
    if codec is None and bitrate_kbps is not None:
        raise InputError("a bitrate needs a codec (h264 or mpeg4)")
    if codec is not None:
        if codec not in FFMPEG_CODECS:
            raise InputError(f"codec {codec!r}: expected one of {', '.join(FFMPEG_CODECS)}")
        if container not in FFMPEG_CONTAINERS:
            raise InputError(f"codec {codec} needs a container of "
                             f"{', '.join(FFMPEG_CONTAINERS)}, not {container!r}")
        if not ffmpeg_available():  # before minutes of rendering, not after
            raise InputError(f"codec {codec} needs the ffmpeg program, which is not on PATH "
                             f"(install it, e.g. apt-get install ffmpeg)")
    out = Path(outdir)
    out.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    g_px = G / meters_per_pixel
    depth_px = bed_depth_m / meters_per_pixel
    times = np.arange(frames) / fps
    shading = ShadingParams(tilt_deg=tilt_deg, slant_deg=slant_deg, albedo=albedo,
                            ambient=ambient, noise=noise, glint_fraction=glint_fraction,
                            shadows=shadows)
    if kind == "waves":
        waves = waves if waves is not None else default_waves(rows, cols, max_slope)
        current_px = (current_m_s[0] / meters_per_pixel, current_m_s[1] / meters_per_pixel)
        truth = _truth_waves(rows, cols, times, depth_px, g_px, waves, current_px, stokes)
        scene_params: dict[str, Any] = {"waves": [asdict(w) for w in waves],
                                        "current_m_s": [float(c) for c in current_m_s],
                                        "stokes": bool(stokes)}
    else:
        current_px = (0.0, 0.0)
        amplitude = 0.3 * depth_px
        truth = _truth_hump(rows, cols, times, depth_px, g_px, amplitude, rng)
        scene_params = {"hump_amplitude_px": amplitude}

    params = dict(kind=kind, rows=rows, cols=cols, frames=frames, fps=fps,
                  meters_per_pixel=meters_per_pixel, bed_depth_m=bed_depth_m,
                  shading=asdict(shading), max_slope=max_slope, container=container, seed=seed,
                  codec=codec, bitrate_kbps=bitrate_kbps, **scene_params)
    png_dir = None  # where PNG frames go: the clip itself, or ffmpeg's input
    if container == "folder":
        video_path = png_dir = out / "frames"
        video_path.mkdir(exist_ok=True)
        writer = None
    elif codec is not None:
        video_path = out / f"clip.{container}"
        png_dir = out / ".frames.tmp"
        shutil.rmtree(png_dir, ignore_errors=True)
        png_dir.mkdir()
        writer = None
    else:
        video_path = out / f"clip.{container}"
        writer = VideoWriter(video_path, fps, (cols, rows))
    truth_tmp = out / ".truth.tmp.h5"
    try:
        with h5py.File(truth_tmp, "w") as f:
            shape = (frames, rows, cols)
            ds = {n: f.create_dataset(n, shape, "f4", chunks=(1, rows, cols), compression="gzip",
                                      compression_opts=1)
                  for n in ("height", "u", "v", "height_t", "intensity")}
            pattern = _texture(rows, cols, frames / fps * np.abs(current_px), seed) \
                if texture > 0 else None
            for k, (eta, p, q, u, v, h_t) in enumerate(truth):
                factor = None
                if pattern is not None:
                    factor = _carried(pattern, rows, cols, times[k], current_px, texture)
                intensity, bgr = render_frame(eta, p, q, shading, rng, factor)
                ds["height"][k], ds["u"][k], ds["v"][k] = eta, u, v
                ds["height_t"][k], ds["intensity"][k] = h_t, intensity
                if writer is None:
                    cv2.imwrite(str(png_dir / f"{k:05d}.png"), bgr)
                else:
                    writer.write(bgr)
            f.attrs.update(kind=kind, fps=float(fps), meters_per_pixel=float(meters_per_pixel),
                           bed_depth_m=float(bed_depth_m), light_tilt_deg=float(tilt_deg),
                           light_slant_deg=float(slant_deg), albedo=float(albedo),
                           ambient=float(ambient), noise=float(noise),
                           glint_fraction=float(glint_fraction), params=json.dumps(params))
        if writer is not None:
            writer.__exit__(None, None, None)
        if codec is not None:
            ffmpeg_encode(png_dir, video_path, fps, codec, bitrate_kbps)
        truth_tmp.replace(out / "truth.h5")
    except BaseException as e:
        if writer is not None:
            writer.__exit__(type(e), e, None)
        truth_tmp.unlink(missing_ok=True)
        raise
    finally:
        if codec is not None and png_dir is not None:
            shutil.rmtree(png_dir, ignore_errors=True)
    config = {
        "input": {"path": video_path.name},
        "workdir": "work",
        "scene": {"fps": float(fps), "meters_per_pixel": float(meters_per_pixel),
                  "bed_depth_m": float(bed_depth_m), "light_tilt_deg": float(tilt_deg),
                  "light_slant_deg": float(slant_deg)},
    }
    (out / "config.yaml").write_text(
        f"# vidfluid run config for the synthetic '{kind}' clip in this folder "
        f"(vidfluid synth); the light is the one it was rendered with.\n"
        + yaml.safe_dump(config, sort_keys=False))
    return out


def _texture(rows: int, cols: int, travel_px: np.ndarray, seed: int) -> np.ndarray:
    """A smooth random pattern (unit std, 2 px correlation) larger than the frame by the
    distance the current carries it over the clip, (rows + 2m, cols + 2m)."""
    from scipy.ndimage import gaussian_filter
    margin = int(np.ceil(float(np.max(travel_px)))) + 8
    rng = np.random.default_rng(seed + 7919)  # its own stream: the sensor noise stays the same
    f = gaussian_filter(rng.standard_normal((rows + 2 * margin, cols + 2 * margin)), 2.0)
    return f / f.std()


def _carried(pattern: np.ndarray, rows: int, cols: int, t: float, current_px, contrast: float):
    """The albedo factor 1 + contrast x pattern(x - U t), clipped at 0.2 (cubic sampling)."""
    from scipy.ndimage import map_coordinates
    margin = (pattern.shape[0] - rows) // 2
    y, x = np.mgrid[0:rows, 0:cols].astype(np.float64)
    f = map_coordinates(pattern, [y + margin - current_px[1] * t, x + margin - current_px[0] * t],
                        order=3, mode="nearest")
    return np.clip(1.0 + contrast * f, 0.2, None)


def read_truth(folder_or_file: str | Path) -> dict[str, Any]:
    """Load a truth file (or the ``truth.h5`` in a clip folder) into memory: arrays and attributes."""
    p = Path(folder_or_file)
    if p.is_dir():
        p = p / "truth.h5"
    with h5py.File(p, "r") as f:
        out: dict[str, Any] = {k: f[k][()] for k in f}
        out.update({k: (v.decode() if isinstance(v, bytes) else v) for k, v in f.attrs.items()})
    out["params"] = json.loads(out["params"])
    return out
