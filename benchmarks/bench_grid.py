"""The shared cell grid's fused-loop idiom (``row_run``) against the hand-written 27-cell loop.

    NUMBA_NUM_THREADS=1 .venv/bin/python -m benchmarks.bench_grid [--n 200000] [--repeats 7]

An SPH-like density sum (cubic-spline-free: a polynomial kernel, so the pair loop dominates)
over a jittered lattice of ``n`` particles, h = 2 spacings, cells of h, particles sorted by cell.
The two kernels differ only in how they walk the 27 cells: the nested z/y loops that sph/wcsph.py
hand-wrote, and ``for r in range(9): lo, hi = row_run(...)``. Both visit the same particles in
the same order, so their sums must agree bit for bit (checked). Also times the binning and the
exact nearest query. Prints medians in ms (wall and process CPU time) and writes the ``grid``
section of docs/performance.md; run serially (NUMBA_NUM_THREADS=1) for stable numbers.
"""
from __future__ import annotations

import argparse
import statistics
import time

import numba
import numpy as np
from numba import njit, prange

from benchmarks._common import machine, write_section
from vidfluid_cli.grid import BinnedPoints, CellGrid, bin_points, cell_of, nearest, row_run


@njit(cache=True, parallel=True)
def density_hand(pos, cs, origin, inv_cell, dims, h, out):
    nx, ny, nz = dims[0], dims[1], dims[2]
    h2 = h * h
    for i in prange(pos.shape[0]):
        xi, yi, zi = pos[i, 0], pos[i, 1], pos[i, 2]
        cx, cy, cz = cell_of(xi, yi, zi, origin, inv_cell, dims)
        rho = 0.0
        x0 = max(cx - 1, 0)
        x1 = min(cx + 1, nx - 1)
        for zz in range(max(cz - 1, 0), min(cz + 2, nz)):
            for yy in range(max(cy - 1, 0), min(cy + 2, ny)):
                row = nx * (yy + ny * zz)
                for j in range(cs[row + x0], cs[row + x1 + 1]):
                    dx = xi - pos[j, 0]
                    dy = yi - pos[j, 1]
                    dz = zi - pos[j, 2]
                    r2 = dx * dx + dy * dy + dz * dz
                    if r2 < h2:
                        q = 1.0 - r2 / h2
                        rho += q * q * q
        out[i] = rho


@njit(cache=True, parallel=True)
def density_row_run(pos, cs, origin, inv_cell, dims, h, out):
    h2 = h * h
    for i in prange(pos.shape[0]):
        xi, yi, zi = pos[i, 0], pos[i, 1], pos[i, 2]
        cx, cy, cz = cell_of(xi, yi, zi, origin, inv_cell, dims)
        rho = 0.0
        for r in range(9):
            lo, hi = row_run(cs, cx, cy, cz, dims, r)
            for j in range(lo, hi):
                dx = xi - pos[j, 0]
                dy = yi - pos[j, 1]
                dz = zi - pos[j, 2]
                r2 = dx * dx + dy * dy + dz * dz
                if r2 < h2:
                    q = 1.0 - r2 / h2
                    rho += q * q * q
        out[i] = rho


def _median_ms(fn, repeats):
    fn()  # compile / warm
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return 1e3 * statistics.median(times)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=200_000)
    ap.add_argument("--repeats", type=int, default=7)
    args = ap.parse_args(argv)
    rng = np.random.default_rng(0)
    side = round(args.n ** (1 / 3))
    spacing = 0.01
    ax = np.arange(side) * spacing
    pos = np.stack(np.meshgrid(ax, ax, ax, indexing="ij"), -1).reshape(-1, 3)
    pos = pos + rng.uniform(-0.1, 0.1, pos.shape) * spacing
    pos = pos[rng.permutation(len(pos))]
    h = 2 * spacing
    grid = CellGrid.covering(pos.min(0) - h, pos.max(0) + h, h)
    order, cs = bin_points(pos, grid)
    spos = np.ascontiguousarray(pos[order])
    a = np.empty(len(pos))
    b = np.empty(len(pos))
    args_k = (spos, cs, grid.origin, grid.inv_cell, grid.dims, h)
    density_hand(*args_k, a)  # compile
    density_row_run(*args_k, b)
    # interleaved, so that machine load hits both alike; wall and process CPU time (on a
    # shared machine the CPU time is the steadier measure)
    t_hand, t_run, c_hand, c_run = [], [], [], []
    for _ in range(args.repeats):
        for kernel, out, times, cpu in ((density_hand, a, t_hand, c_hand),
                                        (density_row_run, b, t_run, c_run)):
            t0, c0 = time.perf_counter(), time.process_time()
            kernel(*args_k, out)
            times.append(1e3 * (time.perf_counter() - t0))
            cpu.append(1e3 * (time.process_time() - c0))
    assert np.array_equal(a, b), "row_run and the hand loop must sum identically"
    t_bin = _median_ms(lambda: bin_points(pos, grid), args.repeats)
    binned = BinnedPoints.build(pos, h)
    q = pos[::4] + rng.uniform(-1, 1, (len(pos[::4]), 3)) * spacing
    t_nn = _median_ms(lambda: nearest(binned, q, 3 * spacing), args.repeats)
    med = statistics.median
    rows = [f"| {name} | {med(c):.1f} | {min(c):.1f} | {med(t):.1f} |" for name, c, t in (
        ("hand-written nested z/y loops (sph/ before the shared grid)", c_hand, t_hand),
        ("`for r in range(9): lo, hi = row_run(...)`", c_run, t_run))]
    text = "\n".join([
        "## grid (`benchmarks/bench_grid.py`)",
        "",
        f"{machine()}; NUMBA_NUM_THREADS={numba.get_num_threads()}; {args.repeats} interleaved "
        f"runs. One density pass over {len(pos)} jittered lattice particles (h = 2 spacings, "
        f"cells of h, {grid.n_cells} cells); both loops visit the same particles in the same "
        "order and give bit-identical sums. CPU time is the process's (steadier than wall time "
        "on a shared machine).",
        "",
        "| 27-cell loop | CPU median ms | CPU min ms | wall median ms |",
        "| --- | --- | --- | --- |",
        *rows,
        "",
        f"bin_points (counting sort of {len(pos)} points): {t_bin:.1f} ms wall median; exact "
        f"nearest of {len(q)} queries within 3 spacings: {t_nn:.1f} ms wall median.",
    ])
    print(text)
    write_section("grid", text)

if __name__ == "__main__":
    main()
