"""The paper's velocity estimate: the shallow-water mass equation with a smoothness term (eq. 7).

Per frame, with water depth h = d + eta (px; method.md §3: the paper's h = eta is wrong),

    E(u, v) = sum_px (h_t + h_x u + h_y v + h (u_x + v_y))^2 + alpha^2 (|grad u|^2 + |grad v|^2),

h_t by central differences over frames (one-sided at the ends). The Euler-Lagrange equations are
one sparse SPD system per frame (:mod:`.velocity_operators`), solved by Jacobi-preconditioned CG
warm-started from the previous frame's solution, with natural boundary conditions.

Known weakness (measured in docs/velocity.md): the mass equation cannot tell a wave travelling at
c = sqrt(g h) from a current at c, and a smooth field of speed ~c costs the smoothness term almost
nothing, so on waves this returns roughly the phase velocity rather than the water's velocity.

Reference: the seed paper, §4.3, eq. 7 (Horn-Schunck-like variational form).
"""
from __future__ import annotations

from typing import Callable

import numpy as np

from .velocity_operators import accumulate_frame, solve_moments, time_derivative


def continuity_velocity(height: np.ndarray, *, fps: float, depth_px: float, alpha: float = 1.0,
                        tol: float = 1e-3, maxiter: int = 2000,
                        progress: Callable[[int], None] | None = None, **_unused
                        ) -> tuple[np.ndarray, np.ndarray, dict]:
    """Depth-averaged velocity from the mass equation alone, frame by frame.

    Parameters
    ----------
    height : (T, H, W) float array
        Surface height eta above the still-water level, px.
    fps : float
        Frame rate, 1/s.
    depth_px : float
        Still-water depth d, px (h = d + eta must stay positive).
    alpha : float
        Smoothness weight, px.
    tol, maxiter
        Relative residual and iteration cap of the CG solve per frame.
    progress : callable, optional
        Called with 1 after each frame.

    Returns
    -------
    u, v : (T, H, W) float32
        Velocity along +column and +row, px/s.
    info : dict
        ``iterations`` (T,) int and ``residual`` (T,) float of the solves.
    """
    eta = np.asarray(height, dtype=np.float64)
    T, H, W = eta.shape
    h_t = time_derivative(eta, fps)
    u = np.empty((T, H, W), np.float32)
    v = np.empty((T, H, W), np.float32)
    U = np.zeros((H, W))
    V = np.zeros((H, W))
    zero = np.zeros((H, W))
    M = np.empty((6, H, W))
    q = np.empty((3, H, W))
    iters = np.zeros(T, np.int64)
    res = np.zeros(T)
    for k in range(T):
        M[:] = 0.0
        q[:] = 0.0
        accumulate_frame(eta[k], h_t[k], zero, zero, float(depth_px), 0.0, M, q, 1.0)
        iters[k], res[k] = solve_moments(M, q, alpha, U, V, tol=tol, maxiter=maxiter)
        u[k], v[k] = U, V
        if progress is not None:
            progress(1)
    return u, v, {"iterations": iters, "residual": res}
