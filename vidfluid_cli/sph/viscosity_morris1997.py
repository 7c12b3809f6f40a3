"""Laminar viscosity of Morris, Fox & Zhu 1997 ("Modeling low Reynolds number incompressible
flows using SPH", J. Comput. Phys. 136), ``simulate.viscosity_model: morris1997``:

    a_i += sum_j m_j (mu_i + mu_j) / (rho_i rho_j) (x_ij . grad W_ij) / (r^2 + eps) v_ij

(v_ij = v_i - v_j, x_ij = x_i - x_j, eps = 0.01 h_s^2, h_s = h / 2), with one fluid viscosity
mu_i = mu_j = mu. It uses the kernel's first derivative instead of a second one, so it needs no
special viscosity kernel and is accurate for any kernel set (Morris et al. validate it on
Couette and Poiseuille flow); like Müller's term it acts along v_ij and is symmetric in i, j.
Since grad W_ij = g(r) x_ij, x_ij . grad W_ij = g r^2 and the pair factor is
-2 mu m_j g r^2 / (rho_i rho_j (r^2 + eps)) >= 0.
"""
from __future__ import annotations

from numba import njit

from .kernels import gradient_factor


@njit(cache=True, inline="always")
def pair_factor(r, r2, h, kernel, mu, m_j, inv_rho_i, inv_rho_j):
    """f_ij (1/s) with a_i -= f_ij (v_i - v_j); arguments as
    :func:`.viscosity_muller2003.pair_factor`."""
    return (-2.0 * mu * m_j * inv_rho_i * inv_rho_j * gradient_factor(r, h, kernel) * r2
            / (r2 + 0.0025 * h * h))
