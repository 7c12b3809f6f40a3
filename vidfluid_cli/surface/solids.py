"""Triangle meshes of rigid bodies: exact primitives, a mesh file, or the body's particles.

A body's mesh is built once in its body frame (origin at the centre of mass, the frame in which
``solids/<name>/body_particles`` are given) and moved every frame by the body's pose
``x = R(q) x_body + c`` (method.md §6). Meshes are plain arrays (:class:`SolidMesh`); writing
them (PLY) and reading mesh files is :mod:`vidfluid_cli.store`'s.
"""
from __future__ import annotations

import itertools
import logging
from dataclasses import dataclass

import numpy as np

from ..rigid.mass_properties import polyhedron_mass_properties, signed_volume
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


@dataclass(frozen=True)
class SolidMesh:
    """A closed, outward triangle mesh of a solid in its body frame.

    Attributes
    ----------
    vertices : (V, 3) float64
        m.
    faces : (F, 3) int64
        Counter-clockwise seen from outside.
    normals : (V, 3) float64
        Unit vertex normals, outward.
    """

    vertices: np.ndarray
    faces: np.ndarray
    normals: np.ndarray

    @property
    def volume(self) -> float:
        """Enclosed volume, m³ (divergence theorem; 0 for an empty mesh)."""
        return signed_volume(self.vertices, self.faces)


def _solid_mesh(vertices, faces, normals) -> SolidMesh:
    return SolidMesh(np.ascontiguousarray(vertices, dtype=np.float64),
                     np.ascontiguousarray(faces, dtype=np.int64).reshape(-1, 3),
                     np.ascontiguousarray(normals, dtype=np.float64))


#: a unit cube's corners in itertools.product order (x slowest) and its 12 outward triangles
#: (trimesh's box, so the vertex order of the PLY files is what it was)
_BOX_CORNERS = np.array(list(itertools.product((-0.5, 0.5), repeat=3)))
_BOX_FACES = np.array([[1, 3, 0], [4, 1, 0], [0, 3, 2], [2, 4, 0], [1, 7, 3], [5, 1, 4],
                       [5, 7, 1], [3, 7, 2], [6, 4, 2], [2, 7, 6], [6, 5, 4], [7, 5, 6]])


def box_mesh(size: np.ndarray) -> SolidMesh:
    """Box of full extents ``size`` (3,) m, centred on the origin (exact: 8 corners, 12 triangles).

    A corner's normal is the mean of its three faces' normals, ``sign(corner)/√3`` (the
    angle-weighted vertex normal: each face meets the corner at 90° however it is split into
    triangles). Boxes are rendered with face normals (flat); these are for the PLY files.
    """
    size = np.broadcast_to(np.asarray(size, dtype=np.float64), (3,))
    return _solid_mesh(_BOX_CORNERS * size, _BOX_FACES, np.sign(_BOX_CORNERS) / np.sqrt(3.0))


def _icosahedron() -> tuple[np.ndarray, np.ndarray]:
    """Unit icosahedron: (12, 3) vertices on the unit sphere, (20, 3) outward faces."""
    t = (1.0 + np.sqrt(5.0)) / 2.0
    v = np.array([[-1, t, 0], [1, t, 0], [-1, -t, 0], [1, -t, 0], [0, -1, t], [0, 1, t],
                  [0, -1, -t], [0, 1, -t], [t, 0, -1], [t, 0, 1], [-t, 0, -1], [-t, 0, 1]])
    f = np.array([[0, 11, 5], [0, 5, 1], [0, 1, 7], [0, 7, 10], [0, 10, 11], [1, 5, 9],
                  [5, 11, 4], [11, 10, 2], [10, 7, 6], [7, 1, 8], [3, 9, 4], [3, 4, 2],
                  [3, 2, 6], [3, 6, 8], [3, 8, 9], [4, 9, 5], [2, 4, 11], [6, 2, 10],
                  [8, 6, 7], [9, 8, 1]])
    return v / np.linalg.norm(v, axis=1, keepdims=True), f


def _subdivide(v: np.ndarray, f: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Split every triangle into four at its edges' midpoints, one new vertex per edge.

    Shared edges get one midpoint (so the mesh stays watertight); the four children keep their
    parent's winding.
    """
    edges = np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), axis=1)
    unique, inverse = np.unique(edges, axis=0, return_inverse=True)
    mid = len(v) + inverse.reshape(3, len(f)).T      # (F, 3): midpoints of edges ab, bc, ca
    a, b, c = f.T
    ab, bc, ca = mid.T
    children = np.concatenate([np.stack([a, ab, ca], 1), np.stack([ab, b, bc], 1),
                               np.stack([ca, bc, c], 1), np.stack([ab, bc, ca], 1)])
    return np.concatenate([v, 0.5 * (v[unique[:, 0]] + v[unique[:, 1]])]), children


def sphere_mesh(radius: float, *, subdivisions: int = 4) -> SolidMesh:
    """Sphere of ``radius`` m centred on the origin, an icosphere whose volume equals the ball's.

    The icosahedron is subdivided ``subdivisions`` times, the new vertices projected onto the
    unit sphere after each pass (``10·4^n + 2`` vertices, ``20·4^n`` triangles: 2562 and 5120 at
    4). An inscribed icosphere loses volume (-0.3 % at 4 subdivisions); its vertices are scaled
    out so that the mesh's volume equals 4/3 pi r^3 exactly, which is what buoyancy "sees". The
    normals are the sphere's own, ``position / |position|``.
    """
    v, f = _icosahedron()
    for _ in range(int(subdivisions)):
        v, f = _subdivide(v, f)
        v = v / np.linalg.norm(v, axis=1, keepdims=True)
    scale = (4.0 / 3.0 * np.pi / signed_volume(v, f)) ** (1.0 / 3.0) * radius
    return _solid_mesh(v * scale, f, v)


def vertex_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Unit vertex normals: the faces' normals weighted by their angle at the vertex.

    Angle weighting (Thürmer & Wüthrich 1998) does not depend on how a flat face is split into
    triangles, and it is what trimesh computes, so mesh files' PLY normals are what they were.

    Parameters
    ----------
    vertices : (V, 3) float array
        m.
    faces : (F, 3) int array
        Outward triangles.

    Returns
    -------
    (V, 3) float64
        Unit outward normals; zero for a vertex no (non-degenerate) triangle uses.
    """
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    tri = v[f]                                        # (F, 3, 3)
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    length = np.linalg.norm(n, axis=1, keepdims=True)
    n = np.divide(n, length, out=np.zeros_like(n), where=length > 0)
    out = np.zeros_like(v)
    for corner in range(3):
        e1 = tri[:, (corner + 1) % 3] - tri[:, corner]
        e2 = tri[:, (corner + 2) % 3] - tri[:, corner]
        angle = np.arctan2(np.linalg.norm(np.cross(e1, e2), axis=1),
                           np.einsum("ij,ij->i", e1, e2))
        np.add.at(out, f[:, corner], n * angle[:, None])
    length = np.linalg.norm(out, axis=1, keepdims=True)
    return np.divide(out, length, out=np.zeros_like(out), where=length > 0)


def _is_closed(faces: np.ndarray) -> bool:
    """Every edge is shared by exactly two triangles (watertight, as trimesh defines it)."""
    f = np.asarray(faces, dtype=np.int64)
    if len(f) == 0:
        return False
    edges = np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), axis=1)
    _, counts = np.unique(edges, axis=0, return_counts=True)
    return bool(np.all(counts == 2))


def file_mesh(vertices: np.ndarray, faces: np.ndarray) -> SolidMesh:
    """A mesh file's triangles (loaded and scaled by :func:`vidfluid_cli.store.load_mesh`),
    centred on their centre of mass.

    The scene places a mesh body by its centre of mass, so the body frame's origin is the
    mesh's centre of mass (of a closed, outward mesh; the bounding-box centre otherwise).

    Parameters
    ----------
    vertices : (V, 3) float array
        m, in the file's frame.
    faces : (F, 3) int array
        Outward triangles.
    """
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    if len(f) == 0:
        raise ValueError("the mesh file holds no triangles")
    used = v[np.unique(f)]
    centre = 0.5 * (used.min(axis=0) + used.max(axis=0))
    if _is_closed(f):
        try:
            centre = polyhedron_mass_properties(v, f)[1]
        except ValueError:   # closed but inward or flat: no mass to centre on
            pass
    v = v - centre
    return _solid_mesh(v, f, vertex_normals(v, f))


def particles_mesh(offsets: np.ndarray, radius: float, *, cell: float, kernel_radius: float
                   ) -> SolidMesh:
    """Mesh of a body known only by its particles (offsets in the body frame, m).

    The particles sample the body's interior on a lattice of spacing 2R, each standing for a cube
    of side 2R, so the body's surface lies R beyond the outer particles' centres: the field of
    :func:`zhu_bridson_field` with surface radius R places it there.
    """
    phi, grid = zhu_bridson_field(offsets, radius, cell=cell, kernel_radius=kernel_radius)
    verts, faces, normals = marching_cubes(phi, grid)
    return _solid_mesh(verts, faces, normals)
def body_mesh(attrs: dict, body_particles: np.ndarray | None, radius: float, *, cell: float,
              kernel_radius: float, mesh_arrays: tuple[np.ndarray, np.ndarray] | None = None
              ) -> tuple[SolidMesh, str]:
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
    mesh : SolidMesh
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


def posed_vertices(mesh: SolidMesh, position: np.ndarray, orientation: np.ndarray
                   ) -> tuple[np.ndarray, np.ndarray]:
    """Vertices and vertex normals of a body-frame mesh moved to a pose.

    Parameters
    ----------
    mesh : SolidMesh
        In the body frame.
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
    normals = mesh.normals @ rot.T
    return verts.astype(np.float32), normals.astype(np.float32)
