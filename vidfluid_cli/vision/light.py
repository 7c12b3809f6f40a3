"""Light direction and albedo from the frames, when the user gives none (method.md §1).

Tilt: the orientation of the image gradient's structure tensor J = mean(grad E grad E^T). To first
order E - mean E ~ cos(slant) (ps p + qs q), so the image changes most along the light's tilt; this
is the sign-free form of Zheng & Chellappa's (1991) tilt estimate, which averages image derivatives
along directions. The tilt of a single image is only defined modulo 180 deg: lighting from tau + 180
deg the surface -z gives the very same image (the convex/concave ambiguity). We report the tilt in
(-90, 90] and say so.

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

#: below this slant (deg) the first-order slope signal sin(slant) is weak: warn the user
LOW_SLANT_DEG = 15.0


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
