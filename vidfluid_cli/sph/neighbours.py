"""The SPH's neighbour search: :mod:`vidfluid_cli.grid` over the fixed domain box, cells >= h.

The grid covers the domain plus its boundary layers, so it needs no hashing; positions outside
are clamped into the border cells (the solver keeps particles inside the box). Particles are
re-sorted by cell every step, so the 27 cells around a particle are 9 contiguous runs of the
sorted arrays (:func:`row_run`), which is what makes the pair loops in :mod:`.wcsph`
cache-friendly.

This module only names the shared pieces the way sph/ uses them.
"""
from __future__ import annotations

import numpy as np

from ..grid import CellGrid, bin_points, cell_of, count_within, offset, row_run

#: The SPH grid is the shared cell grid (``Grid.covering(lo, hi, h)``).
Grid = CellGrid

#: Number of particles of ``pos`` (sorted by cell) within ``h`` of each query point.
count_neighbours = count_within

__all__ = ["Grid", "cell_of", "count_neighbours", "offset", "row_run", "sort_by_cell"]


def sort_by_cell(pos: np.ndarray, grid: CellGrid) -> tuple[np.ndarray, np.ndarray]:
    """Counting sort of particles by grid cell (stable).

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
    return bin_points(pos, grid)
