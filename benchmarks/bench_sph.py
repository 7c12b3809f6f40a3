"""SPH speed, memory and accuracy: ``.venv/bin/python -m benchmarks.bench_sph [--quick]``.

* cost per step against particle count (a block of still water in a box, h = 2 spacings,
  about 28-33 neighbours), particle-steps per second, bytes per particle;
* SPlisHSPlasH's WCSPH on the same block, when ``benchmarks/splishsplash_runner.py`` can run
  (optional: ``pip install pysplishsplash`` in another venv, path in $SPLISHSPLASH_PYTHON);
* the dam break against Martin & Moyce, with the paper's fixed 1 ms / h = spacing beside it.

Writes the ``simulate`` section of docs/performance.md and docs/sph_*.png.
"""
from __future__ import annotations

import json
import os
import resource
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from benchmarks._common import DOCS, ROOT, machine, write_section
from vidfluid_cli.sph.neighbours import count_neighbours, sort_by_cell
from vidfluid_cli.scenarios.volumes import lattice_block
from vidfluid_cli.config import SimulateConfig
from vidfluid_cli.sph.constants import G
from vidfluid_cli.sph.solver import WCSPHSolver
from vidfluid_cli.sph.state import FluidState
from vidfluid_cli.stages.simulate import solver_params


def block(n_target: int, dx: float = 0.01):
    """A cube of ~n_target particles in a box twice as wide, and the solver for it."""
    side = max(int(round(n_target ** (1 / 3))), 4)
    pos = lattice_block([0, 0, 0], [side * dx] * 3, dx)
    c = 10 * np.sqrt(2 * G * side * dx)
    # the simulate stage's defaults, built as the stage builds them
    params = solver_params(SimulateConfig(), spacing=dx, sound_speed=c)
    solver = WCSPHSolver([0, 0, 0], [side * dx, side * dx, 1.5 * side * dx], params)
    return solver, FluidState(pos, np.zeros_like(pos), solver.mass)


def time_steps(solver, state, steps: int, repeats: int = 3) -> float:
    """Median seconds per sub-step (after a warm-up step)."""
    solver.step(state, 1.0)
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(steps):
            solver.step(state, 1.0)
        times.append((time.perf_counter() - t0) / steps)
    return float(np.median(times))


def neighbours(solver, state) -> float:
    order, cs = sort_by_cell(state.position, solver.grid)
    p = np.ascontiguousarray(state.position[order])
    g = solver.grid
    return float(count_neighbours(p, cs, g.origin, 1 / g.cell, g.dims, solver.h, p).mean() - 1)


def state_bytes(state: FluidState, solver) -> float:
    """Bytes per particle held across a step: state arrays + sort buffers (order, cell ids)."""
    per = sum(getattr(state, f).nbytes for f in ("position", "velocity", "mass", "density",
                                                 "pressure", "acceleration", "origin",
                                                 "active")) / state.n
    return per + 16 + 8 * solver.grid.n_cells / state.n


def splishsplash(n: int, steps: int) -> dict | None:
    py = os.environ.get("SPLISHSPLASH_PYTHON", str(ROOT / ".venv-sps" / "bin" / "python"))
    runner = ROOT / "benchmarks" / "splishsplash_runner.py"
    if not Path(py).exists():
        return None
    env = dict(os.environ, LD_PRELOAD="/lib/x86_64-linux-gnu/libGLdispatch.so.0")
    try:
        out = subprocess.run([py, str(runner), str(n), str(steps)], capture_output=True,
                             text=True, timeout=900, env=env)
    except subprocess.TimeoutExpired:
        return None
    for line in out.stdout.splitlines()[::-1]:
        if line.startswith("{"):
            return json.loads(line)
    print(out.stdout[-2000:], out.stderr[-2000:], file=sys.stderr)
    return None


def main() -> None:
    quick = "--quick" in sys.argv
    passes = int(sys.argv[sys.argv.index("--passes") + 1]) if "--passes" in sys.argv else 1
    sizes = [10_000, 30_000, 100_000] if quick else [10_000, 30_000, 100_000, 200_000, 300_000]
    rows = []
    ratios: dict[int, list[float]] = {}
    first_rss: dict[int, float] = {}
    for k in range(passes):
        # passes over all sizes, each size's two solvers back to back: the ratio per pass is
        # side by side, and the median over passes smooths the shared machine's load
        for n in sizes:
            rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
            solver, state = block(n)
            steps = 10 if state.n <= 50_000 else 4
            sec = time_steps(solver, state, steps)
            rss1 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
            sps = splishsplash(state.n, 20) if "--no-sps" not in sys.argv else None
            row = dict(n=state.n, sec=sec, mps=state.n / sec / 1e6,
                       nb=neighbours(solver, state), bpp=state_bytes(state, solver),
                       rss_bpp=max(rss1 - rss0, 0) * 1024 / state.n, sps=sps)
            if sps:
                ratios.setdefault(state.n, []).append(
                    row["mps"] / (sps["particle_steps_per_s"] / 1e6))
            if k == 0:
                # the process's peak RSS grows only in the first pass (later passes reuse it)
                first_rss[state.n] = row["rss_bpp"]
            if k == passes - 1:
                rows.append(dict(row, rss_bpp=first_rss[state.n]))
            print(row, flush=True)
    lines = [f"Measured on: {machine()} (medians of 3 repeats; both solvers in the same run, "
             "one after the other at each size).",
             "Command: `SPLISHSPLASH_PYTHON=<venv with pysplishsplash>/bin/python "
             + "".join(f"{v}={os.environ[v]} " for v in ("NUMBA_NUM_THREADS", "OMP_NUM_THREADS")
                       if v in os.environ)
             + ".venv/bin/python -m benchmarks.bench_sph" + (" --quick" if quick else "")
             + (f" --passes {passes}" if passes > 1 else "") + f"` (load {os.getloadavg()[0]:.1f} "
             "at the end, the machine shared with other sessions).",
             "vidfluid at the simulate stage's defaults (Müller 2003 kernels, h = 2 spacings, "
             "Monaghan pressure and artificial viscosity, Akinci walls with hydrostatic wall "
             "pressure, gradient correction); SPlisHSPlasH 2.19 WCSPH, float32, same neighbour "
             "count, block of water falling in a box.",
             "",
             "| particles | neighbours | ms / step | M particle-steps/s | SPlisHSPlasH WCSPH M/s |"
             " ratio | bytes / particle (arrays) | peak RSS growth / particle |",
             "| --- | --- | --- | --- | --- | --- | --- | --- |"]
    for r in rows:
        s = r["sps"]
        s_m = (f"{s['particle_steps_per_s'] / 1e6:.2f} ({s['particles']} particles)" if s
               else "n/a")
        ratio = f"{r['mps'] / (s['particle_steps_per_s'] / 1e6):.2f}" if s else "n/a"
        lines.append(f"| {r['n']} | {r['nb']:.1f} | {r['sec'] * 1e3:.1f} | {r['mps']:.2f} | "
                     f"{s_m} | {ratio} | {r['bpp']:.0f} | {r['rss_bpp']:.0f} |")
    if passes > 1 and ratios:
        lines += ["", f"Ratio vidfluid / SPlisHSPlasH per pass ({passes} passes; the table is the "
                  "last) and its median: " + "; ".join(
                      f"{n}: " + ", ".join(f"{x:.2f}" for x in v) + f" (**{np.median(v):.2f}**)"
                      for n, v in ratios.items()) + "."]
    _chart(rows)
    lines += ["", "![cost per step](sph_cost.png)"]
    write_section("simulate", "\n".join(lines))


def _chart(rows) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    n = np.array([r["n"] for r in rows])
    ms = np.array([r["sec"] * 1e3 for r in rows])
    fig, ax = plt.subplots(figsize=(6, 4))
    ax.loglog(n, ms, "o-", label="vidfluid WCSPH (numba)")
    sps = [(r["n"], r["n"] / r["sps"]["particle_steps_per_s"] * 1e3) for r in rows if r["sps"]]
    if sps:
        a = np.array(sps)
        ax.loglog(a[:, 0], a[:, 1], "s--", label="SPlisHSPlasH WCSPH")
    ax.loglog(n, ms[0] * n / n[0], ":", color="grey", label="linear in N")
    ax.set_xlabel("particles")
    ax.set_ylabel("ms per sub-step")
    ax.legend()
    ax.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    fig.savefig(DOCS / "sph_cost.png", dpi=110)


if __name__ == "__main__":
    main()
