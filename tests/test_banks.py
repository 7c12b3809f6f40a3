"""Banks are walls (issue 14 follow-up): the water mask reaches volumize and simulate.

A synthetic wave clip with a polygon mask cut as a slanted channel (banks on both sides, so the
stage files' grid, the water's bounding box, holds bank pixels in two corners), run through
``vidfluid run`` at the shipped defaults: VOLUME.h5 has no particle over a bank pixel, SIM.h5's
fluid stays off the banks, the walls hold the water on their own (without the correction, and
the same run without them spills it), and an all-true mask changes nothing, bit for bit.
"""
from __future__ import annotations

import shutil

import h5py
import numpy as np
import pytest
import yaml
from scipy.ndimage import distance_transform_edt

from conftest import assert_one_line_error
from vidfluid_cli.sph.boundary_banks import count_bank_walls, sample_bank_walls
from vidfluid_cli.synthetic import make_clip
from vidfluid_cli.volume.lattice import lattice_columns

ROWS, COLS = 48, 64
#: the channel: its left bank runs from x = 6.5 at the top to 22.5 at the bottom, its right bank
#: from 41.5 to 63.5 (vertices between pixel centres, so no pixel is water by rounding)
CHANNEL = [[6.5, -0.5], [COLS - 22.5, -0.5], [COLS - 0.5, ROWS - 0.5], [22.5, ROWS - 0.5]]


def _config(path, clip, **input_section):
    cfg = {"scene": {"fps": 25.0, "meters_per_pixel": 0.01, "bed_depth_m": 0.1,
                     "light_tilt_deg": 30.0, "light_slant_deg": 45.0},
           "input": {"path": str(clip), **input_section}, "workdir": str(path.parent / path.stem)}
    path.write_text(yaml.safe_dump(cfg))
    return path


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """``vidfluid run --to simulate`` of the clip with the channel mask and without a mask."""
    from click.testing import CliRunner

    from vidfluid_cli.cli.main import cli
    root = tmp_path_factory.mktemp("banks")
    clip = make_clip(root / "clip", "waves", rows=ROWS, cols=COLS, frames=6, container="mkv")
    out = {}
    for name, section in (("channel", {"mask": CHANNEL}), ("plain", {})):
        cfg = _config(root / f"{name}.yaml", clip / "clip.mkv", **section)
        r = CliRunner().invoke(cli, ["run", str(cfg), "--to", "simulate"],
                               catch_exceptions=False)
        assert r.exit_code == 0, r.output
        out[name] = root / name
    return out


def _pixels(pos, s, rows, cols):
    """(row, col) of the pixel nearest each particle's (X, Y) (method.md §0)."""
    c = np.clip(np.rint(pos[:, 0] / s).astype(np.int64), 0, cols - 1)
    r = np.clip(np.rint(rows - 1 - pos[:, 1] / s).astype(np.int64), 0, rows - 1)
    return r, c


def _over_bank(sim_path, water, s):
    """Per frame, the largest distance (px) inside the banks of a fluid particle's pixel."""
    inside = distance_transform_edt(~water)  # 0 on water, px to the nearest water pixel on bank
    with h5py.File(sim_path, "r") as f:
        off, pos = f["frame_offsets"][()], f["position"][()]
    return np.array([inside[_pixels(pos[off[k]:off[k + 1]], s, *water.shape)].max()
                     for k in range(len(off) - 1)])


def test_volume_has_no_particle_over_a_bank(runs):
    with h5py.File(runs["channel"] / "RECON.h5", "r") as f:
        recon_water = f["water_mask"][()]
    with h5py.File(runs["channel"] / "VOLUME.h5", "r") as f:
        water = f["water_mask"][()]
        s = float(f.attrs["meters_per_pixel"])
        pos, off = f["position"][()], f["frame_offsets"][()]
    with h5py.File(runs["plain"] / "VOLUME.h5", "r") as f:
        plain = int(np.diff(f["frame_offsets"][()]).max())
    np.testing.assert_array_equal(water, recon_water)
    assert 0.5 < water.mean() < 0.8  # the grid holds banks (measured 0.67 water)
    assert water.all(axis=0).any() and not water.all(axis=1).any()  # banks on both sides
    assert np.all(water[_pixels(pos, s, *water.shape)])
    # the volume is the water's, not the grid's (the plain grid is 64 wide, the channel's 57)
    per_frame = np.diff(off)
    assert per_frame.min() > 0
    assert per_frame.max() < 0.8 * plain * water.shape[1] / COLS


def test_simulated_fluid_stays_off_the_banks(runs):
    """At the shipped defaults (correction on): no fluid particle stands over a bank pixel
    farther than a particle radius from the water."""
    with h5py.File(runs["channel"] / "VOLUME.h5", "r") as f:
        water, s = f["water_mask"][()], float(f.attrs["meters_per_pixel"])
        radius_px = float(f.attrs["particle_radius_px"])
    with h5py.File(runs["channel"] / "SIM.h5", "r") as f:
        assert f.attrs["complete"] and int(f.attrs["frames_done"]) == 6
        assert int(f.attrs["bank_wall_particles"]) > 0
        assert not np.any(f["wall_hits"][()])
    assert np.all(_over_bank(runs["channel"] / "SIM.h5", water, s) <= radius_px)


def test_the_walls_hold_the_water_without_the_correction(runs, invoke, tmp_path, monkeypatch):
    """SPH alone for 0.32 s: the walls keep the water in the channel; without them (the same
    volume, walls switched off) the water spills many pixels into the empty bank columns."""
    vol = runs["channel"] / "VOLUME.h5"
    with h5py.File(vol, "r") as f:
        water, s = f["water_mask"][()], float(f.attrs["meters_per_pixel"])
        radius_px = float(f.attrs["particle_radius_px"])
    r = invoke("simulate", vol, "-o", tmp_path / "walls.h5", "--no-correction", "--frames", 8)
    assert r.exit_code == 0, r.output
    assert "bank wall particles" in r.stderr
    held = _over_bank(tmp_path / "walls.h5", water, s)
    assert held.max() <= radius_px, held  # measured at most 1 px (R = 1.5 px)
    monkeypatch.setattr("vidfluid_cli.stages.simulate.add_bank_walls", lambda *a, **k: 0)
    r = invoke("simulate", vol, "-o", tmp_path / "open.h5", "--no-correction", "--frames", 8)
    assert r.exit_code == 0, r.output
    spilled = _over_bank(tmp_path / "open.h5", water, s)
    assert spilled.max() > 5 * radius_px, spilled  # measured 17.9 px at frame 8


def test_an_all_true_mask_changes_nothing(runs, invoke, tmp_path):
    """The unmasked clip's files carry an all-true water_mask; the same files without the
    dataset (a hand-written or older VELOCITY.h5, which volumize and simulate read as all
    water) give bit-identical particles and simulation."""
    src = runs["plain"]
    with h5py.File(src / "VOLUME.h5", "r") as f:
        assert f["water_mask"][()].all()
    with h5py.File(src / "SIM.h5", "r") as f:
        assert int(f.attrs["bank_wall_particles"]) == 0
    shutil.copy(src / "VELOCITY.h5", tmp_path / "VELOCITY.h5")
    with h5py.File(tmp_path / "VELOCITY.h5", "r+") as f:
        del f["water_mask"]
    r = invoke("volumize", tmp_path / "VELOCITY.h5", "-o", tmp_path / "VOLUME.h5")
    assert r.exit_code == 0, r.output
    r = invoke("simulate", tmp_path / "VOLUME.h5", "-o", tmp_path / "SIM.h5")
    assert r.exit_code == 0, r.output
    for name, keys in (("VOLUME.h5", ("frame_offsets", "position", "velocity", "surface",
                                      "normal")),
                       ("SIM.h5", ("frame_offsets", "position", "velocity", "origin", "time",
                                   "wall_hits"))):
        with h5py.File(src / name, "r") as a, h5py.File(tmp_path / name, "r") as b:
            assert "water_mask" not in b
            for k in keys:
                np.testing.assert_array_equal(a[k][()], b[k][()], err_msg=f"{name}: {k}")


def test_bank_walls_continue_the_lattice_and_face_away_from_the_water():
    """The wall particles stand on the volume's lattice in the bank columns next to the water,
    at the fluid's levels, with horizontal normals pointing into the bank."""
    rows, cols, r_px, s = 30, 36, 1.5, 0.01
    water = np.zeros((rows, cols), bool)
    water[:, 12:] = True  # a straight bank on the left, columns 0..11
    kw = dict(radius_px=r_px, z_bed=0.0, z_top=0.1, layers=2)
    pos, nrm = sample_bank_walls(water, meters_per_pixel=s, **kw)
    assert len(pos) == count_bank_walls(water, radius_m=r_px * s, **kw)
    xs, ys = lattice_columns(rows, cols, r_px)
    # the lattice columns at x = 7 and 10 px (2 layers), the water starts at 13
    np.testing.assert_allclose(np.unique(pos[:, 0]) / s, [7.0, 10.0])
    assert set(np.round(np.unique(pos[:, 1]) / s, 6)) == set(np.round(rows - 1 - ys, 6))
    np.testing.assert_allclose(np.unique(pos[:, 2]), 0.015 * (1 + 2 * np.arange(3)))
    np.testing.assert_allclose(nrm, np.tile([-1.0, 0.0, 0.0], (len(nrm), 1)), atol=1e-12)
    assert len(sample_bank_walls(np.ones((rows, cols), bool), meters_per_pixel=s, **kw)[0]) == 0
    assert count_bank_walls(None, radius_m=r_px * s, **kw) == 0
    assert xs[2] == 7.0 and xs[4] == 13.0


@pytest.mark.parametrize("mask, needle", [
    (np.zeros((ROWS, 57), bool), "no pixel is water"),
    (np.ones((3,), bool), "expected a (48, 57) dataset"),
])
def test_a_volume_water_mask_that_makes_no_sense_is_refused(runs, invoke, tmp_path, mask,
                                                             needle):
    shutil.copy(runs["channel"] / "VOLUME.h5", tmp_path / "VOLUME.h5")
    with h5py.File(tmp_path / "VOLUME.h5", "r+") as f:
        del f["water_mask"]
        f["water_mask"] = mask
    r = invoke("simulate", tmp_path / "VOLUME.h5", "-o", tmp_path / "SIM.h5", "--frames", 1)
    assert_one_line_error(r, "VOLUME.h5", "water_mask", needle)
    assert not (tmp_path / "SIM.h5").exists()


def test_a_resumed_run_keeps_its_bank_walls(runs, invoke, tmp_path):
    """The walls are rebuilt from VOLUME.h5 when a run resumes: 3 intervals then 2 more give
    the uninterrupted 5 intervals' frames, bit for bit."""
    vol = runs["channel"] / "VOLUME.h5"
    r = invoke("simulate", vol, "-o", tmp_path / "whole.h5", "--frames", 5)
    assert r.exit_code == 0, r.output
    r = invoke("simulate", vol, "-o", tmp_path / "part.h5", "--frames", 3)
    assert r.exit_code == 0, r.output
    r = invoke("simulate", vol, "-o", tmp_path / "part.h5", "--frames", 5, "--resume")
    assert r.exit_code == 0, r.output
    with h5py.File(tmp_path / "whole.h5", "r") as a, h5py.File(tmp_path / "part.h5", "r") as b:
        assert int(b.attrs["bank_wall_particles"]) == int(a.attrs["bank_wall_particles"]) > 0
        for k in ("frame_offsets", "position", "velocity", "origin"):
            np.testing.assert_array_equal(a[k][()], b[k][()], err_msg=k)


def test_volumize_refuses_a_mask_no_lattice_column_stands_on(runs, invoke, tmp_path):
    """One water pixel between the lattice's column centres: nothing to fill, exit 2."""
    shutil.copy(runs["channel"] / "VELOCITY.h5", tmp_path / "VELOCITY.h5")
    with h5py.File(tmp_path / "VELOCITY.h5", "r+") as f:
        mask = np.zeros(f["water_mask"].shape, bool)
        mask[0, 0] = True  # the first column centre is pixel (1, 1) at R = 1.5 px
        del f["water_mask"]
        f["water_mask"] = mask
    r = invoke("volumize", tmp_path / "VELOCITY.h5", "-o", tmp_path / "VOLUME.h5")
    assert_one_line_error(r, "VELOCITY.h5", "water_mask", "no lattice column")
    assert not (tmp_path / "VOLUME.h5").exists()
