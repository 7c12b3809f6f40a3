"""Tait equation of state, Becker & Teschner 2007 ("Weakly compressible SPH for free surface
flows"), the stiff EOS of WCSPH (method.md §5).

    p = B ((rho / rho0)^7 - 1),   B = rho0 c^2 / 7,   clamped at 0.

Why the clamp: the density sum is deficient at a free surface; negative pressure there would pull
surface particles into clumps (tensile instability). Clamping is the usual WCSPH choice for
free-surface flows (SPlisHSPlasH's WCSPH does the same).
"""
from __future__ import annotations

from numba import njit


def tait_stiffness(rho0: float, sound_speed: float) -> float:
    """B = rho0 c^2 / 7 (Pa) for rest density ``rho0`` kg/m^3 and sound speed c m/s."""
    return rho0 * sound_speed ** 2 / 7.0


@njit(cache=True, inline="always")
def tait_pressure(rho: float, rho0: float, stiffness: float) -> float:
    """p = B ((rho/rho0)^7 - 1) clamped at 0 (Pa); ``rho``, ``rho0`` kg/m^3, ``stiffness`` B Pa."""
    r = rho / rho0
    r2 = r * r
    p = stiffness * (r2 * r2 * r2 * r - 1.0)
    return p if p > 0.0 else 0.0
