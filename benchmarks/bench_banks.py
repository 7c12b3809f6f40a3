"""What the banks' walls cost: wall particles and simulate time on a channel clip.

Run: ``NUMBA_NUM_THREADS=1 .venv/bin/python -m benchmarks.bench_banks [COLSxROWS ...]``
(default ``64x48 128x96``). For each size: the synthetic wave clip (6 frames) with the slanted
channel mask of tests/test_banks.py scaled to the frame, and without a mask, run through
``vidfluid run --to volumize``; then ``simulate`` at the defaults (correction on) three times
each: the channel with its bank walls, the channel without them (the walls switched off: what
0.1 did, less the bank columns' particles) and the unmasked clip. Prints a markdown table
(docs/footage.md "Banks are walls").
"""
from __future__ import annotations

import os
import sys
import tempfile
import time
from pathlib import Path

import h5py
import numpy as np
import yaml


def _channel(rows: int, cols: int) -> list[list[float]]:
    """tests/test_banks.py's channel, scaled: banks on both sides, slanted."""
    a, b = round(6.5 / 64 * cols) + 0.5, round(22.5 / 64 * cols) + 0.5
    return [[a, -0.5], [cols - b, -0.5], [cols - 0.5, rows - 0.5], [b, rows - 0.5]]


def _prepare(root: Path, rows: int, cols: int) -> dict[str, Path]:
    from click.testing import CliRunner

    from vidfluid_cli.cli.main import cli
    from vidfluid_cli.synthetic import make_clip
    clip = make_clip(root / "clip", "waves", rows=rows, cols=cols, frames=6, container="mkv")
    out = {}
    for name, section in (("channel", {"mask": _channel(rows, cols)}), ("plain", {})):
        cfg = {"scene": {"fps": 25.0, "meters_per_pixel": 0.01, "bed_depth_m": 0.1,
                         "light_tilt_deg": 30.0, "light_slant_deg": 45.0},
               "input": {"path": str(clip / "clip.mkv"), **section},
               "workdir": str(root / name)}
        (root / f"{name}.yaml").write_text(yaml.safe_dump(cfg))
        r = CliRunner().invoke(cli, ["run", str(root / f"{name}.yaml"), "--to", "volumize"],
                               catch_exceptions=False)
        assert r.exit_code == 0, r.output
        out[name] = root / name / "VOLUME.h5"
    return out


def _simulate(volume: Path, out: Path, walls: bool) -> tuple[float, int, int]:
    """(seconds, fluid particles of frame 0, bank wall particles) of one default simulate."""
    from vidfluid_cli.config import load_config
    from vidfluid_cli.stages import simulate
    keep = simulate.add_bank_walls
    if not walls:
        simulate.add_bank_walls = lambda *a, **k: 0
    try:
        t0 = time.perf_counter()
        res = simulate.run(volume, out, load_config(None, {}), overwrite=True, progress=False)
        secs = time.perf_counter() - t0
    finally:
        simulate.add_bank_walls = keep
    with h5py.File(out, "r") as f:
        n0 = int(f["frame_offsets"][1])
    return secs, n0, int(res.extra["bank_wall_particles"])


def main(sizes: list[str]) -> None:
    env = os.environ.get("NUMBA_NUM_THREADS")
    print(f"NUMBA_NUM_THREADS={env}; simulate at the defaults, 5 intervals, median of 3\n")
    print("| clip | water | fluid particles | bank wall particles | simulate, s |")
    print("| --- | --- | --- | --- | --- |")
    for size in sizes:
        cols, rows = (int(x) for x in size.lower().split("x"))
        with tempfile.TemporaryDirectory() as tmp:
            vols = _prepare(Path(tmp), rows, cols)
            with h5py.File(vols["channel"], "r") as f:
                water = float(f["water_mask"][()].mean())
                grid = f"{f.attrs['cols']}x{f.attrs['rows']}"
            _simulate(vols["plain"], Path(tmp) / "warm.h5", True)  # compile
            for label, vol, walls, wfrac in (
                    (f"{cols}x{rows} channel (grid {grid}), bank walls", "channel", True, water),
                    (f"{cols}x{rows} channel, walls off (control)", "channel", False, water),
                    (f"{cols}x{rows} unmasked", "plain", True, 1.0)):
                runs = [_simulate(vols[vol], Path(tmp) / "s.h5", walls) for _ in range(3)]
                secs = float(np.median([r[0] for r in runs]))
                print(f"| {label} | {wfrac:.0%} | {runs[0][1]} | {runs[0][2]} | {secs:.2f} |")


if __name__ == "__main__":
    main(sys.argv[1:] or ["64x48", "128x96"])
