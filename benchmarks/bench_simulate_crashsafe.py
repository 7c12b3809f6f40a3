"""Cost of simulate's crash-safe output (issue 18): the same simulate before and after, interleaved.

Run (the demo's VOLUME.h5 from ``make demo``'s config, and a source tree of the code before the
change, e.g. ``git archive <commit> | tar -x -C /tmp/before``)::

    NUMBA_NUM_THREADS=1 .venv/bin/python -m benchmarks.bench_simulate_crashsafe \\
        --volume demo/work/VOLUME.h5 --config configs/demo.yaml --before /tmp/before \\
        [--after /tmp/after] [--rounds 3] [--warmup 1] [--frames N]

Each round runs ``vidfluid -v simulate VOLUME -o OUT --config CONFIG --overwrite`` once with the
old code (``PYTHONPATH=BEFORE``) and once with this tree, alternating which goes first, and
records wall time and the child's user + system CPU time (``wait4``; less sensitive to the
other jobs of a shared machine than wall time). For this tree it also reads the stage's log
line "assembled from N frames in A s (the sidecar's frame writes took W s)". Prints a Markdown
table and the medians; the outputs of both are compared dataset by dataset.
"""
from __future__ import annotations

import argparse
import os
import re
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import h5py
import numpy as np

ASSEMBLED = re.compile(r"assembled from (\d+) frames in ([\d.]+) s \(the sidecar's frame "
                       r"writes took ([\d.]+) s\)")


def run_once(volume: Path, config: Path, out: Path, frames: int | None,
             pythonpath: str | None) -> dict:
    """One simulate in a subprocess: wall s, CPU s, and (this tree) assembly/frame-write s."""
    env = dict(os.environ, NUMBA_NUM_THREADS=os.environ.get("NUMBA_NUM_THREADS", "1"))
    env.pop("PYTHONPATH", None)
    if pythonpath:
        env["PYTHONPATH"] = pythonpath
    args = [sys.executable, "-m", "vidfluid_cli.cli", "-v", "simulate", str(volume), "-o",
            str(out), "--config", str(config), "--overwrite"]
    if frames is not None:
        args += ["--frames", str(frames)]
    err = out.with_suffix(".log")
    t0 = time.perf_counter()
    with open(err, "wb") as fe:
        p = subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=fe, env=env,
                             cwd=tempfile.gettempdir())
        _, status, usage = os.wait4(p.pid, 0)
    wall = time.perf_counter() - t0
    if os.waitstatus_to_exitcode(status) != 0:
        raise SystemExit(f"simulate failed: {err.read_text()[-2000:]}")
    text = err.read_text(errors="replace")
    m = ASSEMBLED.search(text)
    return dict(wall=wall, cpu=usage.ru_utime + usage.ru_stime,
                assembly=float(m.group(2)) if m else None,
                frame_writes=float(m.group(3)) if m else None,
                frames=int(m.group(1)) if m else None)


def same_datasets(a: Path, b: Path) -> list[str]:
    """Names of the datasets that differ between two SIM.h5 (empty: identical data)."""
    def names(f):
        out = []
        f.visititems(lambda n, o: out.append(n) if isinstance(o, h5py.Dataset) else None)
        return sorted(out)
    bad = []
    with h5py.File(a) as fa, h5py.File(b) as fb:
        if names(fa) != names(fb):
            return ["dataset names differ"]
        for n in names(fa):
            x, y = fa[n][()], fb[n][()]
            if x.shape != y.shape or x.dtype != y.dtype or not np.array_equal(x, y,
                                                                               equal_nan=True):
                bad.append(n)
    return bad


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--volume", type=Path, required=True)
    ap.add_argument("--config", type=Path, required=True)
    ap.add_argument("--before", type=Path, required=True, help="source tree of the old code")
    ap.add_argument("--after", type=Path, default=None,
                    help="source tree of the new code (default: the installed vidfluid_cli)")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--frames", type=int, default=None)
    ap.add_argument("--warmup", type=int, default=1,
                    help="uncounted runs of each code first (numba compiles its cache on the "
                         "first run of a fresh source tree)")
    ap.add_argument("--out", type=Path, default=Path(tempfile.gettempdir()) / "bench_crashsafe")
    a = ap.parse_args(argv)
    a.out.mkdir(parents=True, exist_ok=True)
    volume, config = a.volume.resolve(), a.config.resolve()
    rows = []
    for which, tree in (("before", a.before), ("after", a.after)):
        for _ in range(a.warmup):
            run_once(volume, config, a.out / f"{which}.h5", a.frames,
                     str(tree.resolve()) if tree else None)
    for r in range(a.rounds):
        order = ("before", "after") if r % 2 == 0 else ("after", "before")
        for which in order:
            res = run_once(volume, config, a.out / f"{which}.h5", a.frames,
                           str(a.before.resolve()) if which == "before"
                           else (str(a.after.resolve()) if a.after else None))
            res.update(round=r, code=which)
            rows.append(res)
            print(f"round {r} {which}: wall {res['wall']:.1f} s, cpu {res['cpu']:.1f} s"
                  + (f", frame writes {res['frame_writes']:.3f} s, assembly "
                     f"{res['assembly']:.3f} s ({res['frames']} frames)"
                     if res["assembly"] is not None else ""), flush=True)
    diff = same_datasets(a.out / "before.h5", a.out / "after.h5")
    med = {c: {k: statistics.median(x[k] for x in rows if x["code"] == c)
               for k in ("wall", "cpu")} for c in ("before", "after")}
    after = [x for x in rows if x["code"] == "after"]
    asm = statistics.median(x["assembly"] for x in after)
    fw = statistics.median(x["frame_writes"] for x in after)
    print("\n| code | wall s (median) | CPU s (median) | sidecar frame writes s | assembly s |")
    print("| --- | --- | --- | --- | --- |")
    print(f"| before (in-place append) | {med['before']['wall']:.1f} | "
          f"{med['before']['cpu']:.1f} | | |")
    print(f"| after (sidecar + assembly) | {med['after']['wall']:.1f} | "
          f"{med['after']['cpu']:.1f} | {fw:.3f} | {asm:.3f} |")
    print(f"\nwall {100 * (med['after']['wall'] / med['before']['wall'] - 1):+.1f} %, CPU "
          f"{100 * (med['after']['cpu'] / med['before']['cpu'] - 1):+.1f} %; frame writes + "
          f"assembly = {100 * (fw + asm) / med['after']['wall']:.2f} % of the after wall time; "
          f"datasets differing before/after: {diff or 'none'}")


if __name__ == "__main__":
    main()
