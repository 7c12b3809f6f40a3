"""Uniform-grid neighbour search: cells of size >= h over a fixed box, counting sort by cell.

Cells are numbered x-fastest, so the three cells (cx-1..cx+1, cy, cz) of one row hold one
contiguous run of sorted particles: a 27-cell search is 9 contiguous ranges, which is what makes
cell-sorted particle arrays cache-friendly (the pair loops in :mod:`.wcsph` walk these ranges).

The grid covers a fixed box (the domain plus its boundary layers), so it needs no hashing;
positions outside are clamped into the border cells (the solver keeps particles inside the box).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit, prange


@dataclass(frozen=True)
class Grid:
    """A uniform grid: ``origin`` (3,) m, ``cell`` size m (>= h), ``dims`` (3,) cell counts."""

    origin: np.ndarray
    cell: float
    dims: np.ndarray

    @classmethod
    def covering(cls, lo: np.ndarray, hi: np.ndarray, cell: float) -> "Grid":
        """The grid whose cells of size ``cell`` cover the box [lo, hi] (m)."""
        lo = np.asarray(lo, dtype=np.float64)
        hi = np.asarray(hi, dtype=np.float64)
        dims = np.maximum(np.ceil((hi - lo) / cell).astype(np.int64), 1)
        return cls(origin=lo.copy(), cell=float(cell), dims=dims)

    @property
    def n_cells(self) -> int:
        return int(np.prod(self.dims))


@njit(cache=True)
def _cell_ids(pos, origin, inv_cell, dims, out):
    n = pos.shape[0]
    nx, ny, nz = dims[0], dims[1], dims[2]
    for i in range(n):
        cx = int(math.floor((pos[i, 0] - origin[0]) * inv_cell))
        cy = int(math.floor((pos[i, 1] - origin[1]) * inv_cell))
        cz = int(math.floor((pos[i, 2] - origin[2]) * inv_cell))
        cx = min(max(cx, 0), nx - 1)
        cy = min(max(cy, 0), ny - 1)
        cz = min(max(cz, 0), nz - 1)
        out[i] = cx + nx * (cy + ny * cz)


@njit(cache=True)
def _counting_sort(cell_id, n_cells, order, cell_start):
    # Stable: particles of one cell keep their relative order, so a run is deterministic.
    cell_start[:] = 0
    for i in range(cell_id.shape[0]):
        cell_start[cell_id[i] + 1] += 1
    for c in range(n_cells):
        cell_start[c + 1] += cell_start[c]
    fill = cell_start[:-1].copy()
    for i in range(cell_id.shape[0]):
        c = cell_id[i]
        order[fill[c]] = i
        fill[c] += 1


def sort_by_cell(pos: np.ndarray, grid: Grid) -> tuple[np.ndarray, np.ndarray]:
    """Counting sort of particles by grid cell.

    Parameters
    ----------
    pos : (N, 3) float64 array
        Positions, m.
    grid : Grid

    Returns
    -------
    order : (N,) int64 array
        Permutation: ``pos[order]`` is sorted by cell.
    cell_start : (n_cells + 1,) int64 array
        Sorted particles of cell c are ``cell_start[c]:cell_start[c+1]``.
    """
    n = pos.shape[0]
    cell_id = np.empty(n, dtype=np.int64)
    _cell_ids(pos, grid.origin, 1.0 / grid.cell, grid.dims, cell_id)
    order = np.empty(n, dtype=np.int64)
    cell_start = np.empty(grid.n_cells + 1, dtype=np.int64)
    _counting_sort(cell_id, grid.n_cells, order, cell_start)
    return order, cell_start


@njit(cache=True, inline="always")
def cell_of(x, y, z, origin, inv_cell, dims):
    """Integer cell coordinates of a point, clamped into the grid."""
    cx = int(math.floor((x - origin[0]) * inv_cell))
    cy = int(math.floor((y - origin[1]) * inv_cell))
    cz = int(math.floor((z - origin[2]) * inv_cell))
    cx = min(max(cx, 0), dims[0] - 1)
    cy = min(max(cy, 0), dims[1] - 1)
    cz = min(max(cz, 0), dims[2] - 1)
    return cx, cy, cz


@njit(cache=True, inline="always")
def row_run(cell_start, cx, cy, cz, dims, r):
    """Index range [lo, hi) of the sorted points in the r-th row of cells around (cx, cy, cz).

    The 27 cells around a cell are 9 rows (r = 0..8: y offset r % 3 - 1, z offset r // 3 - 1),
    each spanning x from cx - 1 to cx + 1 clamped to the grid, and a row is one contiguous run
    of the cell-sorted points (cells are numbered x-fastest). (0, 0) when the row lies outside
    the grid.
    """
    q = (r * 11) >> 5          # r // 3 for r = 0..8, without a signed division's fix-up
    yy = cy + (r - 3 * q) - 1
    zz = cz + q - 1
    # one unsigned compare per axis tests both ends (a negative index wraps to a huge one)
    if np.uint64(yy) >= np.uint64(dims[1]) or np.uint64(zz) >= np.uint64(dims[2]):
        return 0, 0
    row = dims[0] * (yy + dims[1] * zz)
    return cell_start[row + max(cx - 1, 0)], cell_start[row + min(cx + 1, dims[0] - 1) + 1]


@njit(cache=True, parallel=True)
def count_neighbours(pos, cell_start, origin, inv_cell, dims, h, qpos):
    """Number of particles of ``pos`` (sorted by cell) within ``h`` of each query point.

    Used by tests and benchmarks to check the search and report the mean neighbour count.
    """
    m = qpos.shape[0]
    out = np.zeros(m, dtype=np.int64)
    h2 = h * h
    nx, ny = dims[0], dims[1]
    for q in prange(m):
        cx, cy, cz = cell_of(qpos[q, 0], qpos[q, 1], qpos[q, 2], origin, inv_cell, dims)
        c = 0
        for zz in range(max(cz - 1, 0), min(cz + 2, dims[2])):
            for yy in range(max(cy - 1, 0), min(cy + 2, ny)):
                row = nx * (yy + ny * zz)
                a = cell_start[row + max(cx - 1, 0)]
                b = cell_start[row + min(cx + 1, nx - 1) + 1]
                for j in range(a, b):
                    dx = qpos[q, 0] - pos[j, 0]
                    dy = qpos[q, 1] - pos[j, 1]
                    dz = qpos[q, 2] - pos[j, 2]
                    if dx * dx + dy * dy + dz * dz < h2:
                        c += 1
        out[q] = c
    return out
