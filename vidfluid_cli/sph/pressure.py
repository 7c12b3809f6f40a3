"""Registry of the pressure-force forms: config name -> id, and the one dispatch on that id.

Adding a form: a module ``pressure_<method><year>.py`` with
``pressure_coefficient(p_i, p_j, inv_rho_i, inv_rho_j)``, one entry in :data:`PRESSURE_FORMS`
and one branch in :func:`pressure_coefficient`.
"""
from __future__ import annotations

from numba import njit

from . import pressure_monaghan1992, pressure_muller2003

#: pressure-force forms: Müller 2003's average (method.md §5) and Monaghan's (1992) sum
PRESSURE_FORMS = {"muller2003": 0, "monaghan": 1}


@njit(cache=True, inline="always")
def pressure_coefficient(form, p_i, p_j, inv_rho_i, inv_rho_j):
    """P_ij of form ``form`` (an id of :data:`PRESSURE_FORMS`), m^5 / (kg s^2)."""
    if form == 1:
        return pressure_monaghan1992.pressure_coefficient(p_i, p_j, inv_rho_i, inv_rho_j)
    return pressure_muller2003.pressure_coefficient(p_i, p_j, inv_rho_i, inv_rho_j)
