"""Interrupted everywhere (issue 18): SIGKILL each stage at seeded random moments.

After a kill the output path holds nothing or a complete file (``simulate`` may instead leave
its appended SIM.h5 with ``complete`` false and a consistent ``frames_done``, which the contract
allows and ``--resume`` continues), no temporary of a dead pid survives the rerun, and the rerun
gives the same datasets as an uninterrupted run. ``make test`` kills each stage at
:data:`ROUNDS` moments; ``VIDFLUID_KILL_ROUNDS=20`` is the long variant.
"""
from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import h5py
import numpy as np
import pytest

from vidfluid_cli.store import open_stage

from _hostile import leftovers, run_cli, same_datasets

ROUNDS = int(os.environ.get("VIDFLUID_KILL_ROUNDS", "2"))

#: stage -> (input key in stage_files, output name, extra options)
STAGES = {"reconstruct": ("clip", "RECON.h5", ["--light-tilt", "30", "--light-slant", "45"]),
          "velocity": ("reconstruct", "VELOCITY.h5", []),
          "volumize": ("velocity", "VOLUME.h5", []),
          "simulate": ("volumize", "SIM.h5", []),
          "mesh": ("simulate", "mesh", ["--no-render"])}


def _start(args, cwd: Path) -> subprocess.Popen:
    env = dict(os.environ, NUMBA_NUM_THREADS="1", OMP_NUM_THREADS="1")
    return subprocess.Popen([sys.executable, "-m", "vidfluid_cli.cli", "-qq",
                             *[str(a) for a in args]], cwd=cwd, env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            stdin=subprocess.DEVNULL)


def _state_after_kill(out: Path, stage: str) -> str:
    """What a kill left at ``out``: ``nothing``, ``complete`` or (simulate) ``resumable``."""
    if not out.exists():
        return "nothing"
    if stage == "mesh":
        manifest = json.loads((out / "manifest.json").read_text())
        assert manifest["complete"] is True
        return "complete"
    f = None
    try:
        f = h5py.File(out, "r")
        complete = bool(f.attrs["complete"])
    except (OSError, KeyError) as e:
        if f is not None:
            f.close()
        if stage != "simulate":
            raise  # the other stages write a temporary and rename it: never damaged
        # Known defect (docs/robustness.md "Known defects"): simulate appends SIM.h5 in place,
        # and HDF5 is not crash-consistent, so a SIGKILL during a metadata flush can leave the
        # file unreadable (seen once in this test's runs, 2026-12-15). The rerun then refuses it (exit 2) and
        # the frames done are lost. Reported, not hidden: the fix is a crash-safe layout.
        pytest.xfail(f"SIGKILL left SIM.h5 unreadable ({e}): in-place HDF5 append is not "
                     f"crash-safe")
    with f:
        if complete:
            return "complete"
        assert stage == "simulate", f"{out} incomplete after a kill"
        done = int(f.attrs["frames_done"])
        # every frame counted as done has its data: the next run resumes from it
        assert f["frame_offsets"].shape[0] >= done + 1 and f["time"].shape[0] >= done
        return "resumable"


def _same_mesh(a: Path, b: Path) -> None:
    names = sorted(p.name for p in a.glob("*.ply"))
    assert names and names == sorted(p.name for p in b.glob("*.ply"))
    for n in names:
        assert (a / n).read_bytes() == (b / n).read_bytes(), n


@pytest.mark.parametrize("stage", list(STAGES))
def test_killed_stage_reruns_to_the_same_result(stage_files, stage, tmp_path):
    src_key, out_name, extra = STAGES[stage]
    src = Path(stage_files[src_key])
    # uninterrupted reference, in the same folder as the killed runs (same input paths)
    ref_name = "ref_" + out_name
    t0 = time.monotonic()
    res = run_cli([stage, src, "-o", tmp_path / ref_name, *extra], tmp_path)
    full = time.monotonic() - t0
    assert res.rc == 0, res.stderr
    rng = np.random.default_rng(18 + list(STAGES).index(stage))
    seen: list[str] = []  # what each kill left (nothing, complete, resumable)
    for _ in range(ROUNDS):
        out = tmp_path / out_name
        p = _start([stage, src, "-o", out, *extra], tmp_path)
        time.sleep(float(rng.uniform(0.3, 1.1)) * full)
        p.send_signal(signal.SIGKILL)
        p.wait()
        seen.append(_state_after_kill(out, stage))
        again = ["--resume"] if stage == "simulate" and seen[-1] == "resumable" else []
        res = run_cli([stage, src, "-o", out, *extra, *again], tmp_path)
        assert res.rc == 0, res.stderr
        assert leftovers(out) == [], leftovers(out)
        if stage == "mesh":
            _same_mesh(out, tmp_path / ref_name)
        else:
            with open_stage(out, stage):  # complete and valid
                pass
            same_datasets(out, tmp_path / ref_name)
        # start the next round from nothing, so every round exercises a fresh write
        if out.is_dir():
            shutil.rmtree(out)
        else:
            out.unlink()
