"""The coupling's fixed cost per sub-step, piece by piece, at the stage defaults.

Run: ``NUMBA_NUM_THREADS=1 .venv/bin/python -m benchmarks.bench_boundary_merge [--sides 16 32]``.
Prints (does not write docs) the minimum over 30 calls of: the boundary assembly the solver does
every sub-step when a hook is present, as it was (walls + solids re-sorted together,
:func:`joint_resort`, kept here as the reference) and as it is (the walls sorted once, the
solids' particles sorted alone and merged, ``WCSPHSolver._boundary``); ``hook.apply``; and
``compute_forces`` with and without the hook. Minima, because on the shared 2-core machine the
medians of whole steps moved by more than the coupling costs (measured: -45 % to +42 %).
The scene is benchmarks/bench_kinematic.py's (one free cube, 5 % of the fluid's particles).
"""
from __future__ import annotations

import argparse
import time

import numpy as np

from benchmarks.bench_kinematic import _setup
from vidfluid_cli.sph.neighbours import sort_by_cell


def joint_resort(solver, hook):
    """The boundary assembly before the merge: concatenate walls and solids, sort, gather."""
    mpos, mvel, mpsi = hook.boundary_particles()
    mpos = np.ascontiguousarray(mpos, dtype=np.float64).reshape(-1, 3)
    mvel = np.ascontiguousarray(mvel, dtype=np.float64).reshape(-1, 3)
    mpsi = np.ascontiguousarray(mpsi, dtype=np.float64).reshape(-1)
    allpos = np.concatenate([solver.static_pos, mpos])
    order, cs = sort_by_cell(allpos, solver.grid)
    return (np.ascontiguousarray(allpos[order]),
            np.ascontiguousarray(np.concatenate([solver.static_vel, mvel])[order]),
            np.ascontiguousarray(np.concatenate([solver.static_psi, mpsi])[order]),
            np.ascontiguousarray(np.concatenate([solver.static_nrm,
                                                 np.zeros_like(mpos)])[order]), cs)


def _tmin(fn, k: int = 30) -> float:
    best = float("inf")
    for _ in range(k):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best * 1e3


def main(argv=None) -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--sides", type=int, nargs="+", default=[16, 32])
    a = ap.parse_args(argv)
    print("| fluid N | wall particles | solid shell | joint re-sort ms | merge ms | hook.apply ms "
          "| compute_forces ms (no hook / hook) |")
    print("| ---: | ---: | ---: | ---: | ---: | ---: | ---: |")
    for n_side in a.sides:
        solver, fluid, hook = _setup(n_side, "free")
        solver.step(fluid, 2e-4, hook)
        old = joint_resort(solver, hook)
        new = solver._boundary(hook)
        assert all(np.array_equal(x, y) for x, y in zip(old, new[:5]))  # the same arrays
        force = np.zeros((len(hook._psi), 3))
        work = fluid.copy()
        r_old = _tmin(lambda: joint_resort(solver, hook))
        r_new = _tmin(lambda: solver._boundary(hook))
        r_apply = _tmin(lambda: hook.apply(work, force, 1e-6))
        r_plain = _tmin(lambda: solver.compute_forces(work, None), 10)
        r_hook = _tmin(lambda: solver.compute_forces(work, hook), 10)
        print(f"| {fluid.n} | {len(solver.static_pos)} | {len(hook._psi)} | {r_old:.3f} | "
              f"{r_new:.3f} | {r_apply:.3f} | {r_plain:.2f} / {r_hook:.2f} |", flush=True)


if __name__ == "__main__":
    main()
