"""The one neighbour-search grid (vidfluid_cli.grid) against brute force."""
import numpy as np
import pytest
from numba import njit
from scipy.spatial import cKDTree

from vidfluid_cli.grid import (BinnedPoints, CellGrid, GridTooLarge, bin_points, cell_of,
                               column_tops, count_within, in_reach, nearest, row_run)


@njit(cache=False)
def _pairs_via_row_run(spos, cs, origin, inv_cell, dims, h, qpos):
    """Every (query, sorted point) pair closer than h, by the fused-loop idiom of the module."""
    out = []
    h2 = h * h
    for q in range(qpos.shape[0]):
        cx, cy, cz = cell_of(qpos[q, 0], qpos[q, 1], qpos[q, 2], origin, inv_cell, dims)
        for r in range(9):
            lo, hi = row_run(cs, cx, cy, cz, dims, r)
            for j in range(lo, hi):
                d = qpos[q] - spos[j]
                if d[0] * d[0] + d[1] * d[1] + d[2] * d[2] < h2:
                    out.append((q, j))
    return out


def _brute_pairs(a, b, h):
    d2 = ((a[:, None, :] - b[None, :, :]) ** 2).sum(-1)
    q, j = np.nonzero(d2 < h * h)
    return set(zip(q.tolist(), j.tolist()))


def _cell_index(p, grid):
    c = np.clip(np.floor((p - grid.origin) * grid.inv_cell).astype(np.int64), 0, grid.dims - 1)
    return c[:, 0] + grid.dims[0] * (c[:, 1] + grid.dims[1] * c[:, 2])


@pytest.mark.parametrize("n", [0, 1, 7, 3000])
def test_binning_puts_every_point_in_its_cell_stably(n):
    rng = np.random.default_rng(n)
    # some points outside the box: they are clamped into the border cells
    pts = rng.uniform(-0.2, 1.2, (n, 3))
    grid = CellGrid.covering([0, 0, 0], [1, 0.7, 0.5], 0.1)
    order, cs = bin_points(pts, grid)
    assert cs.shape == (grid.n_cells + 1,) and cs[0] == 0 and cs[-1] == n
    assert np.all(np.diff(cs) >= 0)
    assert np.array_equal(np.sort(order), np.arange(n))
    cid = _cell_index(pts, grid)
    counts = np.bincount(cid, minlength=grid.n_cells)
    assert np.array_equal(np.diff(cs), counts)
    for c in np.flatnonzero(counts):
        run = order[cs[c]:cs[c + 1]]
        assert np.all(cid[run] == c)
        assert np.all(np.diff(run) > 0)  # stable: input order within a cell


def test_cells_are_numbered_x_fastest():
    grid = CellGrid.covering([0, 0, 0], [0.3, 0.2, 0.2], 0.1)
    assert grid.dims.tolist() == [3, 2, 2]
    pts = np.array([[0.15, 0.05, 0.05], [0.05, 0.15, 0.05], [0.05, 0.05, 0.15]])
    order, cs = bin_points(pts, grid)
    # cell 1 is (1, 0, 0), cell 3 is (0, 1, 0), cell 6 is (0, 0, 1)
    assert [int(np.searchsorted(cs, k, side="right") - 1) for k in range(3)] == [1, 3, 6]


@pytest.mark.parametrize("case", ["random", "lattice_on_borders", "flat", "outside"])
def test_row_run_pairs_equal_brute_force(case):
    rng = np.random.default_rng(3)
    h = 0.1
    if case == "random":
        pts = rng.uniform(0, 1, (2500, 3))
        q = rng.uniform(-0.05, 1.05, (400, 3))
    elif case == "lattice_on_borders":
        # points exactly on cell faces, queries on the same lattice, h not a multiple of it
        ax = np.arange(0, 1.0001, 0.05)
        pts = np.stack(np.meshgrid(ax, ax, ax[:8], indexing="ij"), -1).reshape(-1, 3)
        q = pts[::7] + 0.0
        h = 0.1
    elif case == "flat":
        pts = rng.uniform(0, 1, (2000, 3))
        pts[:, 2] = 0.3  # a degenerate flat set: one layer of cells along z
        q = pts[::5] + [0, 0, 0.04]
    else:
        pts = rng.uniform(0, 1, (2000, 3))
        # queries beyond the box: clamped into the border cells, pairs still exact
        q = rng.uniform(0, 1, (400, 3))
        q[:200, 0] = rng.uniform(-0.09, 0.0, 200)
        q[200:, 2] = rng.uniform(1.0, 1.09, 200)
    grid = CellGrid.covering(pts.min(0), pts.max(0), h)
    order, cs = bin_points(pts, grid)
    spos = np.ascontiguousarray(pts[order])
    got = {(qq, int(order[j])) for qq, j in
           _pairs_via_row_run(spos, cs, grid.origin, grid.inv_cell, grid.dims, h, q)}
    want = _brute_pairs(q, pts, h)
    assert len(want) > 0
    assert got == want
    counts = count_within(spos, cs, grid.origin, grid.inv_cell, grid.dims, h, q)
    assert np.array_equal(counts, np.bincount([a for a, _ in want], minlength=len(q)))


def test_row_run_outside_rows_are_empty_and_single_cell_grid_works():
    grid = CellGrid.covering([0, 0, 0], [0.05, 0.05, 0.05], 0.1)
    assert grid.dims.tolist() == [1, 1, 1]
    pts = np.array([[0.01, 0.02, 0.03]])
    order, cs = bin_points(pts, grid)
    runs = [_run(cs, 0, 0, 0, grid.dims, r) for r in range(9)]
    assert runs[4] == (0, 1)
    assert all(runs[r] == (0, 0) for r in range(9) if r != 4)
    assert count_within(pts, cs, grid.origin, grid.inv_cell, grid.dims, 0.1, pts).tolist() == [1]


@njit(cache=False)
def _run(cs, cx, cy, cz, dims, r):
    return row_run(cs, cx, cy, cz, dims, r)


@njit(cache=False)
def _reach(p, origin, inv_cell, dims):
    return in_reach(p[0], p[1], p[2], origin, inv_cell, dims)


def test_in_reach_is_the_box_grown_by_one_cell():
    grid = CellGrid.covering([0, 0, 0], [1, 1, 1], 0.25)
    assert _reach(np.array([-0.24, 0.5, 1.24]), grid.origin, grid.inv_cell, grid.dims)
    assert not _reach(np.array([-0.26, 0.5, 0.5]), grid.origin, grid.inv_cell, grid.dims)
    assert not _reach(np.array([0.5, 1.26, 0.5]), grid.origin, grid.inv_cell, grid.dims)


@pytest.mark.parametrize("cell", [0.02, 0.07, 0.3])
def test_nearest_equals_kdtree_within_max_dist(cell):
    rng = np.random.default_rng(11)
    pts = rng.uniform(0, 1, (3000, 3))
    q = np.concatenate([rng.uniform(-0.3, 1.3, (1500, 3)), pts[:200] + 1e-4])
    max_dist = 0.09
    binned = BinnedPoints.build(pts, cell)
    j, d = nearest(binned, q, max_dist)
    dk, jk = cKDTree(pts).query(q, distance_upper_bound=max_dist)
    found = np.isfinite(dk)
    assert found.sum() > 500 and (~found).sum() > 100
    assert np.array_equal(j >= 0, found)
    assert np.array_equal(j[found], jk[found])
    np.testing.assert_allclose(d[found], dk[found], rtol=1e-12)
    assert np.all(np.isinf(d[~found]))


def test_nearest_ties_go_to_the_lowest_index_and_flat_sets_work():
    # a flat lattice, queries at the centre of each square: four points tie
    ax = np.arange(0, 1.0001, 0.1)
    pts = np.stack(np.meshgrid(ax, ax, [0.5], indexing="ij"), -1).reshape(-1, 3)
    rng = np.random.default_rng(2)
    pts = pts[rng.permutation(len(pts))]
    q = np.stack(np.meshgrid(ax[:-1] + 0.05, ax[:-1] + 0.05, [0.5], indexing="ij"),
                 -1).reshape(-1, 3)
    binned = BinnedPoints.build(pts, 0.1)
    j, d = nearest(binned, q, 0.2)
    d2 = ((q[:, None, :] - pts[None]) ** 2).sum(-1)
    assert np.array_equal(j, np.argmin(d2, axis=1))
    np.testing.assert_allclose(d, np.sqrt(d2.min(1)), rtol=1e-12)


def test_nearest_on_empty_and_single_point_sets():
    empty = BinnedPoints.build(np.zeros((0, 3)), 0.1)
    j, d = nearest(empty, np.ones((3, 3)), 1.0)
    assert np.all(j == -1) and np.all(np.isinf(d))
    one = BinnedPoints.build(np.array([[0.2, 0.3, 0.4]]), 0.1)
    j, d = nearest(one, np.array([[0.2, 0.3, 0.5], [0.2, 0.3, 0.9]]), 0.2)
    assert j.tolist() == [0, -1]
    assert d[0] == pytest.approx(0.1) and np.isinf(d[1])
    j, _ = nearest(one, np.zeros((0, 3)), 0.2)
    assert j.shape == (0,)


def test_cell_count_cap_raises_or_grows():
    pts = np.array([[0, 0, 0], [0.01, 0, 0], [10.0, 10.0, 10.0]])
    with pytest.raises(GridTooLarge, match="larger cell"):
        CellGrid.around(pts, 0.01)
    grid = CellGrid.around(pts, 0.01, grow=True)
    assert grid.n_cells <= 64 and grid.cell > 0.01
    # a grown grid still answers exactly
    binned = BinnedPoints.build(pts, 0.01)
    j, _ = nearest(binned, np.array([[0.009, 0, 0], [9.9, 10, 10]]), 0.5)
    assert j.tolist() == [1, 2]
    with pytest.raises(GridTooLarge, match="cap of 100"):
        CellGrid.covering([0, 0, 0], [1, 1, 1], 0.1, max_cells=100)
    with pytest.raises(ValueError, match="cell must be positive"):
        CellGrid.covering([0, 0, 0], [1, 1, 1], 0.0)


def test_column_tops_is_highest_per_column():
    rng = np.random.default_rng(4)
    pts = rng.uniform(0, 1, (4000, 3))
    idx = column_tops(pts, 0.1)
    ij = np.floor((pts[:, :2] - pts[:, :2].min(0)) / 0.1).astype(int)
    key = ij[:, 0] + 100 * ij[:, 1]
    want = {}
    for i, k in enumerate(key):
        if k not in want or pts[i, 2] > pts[want[k], 2]:
            want[k] = i
    assert sorted(idx.tolist()) == sorted(want.values())
    assert len(column_tops(pts, 0.1, np.zeros(len(pts), bool))) == 0


@pytest.mark.parametrize("cell", [0.05, 0.2, 1.0])
def test_nearest_matches_kdtree_for_cells_and_radii(cell):
    rng = np.random.default_rng(3)
    pts = rng.uniform(0, 1, (3000, 3)) * [2.0, 1.0, 0.3]
    query = rng.uniform(-0.5, 1.5, (2000, 3)) * [2.0, 1.0, 0.3]  # some outside the grid box
    grid = BinnedPoints.build(pts, cell)
    for max_dist in (0.03, 0.2, 5.0):
        j, d = nearest(grid, query, max_dist)
        dd, jj = cKDTree(pts).query(query, distance_upper_bound=max_dist)
        hit = np.isfinite(dd)
        np.testing.assert_array_equal(j >= 0, hit)
        np.testing.assert_allclose(d[hit], dd[hit], rtol=0, atol=1e-12)
        np.testing.assert_array_equal(j[~hit], -1)


def test_column_tops_keeps_every_column():
    rng = np.random.default_rng(1)
    pts = rng.uniform(0, 1, (5000, 3))
    idx = column_tops(pts, 0.1)
    cols = np.floor(pts[:, :2] / 0.1).astype(int)
    key = cols[:, 0] * 1000 + cols[:, 1]
    for k in np.unique(key)[:40]:
        members = np.flatnonzero(key == k)
        assert members[np.argmax(pts[members, 2])] in idx
    assert len(idx) == len(np.unique(key))
