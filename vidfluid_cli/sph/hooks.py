"""The step hook through which moving solids (``vidfluid_cli.rigid``) take part in the SPH loop.

Agreed between the SPH, rigid-body and correction engineers; add to it, never rename.

Order of one sub-step of :class:`~vidfluid_cli.sph.solver.WCSPHSolver` with a hook:

1. fluid arrays are sorted by grid cell (WCSPH: at the builds of its Verlet lists, every few
   sub-steps and at each interval's start; indices may change at any sub-step: do not keep
   them);
2. ``hook.boundary_particles()`` is read; those particles join the static box boundary particles
   and are treated exactly like them (Akinci et al. 2012: density ``rho0 psi W``, pressure force
   with the fluid particle's own pressure, boundary viscosity ``simulate.wall_viscosity``);
3. density, pressure, forces; ``boundary_force`` (K, 3) N is minus the sum of the pair forces the
   fluid felt from each moving boundary particle, so fluid + solids conserve momentum;
4. the time step dt is chosen (CFL, with ``hook.max_speed()``) and fluid velocities are updated,
   ``v += a dt``;
5. ``hook.apply(fluid, boundary_force, dt)``: direct forcing on ``fluid.velocity`` (in place),
   body integration, particles moved;
6. fluid positions ``x += v dt``, box walls enforced.

The scene loader the simulate stage calls is expected in ``vidfluid_cli.rigid`` as::

    load_scene(solids: list[SolidSpec], *, particle_radius: float, smoothing_length: float,
               domain_min: np.ndarray, domain_max: np.ndarray, rho0: float,
               beta: float) -> StepHook

(``solids`` validated from the contract's "Scene" by ``vidfluid_cli.config_scene``).

``state()`` returns what SIM.h5 records per frame and what ``restore`` needs for ``--resume``::

    {"solids": {name: {"position": (3,), "orientation": (4,) (w, x, y, z), "velocity": (3,),
                       "angular_velocity": (3,), "body_particles": (M, 3), "mass": float,
                       "density": float, "shape": str, ...any further arrays restore needs}}}

The simulate stage writes ``solids/<name>/{position, orientation, velocity, angular_velocity}``
as (F, ·) datasets, ``body_particles`` once, ``mass``/``density``/``shape`` as group attributes,
and stores the whole dict (arrays at full precision) for resume.
"""
from __future__ import annotations

from typing import TYPE_CHECKING, Protocol, runtime_checkable

import numpy as np

if TYPE_CHECKING:  # pragma: no cover
    from .state import FluidState


@runtime_checkable
class StepHook(Protocol):
    """Moving solids coupled to the fluid, called by the SPH solver once per sub-step."""

    def boundary_particles(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(K,3) positions m, (K,3) velocities m/s, (K,) Akinci-2012 volumes psi (m^3) of the
        moving boundary particles the fluid must see this sub-step (e.g. all rigid-body
        particles)."""
        ...

    def apply(self, fluid: "FluidState", boundary_force: np.ndarray, dt: float) -> None:
        """Called once per sub-step after the SPH forces: ``boundary_force`` (K,3) N is the
        pressure+viscous force the fluid exerted on each moving boundary particle (from the same
        pair terms as the fluid's reaction, so momentum balances). The hook applies direct
        forcing to ``fluid.velocity`` in place (method.md §6), integrates its bodies (gravity,
        boundary_force, contact reaction, walls, solid-solid contact) and moves its particles."""
        ...

    def max_speed(self) -> float:
        """Largest speed of any moving boundary particle, m/s (for the CFL step)."""
        ...

    # Optional: ``boundary_normals() -> (K, 3)`` unit wall normals of the particles of
    # :meth:`boundary_particles` (0 where none), read by the solver when the hook has it. The
    # normal part of the wall artificial viscosity then acts against them as against the box
    # walls (the active region's video shell, vidfluid_cli/region/shell.py); solids have none.
    # Optional: ``reaction_count() -> int``, K' <= K: ``apply`` reads the reaction of the first K'
    # particles only, and ``boundary_force`` is (K', 3) (the active region's hook, whose video
    # shell's reaction is dropped); without it the reaction of all K is computed.

    def state(self) -> dict:
        """What SIM.h5 needs per frame (``{"solids": {name: {...}}}``, see module doc)."""
        ...

    def restore(self, state: dict) -> None:
        """Restore what :meth:`state` returned (for ``--resume``)."""
        ...
