"""A quality figure that needs no ground truth: how well the reconstructed surface, lit by the
estimated light, explains the frame (issue 14 item 4).

The reconstructed height eta (px) gives slopes p = d eta/dx, q = d eta/dy (central differences,
one-sided at the edges); the Lambertian map of method.md §1 renders them,
E^ = R(p, q; ps, qs), in the units of the normalised intensity E that shape from shading was
given (E = (grey - ambient) / albedo, so a flat surface has E = R(0, 0) = cos(slant)). Two numbers
per frame, over the water pixels that are not outliers (glints and statistical outliers are not
Lambertian, the clean-up replaced them):

- ``correlation``: Pearson's r between E^ and E. 1 when the model explains every shading
  variation; about 0 when the frame is not Lambertian water seen from above (banks, trees, a
  specular sky reflection), whatever the scale.
- ``rms``: root mean square of E - E^, in E units (a fraction of the albedo); compare it with the
  frame's own contrast std(E), also returned.

A high correlation does not prove the height right: components of the slope perpendicular to the
light leave E unchanged and are invisible to this figure as they are to shape from shading.
"""
from __future__ import annotations

import math

import numpy as np

from .reflectance import render_lambertian


def rerender(height: np.ndarray, ps: float, qs: float) -> np.ndarray:
    """The Lambertian intensity R(p, q) of a height field (H, W) px under light (ps, qs).

    Returns
    -------
    (H, W) float64, in the units of the normalised intensity E.
    """
    z = np.ascontiguousarray(height, dtype=np.float64)
    out = np.empty_like(z)
    render_lambertian(z, float(ps), float(qs), 1.0 / math.sqrt(1.0 + ps * ps + qs * qs), out)
    return out


def shading_agreement(intensity: np.ndarray, height: np.ndarray, ps: float, qs: float, *,
                      valid: np.ndarray | None = None) -> tuple[float, float, float]:
    """Correlation and RMS difference between a frame's intensity and its re-rendered surface.

    Parameters
    ----------
    intensity : (H, W) array
        Normalised intensity E given to shape from shading.
    height : (H, W) array
        Reconstructed height, px.
    ps, qs : float
        The light gradient used (method.md §0).
    valid : (H, W) bool, optional
        Pixels to compare (water, not outliers); default all.

    Returns
    -------
    correlation : float
        Pearson's r in [-1, 1]; NaN when fewer than 3 pixels are valid or either image is
        uniform over them.
    rms : float
        sqrt(mean (E - E^)^2), E units.
    contrast : float
        std(E) over the valid pixels, E units (the rms of a model that explains nothing but the
        mean).
    """
    E = np.asarray(intensity, dtype=np.float64)
    R = rerender(height, ps, qs)
    if valid is not None:
        sel = np.asarray(valid, dtype=bool)
        E, R = E[sel], R[sel]
    else:
        E, R = E.ravel(), R.ravel()
    if E.size < 3:
        return math.nan, math.nan, math.nan
    rms = float(np.sqrt(np.mean((E - R) ** 2)))
    e, r = E - E.mean(), R - R.mean()
    den = math.sqrt(float(np.dot(e, e)) * float(np.dot(r, r)))
    corr = float(np.dot(e, r)) / den if den > 0 else math.nan
    return corr, rms, float(E.std())
