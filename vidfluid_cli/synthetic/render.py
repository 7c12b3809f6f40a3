"""Render a height field to a video frame with the paper's Lambertian reflectance (method.md §1).

    R(p, q) = max(0, 1 + p ps + q qs) / (sqrt(1 + p^2 + q^2) sqrt(1 + ps^2 + qs^2))
    I       = ambient + albedo * R * (1 - shadow) + glint + noise

with ps = cos(tilt) tan(slant), qs = sin(tilt) tan(slant). The surface normal is (-p, -q, 1) and
the direction toward the light (-ps, -qs, 1). Specular glints are put where the normal is closest
to the mirror direction (Blinn's half vector of light and the overhead camera): the brightest
``glint_fraction`` of the surface saturates, as highlights on real water do. Cast shadows are found
by marching from each pixel toward the light over the height field.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit, prange

#: BGR tint of water whose Y (BT.601) is 1, so grey level = Y of the colour frame
WATER_TINT_BGR = np.array([1.15, 1.02, 0.90], dtype=np.float64)


@dataclass(frozen=True)
class ShadingParams:
    """Light and sensor of a synthetic clip (angles in degrees, levels as fractions of 255)."""

    tilt_deg: float = 30.0
    slant_deg: float = 45.0
    albedo: float = 0.7
    ambient: float = 0.1
    noise: float = 0.0
    glint_fraction: float = 0.0
    glint_strength: float = 0.6
    shadows: bool = False

    @property
    def ps_qs(self) -> tuple[float, float]:
        t, s = np.deg2rad(self.tilt_deg), np.deg2rad(self.slant_deg)
        return float(np.cos(t) * np.tan(s)), float(np.sin(t) * np.tan(s))


def lambertian(p: np.ndarray, q: np.ndarray, ps: float, qs: float) -> np.ndarray:
    """Reflectance map R(p, q) of method.md §1 (array in, same shape out, in [0, 1])."""
    num = np.maximum(0.0, 1.0 + p * ps + q * qs)
    return num / (np.sqrt(1.0 + p * p + q * q) * math.sqrt(1.0 + ps * ps + qs * qs))


@njit(parallel=True, cache=True)
def _cast_shadows(z, dx, dy, rise, out):
    """out[i, j] = 1 where the ray from pixel (i, j) toward the light passes under the surface.

    The ray moves (dx, dy) px per unit horizontal step and rises by ``rise`` px per step.
    """
    R, C = z.shape
    zmax = z.max()
    for i in prange(R):
        for j in range(C):
            out[i, j] = 0.0
            x, y, h = float(j), float(i), z[i, j]
            while True:
                x += dx
                y += dy
                h += rise
                if h > zmax or x < 0 or y < 0 or x > C - 1 or y > R - 1:
                    break
                # bilinear sample of the surface under the ray
                j0, i0 = int(x), int(y)
                j1, i1 = min(j0 + 1, C - 1), min(i0 + 1, R - 1)
                fx, fy = x - j0, y - i0
                s = (z[i0, j0] * (1 - fx) + z[i0, j1] * fx) * (1 - fy) + \
                    (z[i1, j0] * (1 - fx) + z[i1, j1] * fx) * fy
                if s > h:
                    out[i, j] = 1.0
                    break


def shadow_mask(height_px: np.ndarray, params: ShadingParams) -> np.ndarray:
    """Cast-shadow mask (R, C) float64: 1 in shadow, 0 lit."""
    t, s = np.deg2rad(params.tilt_deg), np.deg2rad(params.slant_deg)
    out = np.zeros(height_px.shape, dtype=np.float64)
    if s <= 1e-6:
        return out  # overhead light casts no shadow
    # the light lies toward -(cos t, sin t) horizontally (normal (-p, -q, 1) convention)
    _cast_shadows(np.ascontiguousarray(height_px, dtype=np.float64), -math.cos(t), -math.sin(t),
                  1.0 / math.tan(s), out)
    return out


def glint_map(p: np.ndarray, q: np.ndarray, params: ShadingParams) -> np.ndarray:
    """Additive specular highlight (R, C), non-zero on the ``glint_fraction`` brightest pixels."""
    if params.glint_fraction <= 0:
        return np.zeros(p.shape)
    ps, qs = params.ps_qs
    light = np.array([-ps, -qs, 1.0]) / math.sqrt(1 + ps * ps + qs * qs)
    half = light + np.array([0.0, 0.0, 1.0])
    half /= np.linalg.norm(half)
    score = (-p * half[0] - q * half[1] + half[2]) / np.sqrt(1 + p * p + q * q)
    thr = np.quantile(score, 1.0 - params.glint_fraction)
    top = score.max()
    g = np.where(score > thr, np.sqrt(np.clip((score - thr) / max(top - thr, 1e-12), 0, 1)), 0.0)
    return params.glint_strength * (0.5 + 0.5 * g) * (score > thr)


def render_frame(height_px: np.ndarray, p: np.ndarray, q: np.ndarray, params: ShadingParams,
                 rng: np.random.Generator,
                 albedo_factor: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Shade one frame.

    Parameters
    ----------
    height_px : (R, C) array
        Surface height, px (used for cast shadows).
    p, q : (R, C) arrays
        Surface slopes d eta/dx, d eta/dy (dimensionless).
    params : ShadingParams
    rng : numpy Generator
        Source of sensor noise.
    albedo_factor : (R, C) array, optional
        Multiplies the albedo per pixel (surface texture: foam, debris carried by a current).

    Returns
    -------
    intensity : (R, C) float64
        Grey level in [0, 1] before quantisation (the truth a perfect camera would see).
    bgr : (R, C, 3) uint8
        Colour frame as a camera would store it (tinted, noisy, quantised).
    """
    ps, qs = params.ps_qs
    shade = lambertian(p, q, ps, qs)
    if params.shadows:
        shade = shade * (1.0 - shadow_mask(height_px, params))
    albedo = params.albedo if albedo_factor is None else params.albedo * albedo_factor
    intensity = params.ambient + albedo * shade + glint_map(p, q, params)
    noisy = intensity + (rng.normal(0.0, params.noise, intensity.shape) if params.noise > 0
                         else 0.0)
    bgr = np.clip(noisy[..., None] * WATER_TINT_BGR * 255.0 + 0.5, 0, 255).astype(np.uint8)
    return np.clip(intensity, 0.0, 1.0), bgr
