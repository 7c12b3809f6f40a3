"""SPH step time at the simulate stage's defaults, for a before/after comparison of two trees.

    git archive <commit> vidfluid_cli | tar -x -C /tmp/before
    PYTHONPATH=/tmp/before NUMBA_NUM_THREADS=2 .venv/bin/python benchmarks/bench_sph_terms.py before 30000 100000
    NUMBA_NUM_THREADS=2 .venv/bin/python benchmarks/bench_sph_terms.py after 30000 100000

(alternate the two a few times on a shared machine). Two scenes per size: a block of still water
in a box 1.5 x its height, and a block falling from 1.5 x its height in a box 1.5 x wider; 3
warm-up sub-steps, then 9 timed ones: prints the median wall time, the minimum and the median
process (CPU) time per sub-step, ms. The final positions, velocities and densities go to
$OUT_DIR (default /tmp) as ``sph_terms_<label>_<scene>_<n>.npy``, so the two trees' results can
be compared bit for bit.
"""
from __future__ import annotations

import os
import sys
import time

import numpy as np

from vidfluid_cli.config import SimulateConfig
from vidfluid_cli.scenarios.volumes import lattice_block
from vidfluid_cli.sph.solver import WCSPHSolver
from vidfluid_cli.sph.state import FluidState
from vidfluid_cli.stages.simulate import solver_params


def scene(kind: str, n: int, dx: float = 0.01):
    """Positions (N, 3) m and the box (lo, hi) of the still or falling block of ~n particles."""
    side = max(int(round(n ** (1 / 3))), 4)
    size = side * dx
    if kind == "still":
        return lattice_block([0, 0, 0], [size] * 3, dx), [0, 0, 0], [size, size, 1.5 * size]
    pos = lattice_block([0.25 * size, 0.25 * size, 1.5 * size],
                        [1.25 * size, 1.25 * size, 2.5 * size], dx)
    return pos, [0, 0, 0], [1.5 * size, 1.5 * size, 2.6 * size]


def main(label: str, sizes: list[int], dx: float = 0.01) -> None:
    out_dir = os.environ.get("OUT_DIR", "/tmp")
    for n in sizes:
        for kind in ("still", "fall"):
            pos, lo, hi = scene(kind, n, dx)
            # g written out: the tree measured before may predate sph.constants
            c = 10 * np.sqrt(2 * 9.81 * pos[:, 2].max())
            solver = WCSPHSolver(lo, hi, solver_params(SimulateConfig(), spacing=dx,
                                                       sound_speed=c))
            state = FluidState(pos, np.zeros_like(pos), solver.mass)
            for _ in range(3):
                solver.step(state, 1.0)
            wall, cpu = [], []
            for _ in range(9):
                t0, c0 = time.perf_counter(), time.process_time()
                solver.step(state, 1.0)
                wall.append(time.perf_counter() - t0)
                cpu.append(time.process_time() - c0)
            np.save(os.path.join(out_dir, f"sph_terms_{label}_{kind}_{n}.npy"),
                    np.concatenate([state.position, state.velocity, state.density[:, None]], 1))
            print(label, kind, state.n, f"wall {1e3 * np.median(wall):.1f}",
                  f"min {1e3 * min(wall):.1f}", f"cpu {1e3 * np.median(cpu):.1f}", flush=True)


if __name__ == "__main__":
    main(sys.argv[1], [int(a) for a in sys.argv[2:]] or [30000, 100000])
