"""The one rule for existing outputs, `vidfluid run` resuming simulate, scenes, damaged files."""
from __future__ import annotations

import json
import subprocess
import sys

import h5py
import numpy as np
import pytest
import trimesh

from _simfiles import assert_same_fluid
from conftest import assert_one_line_error
from vidfluid_cli.config import load_config
from vidfluid_cli.config_scene import parse_scene
from vidfluid_cli.errors import ConfigError
from vidfluid_cli.scenarios.volumes import dam_break
from vidfluid_cli.stages.pipeline import run_pipeline
from vidfluid_cli.store import open_stage
from vidfluid_cli.synthetic import make_clip


@pytest.fixture(scope="module")
def column(tmp_path_factory):
    """A tiny dam-break column (6 x 12 x 2 particles) at 200 fps."""
    return dam_break(tmp_path_factory.mktemp("col") / "VOLUME.h5", a=0.03, resolution=6,
                     depth_layers=2, tank_length=3.0, tank_height=2.5, fps=200.0)


def _dead_pid() -> int:
    """The id of a process that has exited."""
    p = subprocess.Popen([sys.executable, "-c", "pass"])
    p.wait()
    return p.pid


# ------------------------------------------------------------------------- --overwrite
def test_overwrite_recomputes_a_current_output(column, tmp_path, invoke):
    out = tmp_path / "SIM.h5"
    args = ("simulate", column, "-o", out, "--frames", 2, "--no-correction")
    assert invoke(*args).exit_code == 0
    with h5py.File(out, "r+") as f:  # a mark that only a rewrite removes
        f.attrs["mark"] = 1
    r = invoke(*args)  # current: skipped, the mark stays
    assert r.exit_code == 0 and "vidfluid: simulate:" not in r.stderr
    with h5py.File(out) as f:
        assert "mark" in f.attrs
    r = invoke(*args, "--overwrite")  # current but --overwrite: simulated again
    assert r.exit_code == 0, r.output
    assert "vidfluid: simulate:" in r.stderr and "3 frames" in r.stderr
    with open_stage(out, "simulate") as s:
        assert "mark" not in s.attrs and s.attrs["frames_done"] == 3


def test_resume_with_fewer_frames_than_done_is_refused(column, tmp_path, invoke):
    out = tmp_path / "SIM.h5"
    assert invoke("simulate", column, "-o", out, "--frames", 4, "--no-correction").exit_code == 0
    r = invoke("simulate", column, "-o", out, "--frames", 2, "--no-correction", "--resume")
    assert_one_line_error(r, str(out), "frames_done", "--overwrite")
    with open_stage(out, "simulate") as s:  # untouched
        assert s.attrs["frames_done"] == 5 and s.n_frames == 5


# ------------------------------------------------------------------------- vidfluid run
RUN = """\
input: {{path: {clip}}}
workdir: {work}
scene: {{meters_per_pixel: 0.01, bed_depth_m: 0.05, light_tilt_deg: 30.0, light_slant_deg: 45.0}}
volumize: {{radius_px: 2.0}}
simulate: {{correction: false}}
mesh: {{render: false}}
"""


def test_run_resumes_an_interrupted_simulate(tmp_path):
    clip = make_clip(tmp_path / "clip", "waves", rows=24, cols=32, frames=4, bed_depth_m=0.05)
    cfgs = {}
    for name in ("whole", "cut"):
        (tmp_path / f"{name}.yaml").write_text(RUN.format(clip=clip / "clip.mkv",
                                                          work=tmp_path / name))
        cfgs[name] = load_config(tmp_path / f"{name}.yaml")
    whole = dict(run_pipeline(cfgs["whole"], stop="simulate"))["simulate"]
    run_pipeline(cfgs["cut"], stop="simulate")
    sim = tmp_path / "cut" / "SIM.h5"
    # what a run killed while writing the last frame leaves: frames_done one short, complete
    # false, part of the last frame's rows written
    with h5py.File(sim, "r+") as f:
        n_frames = int(f.attrs["frames_done"])
        f.attrs["frames_done"] = np.int64(n_frames - 1)
        f.attrs["complete"] = False
        f.attrs["substeps"] = np.int64(0)  # the count before the last frame is unknown here
        n = f["position"].shape[0]
        f["position"].resize(n + 7, axis=0)
    with h5py.File(tmp_path / "whole" / "SIM.h5") as f:
        last = int(np.diff(f["frame_offsets"][()])[-1])
    res = dict(run_pipeline(cfgs["cut"], stop="simulate"))
    assert res["volumize"].skipped and res["reconstruct"].skipped
    r = res["simulate"]
    assert not r.skipped
    assert r.extra["resumed_from"] == n_frames - 1 and r.extra["intervals_simulated"] == 1
    assert "resumed at frames_done" in r.summary
    with h5py.File(tmp_path / "whole" / "SIM.h5") as a, h5py.File(sim) as b:
        assert b.attrs["complete"] and b.attrs["frames_done"] == n_frames
        assert_same_fluid(a, b)
        assert int(np.diff(b["frame_offsets"][()])[-1]) == last
    # the uninterrupted run simulated every interval
    assert whole.extra["resumed_from"] == 0 and whole.extra["intervals_simulated"] == n_frames - 1


def test_run_validates_the_scene_before_any_stage(tmp_path, invoke):
    (tmp_path / "c.yaml").write_text(
        "input: {path: clip.mkv}\nworkdir: w\nsimulate:\n  scene:\n    solid:\n"
        "      - {name: a, shape: sphere, radius: 0.02, center: [0, 0, 0], density: 400}\n")
    r = invoke("run", tmp_path / "c.yaml")
    assert_one_line_error(r, str(tmp_path / "c.yaml"), "unknown key 'solid'", "simulate.scene")
    assert not (tmp_path / "w").exists()


# ------------------------------------------------------------------------- scenes
def _sphere(**kw):
    d = dict(name="ball", shape="sphere", radius=0.01, center=[0.02, 0.005, 0.05], density=300)
    d.update(kw)
    return d


@pytest.mark.parametrize("scene, needle", [
    ({"solid": [_sphere()]}, "unknown key 'solid'"),
    ({"solids": [_sphere(colour="red")]}, "unknown key 'colour'"),
    ({"solids": [_sphere(motion=[{"time": 0, "position": [0, 0, 0], "speed": 1}])]},
     "unknown key 'speed'"),
    ({"solids": [_sphere(fixed=True, motion=[{"time": 0, "position": [0, 0, 0]}])]},
     "fixed: true and motion exclude each other"),
    ({"solids": [_sphere(fixed="yes")]}, "fixed"),
    ({"solids": [_sphere(motion=[{"time": 0, "position": [0, 0, 0]},
                                 {"time": 0, "position": [0, 0, 1]}])]}, "times strictly increase"),
    ({"solids": [_sphere(motion=[{"time": 0, "position": [0, 0, 0], "orientation": [1, 0, 0, 0]},
                                 {"time": 1, "position": [0, 0, 1]}])]}, "on every keyframe or on none"),
    ({"solids": [_sphere(motion=[{"time": 0, "position": [0, 0]}])]}, "motion[0].position"),
])
def test_scene_errors_name_the_key_and_the_file(scene, needle, tmp_path, column, invoke):
    import yaml
    path = tmp_path / "scene.yaml"
    path.write_text(yaml.safe_dump(scene))
    r = invoke("simulate", column, "-o", tmp_path / "SIM.h5", "--frames", 1, "--no-correction",
               "--scene", path)
    assert_one_line_error(r, str(path), needle)
    assert not (tmp_path / "SIM.h5").exists()


def test_fixed_and_motion_become_solidspec_fields():
    fixed, moving = parse_scene({"solids": [
        _sphere(name="post", fixed=True),
        _sphere(motion=[{"time": 0.0, "position": [0, 0, 1], "orientation": [2, 0, 0, 0]},
                        {"time": 0.5, "position": [1, 0, 1], "orientation": [0, 1, 0, 0]}])]})
    assert fixed.fixed and fixed.motion_times is None
    assert not moving.fixed
    np.testing.assert_array_equal(moving.motion_times, [0.0, 0.5])
    assert moving.motion_positions.shape == (2, 3) and moving.motion_orientations.shape == (2, 4)
    np.testing.assert_allclose(moving.motion_orientations[0], [1, 0, 0, 0])
    (no_rot,) = parse_scene({"solids": [_sphere(motion=[{"time": 0, "position": [0, 0, 0]}])]})
    assert no_rot.motion_orientations is None
    with pytest.raises(ConfigError, match="x.yaml.*unknown key 'solid'"):
        parse_scene({"solid": []}, source="x.yaml")


def test_scene_from_a_config_file_and_mesh_file_in_the_digests(tmp_path, column, invoke):
    mesh = trimesh.creation.box(extents=[1.0, 1.0, 1.0])  # file units: cm
    mesh.export(tmp_path / "brick.stl")
    cfg = tmp_path / "config.yaml"
    cfg.write_text("simulate:\n  scene:\n    solids:\n      - {name: brick, shape: mesh, "
                   "file: brick.stl, scale: 0.01, center: [0.02, 0.005, 0.06], density: 500}\n")
    out = tmp_path / "SIM.h5"
    args = ("simulate", column, "-o", out, "--frames", 1, "--no-correction", "--scene", cfg)
    r = invoke(*args)
    assert r.exit_code == 0, r.output
    with open_stage(out, "simulate") as s:
        assert "brick" in s["solids"]
        inputs = s.inputs
        assert inputs["mesh:brick"]["path"] == str((tmp_path / "brick.stl").resolve())
        assert json.loads(s.attrs["params"])["scene"][0]["file"] == "brick.stl"
    assert invoke(*args).exit_code == 0  # current: skipped
    trimesh.creation.box(extents=[1.0, 1.0, 1.2]).export(tmp_path / "brick.stl")
    r = invoke(*args)  # the mesh file changed: not current any more
    assert_one_line_error(r, str(out), "other inputs", "--overwrite")


# ------------------------------------------------------------------------- damaged files
@pytest.mark.parametrize("attr, value", [("fps", "fast"), ("rows", "many"),
                                         ("domain_min", "origin"), ("meters_per_pixel", "1cm")])
def test_string_where_a_number_belongs_is_exit_2(attr, value, column, tmp_path, invoke):
    vol = tmp_path / "VOLUME.h5"
    vol.write_bytes(column.read_bytes())
    with h5py.File(vol, "r+") as f:
        f.attrs[attr] = value
    r = invoke("simulate", vol, "-o", tmp_path / "SIM.h5", "--frames", 1, "--no-correction")
    assert_one_line_error(r, str(vol), f"'{attr}'")


def test_rows_zero_in_sim_is_exit_2(column, tmp_path, invoke):
    sim = tmp_path / "SIM.h5"
    assert invoke("simulate", column, "-o", sim, "--frames", 1, "--no-correction").exit_code == 0
    with h5py.File(sim, "r+") as f:
        f.attrs["rows"] = np.int64(0)
    r = invoke("mesh", sim, "-o", tmp_path / "mesh", "--no-render")
    assert_one_line_error(r, str(sim), "'rows'")


def test_temporaries_of_a_killed_run_are_removed(tmp_path):
    out = tmp_path / "VOLUME.h5"
    dead, alive = _dead_pid(), subprocess.Popen([sys.executable, "-c",
                                                 "import time; time.sleep(60)"])
    try:
        stale = tmp_path / f".VOLUME.h5.{dead}.tmp.h5"
        busy = tmp_path / f".VOLUME.h5.{alive.pid}.tmp.h5"
        other = tmp_path / f".OTHER.h5.{dead}.tmp.h5"
        for p in (stale, busy, other):
            p.write_bytes(b"partial")
        dam_break(out, a=0.03, resolution=4, depth_layers=1)  # written through StageWriter
        assert out.exists() and not stale.exists()
        assert busy.exists() and other.exists()  # a live run's, and another output's
    finally:
        alive.kill()
        alive.wait()
