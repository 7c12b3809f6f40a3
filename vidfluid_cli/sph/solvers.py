"""Registry of the SPH pressure solvers (``simulate.solver``): name -> constructor.

Each takes ``(domain_min, domain_max, params, dfsph_params)`` and has
:class:`~.solver.WCSPHSolver`'s interface (``advance``, ``step``, ``compute_forces``, ``h``,
``mass``, ``p``), so the simulate stage, the step hook of the solids (:mod:`.hooks`) and the
correction work with any of them unchanged.

* ``wcsph`` -- weakly compressible SPH, Tait EOS, acoustic CFL step (:mod:`.solver`);
* ``dfsph`` -- divergence-free SPH, Bender & Koschier 2017 (:mod:`.solver_dfsph`): a pressure
  solve each step, velocity CFL step capped at ``simulate.dfsph_dt_max``.
"""
from __future__ import annotations

from .solver import SolverParams, WCSPHSolver
from .solver_dfsph import DFSPHParams, DFSPHSolver


def _wcsph(domain_min, domain_max, params: SolverParams, dfsph_params: DFSPHParams | None):
    return WCSPHSolver(domain_min, domain_max, params)


def _dfsph(domain_min, domain_max, params: SolverParams, dfsph_params: DFSPHParams | None):
    if dfsph_params is None:
        raise ValueError("the dfsph solver needs its DFSPHParams")
    return DFSPHSolver(domain_min, domain_max, params, dfsph_params)


#: pressure solvers (``simulate.solver``)
SOLVERS = {"wcsph": _wcsph, "dfsph": _dfsph}


def make_solver(name: str, domain_min, domain_max, params: SolverParams,
                dfsph_params: DFSPHParams | None = None):
    """The solver ``name`` (a key of :data:`SOLVERS`) in the box [domain_min, domain_max] m."""
    return SOLVERS[name](domain_min, domain_max, params, dfsph_params)
