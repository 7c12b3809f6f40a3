"""WCSPH's Verlet skin (``simulate.neighbour_skin``, issue 19 item 2): CPU time per
particle-step, for an interleaved A/B against a tree without the lists.

    NUMBA_NUM_THREADS=1 .venv/bin/python -m benchmarks.bench_neighbour_skin block LABEL SKIN 22,31
    NUMBA_NUM_THREADS=1 .venv/bin/python -m benchmarks.bench_neighbour_skin steps LABEL SKIN
    NUMBA_NUM_THREADS=1 .venv/bin/python -m benchmarks.bench_neighbour_skin parts LABEL SKIN
    NUMBA_NUM_THREADS=1 OMP_NUM_THREADS=1 .venv/bin/python -m benchmarks.bench_neighbour_skin \
        peer LABEL 0

* ``block``: bench_solvers' collapsing block (SIDE^3 particles, spacing 0.01 m, in the corner
  of a 2.5 L x 1.5 L x L tank, L = 2 SIDE spacings), 0.1 s after one warm-up sub-step, built
  as the stage builds it with the skin replaced; prints sub-steps, list builds, CPU s, CPU us
  per particle-step and the final front, mean height and largest density;
* ``steps``: bench_sph_terms' still and falling blocks at 10k and 30k, 3 warm-up and 60 timed
  sub-steps, CPU ms per sub-step;
* ``parts``: the 29.8k block's second 0.03 s, CPU s in the builds, the density pass, the force
  pass and the whole sub-steps;
* ``peer``: bench_sph's per particle-step block (still water, wall time of 3 x 10 sub-steps
  after a warm-up) beside SPlisHSPlasH's WCSPH (``benchmarks/splishsplash_runner.py``, 20
  steps, ``$SPLISHSPLASH_PYTHON``, default /tmp/sph_venv_dfsph/bin/python; run with
  ``OMP_NUM_THREADS=1``), 3 passes at 10k and 30k, the ratio per pass (SKIN ignored: the
  tree's default).

Run the tree before with ``PYTHONPATH=<tree>`` and its own interpreter: a tree without
``SolverParams.neighbour_skin`` runs its per-step search (SKIN ignored). Alternate the trees a
few times on a shared machine and quote medians (docs/performance.md "Verlet lists").
"""
from __future__ import annotations

import dataclasses
import sys
import time

import numpy as np

from vidfluid_cli.config import SimulateConfig
from vidfluid_cli.scenarios.volumes import lattice_block
from vidfluid_cli.sph import wcsph
from vidfluid_cli.sph.state import FluidState
from vidfluid_cli.stages.simulate import build_solver, solver_params, sound_speeds


def _params(sc, pos, dx, skin):
    c, c_flow = sound_speeds(sc, pos, np.zeros_like(pos), 0.0)
    p = solver_params(sc, spacing=dx, sound_speed=c, av_sound_speed=c_flow)
    if hasattr(p, "neighbour_skin"):
        p = dataclasses.replace(p, neighbour_skin=skin)
    return p


def _block(side: int, skin: float):
    sc = SimulateConfig()
    dx = 0.01
    b = side * dx
    pos = lattice_block([0, 0, 0], [b, b, b], dx)
    L = 2 * b
    solver = build_solver(sc, [0, 0, 0], [2.5 * L, 1.5 * L, L], _params(sc, pos, dx, skin))
    return solver, FluidState(pos, np.zeros_like(pos), solver.mass)


def block(label: str, skin: float, sides: list[int]) -> None:
    for side in sides:
        solver, state = _block(side, skin)
        warm, _ = solver.step(state, 1e-4)  # compiles the loops
        b0 = getattr(solver, "builds", 0)
        c0 = time.process_time()
        stats = solver.advance(state, 0.1 - warm)
        cpu = time.process_time() - c0
        n = stats.substeps
        print(label, side, state.n, f"substeps {n}",
              f"builds {getattr(solver, 'builds', 0) - b0}", f"cpu_s {cpu:.2f}",
              f"us_per_particle_step {1e6 * cpu / n / state.n:.3f}",
              f"front {state.position[:, 0].max():.5f}",
              f"zmean {state.position[:, 2].mean():.6f}",
              f"rhomax {state.density.max():.2f}", flush=True)


def steps(label: str, skin: float) -> None:
    from benchmarks.bench_sph_terms import scene
    from vidfluid_cli.sph.solver import WCSPHSolver
    for n in (10000, 30000):
        for kind in ("still", "fall"):
            pos, lo, hi = scene(kind, n, 0.01)
            c = 10 * np.sqrt(2 * 9.81 * pos[:, 2].max())
            p = solver_params(SimulateConfig(), spacing=0.01, sound_speed=c)
            if hasattr(p, "neighbour_skin"):
                p = dataclasses.replace(p, neighbour_skin=skin)
            solver = WCSPHSolver(lo, hi, p)
            state = FluidState(pos, np.zeros_like(pos), solver.mass)
            for _ in range(3):
                solver.step(state, 1.0)
            b0 = getattr(solver, "builds", 0)
            c0 = time.process_time()
            for _ in range(60):
                solver.step(state, 1.0)
            cpu = (time.process_time() - c0) / 60
            print(label, kind, state.n, f"cpu_ms {1e3 * cpu:.2f}",
                  f"Mps {state.n / cpu / 1e6:.3f}",
                  f"builds {getattr(solver, 'builds', 0) - b0}/60", flush=True)


def parts(label: str, skin: float) -> None:
    import vidfluid_cli.sph.solver as sv
    solver, state = _block(31, skin)
    solver.advance(state, 0.03)
    spent: dict[str, float] = {}

    def timed(name, fn):
        def run(*a, **k):
            c0 = time.process_time()
            out = fn(*a, **k)
            spent[name] = spent.get(name, 0.0) + time.process_time() - c0
            return out
        return run

    for name in ("_build_lists", "_density_pressure_listed", "_density_pressure"):
        if hasattr(solver, name):
            setattr(solver, name, timed(name, getattr(solver, name)))
    accelerations = wcsph.accelerations
    wcsph.accelerations = timed("accelerations", accelerations)
    sv.sort_by_cell = timed("sort", sv.sort_by_cell)
    solver.step = timed("step", solver.step)
    b0 = getattr(solver, "builds", 0)
    stats = solver.advance(state, 0.03)
    wcsph.accelerations = accelerations
    print(label, "substeps", stats.substeps, "builds", getattr(solver, "builds", 0) - b0,
          {k: round(v, 3) for k, v in spent.items()}, flush=True)


def peer(label: str) -> None:
    import os
    os.environ.setdefault("SPLISHSPLASH_PYTHON", "/tmp/sph_venv_dfsph/bin/python")
    from benchmarks.bench_sph import block as still_block, splishsplash, time_steps
    for k in range(3):
        for n in (10_000, 30_000):
            solver, state = still_block(n)
            sec = time_steps(solver, state, 10)
            sps = splishsplash(state.n, 20)
            if sps is None:
                print("SPlisHSPlasH did not run")
                return
            v = state.n / sec / 1e6
            s = sps["particle_steps_per_s"] / 1e6
            print(label, k, state.n, f"vidfluid {v:.3f} M/s", f"sps {s:.3f} M/s "
                  f"({sps['particles']})", f"ratio {v / s:.2f}", flush=True)


if __name__ == "__main__":
    mode, label, skin = sys.argv[1], sys.argv[2], float(sys.argv[3])
    if mode == "block":
        block(label, skin, [int(a) for a in (sys.argv[4] if len(sys.argv) > 4 else "22,31")
                            .split(",")])
    elif mode == "steps":
        steps(label, skin)
    elif mode == "peer":
        peer(label)
    else:
        parts(label, skin)
