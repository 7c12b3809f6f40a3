"""Triangle meshes of rigid bodies: exact primitives, a mesh file, or the body's particles.

A body's mesh is built once in its body frame (origin at the centre of mass, the frame in which
``solids/<name>/body_particles`` are given) and moved every frame by the body's pose
``x = R(q) x_body + c`` (method.md §6).
"""
from __future__ import annotations

import logging

import numpy as np
import trimesh

from .field import zhu_bridson_field
from .marching import marching_cubes

log = logging.getLogger(__name__)


def quaternion_matrix(q: np.ndarray) -> np.ndarray:
    """Rotation matrix of a quaternion.

    Parameters
    ----------
    q : (4,) float array
        (w, x, y, z); normalised here, so a slightly drifted quaternion is fine.

    Returns
    -------
    (3, 3) float64 array
    """
    w, x, y, z = np.asarray(q, dtype=np.float64) / np.linalg.norm(q)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


def box_mesh(size: np.ndarray) -> trimesh.Trimesh:
    """Box of full extents ``size`` (3,) m, centred on the origin (exact: 12 triangles)."""
    return trimesh.creation.box(extents=np.asarray(size, dtype=np.float64))


def sphere_mesh(radius: float, *, subdivisions: int = 4) -> trimesh.Trimesh:
    """Sphere of ``radius`` m centred on the origin, an icosphere whose volume equals the ball's.

    An inscribed icosphere loses volume (-0.3 % at 4 subdivisions); its vertices are scaled out
    so that the mesh's volume equals 4/3 pi r^3 exactly, which is what buoyancy "sees".
    """
    mesh = trimesh.creation.icosphere(subdivisions=subdivisions, radius=1.0)
    scale = (4.0 / 3.0 * np.pi / mesh.volume) ** (1.0 / 3.0) * radius
    mesh.vertices = mesh.vertices * scale
    return mesh


def file_mesh(vertices: np.ndarray, faces: np.ndarray) -> trimesh.Trimesh:
    """A mesh file's triangles (loaded and scaled by :func:`vidfluid_cli.store.load_mesh`),
    centred on their centre of mass.

    The scene places a mesh body by its centre of mass, so the body frame's origin is the
    mesh's centre of mass (of a watertight mesh; the bounding-box centre otherwise).
    """
    mesh = trimesh.Trimesh(np.asarray(vertices, dtype=np.float64), np.asarray(faces),
                           process=False)
    centre = mesh.center_mass if mesh.is_watertight else mesh.bounds.mean(axis=0)
    mesh.apply_translation(-np.asarray(centre))
    return mesh


def particles_mesh(offsets: np.ndarray, radius: float, *, cell: float, kernel_radius: float
                   ) -> trimesh.Trimesh:
    """Mesh of a body known only by its particles (offsets in the body frame, m).

    The particles sample the body's interior on a lattice of spacing 2R, each standing for a cube
    of side 2R, so the body's surface lies R beyond the outer particles' centres: the field of
    :func:`zhu_bridson_field` with surface radius R places it there.
    """
    phi, grid = zhu_bridson_field(offsets, radius, cell=cell, kernel_radius=kernel_radius)
    verts, faces, normals = marching_cubes(phi, grid)
    return trimesh.Trimesh(verts, faces, vertex_normals=normals, process=False)


def body_mesh(attrs: dict, body_particles: np.ndarray | None, radius: float, *, cell: float,
              kernel_radius: float, mesh_arrays: tuple[np.ndarray, np.ndarray] | None = None
              ) -> tuple[trimesh.Trimesh, str]:
    """The body-frame mesh of a solid from its ``solids/<name>`` attributes.

    Parameters
    ----------
    attrs : dict
        Group attributes: ``shape`` (box | sphere | mesh) with ``size`` (box, full extents, m) or
        ``radius`` (sphere, m).
    body_particles : (M, 3) float array or None
        Particle offsets in the body frame, m; meshed when the attributes do not say the shape.
    radius : float
        Particle radius R, m.
    cell, kernel_radius : float
        Grid spacing and kernel support for the particle fallback, m.
    mesh_arrays : (vertices (V, 3) m, faces (F, 3)), optional
        A mesh solid's file, read by the caller (:func:`vidfluid_cli.store.load_mesh`).

    Returns
    -------
    mesh : trimesh.Trimesh
        In the body frame.
    source : str
        How it was made: ``box``, ``sphere``, ``mesh file``, or ``particles``.
    """
    shape = str(attrs.get("shape", ""))
    if shape == "box" and "size" in attrs:
        size = np.broadcast_to(np.asarray(attrs["size"], dtype=np.float64), (3,))
        return box_mesh(size), "box"
    if shape == "sphere" and "radius" in attrs:
        return sphere_mesh(float(np.asarray(attrs["radius"]).reshape(-1)[0])), "sphere"
    if shape == "mesh" and mesh_arrays is not None:
        return file_mesh(*mesh_arrays), "mesh file"
    if body_particles is None or len(body_particles) == 0:
        raise ValueError("the solid has neither a primitive's size nor body particles")
    return particles_mesh(body_particles, radius, cell=cell, kernel_radius=kernel_radius), \
        "particles"


def posed_vertices(mesh: trimesh.Trimesh, position: np.ndarray, orientation: np.ndarray
                   ) -> tuple[np.ndarray, np.ndarray]:
    """Vertices and vertex normals of a body-frame mesh moved to a pose.

    Parameters
    ----------
    position : (3,) float array
        Centre of mass, world m.
    orientation : (4,) float array
        Unit quaternion (w, x, y, z), body to world.

    Returns
    -------
    verts, normals : (V, 3) float32 arrays
        World m, and unit normals.
    """
    rot = quaternion_matrix(orientation)
    verts = mesh.vertices @ rot.T + np.asarray(position, dtype=np.float64)
    normals = np.asarray(mesh.vertex_normals) @ rot.T
    return verts.astype(np.float32), normals.astype(np.float32)
