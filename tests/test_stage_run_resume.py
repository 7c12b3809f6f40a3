"""A `vidfluid run` killed during simulate and run again equals an uninterrupted run.

While simulate runs its finished frames are in the sidecar SIM.h5.partial/ (store/simpartial.py),
and SIM.h5 appears only when the run ends; the kill here lands mid-way, after frame 3.
"""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import h5py
import numpy as np
import pytest

from _simfiles import assert_same_fluid
from vidfluid_cli.store.simpartial import partial_path, progress
from vidfluid_cli.synthetic import make_clip

CONFIG = """\
input: {{path: {clip}}}
workdir: {work}
scene: {{meters_per_pixel: 0.01, bed_depth_m: 0.05, light_tilt_deg: 30.0, light_slant_deg: 45.0}}
volumize: {{radius_px: 1.0}}
simulate: {{region: full}}
mesh: {{render: false}}
"""
# region full: with no solid the default auto region copies each frame by reference in a few
# ms (docs/region.md), faster than this test can land a kill between frames 3 and 10; the
# full mode's SPH leaves it the window. The copy's kills and resumes are in
# tests/test_interrupted.py and tests/test_region_stage.py.


def vidfluid(*args, **kw):
    return subprocess.Popen([sys.executable, "-m", "vidfluid_cli.cli", *map(str, args)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, **kw)


@pytest.mark.slow
def test_killed_run_resumes_to_the_uninterrupted_result(tmp_path):
    clip = make_clip(tmp_path / "clip", "waves", rows=40, cols=48, frames=10, bed_depth_m=0.05)
    runs = {}
    for name in ("whole", "killed"):
        (tmp_path / f"{name}.yaml").write_text(
            CONFIG.format(clip=clip / "clip.mkv", work=tmp_path / name))
    whole = vidfluid("run", tmp_path / "whole.yaml")
    out, err = whole.communicate(timeout=600)
    assert whole.returncode == 0, err.decode()[-2000:]

    sim = tmp_path / "killed" / "SIM.h5"
    proc = vidfluid("run", tmp_path / "killed.yaml")
    deadline = time.monotonic() + 600
    state = None
    while time.monotonic() < deadline and proc.poll() is None:
        done = progress(sim)
        if done is not None and done >= 3:
            break
        time.sleep(0.05)
    assert proc.poll() is None, "the run ended before it could be killed"
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    done = progress(sim)
    assert not sim.exists() and done is not None and 3 <= done < 10, done  # really mid-way

    again = vidfluid("run", tmp_path / "killed.yaml")
    out, err = again.communicate(timeout=600)
    assert again.returncode == 0, err.decode()[-2000:]
    # the second run continued the killed one: it simulated only the intervals not yet done
    table = out.decode()
    assert f"resumed at frames_done {done}: simulated {9 - (done - 1)} of 9 intervals" in table, \
        table
    with h5py.File(tmp_path / "whole" / "SIM.h5") as a, h5py.File(sim) as b:
        assert a.attrs["complete"] and b.attrs["complete"]
        assert_same_fluid(a, b)
        assert a.attrs["substeps"] == b.attrs["substeps"]
    assert not partial_path(sim).exists()
    assert (tmp_path / "killed" / "mesh" / "fluid_00009.ply").exists()
