"""Rigid bodies two-way coupled to the SPH fluid by direct forcing (method.md §6).

Modules: :mod:`.scene` (the solids as plain data), :mod:`.sampling` (particles inside a shape),
:mod:`.body` (mass properties, quaternion motion), :mod:`.kinematic` (fixed and scripted
solids), :mod:`.direct_forcing` (fluid–solid contact impulses), :mod:`.contact` (solid–wall,
solid–solid), :mod:`.hook` (the SPH step hook).
"""
from __future__ import annotations

from typing import Sequence

import numpy as np

from .scene import SolidSpec

__all__ = ["load_scene", "SolidSpec"]


def load_scene(solids: Sequence[SolidSpec], *, particle_radius: float, smoothing_length: float,
               domain_min: np.ndarray, domain_max: np.ndarray, rho0: float = 1000.0,
               beta: float = 0.5, kernel: str = "muller2003", **hook_options):
    """Turn validated solids into a step hook.

    Parameters
    ----------
    solids : sequence of SolidSpec
        From :func:`vidfluid_cli.config_scene.parse_scene` (or built directly).
    particle_radius : float
        Fluid particle radius R, m.
    smoothing_length : float
        Kernel support h, m.
    domain_min, domain_max : (3,) arrays
        The fluid's domain box, m.
    rho0 : float
        Rest density, kg/m³.
    beta : float
        ``simulate.beta``.
    kernel : str
        ``simulate.kernel``.
    **hook_options
        Passed to :class:`~vidfluid_cli.rigid.hook.RigidHook` (gravity, friction, restitution,
        open_top).

    Returns
    -------
    RigidHook or None
        None when there are no solids.
    """
    if not solids:
        return None
    from .hook import RigidHook
    return RigidHook(list(solids), particle_radius=particle_radius,
                     smoothing_length=smoothing_length, domain_min=domain_min,
                     domain_max=domain_max, rho0=rho0, beta=beta, kernel=kernel, **hook_options)
