"""A small nonlinear 2D shallow-water solver: the ground truth of the nonlinear synthetic scene.

Solves the full (nonlinear) shallow-water equations over a flat bed in a closed box,

    h_t + (h u)_x + (h v)_y = 0
    (h u)_t + (h u^2 + g h^2 / 2)_x + (h u v)_y = 0
    (h v)_t + (h u v)_x + (h v^2 + g h^2 / 2)_y = 0,

by finite volumes on the pixel grid: MUSCL reconstruction of (h, u, v) with the minmod limiter,
the Rusanov (local Lax-Friedrichs) flux, SSP-RK2 in time with a CFL step, and reflective walls.
Units are image units (px, s); the returned fields are the solver's exact discrete solution, so a
velocity estimator is scored against what generated the heights.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit, prange


@njit(cache=True, inline="always")
def _minmod(a, b):
    if a * b <= 0.0:
        return 0.0
    return a if abs(a) < abs(b) else b


@njit(cache=True, inline="always")
def _rusanov(hl, ul, vl, hr, ur, vr, g):
    """Rusanov flux across a face whose normal velocity is u (tangential v)."""
    s = max(abs(ul) + math.sqrt(g * hl), abs(ur) + math.sqrt(g * hr))
    f0 = 0.5 * (hl * ul + hr * ur) - 0.5 * s * (hr - hl)
    f1 = 0.5 * (hl * ul * ul + 0.5 * g * hl * hl + hr * ur * ur + 0.5 * g * hr * hr) \
        - 0.5 * s * (hr * ur - hl * ul)
    f2 = 0.5 * (hl * ul * vl + hr * ur * vr) - 0.5 * s * (hr * vr - hl * vl)
    return f0, f1, f2


@njit(cache=True)
def _padded(h, hu, hv):
    """Primitive variables with two reflective ghost layers: (R+4, C+4) each."""
    R, C = h.shape
    H = np.empty((R + 4, C + 4))
    U = np.empty((R + 4, C + 4))
    V = np.empty((R + 4, C + 4))
    for i in range(R + 4):
        for j in range(C + 4):
            ii, jj = i - 2, j - 2
            su, sv = 1.0, 1.0
            if ii < 0:
                ii, sv = -ii - 1, -1.0
            elif ii >= R:
                ii, sv = 2 * R - ii - 1, -1.0
            if jj < 0:
                jj, su = -jj - 1, -1.0
            elif jj >= C:
                jj, su = 2 * C - jj - 1, -1.0
            hh = h[ii, jj]
            H[i, j] = hh
            U[i, j] = su * hu[ii, jj] / hh
            V[i, j] = sv * hv[ii, jj] / hh
    return H, U, V


@njit(parallel=True, cache=True)
def _rhs(h, hu, hv, g):
    R, C = h.shape
    H, U, V = _padded(h, hu, hv)
    fx = np.empty((R, C + 1, 3))
    fy = np.empty((R + 1, C, 3))
    for i in prange(R):
        I = i + 2
        for f in range(C + 1):  # face between padded columns J-1 and J, J = f + 2
            J = f + 2
            lh = H[I, J - 1] + 0.5 * _minmod(H[I, J - 1] - H[I, J - 2], H[I, J] - H[I, J - 1])
            lu = U[I, J - 1] + 0.5 * _minmod(U[I, J - 1] - U[I, J - 2], U[I, J] - U[I, J - 1])
            lv = V[I, J - 1] + 0.5 * _minmod(V[I, J - 1] - V[I, J - 2], V[I, J] - V[I, J - 1])
            rh = H[I, J] - 0.5 * _minmod(H[I, J] - H[I, J - 1], H[I, J + 1] - H[I, J])
            ru = U[I, J] - 0.5 * _minmod(U[I, J] - U[I, J - 1], U[I, J + 1] - U[I, J])
            rv = V[I, J] - 0.5 * _minmod(V[I, J] - V[I, J - 1], V[I, J + 1] - V[I, J])
            a, b, c = _rusanov(lh, lu, lv, rh, ru, rv, g)
            fx[i, f, 0] = a
            fx[i, f, 1] = b
            fx[i, f, 2] = c
    for f in prange(R + 1):
        I = f + 2
        for j in range(C):
            J = j + 2
            lh = H[I - 1, J] + 0.5 * _minmod(H[I - 1, J] - H[I - 2, J], H[I, J] - H[I - 1, J])
            lu = U[I - 1, J] + 0.5 * _minmod(U[I - 1, J] - U[I - 2, J], U[I, J] - U[I - 1, J])
            lv = V[I - 1, J] + 0.5 * _minmod(V[I - 1, J] - V[I - 2, J], V[I, J] - V[I - 1, J])
            rh = H[I, J] - 0.5 * _minmod(H[I, J] - H[I - 1, J], H[I + 1, J] - H[I, J])
            ru = U[I, J] - 0.5 * _minmod(U[I, J] - U[I - 1, J], U[I + 1, J] - U[I, J])
            rv = V[I, J] - 0.5 * _minmod(V[I, J] - V[I - 1, J], V[I + 1, J] - V[I, J])
            # normal velocity is v: swap roles, then swap the momentum fluxes back
            a, b, c = _rusanov(lh, lv, lu, rh, rv, ru, g)
            fy[f, j, 0] = a
            fy[f, j, 1] = c
            fy[f, j, 2] = b
    dh = np.empty((R, C))
    dhu = np.empty((R, C))
    dhv = np.empty((R, C))
    for i in prange(R):
        for j in range(C):
            dh[i, j] = -(fx[i, j + 1, 0] - fx[i, j, 0]) - (fy[i + 1, j, 0] - fy[i, j, 0])
            dhu[i, j] = -(fx[i, j + 1, 1] - fx[i, j, 1]) - (fy[i + 1, j, 1] - fy[i, j, 1])
            dhv[i, j] = -(fx[i, j + 1, 2] - fx[i, j, 2]) - (fy[i + 1, j, 2] - fy[i, j, 2])
    return dh, dhu, dhv


@njit(cache=True)
def _max_wave_speed(h, hu, hv, g):
    s = 0.0
    R, C = h.shape
    for i in range(R):
        for j in range(C):
            c = math.sqrt(g * h[i, j])
            s = max(s, abs(hu[i, j] / h[i, j]) + c + abs(hv[i, j] / h[i, j]) + c)
    return s


def simulate_shallow_water(h0: np.ndarray, times: np.ndarray, g: float, *,
                           u0: np.ndarray | None = None, v0: np.ndarray | None = None,
                           cfl: float = 0.4) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Integrate the shallow-water equations and sample them at ``times``.

    Parameters
    ----------
    h0 : (R, C) array
        Initial water depth, px (> 0 everywhere).
    times : (T,) array
        Output times, s, non-decreasing, starting at >= 0.
    g : float
        Gravity, px/s^2.
    u0, v0 : (R, C) arrays, optional
        Initial velocity, px/s (default at rest).
    cfl : float
        Courant number of the step.

    Returns
    -------
    h, u, v : (T, R, C) float64 arrays
        Depth (px) and depth-averaged velocity (px/s) at each output time.
    """
    h = np.array(h0, dtype=np.float64)
    if np.any(h <= 0):
        raise ValueError("shallow-water depth must be positive everywhere")
    hu = h * (np.zeros_like(h) if u0 is None else u0)
    hv = h * (np.zeros_like(h) if v0 is None else v0)
    out = np.empty((len(times),) + h.shape, dtype=np.float64)
    out_u, out_v = np.empty_like(out), np.empty_like(out)
    t = 0.0
    for k, t_out in enumerate(np.asarray(times, dtype=np.float64)):
        while t < t_out - 1e-12:
            dt = min(cfl / _max_wave_speed(h, hu, hv, g), t_out - t)
            a = _rhs(h, hu, hv, g)
            h1, hu1, hv1 = h + dt * a[0], hu + dt * a[1], hv + dt * a[2]
            b = _rhs(h1, hu1, hv1, g)
            h = 0.5 * (h + h1 + dt * b[0])
            hu = 0.5 * (hu + hu1 + dt * b[1])
            hv = 0.5 * (hv + hv1 + dt * b[2])
            t += dt
        out[k], out_u[k], out_v[k] = h, hu / h, hv / h
    return out, out_u, out_v
