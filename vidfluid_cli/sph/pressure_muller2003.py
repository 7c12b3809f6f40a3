"""Pressure force of Müller, Charypar & Gross 2003 ("Particle-based fluid simulation for
interactive applications"), method.md §5's formula:

    a_i = -sum_j m_j (p_i + p_j) / (2 rho_i rho_j) grad W_ij

Kept for fidelity to the paper (``SolverParams.pressure_force = "muller2003"``). Why it is not
the default: since sum_j (m_j / rho_j) grad W_ij ~ 0 in the bulk, the average gives
-grad p / (2 rho), half the pressure gradient, so a still tank settles at twice the hydrostatic
pressure (measured: 2.0 to 2.3 x rho g d), and the scheme does not conserve energy.
"""
from __future__ import annotations

from numba import njit


@njit(cache=True, inline="always")
def pressure_coefficient(p_i, p_j, inv_rho_i, inv_rho_j):
    """P_ij = (p_i + p_j) / (2 rho_i rho_j) (m^5 / (kg s^2)); p Pa, inv_rho m^3/kg."""
    return 0.5 * (p_i + p_j) * inv_rho_i * inv_rho_j
