"""A uniform grid over a point set (counting sort), for the contact searches of rigid/.

The solid particles are few compared with the fluid, so the grid is built over them only, over
their bounding box: a fluid particle outside the box (grown by one cell) is rejected at once.
"""
from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def build_grid(points, cell):
    """Sort ``points`` (K, 3) into cells of size ``cell`` (m) over their bounding box.

    Returns
    -------
    lo : (3,) float64
        Corner of cell (0, 0, 0), m.
    dims : (3,) int64
        Cells per axis.
    start : (C + 1,) int64
        Points of cell c are ``order[start[c]:start[c + 1]]``; c = (i*dims[1] + j)*dims[2] + k.
    order : (K,) int64
        Point indices sorted by cell.
    """
    n = points.shape[0]
    lo = np.empty(3)
    hi = np.empty(3)
    for a in range(3):
        lo[a] = np.inf
        hi[a] = -np.inf
    for i in range(n):
        for a in range(3):
            v = points[i, a]
            if v < lo[a]:
                lo[a] = v
            if v > hi[a]:
                hi[a] = v
    dims = np.empty(3, np.int64)
    for a in range(3):
        if n == 0:
            lo[a] = 0.0
            hi[a] = 0.0
        dims[a] = int((hi[a] - lo[a]) / cell) + 1
    ncell = dims[0] * dims[1] * dims[2]
    cell_of = np.empty(n, np.int64)
    count = np.zeros(ncell + 1, np.int64)
    for i in range(n):
        ci = min(int((points[i, 0] - lo[0]) / cell), dims[0] - 1)
        cj = min(int((points[i, 1] - lo[1]) / cell), dims[1] - 1)
        ck = min(int((points[i, 2] - lo[2]) / cell), dims[2] - 1)
        c = (ci * dims[1] + cj) * dims[2] + ck
        cell_of[i] = c
        count[c + 1] += 1
    for c in range(ncell):
        count[c + 1] += count[c]
    start = count.copy()
    fill = count[:-1].copy()
    order = np.empty(n, np.int64)
    for i in range(n):
        c = cell_of[i]
        order[fill[c]] = i
        fill[c] += 1
    return lo, dims, start, order
