"""`vidfluid batch` on a real Dask LocalCluster of 2 workers, and `vidfluid run` end to end."""
from __future__ import annotations

import shutil

import h5py
import numpy as np
import pytest

from conftest import assert_one_line_error
from vidfluid_cli.synthetic import make_clip

TINY = """\
workdir: work
scene: {meters_per_pixel: 0.01, bed_depth_m: 0.05, light_tilt_deg: 30.0, light_slant_deg: 45.0}
volumize: {radius_px: 2.0}
simulate: {correction: false}
mesh: {render: false}
"""


@pytest.fixture(scope="module")
def clips(tmp_path_factory):
    root = tmp_path_factory.mktemp("batch")
    folder = root / "clips"
    folder.mkdir()
    for name, seed in (("a", 0), ("b", 1)):
        c = make_clip(root / name, "waves", rows=24, cols=32, frames=3, seed=seed,
                      bed_depth_m=0.05)
        shutil.copy(c / "clip.mkv", folder / f"{name}.mkv")
    (root / "base.yaml").write_text(TINY)
    return root


def test_batch_on_local_cluster_reports_each_clip(clips, invoke, tmp_path):
    folder = tmp_path / "clips"
    shutil.copytree(clips / "clips", folder)
    (folder / "broken.mp4").write_bytes(b"\x00not a video" * 100)
    r = invoke("batch", folder, "--config", clips / "base.yaml", "--workdir", tmp_path / "out",
               "--workers", 2)
    assert r.exit_code == 1, r.output  # one clip failed ...
    lines = r.stdout.splitlines()
    assert any(l.startswith("a.mkv") and " ok " in l for l in lines), r.stdout
    assert any(l.startswith("b.mkv") and " ok " in l for l in lines), r.stdout
    assert any(l.startswith("broken.mp4") and "FAILED" in l and "cannot open" in l
               for l in lines), r.stdout
    assert "2 of 3 clip(s) ok" in r.stdout
    for name in ("a.mkv", "b.mkv"):  # ... and the others ran to the end
        mesh = tmp_path / "out" / name / "mesh"
        assert (mesh / "fluid_00000.ply").exists() and (mesh / "manifest.json").exists()
        with h5py.File(tmp_path / "out" / name / "SIM.h5") as f:
            assert f.attrs["complete"] and f.attrs["frames_done"] == 3


def test_run_end_to_end_then_skips(clips, invoke, tmp_path):
    cfg = tmp_path / "c.yaml"
    cfg.write_text(TINY + f"input: {{path: {clips / 'clips' / 'a.mkv'}}}\n")
    r = invoke("run", cfg)
    assert r.exit_code == 0, r.output
    assert "reconstruct" in r.stdout and "mesh" in r.stdout and "done" in r.stdout
    r = invoke("run", cfg)
    assert r.exit_code == 0
    status = [line.split()[1] for line in r.stdout.splitlines()[1:6]]
    assert status == ["skipped"] * 5, r.stdout
    r = invoke("run", cfg, "--from", "volumize", "--to", "simulate")
    assert r.exit_code == 0
    assert [line.split()[:2] for line in r.stdout.splitlines()[1:3]] == [
        ["volumize", "done"], ["simulate", "done"]], r.stdout


def test_run_bad_config_value(invoke, tmp_path):
    cfg = tmp_path / "bad.yaml"
    cfg.write_text("simulate: {cfl: 2.0}\n")
    assert_one_line_error(invoke("run", cfg), "bad.yaml", "simulate.cfl")
