"""Placing the scene's solids in the fluid before the first step (docs/rigid.md "Placement").

Whatever a scene says, the simulation must start from a state the solver can take:

* :func:`check_walls`: a solid must lie inside the video's footprint (the lateral extent of the
  domain) and above the bed; one that crosses a side wall or the bed is refused, naming the solid
  and the wall (the box's top is not checked: :func:`grown_top` raises it instead).
* :func:`check_pairs`: two solids that overlap (a particle of one inside the other's shape) are
  refused, naming both. Overlaps shallower than the particles' inset from the faces (0.75R to
  R; what setting one solid down on another gives) pass, and the contact solver separates them
  in the first sub-step.
* :func:`grown_top`: the box grows upward to hold every solid's start position, plus the rise of
  its upward initial velocity, plus a margin.
* :func:`displaced_fluid`: fluid particles closer than the contact distance 2R to a solid's
  particles, or inside its shape, are removed. Left in place, they sit
  inside the solid's boundary particles: the density there reaches twice rho0 and the solver
  stops at t = 0 (measured: the 6 cm cube of density 500 started 40 % immersed).
* :func:`fastest_speed`: the fastest speed a solid can reach, for the sound speed.

Plain functions on arrays and bodies: no config, no files. Errors are
:class:`PlacementError` (a ValueError; the stage reports it as a config error, exit 2) naming the scene source, the solid and the
wall or other solid.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
from scipy.spatial import cKDTree

from ..sph.constants import G, RHO0
from .body import RigidBody, quat_to_matrix

if TYPE_CHECKING:  # annotations only
    from .scene import SolidSpec

_AXES = "xyz"


class PlacementError(ValueError):
    """A scene whose solids cannot start: outside the footprint, across a wall, into each other.

    The message names the scene source, the solid(s) and the overlap; the simulate stage turns
    it into a one-line exit-2 error."""


def shape_extent(spec: SolidSpec, body: RigidBody, particle_radius: float
                 ) -> tuple[np.ndarray, np.ndarray]:
    """Axis-aligned extent (lo (3,), hi (3,), m) of a solid at its start pose.

    Exact for boxes (the rotated corners) and spheres; a mesh's is its particles' extent grown
    by R (the particles stand for lattice cells of size 2R).
    """
    c = np.asarray(body.position, dtype=np.float64)
    if spec.shape == "sphere":
        return c - spec.radius, c + spec.radius
    if spec.shape == "box":
        r = quat_to_matrix(body.orientation)
        half = np.abs(r) @ (0.5 * np.asarray(spec.size, dtype=np.float64))
        return c - half, c + half
    p = body.particle_positions()
    return p.min(axis=0) - particle_radius, p.max(axis=0) + particle_radius


def _label(source: str, index: int, name: str) -> str:
    return f"{source}: solids[{index}] ({name})"


def check_walls(specs: list[SolidSpec], bodies: list[RigidBody], *, particle_radius: float,
                domain_min: np.ndarray, domain_max: np.ndarray, source: str = "scene") -> None:
    """Refuse a solid outside the footprint or crossing a side wall or the bed.

    Parameters
    ----------
    specs, bodies : lists of the same length
        The scene's solids and their bodies at the start pose.
    particle_radius : float
        R, m.
    domain_min, domain_max : (3,) arrays
        The volume's box, m; its x, y extent is the video's footprint, domain_min[2] the bed.
    source : str
        The scene's name in messages.

    Raises
    ------
    PlacementError
        Naming the solid and the wall, with the distance it crosses it by.
    """
    lo_box = np.asarray(domain_min, dtype=np.float64)
    hi_box = np.asarray(domain_max, dtype=np.float64)
    tol = 1e-6 * particle_radius  # a face set exactly on a wall is no overlap
    for i, (spec, body) in enumerate(zip(specs, bodies)):
        lo, hi = shape_extent(spec, body, particle_radius)
        who = _label(source, i, spec.name)
        for a in range(2):
            if hi[a] <= lo_box[a] or lo[a] >= hi_box[a]:
                raise PlacementError(
                    f"{who}.center = {spec.center.tolist()} lies outside the video's footprint "
                    f"({_AXES[a]} {lo_box[a]:.4g}..{hi_box[a]:.4g} m, the domain's lateral "
                    f"extent): move it over the water")
        for a in range(3):
            if lo[a] < lo_box[a] - tol:
                wall = "the bed" if a == 2 else f"the {_AXES[a]}_min wall"
                raise PlacementError(
                    f"{who} overlaps {wall} ({_AXES[a]} = {lo_box[a]:.4g} m) by "
                    f"{lo_box[a] - lo[a]:.4g} m: move it inside the domain")
            if a < 2 and hi[a] > hi_box[a] + tol:
                raise PlacementError(
                    f"{who} overlaps the {_AXES[a]}_max wall ({_AXES[a]} = {hi_box[a]:.4g} m) "
                    f"by {hi[a] - hi_box[a]:.4g} m: move it inside the domain")


def inside_shape(spec: SolidSpec, body: RigidBody, points: np.ndarray, *,
                 particle_radius: float) -> np.ndarray:
    """Which ``points`` (P, 3, world m) lie inside a solid at its pose: (P,) bool.

    Exact for boxes and spheres; for a mesh, inside the union of its particles' cells (cubes of
    side 2R about each particle, in the body frame).
    """
    local = (np.asarray(points, dtype=np.float64) - body.position) @ body.rotation
    if spec.shape == "sphere":
        return np.einsum("ij,ij->i", local, local) < spec.radius ** 2
    if spec.shape == "box":
        return np.all(np.abs(local) < 0.5 * np.asarray(spec.size), axis=1)
    d, _ = cKDTree(body.offsets).query(local, p=np.inf, distance_upper_bound=particle_radius)
    return np.isfinite(d)


def check_pairs(specs: list[SolidSpec], bodies: list[RigidBody], *, particle_radius: float,
                source: str = "scene") -> None:
    """Refuse two solids that overlap: a particle of one inside the other's shape.

    A solid's outer particles lie 0.75R to R inside its faces, so solids that touch (set down on
    each other) pass and overlaps shallower than that are left to the contact solver, which
    pushes them apart in the first sub-step.

    Raises
    ------
    PlacementError
        Naming both solids.
    """
    pts = [b.particle_positions() for b in bodies]
    for i in range(len(bodies)):
        for j in range(i + 1, len(bodies)):
            a = inside_shape(specs[j], bodies[j], pts[i], particle_radius=particle_radius)
            b = inside_shape(specs[i], bodies[i], pts[j], particle_radius=particle_radius)
            if a.any() or b.any():
                raise PlacementError(
                    f"{_label(source, i, specs[i].name)} and solids[{j}] ({specs[j].name}) "
                    f"overlap ({int(a.sum()) + int(b.sum())} of their particles lie inside the "
                    f"other solid): move them apart")


def grown_top(specs: list[SolidSpec], bodies: list[RigidBody], *, particle_radius: float,
              smoothing_length: float, domain_max: np.ndarray, gravity: float = G) -> float:
    """The box's top (m) that holds every solid for the whole run.

    ``max(domain_max[2], top + v_up^2 / (2 g) + h + 2 (2R))`` over the solids: the top of the
    shape at its start, the rise of its upward initial velocity, and a margin of the kernel
    support plus two spacings, so that neither the solid's contact with the top wall nor the
    fluid's boundary layer there acts on it at the start.
    """
    top = float(domain_max[2])
    margin = float(smoothing_length) + 4.0 * particle_radius
    for spec, body in zip(specs, bodies):
        _, hi = shape_extent(spec, body, particle_radius)
        vz = max(float(body.velocity[2]), 0.0)
        top = max(top, float(hi[2]) + vz * vz / (2.0 * gravity) + margin)
    return top


def displaced_fluid(fluid_position: np.ndarray, bodies: list[RigidBody], *,
                    particle_radius: float, specs: list[SolidSpec] | None = None
                    ) -> tuple[np.ndarray, np.ndarray]:
    """Which fluid particles the solids displace: those closer than 2R to a solid particle or
    inside its shape.

    Parameters
    ----------
    fluid_position : (N, 3) array
        Fluid particles, m.
    bodies : list of RigidBody
        The solids at the start pose (all their particles, not only the shell the fluid sees).
    particle_radius : float
        R, m.
    specs : list of SolidSpec, optional
        The solids' shapes, for the inside test (:func:`inside_shape`); without them only the
        distance counts.

    Returns
    -------
    keep : (N,) bool
        The fluid particles that stay.
    removed : (S,) int64
        Particles removed per solid (a particle near two solids counts for the first).
    """
    n = len(fluid_position)
    keep = np.ones(n, dtype=bool)
    removed = np.zeros(len(bodies), dtype=np.int64)
    if n == 0:
        return keep, removed
    fluid = cKDTree(np.asarray(fluid_position, dtype=np.float64))
    # strictly closer than 2R: a fluid particle touching the solid's outer layer (the lattices
    # aligned, 2R apart) is the normal contact and stays
    reach = 2.0 * particle_radius * (1.0 - 1e-9)
    for k, body in enumerate(bodies):
        hits = fluid.query_ball_point(body.particle_positions(), reach)
        idx = np.unique(np.fromiter((j for row in hits for j in row), dtype=np.int64))
        if specs is not None:
            # the sampling's cells cover the shape only to within its inset; the shape is exact
            inside = np.flatnonzero(inside_shape(specs[k], body, fluid_position,
                                                 particle_radius=particle_radius))
            idx = np.union1d(idx, inside)
        idx = idx[keep[idx]] if len(idx) else idx
        keep[idx] = False
        removed[k] = len(idx)
    return keep, removed


def fastest_speed(bodies: list[RigidBody], densities, *, bed_z: float, surface_z: float,
                  particle_radius: float, gravity: float = G, rho0: float = RHO0) -> float:
    """Fastest speed (m/s) a solid is expected to reach.

    An energy bound without drag: ``v^2 = |v0|^2 + 2 g dz_air + 2 g' dz_water``, where
    ``dz_air`` is the fall of its centre to the water surface (the impact speed
    sqrt(2 g dz) of a body dropped dz above the water), ``dz_water`` the rest of the way to the
    bed and ``g' = g (1 - rho0 / rho)`` the buoyancy-reduced gravity under water (0 for bodies
    that float), plus the rim speed of its spin. A scripted solid's fastest keyframe segment
    (linear and rim speed) is its bound; a fixed one does not move.

    Parameters
    ----------
    bodies : list of RigidBody
    densities : sequence of float
        Each body's density, kg/m^3.
    bed_z, surface_z : float
        Height of the bed and of the water surface (top fluid particle + R), m.
    particle_radius : float
        R, m.
    gravity, rho0 : float
        m/s^2, kg/m^3.
    """
    top = 0.0
    for b, density in zip(bodies, densities):
        reach = float(np.sqrt((b.offsets ** 2).sum(axis=1).max())) + particle_radius
        frames = getattr(b, "keyframes", None)
        if frames is not None:
            lin = np.linalg.norm(frames.seg_v, axis=1).max(initial=0.0)
            rot = np.linalg.norm(frames.seg_w, axis=1).max(initial=0.0)
            top = max(top, float(lin + rot * reach))
            continue
        if getattr(b, "kinematic", False):
            continue
        z = float(b.position[2])
        air = max(z - float(surface_z), 0.0)
        water = max(min(z, float(surface_z)) - float(bed_z), 0.0)
        g_water = gravity * max(1.0 - rho0 / float(density), 0.0)
        v2 = float(b.velocity @ b.velocity) + 2.0 * gravity * air + 2.0 * g_water * water
        top = max(top, math.sqrt(v2) + float(np.linalg.norm(b.angular_velocity)) * reach)
    return top


@dataclass
class Placement:
    """What :func:`place_solids` decided (SI units)."""

    keep: np.ndarray                 # (N,) bool, fluid particles that stay
    removed_count: np.ndarray        # (S,) int64 per solid
    removed_volume: np.ndarray       # (S,) m^3 per solid: count x (2R)^3, one lattice cell each
    domain_min: np.ndarray           # (3,) m
    domain_max: np.ndarray           # (3,) m, top grown to hold the solids
    max_speed: float                 # m/s, fastest solid (fastest_speed)
    names: list = field(default_factory=list)

    def attrs(self, k: int) -> dict:
        """``solids/<name>`` attributes of solid ``k`` for SIM.h5."""
        return {"fluid_removed_count": np.int64(self.removed_count[k]),
                "fluid_removed_volume_m3": float(self.removed_volume[k])}


def place_solids(specs: list[SolidSpec], bodies: list[RigidBody], fluid_position: np.ndarray,
                 *, particle_radius: float, smoothing_length: float, domain_min, domain_max,
                 gravity: float = G, source: str = "scene") -> Placement:
    """Check the solids' start positions, grow the box, and pick the fluid they displace.

    Parameters
    ----------
    specs, bodies : lists of the same length
        The scene's solids and their bodies at the start pose.
    fluid_position : (N, 3) array
        The fluid of the first frame, m.
    particle_radius, smoothing_length : float
        R and the kernel support h, m.
    domain_min, domain_max : (3,) arrays
        The volume's box, m.
    gravity : float
        |g|, m/s².
    source : str
        The scene's name in messages.

    Returns
    -------
    Placement

    Raises
    ------
    PlacementError
        A solid outside the footprint, crossing a side wall or the bed, or two solids that
        overlap.
    """
    lo = np.asarray(domain_min, dtype=np.float64).copy()
    hi = np.asarray(domain_max, dtype=np.float64).copy()
    check_walls(specs, bodies, particle_radius=particle_radius, domain_min=lo, domain_max=hi,
                source=source)
    check_pairs(specs, bodies, particle_radius=particle_radius, source=source)
    hi[2] = grown_top(specs, bodies, particle_radius=particle_radius,
                      smoothing_length=smoothing_length, domain_max=hi, gravity=gravity)
    keep, removed = displaced_fluid(fluid_position, bodies, particle_radius=particle_radius,
                                    specs=specs)
    fluid_z = np.asarray(fluid_position, dtype=np.float64).reshape(-1, 3)[:, 2]
    surface_z = float(fluid_z.max()) + particle_radius if fluid_z.size else float(lo[2])
    return Placement(keep=keep, removed_count=removed,
                     removed_volume=removed * (2.0 * particle_radius) ** 3,
                     domain_min=lo, domain_max=hi,
                     max_speed=fastest_speed(bodies, [sp.density for sp in specs], bed_z=lo[2],
                                             surface_z=surface_z,
                                             particle_radius=particle_radius, gravity=gravity),
                     names=[s.name for s in specs])
