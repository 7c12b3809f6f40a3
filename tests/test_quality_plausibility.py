"""A velocity that can be true: the velocity stage's checks against shallow-water physics, and the
sound speed simulate takes from a velocity estimate (issue 14 item 3)."""
from __future__ import annotations

import h5py
import numpy as np
import pytest
import yaml

from vidfluid_cli.io.video import write_video
from vidfluid_cli.sph.constants import G
from vidfluid_cli.synthetic import read_truth
from vidfluid_cli.vision.plausibility import MAX_FROUDE, flow_plausibility, frame_ranges


def _kw(truth):
    s, d = truth["meters_per_pixel"], truth["bed_depth_m"]
    return dict(fps=truth["fps"], depth_px=d / s, g_px=G / s)


def test_true_waves_are_plausible_and_a_runaway_is_not(small_waves):
    truth = read_truth(small_waves)
    ok = flow_plausibility(truth["height"], truth["u"], truth["v"], **_kw(truth))
    assert not ok["implausible"].any()
    # linear waves move the water at u = c eta / d: Fr ~ eta / d, a few hundredths here
    eta_over_d = np.abs(truth["height"]).max() / _kw(truth)["depth_px"]
    assert ok["froude_p99"].max() <= 1.2 * eta_over_d
    assert np.all(ok["mass_residual"] < 1.0)
    fast = flow_plausibility(truth["height"], 40 * truth["u"], 40 * truth["v"], **_kw(truth))
    assert fast["implausible"].all() and fast["froude_p99"].min() > MAX_FROUDE
    # no velocity at all explains none of the surface's change: a residual of exactly 1
    still = flow_plausibility(truth["height"], 0 * truth["u"], 0 * truth["v"], **_kw(truth))
    np.testing.assert_allclose(still["mass_residual"], 1.0, rtol=1e-12)


def test_frame_ranges():
    assert frame_ranges(np.array([0, 1, 2, 5, 7, 8])) == "0-2, 5, 7-8"
    assert frame_ranges(np.arange(0, 40, 2), limit=2) == "0, 2 and 18 more runs"


def _config(path, **scene):
    path.write_text(yaml.safe_dump({"scene": {"meters_per_pixel": 0.01, "bed_depth_m": 0.1,
                                              **scene}}))
    return path


def test_velocity_stage_records_a_plausible_clip_without_warning(small_waves, invoke, tmp_path):
    cfg = _config(tmp_path / "c.yaml", light_tilt_deg=30.0, light_slant_deg=45.0)
    r = invoke("reconstruct", small_waves / "clip.mkv", "-o", tmp_path / "R.h5", "--config", cfg)
    assert r.exit_code == 0, r.output
    r = invoke("velocity", tmp_path / "R.h5", "-o", tmp_path / "V.h5", "--config", cfg)
    assert r.exit_code == 0, r.output
    assert "implausible" not in r.stderr
    with h5py.File(tmp_path / "V.h5", "r") as f:
        T = f["u"].shape[0]
        for name in ("froude_p99", "speed_p99", "mass_residual", "implausible"):
            assert f[name].shape == (T,)
        assert not f["implausible"][()].any() and f.attrs["implausible_frames"] == 0
        assert f.attrs["froude_p99_max"] < 0.1
    r = invoke("info", tmp_path / "V.h5")
    assert "plausibility       plausible" in r.output


def test_flicker_that_is_not_water_is_flagged_naming_the_frames(invoke, tmp_path):
    """Independent random textures each frame (no water moves like that): the mass balance
    cannot be met, and the warning names the frames."""
    import cv2
    rng = np.random.default_rng(0)
    frames = []
    for _ in range(8):
        img = cv2.GaussianBlur(rng.normal(128, 60, (40, 48)).astype(np.float32), (0, 0), 2.0)
        frames.append(np.clip((img - 128) * 3 + 128, 0, 255).astype(np.uint8))
    clip = write_video(tmp_path / "flicker.mkv", frames, 25.0)
    cfg = _config(tmp_path / "c.yaml", bed_depth_m=0.5)
    r = invoke("reconstruct", clip, "-o", tmp_path / "R.h5", "--config", cfg)
    assert r.exit_code == 0, r.output
    r = invoke("velocity", tmp_path / "R.h5", "-o", tmp_path / "V.h5", "--config", cfg)
    assert r.exit_code == 0, r.output  # a warning, not a refusal: the user decides
    assert "the velocity is implausible" in r.stderr
    assert "mass-balance residual" in r.stderr and "frames 0-7" in r.stderr
    with h5py.File(tmp_path / "V.h5", "r") as f:
        assert f["implausible"][()].all()
    assert "implausible in 8 frames" in invoke("info", tmp_path / "V.h5").output


def test_simulate_sound_speed_is_bounded_by_physics_not_by_a_runaway_velocity(
        tiny_waves, invoke, tmp_path):
    cfg = _config(tmp_path / "c.yaml", light_tilt_deg=30.0, light_slant_deg=45.0)
    for stage, src, out in (("reconstruct", tiny_waves / "clip.mkv", "R.h5"),
                            ("velocity", tmp_path / "R.h5", "V.h5"),
                            ("volumize", tmp_path / "V.h5", "VOL.h5")):
        r = invoke(stage, src, "-o", tmp_path / out, "--config", cfg)
        assert r.exit_code == 0, r.output
    # a runaway estimate, 50 m/s in 10 cm of water, as a velocity stage without checks gave
    with h5py.File(tmp_path / "VOL.h5", "r+") as f:
        vel = f["velocity"][()]
        vel[:, 0] += 50.0
        f["velocity"][...] = vel
        top = float(f["position"][:, 2].max())
    r = invoke("simulate", tmp_path / "VOL.h5", "-o", tmp_path / "S.h5", "--config", cfg,
               "--frames", 1)
    assert r.exit_code == 0, r.output
    assert "sound speed is set for" in r.stderr
    with h5py.File(tmp_path / "S.h5", "r") as f:
        c = float(f.attrs["sound_speed"])
    # 10 x the cap 2 sqrt(g H) (H: the fluid's height above the bed), not 10 x 50 m/s
    assert c == pytest.approx(10 * 2 * np.sqrt(G * top), rel=1e-3)


@pytest.mark.parametrize("mask, needle", [
    (np.zeros((32, 40), bool), "no pixel is water"),
    (np.ones((3,), bool), "expected a (32, 40) dataset"),
    (np.full((32, 40), b"x"), "expected booleans"),
])
def test_a_hand_written_water_mask_that_makes_no_sense_is_refused(tiny_waves, invoke, tmp_path,
                                                                    mask, needle):
    from conftest import assert_one_line_error
    cfg = _config(tmp_path / "c.yaml", light_tilt_deg=30.0, light_slant_deg=45.0)
    r = invoke("reconstruct", tiny_waves / "clip.mkv", "-o", tmp_path / "R.h5", "--config", cfg)
    assert r.exit_code == 0, r.output
    with h5py.File(tmp_path / "R.h5", "r+") as f:
        del f["water_mask"]
        f["water_mask"] = mask
    r = invoke("velocity", tmp_path / "R.h5", "-o", tmp_path / "V.h5", "--config", cfg)
    assert_one_line_error(r, "water_mask", needle)
    assert not (tmp_path / "V.h5").exists()
