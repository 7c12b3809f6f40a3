"""The uniform cell grid that every neighbour search of vidfluid uses (SPH, rigid, correction).

A :class:`CellGrid` is a box of cubic cells. Points are binned by a stable counting sort
(:func:`bin_points`): ``order`` is the permutation that sorts them by cell and
``cell_start[c]:cell_start[c + 1]`` the sorted points of cell ``c``.

Cells are numbered x fastest, then y, then z: ``c = cx + nx * (cy + ny * cz)``. The three cells
``cx - 1 .. cx + 1`` of one row (fixed y, z) then hold one contiguous run of sorted points, so the
27 cells around a point are 9 contiguous runs (:func:`row_run`). A fused pair loop reads::

    cx, cy, cz = cell_of(x, y, z, origin, inv_cell, dims)
    for r in range(9):
        lo, hi = row_run(cell_start, cx, cy, cz, dims, r)
        for j in range(lo, hi):
            ...  # sorted point j, within one cell of (x, y, z) along each axis

which finds every sorted point closer than the cell size (cell >= the search radius).

Positions outside the grid are clamped into its border cells (:func:`cell_of`), so a grid over
a fixed box (the SPH domain) needs no hashing; a grid over a point set's bounding box (the solid
particles of rigid/, the video particles of correct/) rejects far queries with :func:`in_reach`.

Exact nearest-neighbour queries within a distance (:func:`nearest_one`, :func:`nearest`) scan
Chebyshev rings of cells around the query and stop as soon as no unscanned cell can hold a closer
point; ties go to the lowest point index, so the answer equals a brute-force ``argmin``.

All lengths are in the units of the points (world metres in the pipeline).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numba import njit, prange

#: Default cap on a point-set grid's cell count, in cells per point (at least 64 cells).
MAX_CELLS_PER_POINT = 8

# Below this many points a numba parallel loop costs more in thread wake-up than it saves
# (the correction measured ~7 ms per parallel call for 1k points on a loaded 2-core machine).
_PARALLEL_MIN = 20_000


class GridTooLarge(ValueError):
    """A grid would need more cells than its cap allows."""


@dataclass(frozen=True)
class CellGrid:
    """A box of cubic cells, numbered x fastest, then y, then z.

    Attributes
    ----------
    origin : (3,) float64
        Lower corner of cell (0, 0, 0), m.
    cell : float
        Cell edge, m (>= the search radius of the 27-cell loops).
    dims : (3,) int64
        Cells along x, y, z (each >= 1).
    inv_cell : float
        ``1 / cell``, 1/m (what the numba helpers take).
    """

    origin: np.ndarray
    cell: float
    dims: np.ndarray
    inv_cell: float = field(init=False)

    def __post_init__(self):
        origin = np.ascontiguousarray(self.origin, dtype=np.float64).reshape(3)
        dims = np.ascontiguousarray(self.dims, dtype=np.int64).reshape(3)
        cell = float(self.cell)
        if not (cell > 0 and math.isfinite(cell)):
            raise ValueError(f"cell must be a positive finite length, got {self.cell}")
        if np.any(dims < 1):
            raise ValueError(f"dims must be >= 1 along every axis, got {dims.tolist()}")
        object.__setattr__(self, "origin", origin)
        object.__setattr__(self, "dims", dims)
        object.__setattr__(self, "cell", cell)
        object.__setattr__(self, "inv_cell", 1.0 / cell)

    @property
    def n_cells(self) -> int:
        """Number of cells, ``prod(dims)``."""
        return int(np.prod(self.dims))

    @classmethod
    def covering(cls, lo: np.ndarray, hi: np.ndarray, cell: float, *,
                 max_cells: int | None = None) -> "CellGrid":
        """The grid of cells of edge ``cell`` (m) whose corner is ``lo`` and that covers [lo, hi].

        Raises :class:`GridTooLarge` when ``max_cells`` is given and the grid needs more cells.
        """
        lo = np.asarray(lo, dtype=np.float64).reshape(3)
        hi = np.asarray(hi, dtype=np.float64).reshape(3)
        if not cell > 0:
            raise ValueError(f"cell must be positive, got {cell}")
        # counted in floats first: a box 10^17 m wide would overflow an int64 cast
        cells = np.maximum(np.ceil((hi - lo) / cell), 1.0)
        n = float(np.prod(cells))
        cap = float(max_cells) if max_cells is not None else 2.0 ** 62
        if not n <= cap:
            raise GridTooLarge(
                f"a grid of {n:.3g} cells of {cell:g} over the box {lo.tolist()} to "
                f"{hi.tolist()} exceeds the cap of {cap:.3g} cells: use a larger cell or a "
                f"smaller box")
        return cls(origin=lo.copy(), cell=float(cell), dims=cells.astype(np.int64))

    @classmethod
    def around(cls, points: np.ndarray, cell: float, *, grow: bool = False,
               max_cells_per_point: int = MAX_CELLS_PER_POINT) -> "CellGrid":
        """The grid of cells of edge ``cell`` over the bounding box of ``points`` (M, 3).

        The cap is ``max(max_cells_per_point * M, 64)`` cells: a stray far point would
        otherwise make the grid enormous. Past the cap, ``grow=True`` enlarges the cell by 1.5x
        until the grid fits (right for searches that only need cell >= their radius, and for
        the exact nearest queries); ``grow=False`` raises :class:`GridTooLarge`.
        An empty point set gets one cell at the origin.
        """
        pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        if not cell > 0:
            raise ValueError(f"cell must be positive, got {cell}")
        cell = float(cell)
        if pts.shape[0] == 0:
            return cls(origin=np.zeros(3), cell=cell, dims=np.ones(3, np.int64))
        # one pass in numba: numpy's min / max along axis 0 of an (M, 3) array cost ~40 us
        # each at M ~ 1k, and the contact grid is rebuilt every sub-step
        lo, hi = bounding_box(pts)
        extent = hi - lo
        if not np.all(np.isfinite(extent)):
            raise ValueError("points must be finite")
        max_cells = max(int(max_cells_per_point) * pts.shape[0], 64)
        while True:
            # counted in floats: one point 10^17 m away would overflow an int64 cast
            cells = np.floor(extent / cell) + 1.0
            n = float(np.prod(cells))
            if n <= max_cells:
                return cls(origin=lo, cell=cell, dims=cells.astype(np.int64))
            if not grow:
                raise GridTooLarge(
                    f"{pts.shape[0]} points spanning {extent.tolist()} need {n:.3g} cells of "
                    f"{cell:g}, more than the cap of {max_cells} ({max_cells_per_point} per "
                    f"point): use a larger cell, drop the far-away points, or allow the cell "
                    f"to grow")
            cell *= 1.5


# --------------------------------------------------------------------------- numba helpers
@njit(cache=True)
def bounding_box(pts):
    """(lo, hi), each (3,): the per-axis minimum and maximum of the points ``pts`` (M >= 1,
    3), in one pass; NaN on an axis with a NaN (as numpy's min / max, so that a caller's
    finiteness check sees it)."""
    lo = pts[0].copy()
    hi = pts[0].copy()
    for i in range(1, pts.shape[0]):
        for a in range(3):
            v = pts[i, a]
            if v < lo[a]:
                lo[a] = v
            elif v > hi[a]:
                hi[a] = v
            elif v != v:
                # NaN: it stays on the axis, since no comparison with it holds
                lo[a] = v
                hi[a] = v
    return lo, hi


@njit(cache=True, inline="always")
def cell_of(x, y, z, origin, inv_cell, dims):
    """Integer cell coordinates ``(cx, cy, cz)`` of the point (x, y, z), clamped into the grid."""
    cx = int(math.floor((x - origin[0]) * inv_cell))
    cy = int(math.floor((y - origin[1]) * inv_cell))
    cz = int(math.floor((z - origin[2]) * inv_cell))
    cx = min(max(cx, 0), dims[0] - 1)
    cy = min(max(cy, 0), dims[1] - 1)
    cz = min(max(cz, 0), dims[2] - 1)
    return cx, cy, cz


@njit(cache=True, inline="always")
def in_reach(x, y, z, origin, inv_cell, dims):
    """Whether (x, y, z) lies in the grid grown by one cell on every side.

    A point outside cannot be within one cell of any binned point: a grid over a point set's
    bounding box rejects it before the (clamped) 27-cell loop.
    """
    cx = math.floor((x - origin[0]) * inv_cell)
    cy = math.floor((y - origin[1]) * inv_cell)
    cz = math.floor((z - origin[2]) * inv_cell)
    return (-1 <= cx <= dims[0] and -1 <= cy <= dims[1] and -1 <= cz <= dims[2])


@njit(cache=True, inline="always")
def offset(x, y, z, points, j):
    """``(dx, dy, dz, r2)``: the vector from ``points[j]`` to (x, y, z), m, and its squared
    length, m^2 -- the first lines of every pair in a neighbour loop."""
    dx = x - points[j, 0]
    dy = y - points[j, 1]
    dz = z - points[j, 2]
    return dx, dy, dz, dx * dx + dy * dy + dz * dz


@njit(cache=True, inline="always")
def row_run(cell_start, cx, cy, cz, dims, r):
    """Sorted-point range [lo, hi) of the r-th of the 3 x 3 rows of cells around (cx, cy, cz).

    ``r % 3`` gives the y offset (-1, 0, 1), ``r // 3`` the z offset, r in 0..8; the row spans
    x from ``cx - 1`` to ``cx + 1`` clamped into the grid. A row outside the grid gives (0, 0).
    Rows come z-major (r = 0..8), the order of the nested z/y loops it replaces.
    """
    # (r * 11) >> 5 is r // 3 for 0 <= r < 9: numba's signed // and % carry a sign fix-up that
    # made the fused loops ~3 % slower than the hand-written z/y loops (benchmarks/bench_grid.py)
    dz = (r * 11) >> 5
    yy = cy + (r - 3 * dz) - 1
    zz = cz + dz - 1
    if yy < 0 or yy >= dims[1] or zz < 0 or zz >= dims[2]:
        return 0, 0
    row = dims[0] * (yy + dims[1] * zz)
    return cell_start[row + max(cx - 1, 0)], cell_start[row + min(cx + 1, dims[0] - 1) + 1]


# --------------------------------------------------------------------------- binning
@njit(cache=True, parallel=True)
def _cell_ids(pos, origin, inv_cell, dims, out):
    for i in prange(pos.shape[0]):
        cx, cy, cz = cell_of(pos[i, 0], pos[i, 1], pos[i, 2], origin, inv_cell, dims)
        out[i] = cx + dims[0] * (cy + dims[1] * cz)


_cell_ids_serial = njit(cache=True)(_cell_ids.py_func)


@njit(cache=True)
def _counting_sort(cell_id, n_cells, order, cell_start):
    # Stable: points of one cell keep their relative order, so a run is deterministic.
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


def bin_points(points: np.ndarray, grid: CellGrid) -> tuple[np.ndarray, np.ndarray]:
    """Stable counting sort of points by cell of ``grid`` (points outside are clamped in).

    Parameters
    ----------
    points : (N, 3) float64 array
        Positions, m.
    grid : CellGrid

    Returns
    -------
    order : (N,) int64 array
        Permutation: ``points[order]`` is sorted by cell, in input order within a cell.
    cell_start : (n_cells + 1,) int64 array
        Sorted points of cell c are ``cell_start[c]:cell_start[c + 1]``.
    """
    pts = np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 3)
    n = pts.shape[0]
    cell_id = np.empty(n, dtype=np.int64)
    kernel = _cell_ids if n >= _PARALLEL_MIN else _cell_ids_serial
    if n:
        kernel(pts, grid.origin, grid.inv_cell, grid.dims, cell_id)
    order = np.empty(n, dtype=np.int64)
    cell_start = np.empty(grid.n_cells + 1, dtype=np.int64)
    _counting_sort(cell_id, grid.n_cells, order, cell_start)
    return order, cell_start


@njit(cache=True, parallel=True)
def count_within(sorted_pos, cell_start, origin, inv_cell, dims, h, qpos):
    """Number of points of ``sorted_pos`` (sorted by cell) closer than ``h`` to each query.

    ``h`` must not exceed the cell size. Tests and benchmarks use it to check the search and
    to report the mean neighbour count.

    Returns
    -------
    (Q,) int64
    """
    m = qpos.shape[0]
    out = np.zeros(m, dtype=np.int64)
    h2 = h * h
    for q in prange(m):
        x, y, z = qpos[q, 0], qpos[q, 1], qpos[q, 2]
        cx, cy, cz = cell_of(x, y, z, origin, inv_cell, dims)
        c = 0
        for r in range(9):
            lo, hi = row_run(cell_start, cx, cy, cz, dims, r)
            for j in range(lo, hi):
                if offset(x, y, z, sorted_pos, j)[3] < h2:
                    c += 1
        out[q] = c
    return out


# --------------------------------------------------------------------------- nearest queries
@dataclass(frozen=True)
class BinnedPoints:
    """A point set binned into a :class:`CellGrid`, for nearest-neighbour queries.

    Attributes
    ----------
    grid : CellGrid
    points : (M, 3) float64
        The points in their input order (indices returned by the queries refer to these).
    order : (M,) int64
        ``points[order]`` is sorted by cell.
    cell_start : (n_cells + 1,) int64
    sorted_points : (M, 3) float64
        ``points[order]``, contiguous (what the scans read).
    """

    grid: CellGrid
    points: np.ndarray
    order: np.ndarray
    cell_start: np.ndarray
    sorted_points: np.ndarray

    @classmethod
    def build(cls, points: np.ndarray, cell: float, *, grow: bool = True) -> "BinnedPoints":
        """Bin ``points`` (M, 3) into a grid of cell ``cell`` over their bounding box.

        ``cell`` about the points' spacing or the typical query distance is a good choice; with
        ``grow`` (default) it is enlarged past the cell-count cap (see :meth:`CellGrid.around`).
        """
        pts = np.ascontiguousarray(points, dtype=np.float64)
        if pts.ndim != 2 or pts.shape[1] != 3:
            raise ValueError(f"points must be (M, 3), got {pts.shape}")
        grid = CellGrid.around(pts, cell, grow=grow)
        order, cs = bin_points(pts, grid)
        return cls(grid, pts, order, cs, np.ascontiguousarray(pts[order]))

    # the arrays the numba kernels take, in their argument order
    def kernel_args(self):
        """``(sorted_points, order, origin, cell, dims, cell_start)`` for :func:`nearest_one`."""
        g = self.grid
        return self.sorted_points, self.order, g.origin, g.cell, g.dims, self.cell_start


@njit(cache=True, inline="always")
def _scan_run(x, y, z, spts, order, a, b, best_d2, best_j):
    for k in range(a, b):
        dx = spts[k, 0] - x
        dy = spts[k, 1] - y
        dz = spts[k, 2] - z
        d2 = dx * dx + dy * dy + dz * dz
        j = order[k]
        # the lowest index wins a tie, whatever order the cells are scanned in
        if d2 < best_d2 or (d2 == best_d2 and 0 <= best_j and j < best_j):
            best_d2 = d2
            best_j = j
    return best_d2, best_j


@njit(cache=True)
def nearest_one(x, y, z, spts, order, origin, cell, dims, cell_start, max_dist):
    """Index and squared distance of the point nearest to (x, y, z), closer than ``max_dist``.

    ``spts, order, origin, cell, dims, cell_start`` are :meth:`BinnedPoints.kernel_args`.
    Returns ``(-1, max_dist**2)`` when no point lies closer than ``max_dist``. Exact: rings of
    cells are scanned until the distance from the query to the scanned block's boundary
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
    nx, ny = dims[0], dims[1]
    for r in range(r0, r_max + 1):
        if (r - 1 + margin) * cell > max_dist:
            break
        x0 = max(cx - r, 0)
        x1 = min(cx + r, nx - 1)
        y0 = max(cy - r, 0)
        y1 = min(cy + r, ny - 1)
        z0 = max(cz - r, 0)
        z1 = min(cz + r, dims[2] - 1)
        for iz in range(z0, z1 + 1):
            edge_z = iz == cz - r or iz == cz + r
            for iy in range(y0, y1 + 1):
                row = nx * (iy + ny * iz)
                if edge_z or iy == cy - r or iy == cy + r:
                    # the whole x row is on ring r: one contiguous run
                    best_d2, best_j = _scan_run(x, y, z, spts, order, cell_start[row + x0],
                                                cell_start[row + x1 + 1], best_d2, best_j)
                else:
                    # interior row of the shell: only its two end cells are on ring r
                    if cx - r >= 0:
                        c = row + cx - r
                        best_d2, best_j = _scan_run(x, y, z, spts, order, cell_start[c],
                                                    cell_start[c + 1], best_d2, best_j)
                    if r > 0 and cx + r <= nx - 1:
                        c = row + cx + r
                        best_d2, best_j = _scan_run(x, y, z, spts, order, cell_start[c],
                                                    cell_start[c + 1], best_d2, best_j)
        reach = (r + margin) * cell
        # strict: a point at exactly ``reach`` in the next ring could still win a tie
        if best_j >= 0 and best_d2 < reach * reach:
            break
        if reach >= max_dist:
            break
    return best_j, best_d2


@njit(cache=True, parallel=True)
def _nearest_many(query, spts, order, origin, cell, dims, cell_start, max_dist, out_j, out_d):
    for i in prange(query.shape[0]):
        j, d2 = nearest_one(query[i, 0], query[i, 1], query[i, 2], spts, order, origin, cell,
                            dims, cell_start, max_dist)
        out_j[i] = j
        out_d[i] = math.sqrt(d2) if j >= 0 else np.inf


_nearest_serial = njit(cache=True)(_nearest_many.py_func)


def nearest(binned: BinnedPoints, query: np.ndarray,
            max_dist: float) -> tuple[np.ndarray, np.ndarray]:
    """Nearest binned point of every query point, closer than ``max_dist``.

    Parameters
    ----------
    binned : BinnedPoints
    query : (N, 3) array
        Query points, same units as the binned points.
    max_dist : float
        Search radius; queries with no point closer get index -1 and distance inf.

    Returns
    -------
    index : (N,) int64
        Into ``binned.points``; ties go to the lowest index.
    distance : (N,) float64
    """
    q = np.ascontiguousarray(query, dtype=np.float64).reshape(-1, 3)
    out_j = np.full(q.shape[0], -1, np.int64)
    out_d = np.full(q.shape[0], np.inf)
    if q.shape[0] and binned.points.shape[0]:
        kernel = _nearest_many if q.shape[0] >= _PARALLEL_MIN else _nearest_serial
        kernel(q, *binned.kernel_args(), float(max_dist), out_j, out_d)
    return out_j, out_d


# --------------------------------------------------------------------------- vertical columns
@njit(cache=True)
def _column_tops(points, mask, origin, inv_cell, nx, ny):
    top = np.full(nx * ny, -1, np.int64)
    for i in range(points.shape[0]):
        if not mask[i]:
            continue
        ix = min(max(int(math.floor((points[i, 0] - origin[0]) * inv_cell)), 0), nx - 1)
        iy = min(max(int(math.floor((points[i, 1] - origin[1]) * inv_cell)), 0), ny - 1)
        c = ix + nx * iy  # x fastest, as the cells of CellGrid
        if top[c] < 0 or points[i, 2] > points[top[c], 2]:
            top[c] = i
    return top


def column_tops(points: np.ndarray, cell: float, mask: np.ndarray | None = None) -> np.ndarray:
    """Index of the highest point (largest Z) in every occupied vertical column of width ``cell``.

    This is the free surface of a particle set seen from above (one sample per column), the
    measure the correction's ICP source and the tracking test use.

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
        Indices into ``points``, ordered by column (x fastest); the first of equal heights.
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
