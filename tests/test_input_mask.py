"""``input.roi`` and ``input.mask``: only the water is reconstructed, on clips with known truth.

The clip with a bank is the synthetic wave clip with its left part replaced by a still, textured
bank (grass, stones): without a mask the light estimate and shape from shading take the bank for
water; with the mask they see only the water, and the quality figure tells the two apart.
"""
from __future__ import annotations

import json

import cv2
import h5py
import numpy as np
import pytest
import yaml

from conftest import assert_one_line_error
from vidfluid_cli.io.video import iter_frames, write_video
from vidfluid_cli.synthetic import make_clip, read_truth
from vidfluid_cli.vision.light import estimate_light
from vidfluid_cli.vision.rectify import polygon_mask

ROWS, COLS = 64, 96
BANK_COLS = 30  # columns 0..29 are the bank
#: the water's outline: a shore that runs slanted from x = 29.5 at the top to 39.5 at the bottom
#: (vertices between pixel centres, so which pixel is water is not a matter of rounding)
POLYGON = [[29.5, -0.5], [96.5, -0.5], [96.5, 63.5], [39.5, 63.5]]


@pytest.fixture(scope="module")
def clips(tmp_path_factory):
    root = tmp_path_factory.mktemp("bank")
    top = make_clip(root / "waves", "waves", rows=ROWS, cols=COLS, frames=6, container="mkv")
    rng = np.random.default_rng(3)
    bank = cv2.GaussianBlur(rng.integers(20, 235, (ROWS, COLS, 3), dtype=np.uint8), (3, 3), 0)
    shore = ~polygon_mask((ROWS, COLS), np.array(POLYGON))
    assert shore[:, :BANK_COLS].all() and not shore[:, 40:].any()
    frames = [np.where(shore[..., None], bank, f.bgr) for f in iter_frames(top / "clip.mkv")]
    with_bank = write_video(root / "bank.mkv", frames, 25.0)
    return top, with_bank, shore, root


def _config(path, light=True, **input_section):
    scene = {"fps": 25.0, "meters_per_pixel": 0.01, "bed_depth_m": 0.1}
    if light:
        scene.update(light_tilt_deg=30.0, light_slant_deg=45.0)
    cfg = {"scene": scene}
    if input_section:
        cfg["input"] = input_section
    path.write_text(yaml.safe_dump(cfg))
    return path


def _read(path):
    with h5py.File(path, "r") as f:
        return {k: f[k][()] for k in ("height", "water_mask")} | dict(f.attrs)


def _corr(a, b):
    return float(np.corrcoef(a.ravel(), b.ravel())[0, 1])


def test_roi_is_the_clip_the_camera_would_have_recorded_of_it(clips, invoke, tmp_path):
    """Reconstructing with input.roi gives exactly what the same pixels cut out beforehand give,
    and the cut heights correlate with the truth there."""
    top, _, _, _ = clips
    truth = read_truth(top)["height"]
    roi = [20, 8, 64, 48]
    x0, y0, w, h = roi
    cut_dir = tmp_path / "cut"
    cut_dir.mkdir()
    for f in iter_frames(top / "clip.mkv"):
        cv2.imwrite(str(cut_dir / f"{f.index:03d}.png"), f.bgr[y0:y0 + h, x0:x0 + w])
    r = invoke("reconstruct", cut_dir, "-o", tmp_path / "cut.h5", "--config",
               _config(tmp_path / "cut.yaml"))
    assert r.exit_code == 0, r.output
    r = invoke("reconstruct", top / "clip.mkv", "-o", tmp_path / "roi.h5", "--config",
               _config(tmp_path / "roi.yaml", roi=roi))
    assert r.exit_code == 0, r.output
    cut, by_roi = _read(tmp_path / "cut.h5"), _read(tmp_path / "roi.h5")
    assert by_roi["height"].shape == (6, h, w) and (by_roi["rows"], by_roi["cols"]) == (h, w)
    assert list(by_roi["crop"]) == roi and by_roi["water_mask"].all()
    np.testing.assert_array_equal(by_roi["height"], cut["height"])
    sub = truth[:, y0:y0 + h, x0:x0 + w]
    # measured 0.80 (the whole frame gives 0.94 on these pixels: a cut loses the long waves'
    # context beyond its edges, docs/footage.md)
    assert np.median([_corr(by_roi["height"][k], sub[k]) for k in range(6)]) > 0.75


@pytest.mark.parametrize("as_file", [False, True])
def test_mask_keeps_the_bank_out(clips, invoke, tmp_path, as_file):
    top, with_bank, shore, _ = clips
    truth = read_truth(top)["height"]
    if as_file:
        img = np.where(shore, 0, 255).astype(np.uint8)
        cv2.imwrite(str(tmp_path / "water.png"), img)
        mask = "water.png"  # relative to the config file's folder
    else:
        mask = POLYGON
    # light not given: estimated, from the water alone when masked
    r = invoke("reconstruct", with_bank, "-o", tmp_path / "masked.h5", "--config",
               _config(tmp_path / "masked.yaml", light=False, mask=mask))
    assert r.exit_code == 0, r.output
    r2 = invoke("reconstruct", with_bank, "-o", tmp_path / "unmasked.h5", "--config",
                _config(tmp_path / "unmasked.yaml", light=False))
    assert r2.exit_code == 0, r2.output
    m, u = _read(tmp_path / "masked.h5"), _read(tmp_path / "unmasked.h5")
    # the grid is the water's bounding box: columns 30..95
    assert m["height"].shape == (6, ROWS, COLS - BANK_COLS)
    water = m["water_mask"]
    np.testing.assert_array_equal(water, ~shore[:, BANK_COLS:])
    assert np.all(m["height"][:, ~water] == 0)
    assert np.abs(m["height"][:, water].mean(axis=1)).max() < 1e-4
    # the light estimated from the water alone is the one estimated on the clip without a bank
    # (46.3 deg; the estimator's own bias on these waves, the rendering light is 30 deg), the
    # one estimated over the bank is not (-40.5 deg)
    clean = estimate_light([f.grey for f in iter_frames(top / "clip.mkv")])
    assert abs(m["light_tilt_deg"] - clean.tilt_deg) < 3.0, (m["light_tilt_deg"], clean)
    assert abs(u["light_tilt_deg"] - clean.tilt_deg) > 30.0, (u["light_tilt_deg"], clean)
    eta = truth[:, :, BANK_COLS:]
    c_masked = np.median([_corr(m["height"][k][water], eta[k][water]) for k in range(6)])
    c_unmasked = np.median([_corr(u["height"][k][:, BANK_COLS:][water], eta[k][water])
                            for k in range(6)])
    assert c_masked > 0.8 and c_masked > c_unmasked + 0.1, (c_masked, c_unmasked)
    # the quality figure, without truth, ranks them alike, if by less (measured 0.956 and
    # 0.930: one image's shading can be explained by some height field, the bank's too; the
    # regulariser and the clean-up explain it less well, 0.84 over the bank alone)
    assert m["quality_correlation_mean"] > 0.9
    assert m["quality_correlation_mean"] > u["quality_correlation_mean"] + 0.01


@pytest.mark.parametrize("section, needle", [
    ({"roi": [80, 0, 40, 20]}, "input.roi"),
    ({"roi": [1.5, 0, 10, 10]}, "input.roi"),
    ({"roi": [0, 0, 10]}, "input.roi"),
    ({"mask": [[0, 0], [5, 5]]}, "input.mask"),
    ({"mask": [[0, 0], [5, "a"], [3, 3]]}, "input.mask"),
    ({"mask": "missing.png"}, "input.mask"),
    ({"mask": [[-10, -10], [-5, -10], [-5, -5]]}, "water pixels"),
])
def test_bad_roi_or_mask_is_a_one_line_error(tmp_path, tiny_waves, invoke, section, needle):
    r = invoke("reconstruct", tiny_waves / "clip.mkv", "-o", tmp_path / "r.h5", "--config",
               _config(tmp_path / "bad.yaml", **section))
    assert_one_line_error(r, needle)
    assert not (tmp_path / "r.h5").exists()


def test_mask_image_of_the_wrong_size_is_refused(tmp_path, tiny_waves, invoke):
    cv2.imwrite(str(tmp_path / "m.png"), np.full((10, 10), 255, np.uint8))
    r = invoke("reconstruct", tiny_waves / "clip.mkv", "-o", tmp_path / "r.h5", "--config",
               _config(tmp_path / "c.yaml", mask="m.png"))
    assert_one_line_error(r, "m.png", "input.mask", "10x10", "40x32")


def test_masked_file_of_the_earlier_solve_is_not_current(clips, invoke, tmp_path):
    """A masked fourier-st RECON.h5 records that its masked pixels carried no data; one without
    that record (made before the solve left them out) is not current: refused, not skipped."""
    _, with_bank, _, _ = clips
    cfg = _config(tmp_path / "masked.yaml", mask=POLYGON)
    out = tmp_path / "masked.h5"
    r = invoke("reconstruct", with_bank, "-o", out, "--config", cfg)
    assert r.exit_code == 0, r.output
    with h5py.File(out, "r") as f:
        params = json.loads(f.attrs["params"])
    assert params["input"]["masked_pixels"] == "no data"
    r = invoke("reconstruct", with_bank, "-o", out, "--config", cfg)
    assert r.exit_code == 0 and "skipping" in r.output, r.output
    del params["input"]["masked_pixels"]
    with h5py.File(out, "r+") as f:
        f.attrs["params"] = json.dumps(params)
    r = invoke("reconstruct", with_bank, "-o", out, "--config", cfg)
    assert r.exit_code == 2, r.output
    assert_one_line_error(r, "made with other parameters", "--overwrite")
