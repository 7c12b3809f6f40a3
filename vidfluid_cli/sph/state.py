"""FluidState: the per-particle arrays of the SPH fluid, able to grow, shrink, reorder and mask.

The solver reorders the arrays by grid cell every sub-step (memory locality), so particle indices
are not stable across sub-steps: code that needs identities (a future region-restricted SPH, the
correction) must keep them in an array of this state (e.g. ``origin``) rather than in indices.
"""
from __future__ import annotations

from dataclasses import dataclass, field, fields

import numpy as np


def _zeros3(n: int) -> np.ndarray:
    return np.zeros((n, 3), dtype=np.float64)


@dataclass
class FluidState:
    """Fluid particles in world metres (method.md §0), SI units.

    Attributes
    ----------
    position : (N, 3) float64, m
    velocity : (N, 3) float64, m/s
    mass : (N,) float64, kg
    density : (N,) float64, kg/m^3 (from the last density pass)
    pressure : (N,) float64, Pa (from the last density pass)
    acceleration : (N, 3) float64, m/s^2 (from the last force pass, gravity included)
    origin : (N,) uint8
        0 simulated/matched, 1 taken from the video, 2 kept splash (contract ``origin``).
    active : (N,) bool
        Integrated when true; an inactive particle still takes part in density and forces of its
        neighbours but does not move (a future band-restricted SPH freezes the far fluid this way).
    """

    position: np.ndarray
    velocity: np.ndarray
    mass: np.ndarray
    density: np.ndarray = field(default=None)  # type: ignore[assignment]
    pressure: np.ndarray = field(default=None)  # type: ignore[assignment]
    acceleration: np.ndarray = field(default=None)  # type: ignore[assignment]
    origin: np.ndarray = field(default=None)  # type: ignore[assignment]
    active: np.ndarray = field(default=None)  # type: ignore[assignment]

    def __post_init__(self) -> None:
        self.position = np.ascontiguousarray(self.position, dtype=np.float64).reshape(-1, 3)
        n = self.position.shape[0]
        self.velocity = np.ascontiguousarray(self.velocity, dtype=np.float64).reshape(n, 3)
        mass = np.asarray(self.mass, dtype=np.float64)
        self.mass = np.ascontiguousarray(np.broadcast_to(mass, (n,)), dtype=np.float64).copy()
        self.density = (np.zeros(n) if self.density is None
                        else np.ascontiguousarray(self.density, dtype=np.float64))
        self.pressure = (np.zeros(n) if self.pressure is None
                         else np.ascontiguousarray(self.pressure, dtype=np.float64))
        self.acceleration = (_zeros3(n) if self.acceleration is None
                             else np.ascontiguousarray(self.acceleration, dtype=np.float64))
        self.origin = (np.zeros(n, dtype=np.uint8) if self.origin is None
                       else np.ascontiguousarray(self.origin, dtype=np.uint8))
        self.active = (np.ones(n, dtype=bool) if self.active is None
                       else np.ascontiguousarray(self.active, dtype=bool))
        for f in fields(self):
            a = getattr(self, f.name)
            if a.shape[0] != n:
                raise ValueError(f"FluidState.{f.name} has {a.shape[0]} rows, position has {n}")

    @property
    def n(self) -> int:
        """Particle count."""
        return int(self.position.shape[0])

    def _map(self, fn) -> None:
        for f in fields(self):
            setattr(self, f.name, np.ascontiguousarray(fn(getattr(self, f.name))))

    def permute(self, order: np.ndarray) -> None:
        """Reorder every array in place of the state: row k becomes old row ``order[k]``."""
        self._map(lambda a: a[order])

    def keep(self, mask: np.ndarray) -> None:
        """Drop the particles where ``mask`` (N,) bool is false."""
        mask = np.asarray(mask, dtype=bool)
        self._map(lambda a: a[mask])

    def append(self, position: np.ndarray, velocity: np.ndarray, mass: float | np.ndarray,
               origin: int | np.ndarray = 0) -> None:
        """Add particles ((M, 3) m, (M, 3) m/s, mass kg scalar or (M,), origin code)."""
        other = FluidState(position, velocity, mass)
        other.origin[:] = origin
        self._map_pair(other)

    def _map_pair(self, other: "FluidState") -> None:
        for f in fields(self):
            setattr(self, f.name, np.ascontiguousarray(
                np.concatenate([getattr(self, f.name), getattr(other, f.name)])))

    def copy(self) -> "FluidState":
        return FluidState(**{f.name: getattr(self, f.name).copy() for f in fields(self)})

    def momentum(self) -> np.ndarray:
        """Total linear momentum (3,), kg m/s."""
        return (self.mass[:, None] * self.velocity).sum(axis=0)
