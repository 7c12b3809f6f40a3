"""What the USD file costs the ``mesh`` stage on the demo (issue 16: "writing the USD for the demo
takes less than 10 % of the mesh stage's time").

Each run is a fresh Python process (so the USD library's import, which ``mesh.run`` does when
``mesh.usd`` is on, is paid as a user pays it) timing ``mesh.run`` on the demo's SIM.h5 with the
demo's config, USD on and off alternately; the stage's wall time and its ``timing_s.usd`` (the
time the stage spends in its USD calls: starting the writer process, handing it each frame's
particles, waiting for the last frames and the last save) and ``timing_s.usd_process_cpu`` (the
writer process's own CPU seconds, spent beside the stage) are taken from each run. The demo is made first when
``--workdir`` holds none (``vidfluid synth`` + ``vidfluid run configs/demo.yaml``, as ``make demo``).

Run: ``.venv/bin/python -m benchmarks.bench_export_usd [--workdir demo] [--rounds 3]`` (writes the
``usd-export`` section of docs/performance.md).
"""
from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from statistics import median

from ._common import ROOT, machine, write_section

#: one timed mesh stage in a fresh process: prints its wall seconds and timing_s as JSON
_ONE_RUN = """
import json, sys, time
if sys.argv[5]:  # another revision first: ahead of the working tree (the cwd) and the install
    sys.path.insert(0, sys.argv[5])
from pathlib import Path
import vidfluid_cli
from vidfluid_cli.config import load_config
from vidfluid_cli.stages import mesh
sim, out, config, usd = sys.argv[1], sys.argv[2], sys.argv[3], sys.argv[4] == "1"
cfg = load_config(Path(config))
t0 = time.perf_counter()
mesh.run(Path(sim), Path(out), cfg, usd=usd, overwrite=True)
wall = time.perf_counter() - t0
manifest = json.loads((Path(out) / "manifest.json").read_text())
print(json.dumps(dict(wall=wall, timing=manifest["timing_s"], package=vidfluid_cli.__file__)))
"""


#: a run counts as quiet when the rest of the machine kept less than this many cores busy
QUIET = 0.25


def _demo(workdir: Path) -> Path:
    """The demo's SIM.h5 under ``workdir``, made as ``make demo`` makes it when missing."""
    sim = workdir / "work" / "SIM.h5"
    if not sim.exists():
        exe = Path(sys.executable).with_name("vidfluid")
        subprocess.run([exe, "synth", workdir / "clip", "--kind", "waves", "--preset", "demo"],
                       check=True, cwd=ROOT)
        subprocess.run([exe, "run", ROOT / "configs" / "demo.yaml", "--input",
                        workdir / "clip" / "clip.mkv", "--workdir", workdir / "work"],
                       check=True, cwd=ROOT)
    return sim


def _busy_seconds() -> float:
    """CPU seconds the whole machine has been busy (all cores, /proc/stat), or nan."""
    try:
        fields = Path("/proc/stat").read_text().splitlines()[0].split()[1:]
    except OSError:
        return float("nan")
    ticks = [int(x) for x in fields]
    busy = sum(ticks[:8]) - ticks[3] - ticks[4]  # all but idle and iowait (guest is in user)
    return busy / os.sysconf("SC_CLK_TCK")


def _one(sim: Path, out: Path, usd: bool, source: Path | None = None) -> dict:
    busy0, own0 = _busy_seconds(), resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    res = subprocess.run([sys.executable, "-c", _ONE_RUN, str(sim), str(out),
                          str(ROOT / "configs" / "demo.yaml"), "1" if usd else "0",
                          str(Path(source).resolve()) if source is not None else ""],
                         check=True, capture_output=True, text=True, cwd=ROOT)
    wall = time.perf_counter() - t0
    busy, own = _busy_seconds() - busy0, resource.getrusage(resource.RUSAGE_CHILDREN)
    own_cpu = (own.ru_utime - own0.ru_utime) + (own.ru_stime - own0.ru_stime)
    r = json.loads(res.stdout.strip().splitlines()[-1])
    want = Path(source).resolve() if source is not None else ROOT
    if not Path(r["package"]).resolve().is_relative_to(want):  # the run measured what it says
        raise RuntimeError(f"the run imported {r['package']}, not the package under {want}")
    # what the rest of the machine ran meanwhile, in cores: the CPU the machine was busy minus
    # this run's own (the process and its USD writer)
    r["load"] = max(busy - own_cpu, 0.0) / wall
    r["cpu"] = own_cpu
    return r


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--workdir", type=Path, default=ROOT / "demo")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--no-write", action="store_true")
    ap.add_argument("--compare", type=Path, default=None,
                    help="a folder holding another revision's vidfluid_cli (e.g. `git archive "
                         "REV vidfluid_cli | tar -x -C DIR`): its USD-on run joins each round")
    args = ap.parse_args(argv)
    sim = _demo(args.workdir.resolve())
    rows, others = [], []
    with tempfile.TemporaryDirectory(prefix="bench_usd_") as tmp:
        _one(sim, Path(tmp) / "warm", True)  # numba's cache and the page cache, not counted
        if args.compare:  # the other revision's numba cache too (it compiles on its first run)
            _one(sim, Path(tmp) / "warm_cmp", True, args.compare)
        for k in range(args.rounds):
            off = _one(sim, Path(tmp) / f"off{k}", False)
            on = _one(sim, Path(tmp) / f"on{k}", True)
            other = (_one(sim, Path(tmp) / f"cmp{k}", True, args.compare)
                     if args.compare else None)
            rows.append((off, on))
            others.append(other)
            print(k, json.dumps(dict(off=off["wall"], on=on["wall"], usd=on["timing"]["usd"],
                                     compare=other and other["wall"])), flush=True)
        size = (Path(tmp) / f"on{args.rounds - 1}" / "scene.usdc").stat().st_size
    share = [(on["wall"] - off["wall"]) / on["wall"] for off, on in rows]
    md = ["Command: `.venv/bin/python -m benchmarks.bench_export_usd --rounds "
          f"{args.rounds}" + (f" --compare {args.compare}" if args.compare else "")
          + f"`. Machine: {machine()}; NUMBA_NUM_THREADS="
          f"{os.environ.get('NUMBA_NUM_THREADS', 'all')}. The demo's `mesh` stage (40 frames, "
          "configs/demo.yaml: preview render on), each run a fresh process timing `mesh.run` "
          "(the USD file written by its child process, store/usdfile.py), USD off and on "
          "alternately; "
          f"`scene.usdc` {size / 1e6:.1f} MB. (others): the cores the rest of the machine "
          "kept busy during the run (/proc/stat's busy time minus the run's own CPU, over its "
          "wall time; 0 = the 2 cores were the run's alone).", "",
          "| round | stage, USD off (others) | stage, USD on (others) | `timing_s.usd` | "
          "writer process CPU | USD's share of the stage (on - off) / on |",
          "|---|---|---|---|---|---|"]
    for k, ((off, on), s) in enumerate(zip(rows, share)):
        md.append(f"| {k + 1} | {off['wall']:.2f} s ({off['load']:.1f}) | {on['wall']:.2f} s "
                  f"({on['load']:.1f}) | {on['timing']['usd']:.3f} s | "
                  f"{on['timing'].get('usd_process_cpu', 0.0):.2f} s | {100 * s:.0f} % |")
    md.append(f"| median | {median(o['wall'] for o, _ in rows):.2f} s | "
              f"{median(o['wall'] for _, o in rows):.2f} s | "
              f"{median(o['timing']['usd'] for _, o in rows):.3f} s | "
              f"{median(o['timing'].get('usd_process_cpu', 0.0) for _, o in rows):.2f} s | "
              f"**{100 * median(share):.0f} %** |")
    quiet = [k for k, (off, on) in enumerate(rows)
             if max(off["load"], on["load"]) < QUIET
             and (not args.compare or others[k]["load"] < QUIET)]
    md += ["", f"Rounds in which the rest of the machine kept less than {QUIET} of a core busy "
           f"during every run: {len(quiet)} of {len(rows)}"
           + (f"; their median share **{100 * median(share[k] for k in quiet):.0f} %**"
              + (f", the compared revision's "
                 f"{100 * median((others[k]['wall'] - rows[k][0]['wall']) / others[k]['wall'] for k in quiet):.0f} %"
                 if args.compare else "") if quiet else "") + "."]
    if args.compare:
        cmp_share = [(o["wall"] - off["wall"]) / o["wall"] for (off, _), o in zip(rows, others)]
        md += ["", f"Compared, in the same rounds: `--compare {args.compare}` with USD on: "
               + ", ".join(f"{o['wall']:.2f} s ({o['load']:.1f})" for o in others)
               + f"; its share of the stage, median **{100 * median(cmp_share):.0f} %**"
               f" (rounds: {', '.join(f'{100 * c:.0f} %' for c in cmp_share)})."]
    print("\n".join(md))
    if not args.no_write:
        write_section("usd-export", "\n".join(md))


if __name__ == "__main__":
    main()
