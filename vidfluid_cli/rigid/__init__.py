"""Rigid bodies two-way coupled to the SPH fluid by direct forcing (method.md §6).

Modules: :mod:`.scene` (the scene YAML), :mod:`.sampling` (particles inside a shape),
:mod:`.body` (mass properties, quaternion motion), :mod:`.kinematic` (fixed and scripted
solids), :mod:`.direct_forcing` (fluid–solid contact impulses), :mod:`.contact` (solid–wall,
solid–solid), :mod:`.hook` (the SPH step hook).
"""
from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from .scene import SolidSpec, parse_scene, read_scene_file

__all__ = ["load_scene", "hook_from_config", "scene_params", "parse_scene", "read_scene_file",
           "SolidSpec"]


def load_scene(scene: Any, *, particle_radius: float, smoothing_length: float,
               domain_min: np.ndarray, domain_max: np.ndarray, rho0: float = 1000.0,
               beta: float = 0.5, kernel: str = "muller2003", base_dir: Path | None = None,
               source: str = "scene", **hook_options):
    """Turn a scene (the contract's "Scene" mapping, or a path to its YAML) into a step hook.

    Parameters
    ----------
    scene : mapping, str or Path
        ``{"solids": [...]}`` (e.g. ``simulate.scene`` of the config), or a scene YAML file.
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
    base_dir : Path, optional
        Folder relative mesh paths are relative to (the scene or config file's folder).
    source : str
        Name of the scene in error messages.
    **hook_options
        Passed to :class:`~vidfluid_cli.rigid.hook.RigidHook` (gravity, friction, restitution,
        open_top).

    Returns
    -------
    RigidHook or None
        None when the scene has no solids.
    """
    if isinstance(scene, (str, Path)):
        source = str(scene)
        scene, base_dir = read_scene_file(scene)
    specs = parse_scene(scene, source=source, base_dir=base_dir)
    if not specs:
        return None
    from .hook import RigidHook
    return RigidHook(specs, particle_radius=particle_radius, smoothing_length=smoothing_length,
                     domain_min=domain_min, domain_max=domain_max, rho0=rho0, beta=beta,
                     kernel=kernel, **hook_options)


def hook_from_config(cfg, *, particle_radius: float, domain_min: np.ndarray,
                     domain_max: np.ndarray, scene_path: str | Path | None = None,
                     rho0: float = 1000.0, **hook_options):
    """The simulate stage's one call: the rigid hook of ``--scene`` or ``simulate.scene``.

    Parameters
    ----------
    cfg : vidfluid_cli.config.Config
        Uses ``simulate.scene`` (relative mesh paths against the config file's folder),
        ``simulate.beta``, ``simulate.kernel`` and ``simulate.smoothing_length`` (in particle
        spacings 2R).
    particle_radius : float
        R, m (VOLUME.h5 ``particle_radius``).
    domain_min, domain_max : (3,) arrays
        VOLUME.h5 ``domain_min`` / ``domain_max``, m.
    scene_path : path, optional
        ``--scene SCENE.yaml``; overrides ``simulate.scene``.

    Returns
    -------
    RigidHook or None
        None when the scene has no solids.
    """
    sim = cfg.simulate
    common = dict(particle_radius=particle_radius,
                  smoothing_length=sim.smoothing_length * 2.0 * particle_radius,
                  domain_min=domain_min, domain_max=domain_max, rho0=rho0, beta=sim.beta,
                  kernel=sim.kernel, **hook_options)
    if scene_path is not None:
        return load_scene(Path(scene_path), **common)
    return load_scene(sim.scene, base_dir=cfg.base_dir, source="config: simulate.scene",
                      **common)


def scene_params(cfg, scene_path: str | Path | None = None) -> list[dict]:
    """The validated solids as plain data, for the simulate stage's ``params`` (skip logic)."""
    if scene_path is not None:
        data, base = read_scene_file(scene_path)
        return [s.as_params() for s in parse_scene(data, source=str(scene_path), base_dir=base)]
    return [s.as_params() for s in parse_scene(cfg.simulate.scene, base_dir=cfg.base_dir,
                                               source="config: simulate.scene")]
