"""Uniform-grid nearest-neighbour search for the correction (ICP and the particle merge).

The target set (the video particles of one frame, or the solid particles) is binned once into a
dense grid of cubic cells stored as compressed cell lists (``start``/``order``, a counting sort);
each query then scans the cells ring by ring (Chebyshev shells around its own cell) and stops as
soon as no unscanned cell can hold a closer point. For the correction's queries, most of which lie
within a particle spacing of the target, that is one or two rings, i.e. 1 to 27 cells: cheaper
than a k-d tree descent, and a kernel that the ICP accumulation can call inline (one pass per
iteration, no intermediate arrays).

All lengths are in the units of the points (world metres in the pipeline).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit, prange

#: Cap on the dense grid's cell count, in cells per target point: the cell grows until it fits.
_MAX_CELLS_PER_POINT = 8


@dataclass(frozen=True)
class UniformGrid:
    """Target points binned into a dense grid of cubic cells.

    Attributes
    ----------
    points : (M, 3) float64
        The target points, same units as ``cell``.
    origin : (3,) float64
        Lower corner of cell (0, 0, 0).
    cell : float
        Cell edge length.
    dims : (3,) int64
        Cells along x, y, z.
    start : (C + 1,) int64
        Cell c holds ``order[start[c]:start[c + 1]]``, cells numbered ``(ix * dims[1] + iy) * dims[2] + iz``.
    order : (M,) int64
        Point indices sorted by cell.
    """

    points: np.ndarray
    origin: np.ndarray
    cell: float
    dims: np.ndarray
    start: np.ndarray
    order: np.ndarray


@njit(cache=True)
def _bin_points(points, origin, inv_cell, dims):
    m = points.shape[0]
    n_cells = dims[0] * dims[1] * dims[2]
    cell_of = np.empty(m, np.int64)
    count = np.zeros(n_cells + 1, np.int64)
    for i in range(m):
        ix = min(max(int((points[i, 0] - origin[0]) * inv_cell), 0), dims[0] - 1)
        iy = min(max(int((points[i, 1] - origin[1]) * inv_cell), 0), dims[1] - 1)
        iz = min(max(int((points[i, 2] - origin[2]) * inv_cell), 0), dims[2] - 1)
        c = (ix * dims[1] + iy) * dims[2] + iz
        cell_of[i] = c
        count[c + 1] += 1
    for c in range(n_cells):
        count[c + 1] += count[c]
    fill = count[:-1].copy()
    order = np.empty(m, np.int64)
    for i in range(m):
        c = cell_of[i]
        order[fill[c]] = i
        fill[c] += 1
    return count, order


def build_grid(points: np.ndarray, cell: float) -> UniformGrid:
    """Bin ``points`` into a dense grid of cells of edge ``cell`` (enlarged if the box is huge).

    Parameters
    ----------
    points : (M, 3) array
        Target points (any float dtype; stored as float64), M >= 1.
    cell : float
        Wanted cell edge, same units as the points; about the spacing of the points or the
        typical query distance is a good choice.
    """
    pts = np.ascontiguousarray(points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3 or pts.shape[0] == 0:
        raise ValueError(f"points must be (M, 3) with M >= 1, got {pts.shape}")
    if not cell > 0:
        raise ValueError(f"cell must be positive, got {cell}")
    lo = pts.min(axis=0)
    extent = pts.max(axis=0) - lo
    cell = float(cell)
    # A stray far point (splash in the target) would make the dense grid enormous: grow the
    # cell until the grid holds at most a few cells per point.
    max_cells = max(_MAX_CELLS_PER_POINT * pts.shape[0], 64)
    while True:
        dims = np.maximum(np.floor(extent / cell).astype(np.int64) + 1, 1)
        if int(np.prod(dims)) <= max_cells:
            break
        cell *= 1.5
    start, order = _bin_points(pts, lo, 1.0 / cell, dims)
    return UniformGrid(pts, lo.astype(np.float64), cell, dims, start, order)


@njit(cache=True, inline="always")
def _scan_cell(x, y, z, points, start, order, c, best_d2, best_j):
    for k in range(start[c], start[c + 1]):
        j = order[k]
        dx = points[j, 0] - x
        dy = points[j, 1] - y
        dz = points[j, 2] - z
        d2 = dx * dx + dy * dy + dz * dz
        if d2 < best_d2:
            best_d2 = d2
            best_j = j
    return best_d2, best_j


@njit(cache=True)
def nearest_one(x, y, z, points, origin, cell, dims, start, order, max_dist):
    """Index and squared distance of the target point nearest to (x, y, z) within ``max_dist``.

    Returns ``(-1, inf)`` when no target point lies within ``max_dist``. Exact (not approximate):
    rings of cells are scanned until the distance from the query to the scanned block's boundary
    exceeds the best distance found.
    """
    fx = (x - origin[0]) / cell
    fy = (y - origin[1]) / cell
    fz = (z - origin[2]) / cell
    cx = int(math.floor(fx))
    cy = int(math.floor(fy))
    cz = int(math.floor(fz))
    # distance from the query to the faces of its own cell, in cells: the scanned block after
    # ring r extends at least r + margin cells from the query in every direction
    margin = min(fx - cx, cx + 1 - fx, fy - cy, cy + 1 - fy, fz - cz, cz + 1 - fz)
    best_d2 = max_dist * max_dist
    best_j = -1
    # the first ring that can touch the grid when the query lies outside it
    gx = max(0, -cx, cx - (dims[0] - 1))
    gy = max(0, -cy, cy - (dims[1] - 1))
    gz = max(0, -cz, cz - (dims[2] - 1))
    r0 = max(gx, gy, gz)
    r_max = int(max_dist / cell) + 2
    for r in range(r0, r_max + 1):
        if (r - 1 + margin) * cell > max_dist:
            break
        x0 = max(cx - r, 0)
        x1 = min(cx + r, dims[0] - 1)
        y0 = max(cy - r, 0)
        y1 = min(cy + r, dims[1] - 1)
        z0 = max(cz - r, 0)
        z1 = min(cz + r, dims[2] - 1)
        for ix in range(x0, x1 + 1):
            edge_x = ix == cx - r or ix == cx + r
            for iy in range(y0, y1 + 1):
                base = (ix * dims[1] + iy) * dims[2]
                if edge_x or iy == cy - r or iy == cy + r:
                    for iz in range(z0, z1 + 1):
                        best_d2, best_j = _scan_cell(x, y, z, points, start, order, base + iz,
                                                     best_d2, best_j)
                else:
                    # interior column of the shell: only its two end cells are on ring r
                    if cz - r >= 0:
                        best_d2, best_j = _scan_cell(x, y, z, points, start, order,
                                                     base + cz - r, best_d2, best_j)
                    if r > 0 and cz + r <= dims[2] - 1:
                        best_d2, best_j = _scan_cell(x, y, z, points, start, order,
                                                     base + cz + r, best_d2, best_j)
        reach = (r + margin) * cell
        if best_j >= 0 and best_d2 <= reach * reach:
            break
        if reach >= max_dist:
            break
    return best_j, best_d2


@njit(cache=True, parallel=True)
def _nearest_many(query, points, origin, cell, dims, start, order, max_dist, out_j, out_d):
    for i in prange(query.shape[0]):
        j, d2 = nearest_one(query[i, 0], query[i, 1], query[i, 2], points, origin, cell, dims,
                            start, order, max_dist)
        out_j[i] = j
        out_d[i] = math.sqrt(d2) if j >= 0 else np.inf


_nearest_serial = njit(cache=True)(_nearest_many.py_func)
_PARALLEL_MIN = 20_000


def nearest(grid: UniformGrid, query: np.ndarray, max_dist: float) -> tuple[np.ndarray, np.ndarray]:
    """Nearest target point of every query point, within ``max_dist``.

    Parameters
    ----------
    grid : UniformGrid
        The binned target points.
    query : (N, 3) array
        Query points, same units as the grid.
    max_dist : float
        Search radius; queries with no target point within it get index -1 and distance inf.

    Returns
    -------
    index : (N,) int64
    distance : (N,) float64
    """
    q = np.ascontiguousarray(query, dtype=np.float64).reshape(-1, 3)
    out_j = np.empty(q.shape[0], np.int64)
    out_d = np.empty(q.shape[0], np.float64)
    if q.shape[0]:
        kernel = _nearest_many if q.shape[0] >= _PARALLEL_MIN else _nearest_serial
        kernel(q, grid.points, grid.origin, grid.cell, grid.dims, grid.start, grid.order,
                      float(max_dist), out_j, out_d)
    return out_j, out_d


@njit(cache=True)
def _column_tops(points, mask, origin, inv_cell, nx, ny):
    top = np.full(nx * ny, -1, np.int64)
    for i in range(points.shape[0]):
        if not mask[i]:
            continue
        ix = min(max(int((points[i, 0] - origin[0]) * inv_cell), 0), nx - 1)
        iy = min(max(int((points[i, 1] - origin[1]) * inv_cell), 0), ny - 1)
        c = ix * ny + iy
        if top[c] < 0 or points[i, 2] > points[top[c], 2]:
            top[c] = i
    return top


def column_tops(points: np.ndarray, cell: float, mask: np.ndarray | None = None) -> np.ndarray:
    """Index of the highest point (largest Z) in every occupied vertical column of width ``cell``.

    This is the free surface of a particle set seen from above (one sample per column), the
    same measure the tracking test uses.

    Parameters
    ----------
    points : (N, 3) array
        World positions, m (Z up).
    cell : float
        Column width in X and Y, m (the particle spacing 2R).
    mask : (N,) bool, optional
        Only these points take part.

    Returns
    -------
    (K,) int64
        Indices into ``points``, sorted by column.
    """
    pts = np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 3)
    sel = np.ones(pts.shape[0], np.bool_) if mask is None else np.asarray(mask, np.bool_)
    if not sel.any():
        return np.empty(0, np.int64)
    lo = pts[sel, :2].min(axis=0)
    hi = pts[sel, :2].max(axis=0)
    nx, ny = (np.floor((hi - lo) / cell).astype(np.int64) + 1).tolist()
    top = _column_tops(pts, sel, np.array([lo[0], lo[1], 0.0]), 1.0 / cell, nx, ny)
    return top[top >= 0]
