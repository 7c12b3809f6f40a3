"""``vidfluid mesh --renderer blender``: Cycles through a real, headless Blender; and the error a
user gets when Blender is not there.

The real-Blender test runs where ``blender`` is on the PATH (`.ci/run` installs Debian's package
when it can) and is skipped, saying so, where it is not: a user's ``make test`` must not need a
650 MB program for an optional renderer.
"""
from __future__ import annotations

import json
import shutil

import cv2
import numpy as np
import pytest

from vidfluid_cli.io.blender import _reason

from conftest import assert_one_line_error

BLENDER = shutil.which("blender")


def _solid_colour_share(img: np.ndarray) -> float:
    """Share of pixels of the crate's orange hue (BGR image)."""
    hsv = cv2.cvtColor(img, cv2.COLOR_BGR2HSV)
    h, s, v = hsv[..., 0].astype(int), hsv[..., 1].astype(int), hsv[..., 2].astype(int)
    return float(np.mean((h >= 5) & (h <= 25) & (s > 120) & (v > 80)))


@pytest.mark.skipif(BLENDER is None, reason="blender is not on the PATH (apt-get install blender)")
def test_real_blender_renders_two_frames_of_the_demo(demo_chain, tmp_path, invoke):
    d = demo_chain["dir"]
    sim2 = tmp_path / "SIM2.h5"
    res = invoke("simulate", d / "work" / "VOLUME.h5", "-o", sim2, "--frames", "1",
                 "--config", demo_chain["config"])
    assert res.exit_code == 0, res.output
    cfg = tmp_path / "small.yaml"
    cfg.write_text("mesh:\n  width: 160\n  height: 90\n  samples: 4\n")
    out = tmp_path / "mesh"
    res = invoke("mesh", sim2, "-o", out, "--config", cfg, "--renderer", "blender")
    assert res.exit_code == 0, res.output
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["renderer"] == "blender" and manifest["frames"] == 2
    assert len(manifest["render_seconds_per_frame"]) == 2
    assert all(s > 0 for s in manifest["render_seconds_per_frame"])
    imgs = [cv2.imread(str(out / "frames" / f"{k:05d}.png")) for k in range(2)]
    for img in imgs:
        assert img.shape == (90, 160, 3)
        # the crate (orange, above the water at the start) is in the picture, and the picture
        # is not one flat colour: sky above, water below
        assert _solid_colour_share(img) > 0.005
        assert img[:20].mean(axis=(0, 1)).tolist() != pytest.approx(
            img[-20:].mean(axis=(0, 1)).tolist(), abs=10)
    cap = cv2.VideoCapture(str(out / "render.mp4"))
    n = 0
    while cap.read()[0]:
        n += 1
    assert n == 2
    assert (out / "side_by_side.mp4").is_file()
    # nothing of Blender's is left in the output
    assert not list(out.glob(".blender*"))


def test_missing_blender_is_a_one_line_error(tmp_path, invoke, monkeypatch):
    """Exit 2 before any work, naming the option and how to fix it; no output folder."""
    from _simfiles import lattice, write_sim
    sim = write_sim(tmp_path / "SIM.h5",
                    [lattice((0, 0, 0), (0.1, 0.1, 0.04), 0.02)] * 2, radius=0.01)
    monkeypatch.setenv("PATH", str(tmp_path / "empty"))
    out = tmp_path / "mesh"
    res = invoke("mesh", sim, "-o", out, "--renderer", "blender")
    assert_one_line_error(res, "mesh.renderer = blender", "'blender'", "apt-get install blender")
    assert not out.exists()
    # a wrong mesh.blender path says the same; the preview renderer needs nothing
    cfg = tmp_path / "c.yaml"
    cfg.write_text(f"mesh:\n  renderer: blender\n  blender: {tmp_path / 'no' / 'blender'}\n")
    res = invoke("mesh", sim, "-o", out, "--config", cfg)
    assert_one_line_error(res, "mesh.renderer = blender", str(tmp_path / "no" / "blender"))
    res = invoke("mesh", sim, "-o", out, "--config", cfg, "--renderer", "preview")
    assert res.exit_code == 0, res.output
    assert (out / "render.mp4").is_file()


def test_a_failing_blender_is_exit_1_with_its_reason(tmp_path, invoke, monkeypatch):
    """A Blender that runs but fails (here: a stand-in that prints a Python error) is a failure
    while running (exit 1) quoting the exception, and leaves no output folder."""
    from _simfiles import lattice, write_sim
    sim = write_sim(tmp_path / "SIM.h5", [lattice((0, 0, 0), (0.1, 0.1, 0.04), 0.02)],
                    radius=0.01)
    fake = tmp_path / "bin" / "blender"
    fake.parent.mkdir()
    fake.write_text("#!/bin/sh\necho 'Traceback (most recent call last):'\n"
                    "echo \"RuntimeError: Error: Cannot read file 'x.ply'\"\n"
                    "echo \"Error: script failed, file: 'y.py', exiting.\"\nexit 1\n")
    fake.chmod(0o755)
    monkeypatch.setenv("PATH", str(fake.parent))
    out = tmp_path / "mesh"
    res = invoke("-q", "mesh", sim, "-o", out, "--renderer", "blender")
    assert_one_line_error(res, "blender", "RuntimeError: Error: Cannot read file 'x.ply'",
                          code=1)
    assert not out.exists() and not list(tmp_path.glob(".mesh.*"))


def test_reason_prefers_the_python_exception():
    lines = ["Read prefs", "Traceback (most recent call last):", "  File 'x', line 1",
             "AttributeError: no such thing", "Error: script failed, file: 'y', exiting."]
    assert _reason(lines) == "AttributeError: no such thing"
    assert _reason(["Blender quit"]) == "Blender quit"
    assert _reason([]) == "no output"
