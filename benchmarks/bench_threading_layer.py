"""Cost of one parallel launch as a process goes on, per numba threading layer (two threads).

Why vidfluid picks numba's "workqueue" layer (vidfluid_cli/__init__.py): each layer runs in a
fresh interpreter with ``NUMBA_THREADING_LAYER`` set and ``NUMBA_NUM_THREADS=2``, launches the
simulate stage's ``sph.wcsph.drift`` kernel on 2,000 particles (the size of the rigid-coupling
tanks) ``--blocks`` x ``--per-block`` times, and reports the wall and CPU microseconds per launch
of each block. A layer whose cost grows block by block leaves work behind per launch; a long run
(a simulate of many sub-steps, the test suite in one process) then crawls.

    NUMBA_NUM_THREADS=2 .venv/bin/python -m benchmarks.bench_threading_layer

Writes the "threading-layer" section of docs/performance.md.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys

from benchmarks._common import machine, write_section

CHILD = r"""
import json, sys, time
import numpy as np
import numba
from vidfluid_cli.sph.wcsph import drift
blocks, per_block = int(sys.argv[1]), int(sys.argv[2])
rng = np.random.default_rng(0)
pos = rng.random((2000, 3)); vel = np.zeros((2000, 3)); active = np.ones(2000, np.bool_)
lo, hi = np.zeros(3), np.ones(3)
drift(pos, vel, active, 1e-4, lo, hi)
rows = []
for _ in range(blocks):
    t0, c0 = time.perf_counter(), time.process_time()
    for _ in range(per_block):
        drift(pos, vel, active, 1e-4, lo, hi)
    rows.append(((time.perf_counter() - t0) / per_block * 1e6,
                 (time.process_time() - c0) / per_block * 1e6))
tbb = [l.split()[-1] for l in open("/proc/self/maps") if "libtbb.so" in l]
print(json.dumps(dict(layer=numba.threading_layer(), rows=rows, tbb=tbb[0] if tbb else "")))
"""


def run_layer(layer: str, blocks: int, per_block: int) -> dict | None:
    env = dict(os.environ, NUMBA_THREADING_LAYER=layer, NUMBA_NUM_THREADS="2")
    out = subprocess.run([sys.executable, "-c", CHILD, str(blocks), str(per_block)], env=env,
                         capture_output=True, text=True, timeout=1800)
    if out.returncode != 0:
        print(f"{layer}: not available ({out.stderr.strip().splitlines()[-1]})", file=sys.stderr)
        return None
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--blocks", type=int, default=8)
    ap.add_argument("--per-block", type=int, default=1000)
    ap.add_argument("--layers", default="tbb,omp,workqueue")
    args = ap.parse_args()
    load0 = os.getloadavg()[0]
    results = {}
    for layer in args.layers.split(","):
        r = run_layer(layer, args.blocks, args.per_block)
        if r:
            results[layer] = r
            print(layer, " ".join(f"{w:.0f}/{c:.0f}" for w, c in r["rows"]), r["tbb"],
                  flush=True)
    load1 = os.getloadavg()[0]
    head = "| layer | " + " | ".join(f"block {k + 1}" for k in range(args.blocks)) + " |"
    lines = [head, "|" + "---|" * (args.blocks + 1)]
    for layer, r in results.items():
        lines.append(f"| {layer} | " + " | ".join(f"{w:.0f} / {c:.0f}" for w, c in r["rows"])
                     + " |")
    tbb = next((r["tbb"] for r in results.values() if r["tbb"]), "none loaded")
    md = f"""## numba threading layer (`benchmarks/bench_threading_layer.py`)

Microseconds per launch (wall / CPU of the process) of the simulate stage's `sph.wcsph.drift`
kernel on 2,000 particles at `NUMBA_NUM_THREADS=2`, each layer in a fresh interpreter, in
consecutive blocks of {args.per_block} launches. Machine: {machine()}; TBB runtime: `{tbb}`;
load average {load0:.1f} at the start, {load1:.1f} at the end (shared with other sessions).
Command: `NUMBA_NUM_THREADS=2 .venv/bin/python -m benchmarks.bench_threading_layer`.

{chr(10).join(lines)}

numba builds a TBB `task_arena` for every parallel launch (its tbbpool.cpp); with this oneTBB
(Debian 12's libtbb12 2021.8, which Debian's Blender package pulls in) each launch leaves work
behind and the next one costs more, growing through 24,000 launches (24 blocks of 1,000 launches of a 3,000-element
loop: 8 us a launch in the first block, 1 ms in the 8th, 3-5 ms in the 21st-24th). In one long
pytest process the rigid-coupling tanks went from seconds to minutes a test, their two threads
at 100 % (tests/test_rigid_coupling.py alone, TBB, two threads, load 4-5: its tanks one after
another took 2, 33, 103 and 336 s); `py-spy dump --native` of the crawling test showed the main thread in
`tbb::task_arena::~task_arena` -> `tbb::detail::r1::terminate` -> `sched_yield` under numba's
`parallel_for`, called from `rigid.direct_forcing`. A fork reset it in one run (numba finalizes TBB's
scheduler before a fork); at one thread it stayed at 2 us a launch (no worker joins the arena).
The libtbb.so.12.20 of pip's `tbb` 2023.2.0 wheel (a side venv, through `LD_LIBRARY_PATH`)
stayed at 2 us a launch over 12 blocks. omp and workqueue vary with the machine's load (above:
13-365 and 31-243 us) but do not grow. GNU OpenMP ("omp") threads spin-wait, which a loaded
machine punishes: the two Archimedes tests of tests/test_rigid_coupling.py
(`NUMBA_THREADING_LAYER=<layer> NUMBA_NUM_THREADS=<n> .venv/bin/python -m pytest -q
-p no:cacheprovider tests/test_rigid_coupling.py -k archimedes`, pytest's time, runs one after
another) took 204 s on omp at two threads (load 4.5) against 45 s and 31 s on workqueue at two
threads (load 6.8, 4.2) and 36 s and 21 s at one thread (load 6.4, 3.8); in a second sequence at
load 2.7-3.3: omp 49.5 s, workqueue 16.6 s at two threads and 16.8 s at one, TBB 11.0 s at two
(a fresh process, before launches pile up: TBB is the fastest layer for a short run and the
slowest for a long one). So vidfluid sets
`NUMBA_THREADING_LAYER=workqueue` at two or more numba threads unless the caller sets it
(vidfluid_cli/__init__.py): a cost that does not grow, fork-safe (the USD writer forks); it is not
thread-safe, and vidfluid launches parallel kernels from one thread at a time (reconstruct's frame
workers run serial kernels only). At one thread (`NUMBA_NUM_THREADS=1`, what `make test`, CI and
the benchmarks run) it sets numba's `forksafe` order instead (TBB, a fork-safe OpenMP, else
workqueue): no worker joins the arena, so TBB does not grow there, and workqueue's launches cost
14-84 us at one thread against TBB's and OpenMP's 1-2 us (a 1,000-element prange kernel, 5,000
launches, load 1-2), which the active region's small kernels feel: the paper-scale auto run of
`benchmarks/bench_region.py` (49 intervals, `/usr/bin/time`-style wall and CPU of the stage call)
took 12.2 / 12.1 s wall on workqueue against 7.4 / 7.5 s on TBB at one thread, two rounds
interleaved at load 1-2.
"""
    write_section("threading-layer", md)


if __name__ == "__main__":
    main()
