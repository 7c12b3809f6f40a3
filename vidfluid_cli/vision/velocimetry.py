"""Surface velocimetry: the steady current from how the image changes over the clip.

Why not optical flow or image-pair PIV. On water the image moves for two reasons: the surface
texture (foam, debris, ripples too short to be waves) is carried by the current U, and the
waves' shading travels at the current plus the waves' own phase speed c = sqrt(g d). Pair-wise
motion estimators cannot tell them apart: on the project's still-water wave clips OpenCV's DIS
follows the shading at about the phase speed (docs/velocity.md: 14 to 38 x the water's
velocity), so a PIV of such a clip reports a strong, spurious current.

What is done instead: the Doppler-shifted dispersion relation, fitted in the space-time
spectrum of the whole clip (Young, Rosenthal & Ziemer 1985; Senet, Seemann & Ziemer 2001,
the standard current retrieval of marine-radar image sequences). In the 3D spectrum
P(k, omega) of the grey frames (k in rad/px, omega in rad/s)

* texture advected by U lies on the plane omega = k . U;
* shallow-water waves on U lie on the cone omega = k . U +- c |k| (non-dispersive: the same
  waves the velocity stage assumes, method.md §3); given the depth, a second cone follows the
  full linear dispersion omega = k . U +- sqrt(g |k| tanh(|k| d)), the short ripples of real
  water being deep-water waves.

The current is the U whose plane and cone hold the most spectral energy. The whole clip enters
one spectrum, so the result is the time average by construction (the steady part), and waves
that travel both ways average to no current instead of to their phase speed.

Interrogation windows and outlier tests, as a PIV user expects: the fit runs per window
(``window`` px, 50 % overlap). A window counts only where moving texture is found: the
fraction of its moving spectral energy on the texture plane alone (nearer the plane than the
cones, on U and at rest), the analogue of a correlation peak ratio, must reach ``min_texture``,
and that energy must fill its plane (spread over at least :data:`MIN_TEXTURE_BINS` bins, as
broadband texture does, where a few spectral lines of the waves' shading do not); the waves alone
fix the current through their Doppler shift, which a clip of a few seconds resolves too
coarsely (docs/current.md), so waves without texture report no current rather than a guess.
The windows then pass the normalised median test (Westerweel & Scarano 2005, eps = 0.1
px/frame, threshold 2). Frequencies wrap at the frame rate, so a pattern that
moves more than half its wavelength per frame (temporal aliasing) is still placed right.

Units: image frame, x = column, y = row, velocities in px/s along +column / +row.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.interpolate import griddata
from scipy.ndimage import gaussian_filter
from scipy.spatial import QhullError

#: normalised median test (Westerweel & Scarano 2005): noise level eps (px/frame) and threshold
MEDIAN_EPS_PX_PER_FRAME = 0.1
MEDIAN_THRESHOLD = 2.0
#: the lowest shallow-water wave frequency c |k| the fit uses, in frequency bins (2 pi fps / T)
K_MIN_SIGMAS = 3.0
#: fewest spectral bins, effectively, that a window's texture energy must spread over (of the
#: ``top_bins`` = 1500 most energetic): texture carried by a current is broadband and fills its
#: plane (measured 123-147 on the synthetic current clip, 93-185 (min, median) on the same at
#: paper size, 200-320 in the Geul's passing windows),
#: while what else a plane can catch is a few spectral lines (the shading's products of a few
#: wave trains, a ringing hump's modes: 9-17 on the paper-size still-wave clip, 12-45 on the
#: paper-size hump, whose windows had passed the texture share; docs/current.md)
MIN_TEXTURE_BINS = 80.0


@dataclass(frozen=True)
class CurrentFit:
    """The current of one interrogation window (or the whole water).

    Attributes
    ----------
    u, v : float
        Current along +column and +row, px/s.
    explained : float
        Fraction of the moving spectral energy on the fitted plane and cone, in [0, 1].
    explained_at_rest : float
        The same fraction for U = 0 (how much a still current would explain).
    texture : float
        Fraction of the moving spectral energy on the texture plane alone (nearer the plane
        than the wave cone): what only a current carrying texture explains.
    texture_bins : float
        How many spectral bins that energy spreads over, effectively: (sum e)^2 / sum e^2 over
        the bins' plane-alone energies e (:data:`MIN_TEXTURE_BINS`).
    """

    u: float
    v: float
    explained: float
    explained_at_rest: float
    texture: float
    texture_bins: float = 0.0


def _spectrum(frames: np.ndarray, water: np.ndarray | None, fps: float, top_bins: int,
              k_min: float):
    """The ``top_bins`` most energetic (k, omega) bins of the clip's windowed 3D spectrum with
    |k| >= ``k_min`` (rad/px)."""
    f = np.asarray(frames, dtype=np.float64)
    T, H, W = f.shape
    # what does not move (the bed seen through clear water, the sky's reflection, the mask's
    # edge) is the temporal mean: removing it leaves only what changes
    f = f - f.mean(axis=0)
    m = np.ones((H, W)) if water is None else np.asarray(water, np.float64)
    if k_min > 0:
        # the long waves below k_min are left out of the fit; take them out of the frames too
        # (a normalised-convolution high-pass, blind to what is not water), or the windows'
        # leakage spreads their energy over the short scales the fit uses
        sig = 2.0 / k_min
        low = gaussian_filter(m, sig, mode="nearest")
        for t in range(T):
            f[t] -= gaussian_filter(f[t] * m, sig, mode="nearest") / np.maximum(low, 1e-6)
    f = f * m
    taper = (np.hanning(T + 2)[1:-1, None, None] * np.hanning(H + 2)[None, 1:-1, None]
             * np.hanning(W + 2)[None, None, 1:-1])
    P = np.abs(np.fft.fftn(f * taper)) ** 2
    # numpy's transform is sum f exp(-i (k.x + omega t)): a pattern f(x - U t) puts its energy
    # at -omega = k . U, so the frequency axis is flipped to read omega = k . U
    om = -2 * np.pi * np.fft.fftfreq(T, 1.0 / fps)
    ky = 2 * np.pi * np.fft.fftfreq(H)
    kx = 2 * np.pi * np.fft.fftfreq(W)
    OM, KY, KX = np.meshgrid(om, ky, kx, indexing="ij")
    keep = np.hypot(KX, KY) >= k_min
    p, kxs, kys, oms = P[keep], KX[keep], KY[keep], OM[keep]
    n = min(top_bins, p.size)
    idx = np.argpartition(p, p.size - n)[p.size - n:]
    return p[idx], kxs[idx], kys[idx], oms[idx]


def _weights(U: np.ndarray, kx, ky, om, speeds, sigma: float, fps: float,
             plane_only: bool = False) -> np.ndarray:
    """(M, N) weight of each of N bins on the plane and cones of each candidate current U
    (M, 2) px/s (:func:`_explained`)."""
    period = 2 * np.pi * fps

    def dist(pred):
        d = om[None, :] - pred
        return np.abs(d - period * np.round(d / period))  # omega wraps at the frame rate

    kU = U[:, 0:1] * kx[None, :] + U[:, 1:2] * ky[None, :]
    plane = dist(kU)
    cone = np.minimum.reduce([dist(kU + sign * w[None, :]) for w in speeds for sign in (1, -1)])
    if plane_only:
        rest = np.minimum.reduce([dist(sign * w[None, :]) for w in speeds for sign in (1, -1)])
        return np.where(plane < np.minimum(cone, rest), np.exp(-0.5 * (plane / sigma) ** 2), 0.0)
    return np.exp(-0.5 * (np.minimum(plane, cone) / sigma) ** 2)


def _explained(U: np.ndarray, p, kx, ky, om, speeds, sigma: float, fps: float,
               plane_only: bool = False) -> np.ndarray:
    """Energy fraction on the plane and cones of each candidate current U (M, 2) px/s.

    ``speeds`` lists the waves' frequency in still water per bin, sigma_j(|k|) (rad/s), one
    array per dispersion relation; each gives a cone omega = k . U +- sigma_j.
    With ``plane_only`` the fraction on the texture plane alone, counting a bin only where the
    plane is nearer than every cone, both on U and at rest: energy that neither waves on the
    current nor waves on still water explain (a candidate U can always move its own cones off
    still waves and claim them for its plane; the rest cones take them back).
    """
    return (_weights(U, kx, ky, om, speeds, sigma, fps, plane_only) @ p) / p.sum()


def fit_current(frames: np.ndarray, *, fps: float, celerity_px: float,
                water: np.ndarray | None = None, max_speed_px: float | None = None,
                g_px: float | None = None, depth_px: float | None = None,
                top_bins: int = 1500) -> CurrentFit:
    """Fit one uniform current to a clip (module docstring).

    Parameters
    ----------
    frames : (T, H, W) float
        Grey frames (any units), T >= 4.
    fps : float
        Frame rate, 1/s.
    celerity_px : float
        Shallow-water wave speed sqrt(g d), px/s.
    water : (H, W) bool, optional
        Water pixels; the rest is left out. None: all.
    g_px, depth_px : float, optional
        Gravity (px/s^2) and still depth (px): with both, a second cone follows the full linear
        dispersion relation sigma^2 = g |k| tanh(|k| d) beside the shallow-water one. The short
        scales the fit uses are deep-water waves on real water (k d > 3), slower than c; the
        synthetic clips' waves are non-dispersive. Energy off every cone is claimed by the
        texture plane, so both are kept (module docstring; docs/current.md, the Geul clip).
    max_speed_px : float, optional
        Largest current searched, px/s; default 0.5 c. As U nears c the texture plane
        omega = k . U nears the still waves' cone omega = c |k| along U, and a clip of a few
        seconds cannot tell them apart: at 0.9 c the still-water wave clip (96x72, 40 frames)
        reported a spurious current of 0.9 c carrying "texture" (docs/current.md).
    top_bins : int
        How many of the most energetic spectral bins enter the fit.

    Returns
    -------
    CurrentFit
    """
    T = frames.shape[0]
    if T < 4:
        raise ValueError(f"velocimetry needs at least 4 frames, got {T}")
    c = float(celerity_px)
    umax = 0.5 * c if max_speed_px is None else float(max_speed_px)
    # the Hann window's main lobe is about two frequency bins wide: one bin is the tolerance
    sigma = 2 * np.pi * fps / T
    # only scales at which the clip's frequency resolution separates the texture plane from the
    # wave cone (c |k| >= K_MIN_SIGMAS sigma; their gap is at least (c - |U|) |k|): at longer ones a clip of
    # a few seconds holds too few periods to tell a wave from texture on a current, and the
    # temporal window's leakage lets some plane through any wave (measured: a spurious current
    # at the search limit on 8- and 24-frame wave clips without it)
    p, kx, ky, om = _spectrum(frames, water, fps, top_bins, k_min=K_MIN_SIGMAS * sigma / c)
    if not p.size or not p.sum() > 0:
        return CurrentFit(0.0, 0.0, 0.0, 0.0, 0.0)
    k = np.hypot(kx, ky)
    speeds = [c * k]
    if g_px is not None and depth_px is not None:
        speeds.append(np.sqrt(g_px * k * np.tanh(k * depth_px)))
    rest = float(_explained(np.zeros((1, 2)), p, kx, ky, om, speeds, sigma, fps)[0])
    centre, step, half = np.zeros(2), umax / 20.0, 20
    for _ in range(5):
        g = np.arange(-half, half + 1) * step
        cand = np.stack(np.meshgrid(centre[0] + g, centre[1] + g), -1).reshape(-1, 2)
        cand = cand[np.hypot(cand[:, 0], cand[:, 1]) <= umax + 1e-9]
        score = _explained(cand, p, kx, ky, om, speeds, sigma, fps)
        # a wave train from one direction fixes U only along it: of near-equal fits take the
        # slowest (a penalty of 0.1 % of the energy at the largest speed)
        score = score - 1e-3 * (np.hypot(cand[:, 0], cand[:, 1]) / umax) ** 2
        centre = cand[int(np.argmax(score))]
        # the coarse level searches every current; the finer ones only around the best
        step, half = step / 4.0, 5
    best = float(_explained(centre[None, :], p, kx, ky, om, speeds, sigma, fps)[0])
    e = _weights(centre[None, :], kx, ky, om, speeds, sigma, fps, True)[0] * p
    texture = float(e.sum() / p.sum())
    bins = float(e.sum() ** 2 / (e ** 2).sum()) if e.any() else 0.0
    return CurrentFit(float(centre[0]), float(centre[1]), best, rest, texture, bins)


def window_starts(n: int, window: int) -> list[int]:
    """Starts of the windows (50 % overlap) along an axis of n px, the last one flush."""
    if n <= window:
        return [0]
    step = max(1, window // 2)
    starts = list(range(0, n - window + 1, step))
    if starts[-1] != n - window:
        starts.append(n - window)
    return starts


def normalised_median_test(u: np.ndarray, v: np.ndarray, valid: np.ndarray, *,
                           eps: float, threshold: float = MEDIAN_THRESHOLD) -> np.ndarray:
    """Westerweel & Scarano (2005) on a grid of vectors: True where a vector passes.

    r = |u - median(neighbours)| / (median(|neighbours - their median|) + eps), per component,
    over the 8 valid neighbours; a vector with no valid neighbour passes (nothing to hold it to).

    Parameters
    ----------
    u, v : (ny, nx) float
    valid : (ny, nx) bool
        Vectors that entered (the others are neither tested nor used as neighbours).
    eps : float
        The measurement's noise level, same units as u.
    """
    ny, nx = u.shape
    ok = valid.copy()
    for i in range(ny):
        for j in range(nx):
            if not valid[i, j]:
                continue
            nb = [(a, b) for a in range(max(0, i - 1), min(ny, i + 2))
                  for b in range(max(0, j - 1), min(nx, j + 2))
                  if (a, b) != (i, j) and valid[a, b]]
            if not nb:
                continue
            for comp in (u, v):
                vals = np.array([comp[a, b] for a, b in nb])
                med = np.median(vals)
                r = abs(comp[i, j] - med) / (np.median(np.abs(vals - med)) + eps)
                if r > threshold:
                    ok[i, j] = False
    return ok


@dataclass
class CurrentField:
    """The time-averaged surface current of a clip.

    Attributes
    ----------
    u, v : (H, W) float32
        Current along +column / +row, px/s (0 outside the water, and everywhere when no moving
        texture was found).
    mean_u, mean_v : float
        Its mean over the water, px/s.
    windows : (n, 9) float64
        Per window: centre column, centre row (px), u, v (px/s), explained, explained at rest,
        texture, passed (1/0: the texture and median tests), texture bins.
    explained, texture : float
        The whole water's fit (:class:`CurrentFit`).
    measured : bool
        False when no window and not the whole water held moving texture: the current is then
        reported as 0 (not measured), not as whatever the waves alone would suggest.
    """

    u: np.ndarray
    v: np.ndarray
    mean_u: float
    mean_v: float
    windows: np.ndarray
    explained: float
    texture: float
    measured: bool


def surface_current(frames: np.ndarray, *, fps: float, celerity_px: float,
                    water: np.ndarray | None = None, window: int = 64,
                    min_texture: float = 0.05, min_water: float = 0.5,
                    max_speed_px: float | None = None, g_px: float | None = None,
                    depth_px: float | None = None) -> CurrentField:
    """The current of a clip, per interrogation window, filtered, on the pixel grid.

    Parameters
    ----------
    frames : (T, H, W) float
        Grey frames on the water grid (rectified, masked), T >= 4.
    fps : float
        Frame rate, 1/s.
    celerity_px : float
        sqrt(g d), px/s.
    water : (H, W) bool, optional
        Water pixels (None: all).
    window : int
        Interrogation window, px (50 % overlap); a grid smaller than it is one window.
    min_texture : float
        Windows where less of the moving energy lies on the texture plane alone, or where it
        spreads over fewer than :data:`MIN_TEXTURE_BINS` spectral bins, are dropped:
        without moving texture the fit rests on the waves' Doppler shift, which a short clip
        resolves too coarsely (module docstring; docs/current.md has the measurements).
    min_water : float
        Windows with less water than this fraction are not fitted.
    max_speed_px : float, optional
        Largest current searched, px/s (default 0.5 c).
    g_px, depth_px : float, optional
        Gravity (px/s^2) and depth (px) for the dispersive cone (:func:`fit_current`).

    Returns
    -------
    CurrentField
        Fewer than three windows passing: their mean is the field, uniform; a grid that is one
        window: the whole water's fit; otherwise (no texture): zero, ``measured`` False.
    """
    T, H, W = frames.shape
    wmask = np.ones((H, W), bool) if water is None else np.asarray(water, bool)
    whole = fit_current(frames, fps=fps, celerity_px=celerity_px, water=wmask,
                        max_speed_px=max_speed_px, g_px=g_px, depth_px=depth_px)
    ys, xs = window_starts(H, window), window_starts(W, window)
    grid_u = np.zeros((len(ys), len(xs)))
    grid_v = np.zeros_like(grid_u)
    entered = np.zeros(grid_u.shape, bool)
    fits = {}
    if len(ys) * len(xs) > 1:
        for a, y0 in enumerate(ys):
            for b, x0 in enumerate(xs):
                sl = (slice(y0, y0 + window), slice(x0, x0 + window))
                wm = wmask[sl]
                if wm.mean() < min_water:
                    continue
                fit = fit_current(frames[:, sl[0], sl[1]], fps=fps, celerity_px=celerity_px,
                                  water=wm, max_speed_px=max_speed_px, g_px=g_px,
                                  depth_px=depth_px)
                fits[a, b] = (fit, x0 + 0.5 * (wm.shape[1] - 1), y0 + 0.5 * (wm.shape[0] - 1))
                grid_u[a, b], grid_v[a, b] = fit.u, fit.v
                entered[a, b] = (fit.texture >= min_texture
                                 and fit.texture_bins >= MIN_TEXTURE_BINS)
    passed = normalised_median_test(grid_u, grid_v, entered,
                                    eps=MEDIAN_EPS_PX_PER_FRAME * fps)
    rows = [(cx, cy, fit.u, fit.v, fit.explained, fit.explained_at_rest, fit.texture,
             float(passed[a, b]), fit.texture_bins) for (a, b), (fit, cx, cy) in fits.items()]
    table = np.array(rows, np.float64).reshape(-1, 9)
    good = table[table[:, 7] > 0]
    measured = True
    if len(good) >= 3:
        yy, xx = np.mgrid[0:H, 0:W]
        u, v = (_interpolate(good[:, :2], good[:, col], xx, yy) for col in (2, 3))
    elif len(good):
        u = np.full((H, W), float(np.mean(good[:, 2])))
        v = np.full((H, W), float(np.mean(good[:, 3])))
    elif not fits and whole.texture >= min_texture and whole.texture_bins >= MIN_TEXTURE_BINS:
        # the whole water speaks only where it is a single window: where windows were fitted
        # and none holds texture, the whole water's finer frequency grid does not make one (on
        # the 88x72, 24-frame still-wave clip its texture share was 0.09 with every window's
        # below 0.03, and the current it reported was spurious)
        u, v = np.full((H, W), whole.u), np.full((H, W), whole.v)
    else:
        u, v, measured = np.zeros((H, W)), np.zeros((H, W)), False
    u = np.where(wmask, u, 0.0).astype(np.float32)
    v = np.where(wmask, v, 0.0).astype(np.float32)
    return CurrentField(u, v, float(u[wmask].mean()), float(v[wmask].mean()), table,
                        whole.explained, whole.texture, measured)


def _interpolate(pts: np.ndarray, vals: np.ndarray, xx: np.ndarray, yy: np.ndarray) -> np.ndarray:
    """Linear between the window centres, the nearest window's value beyond their hull."""
    try:
        lin = griddata(pts, vals, (xx, yy), method="linear")
    except QhullError:  # collinear centres (one row of windows): no triangulation
        lin = np.full(xx.shape, np.nan)
    near = griddata(pts, vals, (xx, yy), method="nearest")
    return np.where(np.isfinite(lin), lin, near)


def speed_direction(u: float, v: float) -> tuple[float, float]:
    """Speed (same units) and direction (deg, from +column toward -row: counter-clockwise
    on the map, world X toward world Y) of an image-frame vector."""
    return math.hypot(u, v), math.degrees(math.atan2(-v, u))
