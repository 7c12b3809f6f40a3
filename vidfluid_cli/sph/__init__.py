"""Weakly compressible SPH (method.md §5): kernels, neighbour grid, WCSPH terms, walls, solver.

Modules: :mod:`.kernels` (Müller 2003, cubic spline, Wendland), :mod:`.neighbours` (uniform
grid, counting sort, ``row_run``), :mod:`.wcsph` (the fused density / force / reaction loops,
integration) over the bundles of :mod:`.bundles`, one module per physics term
(:mod:`.eos_tait`, :mod:`.pressure_monaghan1992`, :mod:`.pressure_muller2003`,
:mod:`.artificial_viscosity_monaghan1992`, :mod:`.viscosity_muller2003`,
:mod:`.viscosity_morris1997`) with the registries :mod:`.pressure` and :mod:`.viscosity`,
:mod:`.boundary_akinci2012` and :mod:`.boundary_penalty` (walls), :mod:`.constants` (gravity,
rho0), :mod:`.timestep` (CFL), :mod:`.state` (:class:`FluidState`), :mod:`.hooks`
(:class:`StepHook` for moving solids), :mod:`.solver` (:class:`WCSPHSolver`). Hand-written VOLUME.h5 scenes are in
:mod:`vidfluid_cli.scenarios.volumes`.
"""
from .hooks import StepHook
from .state import FluidState

__all__ = ["FluidState", "StepHook"]
