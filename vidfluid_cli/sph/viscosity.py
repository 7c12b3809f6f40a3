"""Registry of the laminar viscosity models: config name -> id, and the one dispatch on that id.

``simulate.viscosity_model`` takes the keys of :data:`VISCOSITY_MODELS` (config imports them).
Every model is a module ``viscosity_<method><year>.py`` with one inline numba function
``pair_factor(r, r2, h, kernel, mu, m_j, inv_rho_i, inv_rho_j) -> f_ij`` (1/s), the pair's
contribution a_i -= f_ij (v_i - v_j). Adding a model (docs/simulate.md): the new module, its
entry in :data:`VISCOSITY_MODELS` and its branch in :func:`viscosity_pair_factor`. The id is a
plain integer so the fused loops of :mod:`.wcsph` stay cacheable (numba does not cache functions
that take other compiled functions as arguments) and the branch inlines into the pair loop.
"""
from __future__ import annotations

from numba import njit

from . import viscosity_morris1997, viscosity_muller2003

#: laminar viscosity models (``simulate.viscosity_model``): name -> id of the dispatch below
VISCOSITY_MODELS = {"muller2003": 0, "morris1997": 1}


@njit(cache=True, inline="always")
def viscosity_pair_factor(model, r, r2, h, kernel, mu, m_j, inv_rho_i, inv_rho_j):
    """f_ij (1/s) of model ``model`` (an id of :data:`VISCOSITY_MODELS`)."""
    if model == 1:
        return viscosity_morris1997.pair_factor(r, r2, h, kernel, mu, m_j, inv_rho_i, inv_rho_j)
    return viscosity_muller2003.pair_factor(r, r2, h, kernel, mu, m_j, inv_rho_i, inv_rho_j)
