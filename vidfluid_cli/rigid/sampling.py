"""Particles inside a solid's shape at spacing 2R (method.md §6), in the shape's own frame.

Boxes and spheres are sampled on a lattice in closed form; meshes (loaded and checked watertight
by :func:`vidfluid_cli.store.load_mesh`) on the lattice of their bounding box, keeping the points
inside the mesh. The outer shell of the sampled particles (those within
the kernel support of the outside) is marked: only these can ever meet a fluid particle, so only
they are handed to the fluid solver.
"""
from __future__ import annotations

import numpy as np
from numba import njit, prange
from scipy import ndimage

from .mass_properties import polyhedron_mass_properties


def _centred_axis(extent: float, spacing: float) -> np.ndarray:
    """Cell centres of ``n = round(extent/spacing)`` equal cells covering [-extent/2, extent/2]."""
    n = max(1, int(round(extent / spacing)))
    step = extent / n
    return (np.arange(n) + 0.5) * step - 0.5 * extent


def sample_box(size: np.ndarray, spacing: float) -> np.ndarray:
    """Particles filling a box centred at the origin.

    The lattice spacing per axis is ``size/round(size/spacing)`` (within a few percent of
    ``spacing``), so the particles tile the box exactly: each one is the centre of one cell and the
    outermost lie half a cell inside the faces (that is where a fluid particle of the same size
    touching the face would put its own centre a radius away).

    Parameters
    ----------
    size : (3,) array
        Full extents, m.
    spacing : float
        Target particle spacing 2R, m.

    Returns
    -------
    (K, 3) float64
        Positions relative to the box centre, m.
    """
    axes = [_centred_axis(float(e), spacing) for e in size]
    g = np.meshgrid(*axes, indexing="ij")
    return np.stack([a.ravel() for a in g], axis=1)


def sample_sphere(radius: float, spacing: float) -> np.ndarray:
    """Lattice points (spacing 2R, one at the centre) inside a sphere at the origin, m.

    At least one particle (the centre) is returned, for spheres smaller than the spacing.
    """
    n = int(np.ceil(radius / spacing))
    ax = np.arange(-n, n + 1) * spacing
    g = np.meshgrid(ax, ax, ax, indexing="ij")
    pts = np.stack([a.ravel() for a in g], axis=1)
    # A lattice point stands for its cell: keeping the points inside the sphere makes the union of
    # the cells (what the fluid is kept out of) approximate the sphere, count * spacing^3 ~ volume,
    # as for the box (cell centres inside the faces) and meshes (points inside the surface).
    keep = np.linalg.norm(pts, axis=1) < radius
    if not keep.any():
        return np.zeros((1, 3))
    return pts[keep]


def sample_mesh(vertices: np.ndarray, faces: np.ndarray, spacing: float, *,
                centre: np.ndarray | None = None) -> np.ndarray:
    """Lattice points (spacing 2R) inside a watertight, outward triangle mesh, in its frame.

    The lattice is centred on the bounding box; meshes thinner than the spacing get one point,
    their centre of mass.

    Parameters
    ----------
    vertices : (V, 3) float array
        m (loaded and checked watertight by :func:`vidfluid_cli.store.load_mesh`).
    faces : (F, 3) int array
        Outward triangles.
    spacing : float
        2R, m.
    centre : (3,) array, optional
        The mesh's centre of mass, m, when the caller has it already (the thin-mesh fallback);
        computed by :func:`~.mass_properties.polyhedron_mass_properties` otherwise.

    Returns
    -------
    (K, 3) float64
        m, in the vertices' frame.
    """
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    tri = np.ascontiguousarray(v[f])                # (F, 3, 3); unused vertices do not count
    lo, hi = tri.min(axis=(0, 1)), tri.max(axis=(0, 1))
    axes = [_centred_axis(float(e), spacing) + 0.5 * (lo[i] + hi[i])
            for i, e in enumerate(hi - lo)]
    g = np.meshgrid(*axes, indexing="ij")
    pts = np.stack([a.ravel() for a in g], axis=1)
    inside = winding_number(pts, tri) > 0.5
    if not inside.any():
        if centre is None:
            centre = polyhedron_mass_properties(v, f)[1]
        return np.asarray(centre, dtype=np.float64).reshape(1, 3)
    return pts[inside]


@njit(cache=True, parallel=True)
def winding_number(points, triangles):
    """Generalised winding number of a closed triangle mesh at each point (1 inside, 0 outside).

    The sum of the solid angles the triangles subtend at the point over 4 pi (Van Oosterom &
    Strackee 1983; Jacobson et al. 2013). Exact for watertight meshes and needs no spatial
    index (trimesh's ``contains`` needs the optional rtree package).

    Parameters
    ----------
    points : (P, 3) float64
    triangles : (T, 3, 3) float64
        Vertices of each triangle, consistently (outward) oriented.

    Returns
    -------
    (P,) float64
    """
    n = points.shape[0]
    out = np.empty(n)
    for i in prange(n):
        total = 0.0
        for t in range(triangles.shape[0]):
            ax = triangles[t, 0, 0] - points[i, 0]
            ay = triangles[t, 0, 1] - points[i, 1]
            az = triangles[t, 0, 2] - points[i, 2]
            bx = triangles[t, 1, 0] - points[i, 0]
            by = triangles[t, 1, 1] - points[i, 1]
            bz = triangles[t, 1, 2] - points[i, 2]
            cx = triangles[t, 2, 0] - points[i, 0]
            cy = triangles[t, 2, 1] - points[i, 1]
            cz = triangles[t, 2, 2] - points[i, 2]
            la = np.sqrt(ax * ax + ay * ay + az * az)
            lb = np.sqrt(bx * bx + by * by + bz * bz)
            lc = np.sqrt(cx * cx + cy * cy + cz * cz)
            det = (ax * (by * cz - bz * cy) - ay * (bx * cz - bz * cx)
                   + az * (bx * cy - by * cx))
            den = (la * lb * lc + (ax * bx + ay * by + az * bz) * lc
                   + (bx * cx + by * cy + bz * cz) * la + (cx * ax + cy * ay + cz * az) * lb)
            total += 2.0 * np.arctan2(det, den)
        out[i] = total / (4.0 * np.pi)
    return out


def shell_mask(points: np.ndarray, spacing: float, depth: float) -> np.ndarray:
    """Which particles of a lattice sampling lie within ``depth`` of the outside.

    Parameters
    ----------
    points : (K, 3) array
        Lattice points (spacing roughly ``spacing`` per axis), m.
    spacing : float
        Lattice spacing, m.
    depth : float
        Distance from the outside, m (the fluid kernel's support: deeper particles never have a
        fluid neighbour).

    Returns
    -------
    (K,) bool
    """
    lo = points.min(axis=0)
    # Per-axis step: the box sampler stretches the spacing slightly per axis.
    step = np.empty(3)
    for a in range(3):
        u = np.unique(np.round(points[:, a], 12))
        step[a] = np.min(np.diff(u)) if len(u) > 1 else spacing
    idx = np.rint((points - lo) / step).astype(np.int64)
    k = int(np.ceil(depth / spacing - 1e-9))
    shape = tuple(idx.max(axis=0) + 1 + 2 * (k + 1))
    occ = np.zeros(shape, dtype=bool)
    off = idx + k + 1
    occ[off[:, 0], off[:, 1], off[:, 2]] = True
    inner = ndimage.binary_erosion(occ, structure=np.ones((3, 3, 3), bool), iterations=k)
    return ~inner[off[:, 0], off[:, 1], off[:, 2]]
