"""Marching cubes on a :class:`~vidfluid_cli.surface.field.Grid` field: vidfluid's parallel
numba mesher (default) and scikit-image's Lewiner, selectable.

``marching_cubes_numba``: three parallel passes over the grid's i-planes. (1) classify every cell
(its 8-bit case) and count, per plane, the grid edges that cross the level and the triangles;
(2) after a prefix sum, number the crossing edges plane by plane and place one vertex on each
(linear interpolation; normal = the field's central-difference gradient interpolated along the
edge, pointing out of the water); (3) write each cell's triangles from the case table as the ids
of its edges' vertices. Vertices are shared between cells, so a closed surface is a watertight
mesh. The case table (:mod:`~vidfluid_cli.surface.mc_tables`) is generated from the cube's faces
and resolves an ambiguous face by separating its inside corners, which depends on that face
alone, so neighbouring cells always agree (no cracks). Unlike Lewiner's table it does not resolve
ambiguities inside a cell by the trilinear interpolant: where two inside corners touch only
diagonally it keeps them apart, so its topology can differ from scikit-image's there (thin
necks of water may part one cell earlier); on smooth fields the two meshes are the same.
``benchmarks/bench_mesh.py`` times both on the same grid.

``marching_cubes_skimage``: scikit-image's ``marching_cubes`` (Lewiner et al. 2003), wound
outward, normals flipped to point out of the water. Tried and dropped for it: cropping the grid
to the inside nodes' bounding box (exact, but its time follows the surface cells, not the empty
ones), and scikit-image's ``mask`` (it must cover two cells around every surface cell to give the
same mesh, and then it is no faster).

References
----------
Lorensen, W. E., Cline, H. E. (1987). Marching cubes: a high resolution 3D surface construction
algorithm. SIGGRAPH '87, 163-169.
Lewiner, T., Lopes, H., Vieira, A. W., Tavares, G. (2003). Efficient implementation of marching
cubes' cases with topological guarantees. Journal of Graphics Tools 8(2), 1-15.
"""
from __future__ import annotations

import math

import numba
import numpy as np
from numba import njit, prange
from skimage.measure import marching_cubes as _skimage_marching_cubes

from .field import Grid
from .mc_tables import EDGE_GRID, TRI_COUNTS, TRI_TABLE


def marching_cubes(phi: np.ndarray, grid: Grid, *, level: float = 0.0, method: str = "numba"
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Triangle mesh of the level set ``phi = level``, in world coordinates.

    ``method`` picks the mesher from :data:`MESHERS`: ``numba`` (vidfluid's parallel marching
    cubes, the default) or ``skimage`` (scikit-image's Lewiner). Both return the same layout.

    Parameters
    ----------
    phi : (nx, ny, nz) float array
        Field on ``grid``, negative inside, m.
    grid : Grid
        Origin (m) and node spacing (m) of ``phi``.
    level : float
        Iso-value, m.

    Returns
    -------
    verts : (V, 3) float32 array
        Vertex positions, world m.
    faces : (F, 3) int32 array
        Vertex indices, counter-clockwise seen from outside (normals point out of the fluid).
    normals : (V, 3) float32 array
        Unit outward vertex normals (the field's gradient direction).

    Notes
    -----
    The surface is closed whenever ``phi > level`` on the grid's boundary (the field of
    :func:`~vidfluid_cli.surface.field.zhu_bridson_field` is, with its default margin).
    """
    # the name was validated where the user gave it (config ``mesh.mesher``)
    return MESHERS[method](phi, grid, level=level)


def marching_cubes_skimage(phi: np.ndarray, grid: Grid, *, level: float = 0.0
                           ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """scikit-image's Lewiner marching cubes, in the layout of :func:`marching_cubes`."""
    if phi.ndim != 3 or min(phi.shape) < 2:
        raise ValueError(f"phi must be a 3-D array with at least 2 nodes per axis, got {phi.shape}")
    phi = np.ascontiguousarray(phi, dtype=np.float32)
    try:
        verts, faces, normals, _ = _skimage_marching_cubes(
            phi, level=level, spacing=(grid.cell,) * 3, gradient_direction="descent",
            method="lewiner")
    except ValueError:  # the level is outside the field's range: all air or all water
        return (np.zeros((0, 3), np.float32), np.zeros((0, 3), np.int32),
                np.zeros((0, 3), np.float32))
    offset = np.asarray(grid.origin)
    verts = verts.astype(np.float32, copy=False)
    verts += offset.astype(np.float32)  # in place: the arrays are large, copies cost time
    # "descent" winds the faces outward for a field that is low inside; scikit-image's normals
    # point down the gradient whatever the option, i.e. inward for our field: flip them
    normals = normals.astype(np.float32, copy=False)
    np.negative(normals, out=normals)
    return verts, faces.astype(np.int32, copy=False), normals


# --------------------------------------------------------------------------- own mesher
@njit(cache=True, parallel=True)
def _classify(phi, level, tri_counts, cases, edge_counts, tri_counts_out):
    """One pass: per i-plane the crossing grid edges it owns (x-edges from i, y- and z-edges
    in i) and the triangles of its cells, and every cell's case (bit c: corner c inside)."""
    nx, ny, nz = phi.shape
    for i in prange(nx):
        ce = 0
        ct = 0
        for j in range(ny):
            for k in range(nz):
                a = phi[i, j, k] < level
                if i + 1 < nx and (phi[i + 1, j, k] < level) != a:
                    ce += 1
                if j + 1 < ny and (phi[i, j + 1, k] < level) != a:
                    ce += 1
                if k + 1 < nz and (phi[i, j, k + 1] < level) != a:
                    ce += 1
                if i + 1 < nx and j + 1 < ny and k + 1 < nz:
                    c = _case(phi, level, i, j, k)
                    cases[i, j, k] = c
                    ct += tri_counts[c]
        edge_counts[i] = ce
        tri_counts_out[i] = ct


@njit(cache=True)
def _grad(phi, i, j, k, axis):
    n = phi.shape[axis]
    idx = (i, j, k)[axis]
    lo = max(idx - 1, 0)
    hi = min(idx + 1, n - 1)
    if axis == 0:
        return (phi[hi, j, k] - phi[lo, j, k]) / (hi - lo)
    if axis == 1:
        return (phi[i, hi, k] - phi[i, lo, k]) / (hi - lo)
    return (phi[i, j, hi] - phi[i, j, lo]) / (hi - lo)


@njit(cache=True)
def _edge_vertex(phi, level, i, j, k, i1, j1, k1, v, origin, cell, verts, normals):
    """Place vertex ``v`` where the field crosses ``level`` on the grid edge (i,j,k)-(i1,j1,k1)."""
    p0 = phi[i, j, k]
    p1 = phi[i1, j1, k1]
    t = (level - p0) / (p1 - p0)
    verts[v, 0] = origin[0] + cell * (i + t * (i1 - i))
    verts[v, 1] = origin[1] + cell * (j + t * (j1 - j))
    verts[v, 2] = origin[2] + cell * (k + t * (k1 - k))
    gx = (1 - t) * _grad(phi, i, j, k, 0) + t * _grad(phi, i1, j1, k1, 0)
    gy = (1 - t) * _grad(phi, i, j, k, 1) + t * _grad(phi, i1, j1, k1, 1)
    gz = (1 - t) * _grad(phi, i, j, k, 2) + t * _grad(phi, i1, j1, k1, 2)
    gn = math.sqrt(gx * gx + gy * gy + gz * gz) + 1e-30
    normals[v, 0] = gx / gn
    normals[v, 1] = gy / gn
    normals[v, 2] = gz / gn


@njit(cache=True, parallel=True)
def _place_vertices(phi, level, start, origin, cell, edge_id, verts, normals):
    """Number the crossing edges plane by plane and place a vertex on each (linear in phi)."""
    nx, ny, nz = phi.shape
    for i in prange(nx):
        v = start[i]
        for j in range(ny):
            for k in range(nz):
                a = phi[i, j, k] < level
                if i + 1 < nx and (phi[i + 1, j, k] < level) != a:
                    edge_id[0, i, j, k] = v
                    _edge_vertex(phi, level, i, j, k, i + 1, j, k, v, origin, cell, verts,
                                 normals)
                    v += 1
                if j + 1 < ny and (phi[i, j + 1, k] < level) != a:
                    edge_id[1, i, j, k] = v
                    _edge_vertex(phi, level, i, j, k, i, j + 1, k, v, origin, cell, verts,
                                 normals)
                    v += 1
                if k + 1 < nz and (phi[i, j, k + 1] < level) != a:
                    edge_id[2, i, j, k] = v
                    _edge_vertex(phi, level, i, j, k, i, j, k + 1, v, origin, cell, verts,
                                 normals)
                    v += 1


@njit(cache=True, inline="always")
def _case(phi, level, i, j, k):
    c = 0
    if phi[i, j, k] < level:
        c |= 1
    if phi[i + 1, j, k] < level:
        c |= 2
    if phi[i + 1, j + 1, k] < level:
        c |= 4
    if phi[i, j + 1, k] < level:
        c |= 8
    if phi[i, j, k + 1] < level:
        c |= 16
    if phi[i + 1, j, k + 1] < level:
        c |= 32
    if phi[i + 1, j + 1, k + 1] < level:
        c |= 64
    if phi[i, j + 1, k + 1] < level:
        c |= 128
    return c


@njit(cache=True, parallel=True)
def _emit_triangles(cases, start, tri_counts, tri_table, edge_grid, edge_id, faces):
    """Write the triangles of every cell, plane by plane from ``start``, as vertex ids."""
    mx, my, mz = cases.shape
    for i in prange(mx):
        f = start[i]
        for j in range(my):
            for k in range(mz):
                case = cases[i, j, k]
                if tri_counts[case] == 0:
                    continue
                for t in range(tri_counts[case]):
                    for c in range(3):
                        e = tri_table[case, t, c]
                        faces[f, c] = edge_id[edge_grid[e, 0], i + edge_grid[e, 1],
                                              j + edge_grid[e, 2], k + edge_grid[e, 3]]
                    f += 1


#: grids smaller than this run the mesher on one thread: a small grid takes tens of ms, and on
#: a shared machine a parallel region waits for descheduled threads (benchmarks/bench_mesh.py
#: measured 73 ms on two threads against 29 ms on one, scikit-image 52 ms, for 0.5 M nodes)
SERIAL_BELOW_NODES = 2_000_000


def marching_cubes_numba(phi: np.ndarray, grid: Grid, *, level: float = 0.0
                         ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Parallel marching cubes (numba), same interface and conventions as :func:`marching_cubes`.

    Cases from :mod:`~vidfluid_cli.surface.mc_tables` (generated; ambiguous faces separate the
    inside corners, which keeps neighbouring cells consistent: watertight). Vertices on grid
    edges are shared, numbered plane by plane after a parallel count and a prefix sum; normals
    are the field's central-difference gradient interpolated along the edge.
    """
    phi = np.ascontiguousarray(phi, dtype=np.float32)
    if phi.ndim != 3 or min(phi.shape) < 2:
        raise ValueError(f"phi must be a 3-D array with at least 2 nodes per axis, got {phi.shape}")
    threads = numba.get_num_threads()
    if phi.size < SERIAL_BELOW_NODES:
        numba.set_num_threads(1)
    try:
        return _marching_cubes_numba(phi, grid, level)
    finally:
        numba.set_num_threads(threads)


def _marching_cubes_numba(phi, grid, level):
    nx, ny, nz = phi.shape
    lvl = np.float32(level)
    cases = np.empty((nx - 1, ny - 1, nz - 1), np.uint8)
    edge_counts = np.zeros(nx, np.int64)
    tri_counts = np.zeros(nx, np.int64)
    _classify(phi, lvl, TRI_COUNTS, cases, edge_counts, tri_counts)
    vstart = np.concatenate([[0], np.cumsum(edge_counts)])
    fstart = np.concatenate([[0], np.cumsum(tri_counts)])
    verts = np.empty((int(vstart[-1]), 3), np.float32)
    normals = np.empty((int(vstart[-1]), 3), np.float32)
    edge_id = np.empty((3,) + phi.shape, np.int32)
    _place_vertices(phi, lvl, vstart, np.asarray(grid.origin, np.float64), float(grid.cell),
                    edge_id, verts, normals)
    faces = np.empty((int(fstart[-1]), 3), np.int32)
    _emit_triangles(cases, fstart, TRI_COUNTS, TRI_TABLE, EDGE_GRID, edge_id, faces)
    return verts, faces, normals


#: mesher name -> function (config ``mesh.mesher``)
MESHERS = {"numba": marching_cubes_numba, "skimage": marching_cubes_skimage}
