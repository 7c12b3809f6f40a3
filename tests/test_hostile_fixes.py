"""What the fuzzer found (issue 18), one test each; every one failed before its fix.

The commands run in a subprocess under the 2 GB address-space limit of tests/_hostile.py, as the
fuzzer runs them (an alias bomb or a huge declared dataset must not take the test process down).
"""
from __future__ import annotations

import json
import shutil

import h5py
import numpy as np

from vidfluid_cli.config import load_config
from vidfluid_cli.sph.solver import IntervalStats, WCSPHSolver
from vidfluid_cli.stages import simulate as simulate_stage

from _hostile import check_outcome, run_cli


def _copy(stage_files, key, tmp_path, name):
    shutil.copy(stage_files[key], tmp_path / name)
    return tmp_path / name


def _refused(res, out, *needles):
    assert check_outcome(res, out, names=needles[:1], stage=None) == "exit 2", res.stderr
    for n in needles:
        assert n in res.stderr, (n, res.stderr)


# --------------------------------------------------------------------------- YAML
def test_deeply_nested_config_is_a_config_error(stage_files, tmp_path):
    # was: exit 1, "internal error: RecursionError" from the YAML parser
    _copy(stage_files, "velocity", tmp_path, "VELOCITY.h5")
    (tmp_path / "deep.yaml").write_text("volumize:\n  radius_px: " + "[" * 500 + "1" +
                                        "]" * 500 + "\n")
    res = run_cli(["volumize", "VELOCITY.h5", "-o", "out.h5", "--config", "deep.yaml"],
                  tmp_path)
    _refused(res, tmp_path / "out.h5", "deep.yaml", "nested 500 levels")


def _bomb(key_lines: list[str], depth: int = 9) -> str:
    indent = " " * (2 * len(key_lines))
    lines = [f"{' ' * (2 * i)}{k}:" for i, k in enumerate(key_lines)]
    lines.append(f"{indent}- &l0 [{', '.join(['lol'] * 9)}]")
    for i in range(1, depth):
        lines.append(f"{indent}- &l{i} [{', '.join([f'*l{i - 1}'] * 9)}]")
    return "\n".join(lines) + "\n"


def test_alias_bomb_config_is_a_config_error(stage_files, tmp_path):
    # was: exit 1, "internal error: MemoryError" (the error message's repr expanded 9^9 values)
    _copy(stage_files, "velocity", tmp_path, "VELOCITY.h5")
    (tmp_path / "bomb.yaml").write_text(_bomb(["input", "frames"]))
    res = run_cli(["volumize", "VELOCITY.h5", "-o", "out.h5", "--config", "bomb.yaml"],
                  tmp_path)
    _refused(res, tmp_path / "out.h5", "bomb.yaml", "aliases")


def test_alias_bomb_scene_is_a_config_error(stage_files, tmp_path):
    _copy(stage_files, "volumize", tmp_path, "VOLUME.h5")
    (tmp_path / "scene.yaml").write_text(_bomb(["solids"]))
    res = run_cli(["simulate", "VOLUME.h5", "-o", "out.h5", "--scene", "scene.yaml"], tmp_path)
    _refused(res, tmp_path / "out.h5", "scene.yaml", "aliases")


def test_long_values_are_cut_short_in_messages(tmp_path):
    cfg = tmp_path / "c.yaml"
    cfg.write_text("input:\n  frames: [" + ", ".join(["12345"] * 5000) + "]\n")
    try:
        load_config(cfg)
    except Exception as e:  # a ConfigError, one short line
        assert len(str(e)) < 400 and "must be a string" in str(e), str(e)
    else:
        raise AssertionError("a list for input.frames was accepted")


# --------------------------------------------------------------------------- scenes
def test_free_solid_larger_than_the_box_is_refused(stage_files, tmp_path):
    # was: a 3 m box in a 0.16 m box sat in wall contact with its whole shell: > 90 s for one
    # frame of a 67-particle clip (the fuzzer's timeout)
    _copy(stage_files, "volumize", tmp_path, "VOLUME.h5")
    (tmp_path / "scene.yaml").write_text(json.dumps({"solids": [
        {"name": "big", "shape": "box", "size": [3.0, 3.0, 3.0], "center": [0.08, 0.06, 0.05],
         "density": 500}]}))
    res = run_cli(["simulate", "VOLUME.h5", "-o", "out.h5", "--scene", "scene.yaml",
                   "--frames", "1"], tmp_path, timeout=30)
    _refused(res, tmp_path / "out.h5", "scene.yaml", "big", "cannot fit")


def test_solid_beyond_the_memory_budget_is_refused(stage_files, tmp_path):
    _copy(stage_files, "volumize", tmp_path, "VOLUME.h5")
    (tmp_path / "scene.yaml").write_text(json.dumps({"solids": [
        {"name": "pier", "shape": "box", "size": [1e4, 1e4, 1e4], "center": [0.08, 0.06, 0.05],
         "fixed": True}]}))
    res = run_cli(["simulate", "VOLUME.h5", "-o", "out.h5", "--scene", "scene.yaml",
                   "--frames", "1"], tmp_path, timeout=30)
    _refused(res, tmp_path / "out.h5", "scene.yaml", "pier", "VIDFLUID_MEMORY_BUDGET")


# --------------------------------------------------------------------------- VOLUME.h5 frames
def test_nan_in_a_later_volume_frame_is_refused_before_any_work(stage_files, tmp_path):
    # was: exit 1 "internal error: ValueError: points must be finite" from the correction of
    # frame 2, after simulating, with a partial SIM.h5 left at the output path
    vol = _copy(stage_files, "volumize", tmp_path, "VOLUME.h5")
    with h5py.File(vol, "r+") as f:
        off = f["frame_offsets"][()]
        row = f["position"][off[2] + 3]
        row[1] = np.nan
        f["position"][off[2] + 3] = row
    res = run_cli(["simulate", "VOLUME.h5", "-o", "out.h5"], tmp_path)
    _refused(res, tmp_path / "out.h5", "VOLUME.h5", "'position'", "frame 2")


def test_inf_in_a_later_normal_is_refused(stage_files, tmp_path):
    vol = _copy(stage_files, "volumize", tmp_path, "VOLUME.h5")
    with h5py.File(vol, "r+") as f:
        off = f["frame_offsets"][()]
        f["normal"][off[3]] = [np.inf, 0, 0]
    res = run_cli(["simulate", "VOLUME.h5", "-o", "out.h5"], tmp_path)
    _refused(res, tmp_path / "out.h5", "VOLUME.h5", "'normal'", "frame 3")


# --------------------------------------------------------------------------- sizes
def test_huge_declared_dataset_is_refused(stage_files, tmp_path):
    # was: exit 1 "internal error: MemoryError: Unable to allocate 13.4 GiB" (a 40 kB file)
    recon = _copy(stage_files, "reconstruct", tmp_path, "RECON.h5")
    with h5py.File(recon, "r+") as f:
        t = f["height"].shape[0]
        f.attrs["rows"] = f.attrs["cols"] = 30000
        for name in ("intensity", "height_raw", "outlier_mask", "height", "remap"):
            extra = (3,) if name == "remap" else ()
            dtype = f[name].dtype
            del f[name]
            f.create_dataset(name, shape=(t, 30000, 30000) + extra, dtype=dtype,
                             chunks=(1, 1, 64) + extra)
    res = run_cli(["velocity", "RECON.h5", "-o", "out.h5"], tmp_path)
    _refused(res, tmp_path / "out.h5", "RECON.h5", "(4, 30000, 30000)", "GB")


def test_huge_domain_is_refused(stage_files, tmp_path):
    # was: exit 1 "internal error: MemoryError: Unable to allocate 28.0 GiB" (box walls)
    vol = _copy(stage_files, "volumize", tmp_path, "VOLUME.h5")
    with h5py.File(vol, "r+") as f:
        f.attrs["domain_max"] = np.array([100.0, 100.0, 10.0])
    res = run_cli(["simulate", "VOLUME.h5", "-o", "out.h5", "--frames", "1"], tmp_path)
    _refused(res, tmp_path / "out.h5", "VOLUME.h5", "domain_min/domain_max", "box walls")


def test_sph_grid_beyond_the_budget_is_refused(stage_files, tmp_path):
    # a deep box: its neighbour grid (volume / h^3) outgrows the walls (area / spacing^2)
    vol = _copy(stage_files, "volumize", tmp_path, "VOLUME.h5")
    with h5py.File(vol, "r+") as f:
        f.attrs["domain_max"] = np.array([30.0, 30.0, 30.0])
    res = run_cli(["simulate", "VOLUME.h5", "-o", "out.h5", "--frames", "1"], tmp_path,
                  env={"VIDFLUID_MEMORY_BUDGET": "2.5e9"})
    _refused(res, tmp_path / "out.h5", "VOLUME.h5", "SPH neighbour grid", "cap")


def test_far_particle_is_refused_by_the_mesh_field_grid(stage_files, tmp_path):
    # was: exit 1 "internal error: MemoryError" (one particle 1000 km away)
    sim = _copy(stage_files, "simulate", tmp_path, "SIM.h5")
    with h5py.File(sim, "r+") as f:
        row = f["position"][5]
        row[0] = 1e6
        f["position"][5] = row
    res = run_cli(["mesh", "SIM.h5", "-o", "outdir", "--no-render"], tmp_path)
    _refused(res, tmp_path / "outdir", "SIM.h5", "position", "field grid of frame 0")


def test_explicit_radius_is_checked_against_the_budget(stage_files, tmp_path):
    # --radius skips volumize.max_particles; it was never checked before it was used
    _copy(stage_files, "velocity", tmp_path, "VELOCITY.h5")
    res = run_cli(["volumize", "VELOCITY.h5", "-o", "out.h5", "--radius", "0.2"], tmp_path,
                  env={"VIDFLUID_MEMORY_BUDGET": "1e6"})
    _refused(res, tmp_path / "out.h5", "--radius", "particles", "larger radius")


# --------------------------------------------------------------------------- wall hits
def test_wall_hits_are_recorded_per_frame_and_reported(stage_files, tmp_path, monkeypatch):
    real = WCSPHSolver.advance

    def advance(self, *a, **kw):  # the clamp catching 3 runaway moves per interval
        stats: IntervalStats = real(self, *a, **kw)
        stats.wall_hits += 3
        return stats

    monkeypatch.setattr(WCSPHSolver, "advance", advance)
    out = tmp_path / "SIM.h5"
    # the whole box simulated: with no solid the auto region only copies the footage
    res = simulate_stage.run(stage_files["volumize"], out,
                             load_config(None, {"simulate.region": "full"}), progress=False)
    with h5py.File(out, "r") as f:
        hits = f["wall_hits"][()]
        n = f["time"].shape[0]
    base = hits - np.array([0] + [3] * (n - 1))
    assert hits.dtype == np.int64 and hits.shape == (n,) and hits[0] == 0
    assert np.all(base >= 0)
    assert f"{int(hits.sum())} wall hits" in res.summary, res.summary


def test_no_wall_hits_leave_the_summary_alone(stage_files, tmp_path):
    out = tmp_path / "SIM.h5"
    res = simulate_stage.run(stage_files["volumize"], out, load_config(None), progress=False)
    with h5py.File(out, "r") as f:
        hits = f["wall_hits"][()]
    assert ("wall hits" in res.summary) == bool(hits.sum())


# --------------------------------------------------------------------------- odd attributes
def test_odd_vidfluid_stage_and_complete_are_one_line_errors(stage_files, tmp_path):
    # was: exit 1 "internal error: ValueError: The truth value of an empty array is
    # ambiguous" (vidfluid_stage an empty array; complete an array) and "UnicodeEncodeError:
    # surrogates not allowed" (vidfluid_stage invalid UTF-8, in `info` and the error line)
    from click.testing import CliRunner
    from vidfluid_cli.cli.main import cli
    cases = [("vidfluid_stage", np.zeros(0), "vidfluid_stage"),
             ("vidfluid_stage", b"\xff\xfe", "vidfluid_stage"),
             ("complete", np.array([True, False]), "complete")]
    for i, (attr, value, field) in enumerate(cases):
        f_path = _copy(stage_files, "reconstruct", tmp_path, f"RECON{i}.h5")
        with h5py.File(f_path, "r+") as f:
            f.attrs[attr] = value
        res = run_cli(["velocity", f_path.name, "-o", f"out{i}.h5"], tmp_path)
        _refused(res, tmp_path / f"out{i}.h5", f_path.name, field)
        info = CliRunner().invoke(cli, ["info", str(f_path)])
        assert info.exit_code == 0, info.output


def test_clip_too_long_to_hold_is_refused_where_the_stage_holds_it(stage_files, tmp_path):
    # each frame fits; the velocity stage holds every frame at once, 10^7 of them do not
    recon = _copy(stage_files, "reconstruct", tmp_path, "RECON.h5")
    with h5py.File(recon, "r+") as f:
        for name in ("intensity", "height_raw", "outlier_mask", "height", "remap"):
            shape, dtype = f[name].shape, f[name].dtype
            del f[name]
            f.create_dataset(name, shape=(10 ** 7,) + shape[1:], dtype=dtype,
                             chunks=(1,) + shape[1:])
    res = run_cli(["velocity", "RECON.h5", "-o", "out.h5"], tmp_path)
    _refused(res, tmp_path / "out.h5", "RECON.h5", "'height'", "whole clip")


def test_info_shows_odd_provenance_attributes(stage_files, tmp_path):
    # was: exit 1 "internal error: TypeError: Object of type ndarray is not JSON serializable"
    # (params an array) and AttributeError (inputs a mapping of numbers)
    from click.testing import CliRunner
    from vidfluid_cli.cli.main import cli
    for i, (attr, value) in enumerate([("params", np.zeros(0)), ("params", np.arange(3)),
                                       ("inputs", '{"volume": 5}')]):
        f_path = _copy(stage_files, "velocity", tmp_path, f"V{i}.h5")
        with h5py.File(f_path, "r+") as f:
            f.attrs[attr] = value
        res = CliRunner().invoke(cli, ["info", str(f_path)])
        assert res.exit_code == 0, res.output
        assert attr in res.output


def test_control_characters_in_quoted_values_stay_on_one_line(stage_files, tmp_path):
    # was: `vidfluid_stage = "\x1e"` (found by the long fuzz run) printed the record separator
    # raw inside the error, and str.splitlines() -- as a script reading stderr -- saw two lines
    for i, value in enumerate(["\x1e", "a\nb", "x\u2028y", "\r"]):
        f_path = _copy(stage_files, "reconstruct", tmp_path, f"RECON{i}.h5")
        with h5py.File(f_path, "r+") as f:
            f.attrs["vidfluid_stage"] = value
        res = run_cli(["velocity", f_path.name, "-o", f"out{i}.h5"], tmp_path)
        _refused(res, tmp_path / f"out{i}.h5", f_path.name, "reconstruct")
        assert repr(value)[1:-1] in res.stderr, res.stderr


def test_a_string_where_a_stage_number_belongs_is_a_one_line_error(stage_files, tmp_path):
    # was: `bed_depth_m = ""` in VELOCITY.h5 (found by the long fuzz run) gave exit 1
    # "internal error: ValueError: could not convert string to float" in volumize
    for i, (key, name, attr, cmd) in enumerate([
            ("velocity", "VELOCITY.h5", "bed_depth_m", "volumize"),
            ("velocity", "VELOCITY.h5", "alpha", "volumize"),
            ("volumize", "VOLUME.h5", "particle_radius", "simulate"),
            ("reconstruct", "RECON.h5", "light_slant_deg", "velocity")]):
        f_path = _copy(stage_files, key, tmp_path, f"{i}{name}")
        with h5py.File(f_path, "r+") as f:
            f.attrs[attr] = ""
        res = run_cli([cmd, f_path.name, "-o", f"out{i}.h5"], tmp_path)
        _refused(res, tmp_path / f"out{i}.h5", f_path.name, attr)


def test_stacked_particles_are_refused_before_the_quadratic_neighbour_loops(stage_files,
                                                                             tmp_path):
    # was: a VOLUME.h5 declaring 10^6 particles it never wrote (all read as the origin; found
    # by the long fuzz run) ran simulate past the fuzzer's 90 s limit
    f_path = _copy(stage_files, "volumize", tmp_path, "VOLUME.h5")
    with h5py.File(f_path, "r+") as f:
        frames = f["frame_offsets"].shape[0] - 1
        n = 200_000
        for name in ("position", "velocity", "normal", "surface", "frame_offsets"):
            if name not in f:
                continue
            old = f[name]
            shape, dtype = old.shape, old.dtype
            del f[name]
            if name == "frame_offsets":
                f[name] = np.linspace(0, n, frames + 1).astype(np.int64)
            else:
                f.create_dataset(name, shape=(n,) + shape[1:], dtype=dtype,
                                 chunks=(64,) + shape[1:])
    res = run_cli(["simulate", "VOLUME.h5", "-o", "out.h5", "--frames", "1"], tmp_path,
                  timeout=60)
    _refused(res, tmp_path / "out.h5", "VOLUME.h5", "position", "one cube")


def test_a_far_particle_in_a_later_volume_frame_is_refused(stage_files, tmp_path):
    # was: one particle of a later frame 2.8e17 m away (found by the long fuzz run) overflowed
    # the correction grid's int64 cell count: exit 1 "internal error: ValueError: dims must be
    # >= 1 along every axis, got [-9223372036854775807, 4, 3]"
    f_path = _copy(stage_files, "volumize", tmp_path, "VOLUME.h5")
    with h5py.File(f_path, "r+") as f:
        last = int(f["frame_offsets"][-2])
        f["position"][last] = [2.8e17, 0.0, 0.0]
    res = run_cli(["simulate", "VOLUME.h5", "-o", "out.h5"], tmp_path)
    _refused(res, tmp_path / "out.h5", "VOLUME.h5", "position", "outside the box")


def test_far_points_do_not_overflow_the_cell_grid():
    from vidfluid_cli.grid.cellgrid import CellGrid, GridTooLarge
    pts = np.array([[0.0, 0.0, 0.0], [2.8e17, 1.0, 1.0]])
    grid = CellGrid.around(pts, 0.01, grow=True)
    assert np.all(grid.dims >= 1)
    for build in (lambda: CellGrid.around(pts, 0.01, grow=False),
                  lambda: CellGrid.covering(pts[0], pts[1], 0.01)):
        try:
            build()
        except GridTooLarge as e:
            assert "cells" in str(e)
        else:
            raise AssertionError("a 10^17 m span must not fit the cell cap")


def test_opencv_warnings_stay_off_stderr(tmp_path):
    # was: a 1x1 four-channel TIFF frame folder (found by the long fuzz run) put OpenCV's
    # "[ WARN:0@...] TIFFReadDirectory: ..." line on stderr before vidfluid's one-line error
    import cv2
    frames = tmp_path / "frames"
    frames.mkdir()
    for i in range(4):
        cv2.imwrite(str(frames / f"f{i}.tif"), np.full((1, 1, 4), 100 + i, np.uint8))
    res = run_cli(["reconstruct", "frames", "-o", "out.h5"], tmp_path)
    assert "WARN" not in res.stderr, res.stderr
    assert check_outcome(res, tmp_path / "out.h5", names=("frames",), stage="reconstruct") \
        in ("exit 0", "exit 2")
