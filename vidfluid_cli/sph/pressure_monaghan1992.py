"""Symmetric pressure force of Monaghan 1992 ("Smoothed particle hydrodynamics", ARA&A 30),
the simulate stage's default:

    a_i = -sum_j m_j (p_i / rho_i^2 + p_j / rho_j^2) grad W_ij

It is the energy-consistent form for summation density: a still tank settles at rho g d (see
:mod:`.pressure_muller2003` for why the other form does not). Symmetric in i, j, so
F_ij = -F_ji (linear momentum conserved).
"""
from __future__ import annotations

from numba import njit


@njit(cache=True, inline="always")
def pressure_coefficient(p_i, p_j, inv_rho_i, inv_rho_j):
    """P_ij = p_i / rho_i^2 + p_j / rho_j^2 (m^5 / (kg s^2)); p Pa, inv_rho m^3/kg."""
    return p_i * inv_rho_i * inv_rho_i + p_j * inv_rho_j * inv_rho_j
