"""Robustness: random solids scenes through ``vidfluid simulate`` at the defaults (issue 12).

Run: ``NUMBA_NUM_THREADS=1 .venv/bin/python -m benchmarks.bench_random_scenes [--scenes 200]
[--seconds 0.5] [--seed 0]``. Writes the ``random_scenes`` section of docs/rigid.md.

Each scene (:func:`vidfluid_cli.scenarios.tank.random_scene`: 1-3 boxes or spheres of 2-20
particle radii, density 100-3000, anywhere in the box grown by 15 % on every side, up to 3 m/s)
goes into a small tank of still water (2R = 1 cm, 16 x 16 cm floor, 3 cm deep, box 10 cm high,
a hand-written one-frame VOLUME.h5) and is simulated for ``--seconds`` with the CLI as a user
runs it (no config, no options but ``--frames``). Each must either run (exit 0) or be refused
(exit 2, one line); a blow-up (exit 1) or anything else is a finding.
"""
from __future__ import annotations

import argparse
import collections
import re
import tempfile
import time
from pathlib import Path

import numpy as np
import yaml
from click.testing import CliRunner

from benchmarks._common import DOCS, machine, write_section
from vidfluid_cli.cli.main import cli
from vidfluid_cli.scenarios.tank import random_scene
from vidfluid_cli.scenarios.volumes import lattice_block, write_volume

SPACING = 0.01
FPS = 20.0


def write_tank(path: Path, *, width: float = 0.16, depth: float = 0.03, height: float = 0.1,
               spacing: float = SPACING) -> tuple[np.ndarray, np.ndarray]:
    """A still tank VOLUME.h5; returns its box (domain_min, domain_max), m."""
    lo, hi = np.zeros(3), np.array([width, width, height])
    pos = lattice_block(lo, [width, width, depth], spacing)
    write_volume(path, pos, np.zeros_like(pos), particle_radius=spacing / 2, domain_min=lo,
                 domain_max=hi, fps=FPS, bed_depth_m=depth)
    return lo, hi


def run_scene(runner: CliRunner, volume: Path, scene: dict, workdir: Path, frames: int):
    """``vidfluid simulate`` one scene; returns (outcome, message, seconds).

    outcome: ``ran`` (exit 0), ``refused`` (exit 2), ``blew_up`` (exit 1, unstable) or
    ``error`` (anything else).
    """
    scene_path = workdir / "scene.yaml"
    scene_path.write_text(yaml.safe_dump(scene, sort_keys=False))
    out = workdir / "SIM.h5"
    t0 = time.perf_counter()
    r = runner.invoke(cli, ["simulate", str(volume), "-o", str(out), "--scene", str(scene_path),
                            "--frames", str(frames), "--overwrite"])
    secs = time.perf_counter() - t0
    err = (r.stderr or "").strip().splitlines()
    msg = err[-1] if err else ""
    if r.exit_code == 0:
        return "ran", "", secs
    if r.exit_code == 2 and len(err) == 1 and msg.startswith("vidfluid: error:"):
        return "refused", msg, secs
    if r.exit_code == 1 and "unstable" in msg:
        return "blew_up", msg, secs
    return "error", f"exit {r.exit_code}: {msg or r.exception!r}", secs


def reason_of(message: str) -> str:
    """The kind of a refusal, for the table (the message without its numbers and names)."""
    for key, text in (("outside the video's footprint", "outside the footprint"),
                      ("overlaps the bed", "overlaps the bed"),
                      ("wall (", "overlaps a side wall"), ("overlap (", "solids overlap"),
                      ("displace every fluid", "displaces all the water")):
        if key in message:
            return text
    return re.sub(r"[-0-9.e]+", "#", message.split("error:", 1)[-1]).strip()[:80]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--scenes", type=int, default=200)
    ap.add_argument("--seconds", type=float, default=0.5)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--no-docs", action="store_true", help="print only, leave docs/ alone")
    args = ap.parse_args()
    frames = max(1, int(round(args.seconds * FPS)))
    rng = np.random.default_rng(args.seed)
    runner = CliRunner()
    counts: collections.Counter = collections.Counter()
    reasons: collections.Counter = collections.Counter()
    findings, times = [], collections.defaultdict(list)
    t_all = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        lo, hi = write_tank(tmp / "VOLUME.h5")
        for i in range(args.scenes):
            scene = random_scene(rng, domain_min=lo, domain_max=hi, particle_radius=SPACING / 2)
            outcome, msg, secs = run_scene(runner, tmp / "VOLUME.h5", scene, tmp, frames)
            counts[outcome] += 1
            times[outcome].append(secs)
            if outcome == "refused":
                reasons[reason_of(msg)] += 1
            elif outcome != "ran":
                findings.append((i, outcome, msg, scene))
            print(f"{i:4d} {outcome:8s} {secs:6.1f} s {msg[:300]}", flush=True)
    total = time.perf_counter() - t_all
    lines = [f"{args.scenes} random scenes (seed {args.seed}), {args.seconds} s each in a 16 x 16 "
             f"x 10 cm tank 3 cm deep at 2R = 1 cm, `vidfluid simulate` at the defaults; "
             f"{machine()}, NUMBA_NUM_THREADS=1, {total / 60:.1f} min in all "
             f"(`python -m benchmarks.bench_random_scenes`).", "",
             "| outcome | scenes | median s per scene |", "|---|---|---|"]
    for k in ("ran", "refused", "blew_up", "error"):
        med = f"{np.median(times[k]):.1f}" if times[k] else "-"
        lines.append(f"| {k} | {counts[k]} | {med} |")
    lines += ["", "Refusals (exit 2, one line):", ""]
    lines += [f"- {k}: {v}" for k, v in reasons.most_common()]
    if findings:
        lines += ["", "Findings (neither ran nor refused):", ""]
        lines += [f"- scene {i}: {o}: {m}" for i, o, m, _ in findings]
    text = "\n".join(lines)
    print(text)
    for i, o, m, s in findings:
        print(i, o, yaml.safe_dump(s, default_flow_style=True))
    if not args.no_docs:
        write_section("random_scenes", text, DOCS / "rigid.md")


if __name__ == "__main__":
    main()
