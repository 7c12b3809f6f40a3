"""WCSPH against DFSPH per simulated second (issue 19):
``.venv/bin/python -m benchmarks.bench_solvers [--side 31] [--duration 0.1] [--no-write]``.

* the collapsing block: a cube of SIDE^3 particles (spacing 0.01 m) in the corner of a
  2.5 L x 1.5 L x L tank, L = 2 SIDE spacings, released at rest; wall seconds per simulated
  second, sub-steps and (DFSPH) pressure iterations per sub-step, at the simulate stage's
  defaults with ``simulate.solver`` wcsph or dfsph;
* SPlisHSPlasH 2.19's DFSPH on the same block, when ``benchmarks/splishsplash_dfsph_runner.py``
  can run (``$SPLISHSPLASH_PYTHON``, default /tmp/sph_venv/bin/python; optional, never a
  dependency);
* the dam break against Martin & Moyce (n^2 = 2, the slab of tests/test_sph_physics.py) per
  solver and step setting: mean front error over 0.8 <= T <= 3 against wall seconds per
  simulated second.

Writes the ``solvers`` section of docs/performance.md and docs/sph_solvers.png.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import os
import subprocess
import time
from pathlib import Path

import numpy as np

from benchmarks._common import DOCS, ROOT, machine, write_section
from vidfluid_cli.config import SimulateConfig
from vidfluid_cli.scenarios.volumes import lattice_block
from vidfluid_cli.sph.constants import G
from vidfluid_cli.sph.solver import expected_speed
from vidfluid_cli.sph.solvers import make_solver
from vidfluid_cli.sph.state import FluidState
from vidfluid_cli.stages.simulate import dfsph_params, solver_params

DATA = ROOT / "tests" / "data"


def build(sc: SimulateConfig, pos, spacing, lo, hi, **over):
    """The solver of ``sc`` as the simulate stage builds it, fields ``over`` replaced."""
    c = sc.sound_speed or 10.0 * expected_speed(pos, np.zeros_like(pos), 0.0)
    params = dataclasses.replace(solver_params(sc, spacing=spacing, sound_speed=c), **over)
    return make_solver(sc.solver, lo, hi, params, dfsph_params(sc))


def counters(solver) -> tuple[int, int]:
    return getattr(solver, "iterations", 0), getattr(solver, "iterations_divergence", 0)


def collapsing_block(sc: SimulateConfig, side: int, duration: float) -> dict:
    """Wall s per simulated s of the block (after one warm-up sub-step, excluded)."""
    dx = 0.01
    b = side * dx
    pos = lattice_block([0, 0, 0], [b, b, b], dx)
    L = 2 * b
    solver = build(sc, pos, dx, [0, 0, 0], [2.5 * L, 1.5 * L, L])
    state = FluidState(pos, np.zeros_like(pos), solver.mass)
    warm, _ = solver.step(state, 1e-4)  # compiles the loops
    it0, iv0 = counters(solver)
    t0 = time.perf_counter()
    stats = solver.advance(state, duration - warm)
    sec = time.perf_counter() - t0
    it1, iv1 = counters(solver)
    n = stats.substeps
    return dict(solver=sc.solver, particles=state.n, substeps=n, seconds=sec,
                wall_per_simulated_s=sec / (duration - warm),
                iterations=(it1 - it0) / n, iterations_divergence=(iv1 - iv0) / n,
                max_density=float(state.density.max() / 1000.0))


def splishsplash(side: int, duration: float) -> dict | None:
    py = os.environ.get("SPLISHSPLASH_PYTHON", "/tmp/sph_venv/bin/python")
    if not Path(py).exists():
        return None
    env = dict(os.environ, LD_PRELOAD="/lib/x86_64-linux-gnu/libGLdispatch.so.0")
    out = subprocess.run([py, str(ROOT / "benchmarks" / "splishsplash_dfsph_runner.py"),
                          str(side), str(duration)], capture_output=True, text=True,
                         timeout=3600, env=env)
    for line in reversed(out.stdout.splitlines()):
        if line.startswith("{"):
            return json.loads(line)
    return None


def dam_break(sc: SimulateConfig, *, a=0.05715, resolution=20, depth_layers=4,
              t_end_T=3.1, step_T=0.1) -> dict:
    """Front error against Martin & Moyce and wall s per simulated s of the n^2 = 2 slab."""
    dx = a / resolution
    pos = lattice_block([0, 0, 0], [a, depth_layers * dx, 2 * a], dx)
    # water's viscosity (the experiment's fluid), as tests/test_sph_physics.py
    solver = build(sc, pos, dx, [0, 0, 0], [6 * a, depth_layers * dx, 2.5 * a], viscosity=1e-3)
    state = FluidState(pos, np.zeros_like(pos), solver.mass)
    tscale = np.sqrt(2 * G / a)
    T, Z = [0.0], [1.0]
    steps = 0
    it0, _ = counters(solver)
    t0 = time.perf_counter()
    while T[-1] < t_end_T:
        steps += solver.advance(state, step_T / tscale).substeps
        T.append(T[-1] + step_T)
        Z.append((state.position[:, 0].max() + dx / 2) / a)
    sec = time.perf_counter() - t0
    ref = np.loadtxt(DATA / "martin_moyce_1952_n2_2_front_lethe.csv", delimiter=",",
                     skiprows=2)
    m = (ref[:, 0] >= 0.8) & (ref[:, 0] <= 3.0)
    zi = np.interp(ref[m, 0], T, Z)
    err = float(np.mean(np.abs(zi - ref[m, 1]) / ref[m, 1]))
    sim_s = T[-1] / tscale
    it1, _ = counters(solver)
    return dict(solver=sc.solver, particles=state.n, substeps=steps, error=err,
                wall_per_simulated_s=sec / sim_s, iterations=(it1 - it0) / max(steps, 1),
                bias=float(np.mean(zi / ref[m, 1] - 1)))


#: the settings compared: (label, SimulateConfig changes)
VARIANTS = [
    ("wcsph (defaults: cfl 0.4, dt_max 1 ms)", dict(solver="wcsph")),
    ("dfsph (defaults: cfl 0.5, dt_max 5 ms)", dict(solver="dfsph")),
    ("dfsph cfl 1.0", dict(solver="dfsph", dfsph_cfl=1.0)),
]


def chart(rows, path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(6, 4))
    for label, r in rows:
        ax.scatter(r["error"] * 100, r["wall_per_simulated_s"], label=label)
    ax.set_xlabel("dam-break front error vs Martin & Moyce, mean 0.8 <= T <= 3 (%)")
    ax.set_ylabel("wall seconds per simulated second")
    ax.set_title("n^2 = 2 dam break slab, per solver and step setting")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--side", type=int, default=31)
    ap.add_argument("--duration", type=float, default=0.1)
    ap.add_argument("--no-write", action="store_true")
    ap.add_argument("--skip-block", action="store_true")
    args = ap.parse_args()
    base = SimulateConfig()
    load = os.getloadavg()[0]
    dam = []
    for label, change in VARIANTS:
        r = dam_break(dataclasses.replace(base, **change))
        dam.append((label, r))
        print(label, json.dumps(r), flush=True)
    blocks = []
    if not args.skip_block:
        for label, change in VARIANTS[:2]:
            r = collapsing_block(dataclasses.replace(base, **change), args.side, args.duration)
            blocks.append((label, r))
            print(label, json.dumps(r), flush=True)
    sps = None if args.skip_block else splishsplash(args.side, args.duration)
    print("splishsplash", json.dumps(sps), flush=True)
    if args.no_write:
        return
    md = ["### Solvers (issue 19): WCSPH against DFSPH per simulated second", "",
          f"Machine: {machine()}; load average {load:.1f} at the start (shared cores: "
          f"timings are noisy). Command: `.venv/bin/python -m benchmarks.bench_solvers "
          f"--side {args.side} --duration {args.duration}`.", "",
          f"**Collapsing block**, {args.side}^3 particles, spacing 0.01 m, 2.5 L x 1.5 L x L "
          f"tank (L = 2 block sides), first {args.duration} s from rest:", "",
          "| solver | particles | sub-steps | pressure iterations / sub-step | "
          "wall s / simulated s |", "|---|---|---|---|---|"]
    for label, r in blocks:
        md.append(f"| {label} | {r['particles']:,} | {r['substeps']} | "
                  f"{r['iterations']:.1f} | {r['wall_per_simulated_s']:.1f} |")
    if sps is not None:
        md.append(f"| SPlisHSPlasH 2.19 DFSPH (cfl 0.5, max 5 ms, 0.05 %) | "
                  f"{sps['particles']:,} | {sps['steps']} | - | "
                  f"{sps['wall_per_simulated_s']:.1f} |")
    md += ["", "**Dam break** (n^2 = 2 slab, a = 57 mm, 20 particles across, 4 deep; water "
           "mu 1e-3 Pa s), front error against Martin & Moyce and cost "
           "(chart: docs/sph_solvers.png):", "",
           "| solver, step | sub-steps | pressure iterations / sub-step | "
           "front error (mean bias) | wall s / simulated s |", "|---|---|---|---|---|"]
    for label, r in dam:
        md.append(f"| {label} | {r['substeps']} | {r['iterations']:.1f} | "
                  f"{100 * r['error']:.1f} % ({100 * r['bias']:+.1f} %) | "
                  f"{r['wall_per_simulated_s']:.1f} |")
    write_section("solvers", "\n".join(md))
    chart(dam, DOCS / "sph_solvers.png")


if __name__ == "__main__":
    main()
