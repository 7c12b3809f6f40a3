"""The coupling's cost per sub-step in instructions, which a loaded machine cannot disturb:
``NUMBA_NUM_THREADS=1 .venv/bin/python -m benchmarks.bench_coupling_instructions
[--sides 16 32] [--steps 5] [--no-docs]``.

The scenes of :mod:`benchmarks.bench_kinematic` (a tank of N fluid particles, one cube of 5 %
of N half immersed in the middle: free (density 500), ``fixed: true`` or scripted, at the
stage's solver defaults). Each kind runs in its own ``valgrind --tool=callgrind`` process: after
two warm-up sub-steps of each (collection off), ``steps`` sub-steps of the fluid alone run
inside ``map`` and ``steps`` sub-steps with the solid inside ``filter``, and callgrind collects
only inside CPython's ``map_next`` and ``filter_next`` (``--toggle-collect``), so the two
inclusive counts are exactly the instructions of those sub-steps (interpreter included). The
coupling cost is (I_with - I_without) / I_without. Instructions are not seconds (cache misses
and branch costs differ), but they do not move with the load. Needs valgrind; writes the
``coupling-instructions`` section of docs/performance.md.
"""
from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from benchmarks._common import machine, write_section

KINDS = ("free", "fixed", "scripted")


def child(kind: str, n_side: int, steps: int) -> None:
    """Run inside callgrind: the fluid's sub-steps under map, the coupled ones under filter."""
    from benchmarks.bench_kinematic import _setup
    solver, fluid, hook = _setup(n_side, kind)
    plain, coupled = fluid.copy(), fluid.copy()
    dt = 2e-4
    for _ in range(2):  # compile (from numba's cache) and warm, outside the collection
        solver.step(plain, dt)
        solver.step(coupled, dt, hook)
    list(map(lambda _: solver.step(plain, dt), range(steps)))
    list(filter(lambda _: solver.step(coupled, dt, hook) is None, range(steps)))
    print(f"shell={len(hook._psi)} n={fluid.n}")


def inclusive(out_file: Path) -> dict:
    """Inclusive instruction counts of map_next and filter_next from callgrind_annotate."""
    text = subprocess.run(["callgrind_annotate", "--inclusive=yes", str(out_file)],
                          capture_output=True, text=True, check=True).stdout
    found = {}
    for name in ("map_next", "filter_next"):
        m = re.search(r"^\s*([\d,]+)\s.*bltinmodule\.c:" + name + r"\b", text, re.M)
        if m is None:
            raise RuntimeError(f"{out_file}: no {name} in callgrind_annotate's output")
        found[name] = int(m.group(1).replace(",", ""))
    return found


def measure(kind: str, n_side: int, steps: int, folder: Path) -> dict:
    out = folder / f"cg.{kind}.{n_side}"
    env = dict(os.environ, NUMBA_NUM_THREADS="1")
    cmd = ["valgrind", "--tool=callgrind", f"--callgrind-out-file={out}",
           "--toggle-collect=map_next", "--toggle-collect=filter_next", sys.executable, "-m",
           "benchmarks.bench_coupling_instructions", "--child", kind, str(n_side), str(steps)]
    t0 = time.perf_counter()
    r = subprocess.run(cmd, capture_output=True, text=True, env=env,
                       cwd=Path(__file__).resolve().parents[1])
    if r.returncode != 0:
        raise RuntimeError(f"callgrind run failed: {r.stderr[-2000:]}")
    info = dict(kv.split("=") for kv in r.stdout.split()[-2:])
    counts = inclusive(out)
    plain, coupled = counts["map_next"] / steps, counts["filter_next"] / steps
    return dict(kind=kind, n=int(info["n"]), shell=int(info["shell"]), plain=plain,
                coupled=coupled, ratio=(coupled - plain) / plain,
                seconds=time.perf_counter() - t0)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--sides", type=int, nargs="+", default=[16, 32])
    ap.add_argument("--steps", type=int, default=5)
    ap.add_argument("--no-docs", action="store_true")
    ap.add_argument("--child", nargs=3, metavar=("KIND", "SIDE", "STEPS"), help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if a.child:
        child(a.child[0], int(a.child[1]), int(a.child[2]))
        return
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for n_side in a.sides:
            for kind in KINDS:
                rows.append(measure(kind, n_side, a.steps, Path(tmp)))
                print(rows[-1], flush=True)
    lines = [f"Measured on: {machine()}.",
             f"Command: `.venv/bin/python -m benchmarks.bench_coupling_instructions --sides "
             f"{' '.join(map(str, a.sides))} --steps {a.steps}` (valgrind callgrind, "
             f"NUMBA_NUM_THREADS=1, instructions of {a.steps} sub-steps each, stage solver "
             f"defaults, bench_kinematic's scenes).", "",
             "| solid | fluid particles | solid shell particles | fluid step | with the solid | "
             "coupling cost |", "| --- | --- | --- | --- | --- | --- |"]
    for r in rows:
        lines.append(f"| {r['kind']} | {r['n']} | {r['shell']} | {r['plain'] / 1e6:.1f} M "
                     f"instr | {r['coupled'] / 1e6:.1f} M instr | {100 * r['ratio']:.1f} % |")
    text = "\n".join(lines)
    print(text)
    if not a.no_docs:
        write_section("coupling-instructions", text)


if __name__ == "__main__":
    main()
