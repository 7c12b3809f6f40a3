"""The solids of a simulation as plain data (docs/contract.md "Scene").

:class:`SolidSpec` is what the rigid-body code works from. It is built and validated from the
scene YAML by :func:`vidfluid_cli.config_scene.parse_scene` (config is the only validator of
user input; this package reads no files), or directly by code that knows its values.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np


@dataclass
class SolidSpec:
    """One validated solid of the scene (SI units, world frame)."""

    name: str
    shape: str                              # box | sphere | mesh
    density: float                          # kg/m^3
    center: np.ndarray                      # (3,) m
    velocity: np.ndarray = field(default_factory=lambda: np.zeros(3))           # (3,) m/s
    angular_velocity: np.ndarray = field(default_factory=lambda: np.zeros(3))   # (3,) rad/s
    orientation: np.ndarray = field(default_factory=lambda: np.array([1.0, 0, 0, 0]))  # (4,)
    size: np.ndarray | None = None          # box full extents (3,) m
    radius: float | None = None             # sphere radius m
    file: Path | None = None                # mesh file (resolved)
    file_text: str | None = None            # mesh file as written in the scene
    scale: float = 1.0                      # mesh scale
    mesh_vertices: np.ndarray | None = None  # (V, 3) m, the mesh file's frame, scaled
    mesh_faces: np.ndarray | None = None     # (F, 3) int, outward
    fixed: bool = False                     # a static obstacle (kinematic, zero velocity)
    motion_times: np.ndarray | None = None          # (K,) s, strictly increasing (scripted)
    motion_positions: np.ndarray | None = None      # (K, 3) m, centre of mass at those times
    motion_orientations: np.ndarray | None = None   # (K, 4) unit quaternions (w, x, y, z)

    @property
    def scripted(self) -> bool:
        """The solid follows keyframes (``motion``)."""
        return self.motion_times is not None

    @property
    def kinematic(self) -> bool:
        """Fixed or scripted: nothing the fluid or other solids do moves it."""
        return self.fixed or self.scripted

    def as_params(self) -> dict[str, Any]:
        """Plain data for the stage's ``params`` (so that skip logic sees scene changes)."""
        out: dict[str, Any] = dict(name=self.name, shape=self.shape, density=self.density,
                                   center=self.center.tolist(), velocity=self.velocity.tolist(),
                                   angular_velocity=self.angular_velocity.tolist(),
                                   orientation=self.orientation.tolist())
        if self.shape == "box":
            out["size"] = self.size.tolist()
        elif self.shape == "sphere":
            out["radius"] = self.radius
        else:
            out["file"] = self.file_text
            out["scale"] = self.scale
        if self.fixed:
            out["fixed"] = True
        if self.scripted:
            out["motion_times"] = self.motion_times.tolist()
            out["motion_positions"] = self.motion_positions.tolist()
            if self.motion_orientations is not None:
                out["motion_orientations"] = self.motion_orientations.tolist()
        return out
