"""The Lambertian reflectance map of method.md §1 and its light-direction helpers.

    R(p, q) = max(0, 1 + p ps + q qs) / (sqrt(1 + p^2 + q^2) sqrt(1 + ps^2 + qs^2))

Surface normal (-p, -q, 1), direction toward the light (-ps, -qs, 1), with
ps = cos(tilt) tan(slant), qs = sin(tilt) tan(slant) (tilt from +x toward +y, slant from the
viewing axis). Slopes p = dz/dx, q = dz/dy are dimensionless (heights and x, y in pixels).
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit


def light_gradient(tilt_deg: float, slant_deg: float) -> tuple[float, float]:
    """(ps, qs) of a light at ``tilt_deg`` (from +x toward +y) and ``slant_deg`` (from the view)."""
    t, s = math.radians(tilt_deg), math.radians(slant_deg)
    return math.cos(t) * math.tan(s), math.sin(t) * math.tan(s)


@njit(cache=True, inline="always")
def reflectance(p: float, q: float, ps: float, qs: float, inv_norm_s: float) -> float:
    """R(p, q) for one pixel; ``inv_norm_s`` = 1 / sqrt(1 + ps^2 + qs^2)."""
    num = 1.0 + p * ps + q * qs
    if num <= 0.0:
        return 0.0
    return num * inv_norm_s / math.sqrt(1.0 + p * p + q * q)


@njit(cache=True, inline="always")
def reflectance_dz(p: float, q: float, ps: float, qs: float, inv_norm_s: float) -> float:
    """dR/dZ when p and q both grow by one per unit of Z (Tsai & Shah's backward differences).

    dR/dZ = (ps + qs) / (sqrt(1+p^2+q^2) sqrt(1+ps^2+qs^2))
            - (p + q)(1 + p ps + q qs) / ((1+p^2+q^2)^{3/2} sqrt(1+ps^2+qs^2))
    (zero in the attached shadow, where R is clamped to 0).
    """
    num = 1.0 + p * ps + q * qs
    if num <= 0.0:
        return 0.0
    n2 = 1.0 + p * p + q * q
    rn = 1.0 / math.sqrt(n2)
    return inv_norm_s * ((ps + qs) * rn - (p + q) * num * rn / n2)


@njit(cache=True, nogil=True)
def render_lambertian(z, ps, qs, inv_norm_s, out):
    """R(p, q) of the height field z (H, W) px into ``out``, with central-difference slopes
    (one-sided at the edges, 0 across a one-pixel dimension); ``inv_norm_s`` 1 / |(ps, qs, 1)|."""
    H, W = z.shape
    for i in range(H):
        for j in range(W):
            if W == 1:
                p = 0.0
            elif j == 0:
                p = z[i, 1] - z[i, 0]
            elif j == W - 1:
                p = z[i, W - 1] - z[i, W - 2]
            else:
                p = 0.5 * (z[i, j + 1] - z[i, j - 1])
            if H == 1:
                q = 0.0
            elif i == 0:
                q = z[1, j] - z[0, j]
            elif i == H - 1:
                q = z[H - 1, j] - z[H - 2, j]
            else:
                q = 0.5 * (z[i + 1, j] - z[i - 1, j])
            out[i, j] = reflectance(p, q, ps, qs, inv_norm_s)
