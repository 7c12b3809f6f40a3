"""Is an estimated velocity one that water can have? Checks against shallow-water physics
(issue 14 item 3).

Three figures per frame, over the water pixels (px and s throughout, g_px = 9.81 / s):

- the Froude number Fr = |u| / sqrt(g_px h), h = d + eta: the speed against that of a shallow-water
  wave. Waves move the water by u ~ c eta / d, so Fr ~ eta / d, a few hundredths for ripples and
  at most ~0.3 for steep waves; rivers flow at Fr < 1 except over rapids and weirs. A velocity
  with Fr > 1 over a large part of a clip that looks calm is an estimate that ran away (a bank
  taken for water, a wrong scale or depth), not a flow. The figure is the 99th percentile of Fr
  over the water (robust against a few bad pixels at an edge).
- the speed itself, 99th percentile, to report in m/s beside sqrt(g d);
- the relative mass-balance residual rms(h_t + div(h u)) / rms(h_t): how far the velocity is
  from explaining how the surface changes. Both estimators trade it against smoothness and the
  rest prior; measured on the synthetic clips it stays well below 1, while a velocity that
  explains nothing of h_t has a residual of 1 or more.
"""
from __future__ import annotations

import math

import numpy as np

from .velocity_operators import time_derivative

#: Fr_99 above this is implausible for footage of water (supercritical almost everywhere)
MAX_FROUDE = 1.0
#: relative mass residual above this: the velocity does not explain the surface's change
MAX_MASS_RESIDUAL = 1.0


def flow_plausibility(height: np.ndarray, u: np.ndarray, v: np.ndarray, *, fps: float,
                      depth_px: float, g_px: float, water: np.ndarray | None = None
                      ) -> dict[str, np.ndarray]:
    """Froude number, speed and mass-balance residual of every frame.

    Parameters
    ----------
    height : (T, H, W) array
        Surface height eta, px.
    u, v : (T, H, W) arrays
        Depth-averaged velocity along +column and +row, px/s.
    fps : float
        Frame rate, 1/s.
    depth_px : float
        Still-water depth d, px.
    g_px : float
        Gravity, px/s^2.
    water : (H, W) bool, optional
        Pixels to judge (default all).

    Returns
    -------
    dict of (T,) float64 arrays
        ``froude_p99`` (dimensionless), ``speed_p99`` (px/s), ``mass_residual`` (relative; NaN
        where the surface does not change at all), and ``implausible`` (T,) bool: Fr_99 above
        :data:`MAX_FROUDE` or a mass residual above :data:`MAX_MASS_RESIDUAL`.
    """
    eta = np.asarray(height, dtype=np.float64)
    T = eta.shape[0]
    sel = (np.ones(eta.shape[1:], bool) if water is None else np.asarray(water, bool))
    # the divergence is judged inside the water: at a bank the velocity is zero by decree and
    # the differences straddle it
    inner = sel.copy()
    inner[1:, :] &= sel[:-1, :]
    inner[:-1, :] &= sel[1:, :]
    inner[:, 1:] &= sel[:, :-1]
    inner[:, :-1] &= sel[:, 1:]
    if not inner.any():
        inner = sel
    h = np.maximum(depth_px + eta, 1e-9)
    h_t = time_derivative(eta, fps)
    froude = np.empty(T)
    speed = np.empty(T)
    resid = np.empty(T)
    for k in range(T):
        uk = np.asarray(u[k], dtype=np.float64)
        vk = np.asarray(v[k], dtype=np.float64)
        s = np.hypot(uk, vk)
        speed[k] = float(np.percentile(s[sel], 99))
        froude[k] = float(np.percentile((s / np.sqrt(g_px * h[k]))[sel], 99))
        div = np.gradient(h[k] * uk, axis=1) + np.gradient(h[k] * vk, axis=0)
        r = (h_t[k] + div)[inner]
        scale = math.sqrt(float(np.mean(h_t[k][inner] ** 2)))
        resid[k] = math.sqrt(float(np.mean(r * r))) / scale if scale > 0 else math.nan
    bad = (froude > MAX_FROUDE) | (np.nan_to_num(resid, nan=0.0) > MAX_MASS_RESIDUAL)
    return {"froude_p99": froude, "speed_p99": speed, "mass_residual": resid,
            "implausible": bad}


def frame_ranges(frames: np.ndarray, limit: int = 8) -> str:
    """``0-4, 7, 9-12`` for the frame indices ``frames`` (sorted ints), at most ``limit`` runs."""
    idx = [int(k) for k in np.asarray(frames).ravel()]
    runs: list[list[int]] = []
    for k in idx:
        if runs and k == runs[-1][1] + 1:
            runs[-1][1] = k
        else:
            runs.append([k, k])
    text = ", ".join(f"{a}" if a == b else f"{a}-{b}" for a, b in runs[:limit])
    return text + (f" and {len(runs) - limit} more runs" if len(runs) > limit else "")
