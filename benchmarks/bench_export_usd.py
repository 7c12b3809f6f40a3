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
import subprocess
import sys
import tempfile
from pathlib import Path
from statistics import median

from ._common import ROOT, machine, write_section

#: one timed mesh stage in a fresh process: prints its wall seconds and timing_s as JSON
_ONE_RUN = """
import json, sys, time
from pathlib import Path
from vidfluid_cli.config import load_config
from vidfluid_cli.stages import mesh
sim, out, config, usd = sys.argv[1], sys.argv[2], sys.argv[3], sys.argv[4] == "1"
cfg = load_config(Path(config))
t0 = time.perf_counter()
mesh.run(Path(sim), Path(out), cfg, usd=usd, overwrite=True)
wall = time.perf_counter() - t0
manifest = json.loads((Path(out) / "manifest.json").read_text())
print(json.dumps(dict(wall=wall, timing=manifest["timing_s"])))
"""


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


def _one(sim: Path, out: Path, usd: bool) -> dict:
    res = subprocess.run([sys.executable, "-c", _ONE_RUN, str(sim), str(out),
                          str(ROOT / "configs" / "demo.yaml"), "1" if usd else "0"],
                         check=True, capture_output=True, text=True, cwd=ROOT)
    r = json.loads(res.stdout.strip().splitlines()[-1])
    r["load"] = os.getloadavg()[0]
    return r


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--workdir", type=Path, default=ROOT / "demo")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--no-write", action="store_true")
    args = ap.parse_args(argv)
    sim = _demo(args.workdir.resolve())
    rows = []
    with tempfile.TemporaryDirectory(prefix="bench_usd_") as tmp:
        _one(sim, Path(tmp) / "warm", True)  # numba's cache and the page cache, not counted
        for k in range(args.rounds):
            off = _one(sim, Path(tmp) / f"off{k}", False)
            on = _one(sim, Path(tmp) / f"on{k}", True)
            rows.append((off, on))
            print(k, json.dumps(dict(off=off["wall"], on=on["wall"], usd=on["timing"]["usd"])),
                  flush=True)
        size = (Path(tmp) / f"on{args.rounds - 1}" / "scene.usdc").stat().st_size
    share = [(on["wall"] - off["wall"]) / on["wall"] for off, on in rows]
    md = ["Command: `.venv/bin/python -m benchmarks.bench_export_usd --rounds "
          f"{args.rounds}`. Machine: {machine()}; NUMBA_NUM_THREADS="
          f"{os.environ.get('NUMBA_NUM_THREADS', 'all')}. The demo's `mesh` stage (40 frames, "
          "configs/demo.yaml: preview render on), each run a fresh process timing `mesh.run` "
          "(the USD file written by its child process, store/usdfile.py), USD off and on "
          "alternately; "
          f"`scene.usdc` {size / 1e6:.1f} MB.", "",
          "| round | stage, USD off (load) | stage, USD on (load) | `timing_s.usd` | "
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
    print("\n".join(md))
    if not args.no_write:
        write_section("usd-export", "\n".join(md))


if __name__ == "__main__":
    main()
