"""Shape from shading by Tsai & Shah (1994), the paper's method (method.md §1).

Tsai, P.-S. and Shah, M., "Shape from shading using linear approximation", Image and Vision
Computing 12(8), 1994. With backward differences p = Z(x,y) - Z(x-1,y), q = Z(x,y) - Z(x,y-1),
each pixel solves f(Z) = E - R(p, q) = 0 by a Newton step linearised at the previous iterate
(Jacobi: every pixel reads its neighbours' previous values):

    df/dZ = -dR/dZ
    K     = S df / (Wn + S df^2)            (S starts at 0.01 per pixel)
    S    <- (1 - K df) S
    Z    <- Z - K f

Known weakness (method.md §1, measured in docs/reconstruct.md): each iteration integrates one
pixel further, so after a few iterations Z is close to a directional derivative of the surface.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from .reflectance import reflectance, reflectance_dz


@njit(cache=True, nogil=True)
def _tsai_shah_sweeps(E, ps, qs, iterations, wn, s0, Z, S, Z_prev):
    """Run ``iterations`` Jacobi sweeps in place on Z (H, W) and S (H, W); Z_prev is scratch."""
    H, W = E.shape
    inv_norm_s = 1.0 / math.sqrt(1.0 + ps * ps + qs * qs)
    for i in range(H):
        for j in range(W):
            Z[i, j] = 0.0
            S[i, j] = s0
    for _ in range(iterations):
        for i in range(H):
            for j in range(W):
                Z_prev[i, j] = Z[i, j]
        for i in range(H):
            for j in range(W):
                z = Z_prev[i, j]
                # the first row/column has no backward neighbour: its slope term is zero
                p = z - Z_prev[i, j - 1] if j > 0 else 0.0
                q = z - Z_prev[i - 1, j] if i > 0 else 0.0
                f = E[i, j] - reflectance(p, q, ps, qs, inv_norm_s)
                df = -reflectance_dz(p, q, ps, qs, inv_norm_s)
                s = S[i, j]
                k = s * df / (wn + s * df * df)
                S[i, j] = (1.0 - k * df) * s
                Z[i, j] = z - k * f


def tsai_shah(E: np.ndarray, ps: float, qs: float, *, iterations: int = 5, wn: float = 1e-4,
              s0: float = 0.01) -> np.ndarray:
    """Tsai & Shah's linear-approximation SFS on one frame.

    Parameters
    ----------
    E : (H, W) array
        Normalised grey level (ambient removed, divided by the albedo), dimensionless.
    ps, qs : float
        Light gradient (method.md §0).
    iterations : int
        Newton (Jacobi) sweeps.
    wn : float
        Wn, the regulariser of the Kalman-like gain.
    s0 : float
        Initial S of every pixel.

    Returns
    -------
    Z : (H, W) float64
        Height, px (arbitrary offset; the stage subtracts min and mean).
    """
    E = np.ascontiguousarray(E, dtype=np.float64)
    Z = np.empty_like(E)
    S = np.empty_like(E)
    scratch = np.empty_like(E)
    _tsai_shah_sweeps(E, float(ps), float(qs), int(iterations), float(wn), float(s0), Z, S,
                      scratch)
    return Z


def tsai_shah_numpy(E: np.ndarray, ps: float, qs: float, *, iterations: int = 5,
                    wn: float = 1e-4, s0: float = 0.01) -> np.ndarray:
    """Vectorised numpy version of :func:`tsai_shah` (reference for tests and benchmarks)."""
    E = np.asarray(E, dtype=np.float64)
    Z = np.zeros_like(E)
    S = np.full_like(E, s0)
    inv_ns = 1.0 / math.sqrt(1.0 + ps * ps + qs * qs)
    for _ in range(iterations):
        p = np.zeros_like(Z)
        q = np.zeros_like(Z)
        p[:, 1:] = Z[:, 1:] - Z[:, :-1]
        q[1:, :] = Z[1:, :] - Z[:-1, :]
        num = 1.0 + p * ps + q * qs
        n2 = 1.0 + p * p + q * q
        rn = 1.0 / np.sqrt(n2)
        lit = num > 0
        R = np.where(lit, num * inv_ns * rn, 0.0)
        dR = np.where(lit, inv_ns * ((ps + qs) * rn - (p + q) * num * rn / n2), 0.0)
        f = E - R
        df = -dR
        K = S * df / (wn + S * df * df)
        S = (1.0 - K * df) * S
        Z = Z - K * f
    return Z
