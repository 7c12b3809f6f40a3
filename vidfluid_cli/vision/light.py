"""Light direction and albedo from the frames, when the user gives none (method.md §1).

Tilt: the orientation of the image gradient's structure tensor J = mean(grad E grad E^T). To first
order E - mean E ~ cos(slant) (ps p + qs q), so the image changes most along the light's tilt; this
is the sign-free form of Zheng & Chellappa's (1991) tilt estimate, which averages image derivatives
along directions. The tilt of a single image is only defined modulo 180 deg: lighting from tau + 180
deg the surface -z gives the very same image (the convex/concave ambiguity). :func:`estimate_tilt`
reports the tilt in (-90, 90].

The light's side: the ambiguity is exact, not a limit of linearisation. Lambertian R(p, q) with
light (ps, qs) equals R(-p, -q) with (-ps, -qs), the glints' half-vector score too, so linear waves
(a symmetric height distribution, and -eta solves the wave equation as eta does, travelling the
same way) give identical frames under either light (measured: 3e-16 apart, method.md section 1,
"Light estimated"). No cue of the image alone tells them apart; the water does: gravity waves
have sharper, higher crests than troughs (the Stokes bound harmonics), a positive height
skewness. :func:`resolve_tilt_sign` therefore solves the light frames with the single-frame
Fourier SFS at the estimated tilt and, if the heights come out skewed negative (troughs sharp),
turns the light by 180 deg. Where the waves are linear the skewness is that of the sample (the
sign is then a coin toss, and the stage says so when |skewness| is small); on gentle waves with
Stokes harmonics it is right in 7-8 of 10 held-out fields (benchmarks/bench_light_side.py), so
the stage's default stays the half-plane (``reconstruct.light_side``).

Slant and albedo: for water (small slopes) one image fixes only the product albedo x sin(slant)
together with the height scale, not each of them. With a known albedo the slant follows from the
mean brightness, mean(I) - ambient ~ albedo cos(slant); otherwise a slant is assumed and the
albedo follows from the same relation. The correlation of the height with the truth does not depend
on the slant, only its scale does.

Reference: Q. Zheng and R. Chellappa, "Estimation of illuminant direction, albedo, and shape from
shading", IEEE PAMI 13(7), 1991.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .reflectance import light_gradient
from .sfs_fourier import FourierSFS

#: below this slant (deg) the first-order slope signal sin(slant) is weak: warn the user
LOW_SLANT_DEG = 15.0


#: below this |skewness| of the light frames' heights the stage warns that the side is a guess
WEAK_SKEWNESS = 0.1


@dataclass(frozen=True)
class LightEstimate:
    """Estimated light: tilt (deg, in (-90, 90]), slant (deg), albedo, and the evidence.

    ``anisotropy`` = (l1 - l2) / (l1 + l2) of the structure tensor's eigenvalues: near zero when
    the light is overhead (or the image has no orientation), up to 1 for one lit wave.
    """

    tilt_deg: float
    slant_deg: float
    albedo: float
    anisotropy: float
    slant_assumed: bool


def structure_tensor(grey: np.ndarray, mask: np.ndarray | None = None) -> np.ndarray:
    """Mean outer product of the central-difference image gradient, (2, 2) float64.

    Parameters
    ----------
    grey : (H, W) array
        Grey level, any linear scale.
    mask : (H, W) bool, optional
        Water pixels: only gradients whose four neighbours are all water count (the edge of
        the water against a bank is not shading).
    """
    g = np.asarray(grey, dtype=np.float64)
    gx = 0.5 * (g[1:-1, 2:] - g[1:-1, :-2])
    gy = 0.5 * (g[2:, 1:-1] - g[:-2, 1:-1])
    if mask is not None:
        m = np.asarray(mask, dtype=bool)
        sel = m[1:-1, 2:] & m[1:-1, :-2] & m[2:, 1:-1] & m[:-2, 1:-1]
        if not sel.any():
            return np.zeros((2, 2))
        gx, gy = gx[sel], gy[sel]
    return np.array([[np.mean(gx * gx), np.mean(gx * gy)], [np.mean(gx * gy), np.mean(gy * gy)]])


def estimate_tilt(J: np.ndarray) -> tuple[float, float]:
    """Tilt (deg, in (-90, 90]) and anisotropy of a structure tensor J (2, 2)."""
    jxx, jxy, jyy = float(J[0, 0]), float(J[0, 1]), float(J[1, 1])
    tilt = 0.5 * math.degrees(math.atan2(2 * jxy, jxx - jyy))
    if tilt <= -90.0:
        tilt += 180.0
    trace = jxx + jyy
    diff = math.hypot(jxx - jyy, 2 * jxy)
    return tilt, (diff / trace if trace > 0 else 0.0)


def estimate_light(frames: list[np.ndarray], *, ambient: float = 0.0,
                   albedo: float | None = None, assumed_slant_deg: float = 45.0,
                   mask: np.ndarray | None = None) -> LightEstimate:
    """Estimate tilt, slant and albedo from a few grey frames.

    Parameters
    ----------
    frames : list of (H, W) arrays
        Grey levels in [0, 1].
    ambient : float
        Grey level of unlit water, [0, 1].
    albedo : float, optional
        Known albedo: then the slant is estimated from the mean brightness.
    assumed_slant_deg : float
        Slant used when the albedo is unknown.
    mask : (H, W) bool, optional
        Water pixels; the rest of the frame (banks, sky) is ignored.
    """
    J = sum(structure_tensor(f, mask) for f in frames) / max(len(frames), 1)
    tilt, aniso = estimate_tilt(J)
    mean_lit = float(np.mean([np.mean(f if mask is None else f[mask]) for f in frames])) - ambient
    if albedo is not None:
        c = min(max(mean_lit / albedo, 1e-3), 1.0)
        slant = math.degrees(math.acos(c))
        return LightEstimate(tilt, min(slant, 89.0), float(albedo), aniso, False)
    slant = assumed_slant_deg
    est_albedo = max(mean_lit, 1e-3) / math.cos(math.radians(slant))
    return LightEstimate(tilt, slant, est_albedo, aniso, True)


def height_skewness(heights, mask: np.ndarray | None = None) -> float:
    """Skewness E[h^3] / E[h^2]^1.5 of heights pooled over frames, each frame's mean removed.

    Parameters
    ----------
    heights : iterable of (H, W) arrays
        Heights, any unit.
    mask : (H, W) bool, optional
        Water pixels (the rest is left out).

    Returns
    -------
    float
        Dimensionless; 0 for a flat field.
    """
    m2 = m3 = 0.0
    n = 0
    for h in heights:
        a = np.asarray(h, dtype=np.float64)
        a = a[mask] if mask is not None else a.ravel()
        a = a - a.mean()
        m2 += float(np.dot(a, a))
        m3 += float(np.sum(a * a * a))
        n += a.size
    if n == 0 or m2 <= 0.0:
        return 0.0
    return (m3 / n) / (m2 / n) ** 1.5


def resolve_tilt_sign(frames: list[np.ndarray], tilt_deg: float, slant_deg: float, *,
                      mask: np.ndarray | None = None) -> tuple[float, float]:
    """The light's side from the crests: ``tilt_deg`` or ``tilt_deg + 180``, whichever makes the
    heights of ``frames`` skewed positive (module docstring).

    Parameters
    ----------
    frames : list of (H, W) arrays
        Grey levels (any linear scale and offset: the skewness's sign does not depend on them).
    tilt_deg, slant_deg : float
        The estimated light, deg (the slant sets only the heights' scale).
    mask : (H, W) bool, optional
        Water pixels; the rest is set to the water's mean level (no slope) and left out.

    Returns
    -------
    tilt : float
        deg, in (-180, 180].
    skewness : float
        Of the heights lit from the returned tilt (>= 0 unless the field is flat).
    """
    ps, qs = light_gradient(tilt_deg, slant_deg)
    heights = []
    sfs = None
    for g in frames:
        e = np.array(g, dtype=np.float64)
        if mask is not None:
            e[~mask] = float(e[mask].mean())
        if sfs is None:
            sfs = FourierSFS(e.shape, ps, qs)
        heights.append(sfs(e))
    skew = height_skewness(heights, mask)
    tilt = float(tilt_deg)
    if skew < 0.0:
        tilt, skew = tilt + 180.0, -skew
    tilt = (tilt + 180.0) % 360.0 - 180.0
    if tilt <= -180.0:
        tilt += 360.0
    return tilt, skew
