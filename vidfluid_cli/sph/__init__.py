"""Weakly compressible SPH (method.md §5): kernels, neighbour grid, WCSPH terms, walls, solver.

Modules: :mod:`.kernels` (Müller 2003, cubic spline, Wendland), :mod:`.neighbours` (uniform
grid, counting sort), :mod:`.wcsph` (density, Tait, forces, integration),
:mod:`.boundary_akinci2012` and :mod:`.boundary_penalty` (walls), :mod:`.timestep` (CFL),
:mod:`.state` (:class:`FluidState`), :mod:`.hooks` (:class:`StepHook` for moving solids),
:mod:`.solver` (:class:`WCSPHSolver`). Hand-written VOLUME.h5 scenes are in
:mod:`vidfluid_cli.scenarios.volumes`.
"""
from .hooks import StepHook
from .state import FluidState

__all__ = ["FluidState", "StepHook"]
