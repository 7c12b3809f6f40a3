"""Laminar viscosity of Müller, Charypar & Gross 2003 (method.md §5), the default
``simulate.viscosity_model``:

    a_i += mu sum_j m_j (v_j - v_i) / (rho_i rho_j) lap W_ij

with lap W the kernel set's viscosity Laplacian (:func:`.kernels.viscosity_laplacian`: Müller's
45 (h - r) / (pi h^6), Brookshaw's 2 |dW/dr| / r for the other sets). Symmetric in i, j, so it
conserves linear momentum.
"""
from __future__ import annotations

from numba import njit

from .kernels import viscosity_laplacian


@njit(cache=True, inline="always")
def pair_factor(r, r2, h, kernel, mu, m_j, inv_rho_i, inv_rho_j):
    """f_ij (1/s) with a_i -= f_ij (v_i - v_j): mu m_j lap W(r) / (rho_i rho_j).

    ``r`` m (``r2`` = r^2, unused here), ``h`` support m, ``kernel`` id, ``mu`` Pa s, ``m_j``
    kg, ``inv_rho_*`` m^3/kg.
    """
    return mu * m_j * inv_rho_i * inv_rho_j * viscosity_laplacian(r, h, kernel)
