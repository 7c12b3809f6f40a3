"""One uniform-grid neighbour search for the SPH, the rigid-body contacts and the correction.

See :mod:`.cellgrid`: :class:`CellGrid` (the geometry), :func:`bin_points` (counting sort by
cell), the inline numba helpers :func:`cell_of`, :func:`row_run` and :func:`in_reach` for fused
27-cell loops, and exact nearest-neighbour queries (:class:`BinnedPoints`, :func:`nearest`,
:func:`nearest_one`).
"""
from .cellgrid import (BinnedPoints, CellGrid, GridTooLarge, MAX_CELLS_PER_POINT, bin_points,
                       cell_of, column_tops, count_within, in_reach, nearest, nearest_one, offset,
                       row_run)

__all__ = ["BinnedPoints", "CellGrid", "GridTooLarge", "MAX_CELLS_PER_POINT", "bin_points",
           "cell_of", "column_tops", "count_within", "in_reach", "nearest", "nearest_one",
           "offset", "row_run"]
