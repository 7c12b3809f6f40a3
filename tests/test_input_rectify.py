"""``input.rectify``: an oblique view of known waves, rectified back, is as good as a top-down one.

The oblique clip is made the way a camera would see the synthetic waves: the top-down render
(Lambertian shading does not depend on the viewing direction) warped by a known homography onto
a larger frame with a textured bank around the water, encoded losslessly. ``vidfluid reconstruct``
with the four corners' image and water positions must give heights that correlate with the truth
within 0.05 of what the top-down clip gives.
"""
from __future__ import annotations

import cv2
import h5py
import numpy as np
import pytest
import yaml

from conftest import assert_one_line_error
from vidfluid_cli.io.video import iter_frames, write_video
from vidfluid_cli.synthetic import make_clip, read_truth
from vidfluid_cli.vision.rectify import (apply_homography, homography, plan_rectification,
                                         warp_to_grid)

ROWS, COLS, S = 72, 96, 0.01
#: where the truth frame's corners (top-left, top-right, bottom-right, bottom-left) appear in the
#: 200x150 oblique frame: the far bank (top) narrower, as from a camera on the near bank
IMAGE_CORNERS = [[50.0, 20.0], [150.0, 20.0], [195.0, 140.0], [5.0, 140.0]]
#: the same corners on the water plane, m (X along columns, Y up the frame: row 0 is Y = 0.71)
WATER_CORNERS = [[0.0, (ROWS - 1) * S], [(COLS - 1) * S, (ROWS - 1) * S], [(COLS - 1) * S, 0.0],
                 [0.0, 0.0]]


def _oblique_clip(top_down, out):
    """Warp every frame of the top-down clip onto a 200x150 oblique view with a textured bank."""
    src = np.array([[0, 0], [COLS - 1, 0], [COLS - 1, ROWS - 1], [0, ROWS - 1]], np.float32)
    Hpix = cv2.getPerspectiveTransform(src, np.array(IMAGE_CORNERS, np.float32))
    rng = np.random.default_rng(5)
    bank = rng.integers(40, 220, size=(150, 200, 3), dtype=np.uint8)  # grass and stones
    frames = []
    for f in iter_frames(top_down):
        water = cv2.warpPerspective(f.bgr, Hpix, (200, 150), flags=cv2.INTER_CUBIC)
        inside = cv2.warpPerspective(np.full((ROWS, COLS), 255, np.uint8), Hpix, (200, 150),
                                     flags=cv2.INTER_NEAREST) > 0
        frames.append(np.where(inside[..., None], water, bank))
    return write_video(out, frames, 25.0)


def _median_correlation(recon, truth):
    with h5py.File(recon, "r") as f:
        h = f["height"][()]
    eta = truth["height"]
    assert h.shape == eta.shape
    # the edge pixels see the wrap of the warp's interpolation: compare the interior
    core = (slice(None), slice(2, -2), slice(2, -2))
    h, eta = h[core], eta[core]
    return float(np.median([np.corrcoef(h[k].ravel(), eta[k].ravel())[0, 1]
                            for k in range(len(h))]))


@pytest.fixture(scope="module")
def clips(tmp_path_factory):
    root = tmp_path_factory.mktemp("oblique")
    top = make_clip(root / "top", "waves", rows=ROWS, cols=COLS, frames=6, container="mkv")
    oblique = _oblique_clip(top / "clip.mkv", root / "oblique.mkv")
    return top, oblique, root


def _config(path, **input_section):
    cfg = {"scene": {"fps": 25.0, "meters_per_pixel": S, "bed_depth_m": 0.1,
                     "light_tilt_deg": 30.0, "light_slant_deg": 45.0}}
    if input_section:
        cfg["input"] = input_section
    path.write_text(yaml.safe_dump(cfg))
    return path


def test_rectified_oblique_view_correlates_like_the_top_down_one(clips, invoke):
    top, oblique, root = clips
    truth = read_truth(top)
    r = invoke("reconstruct", top / "clip.mkv", "-o", root / "top.h5", "--config",
               _config(root / "top.yaml"))
    assert r.exit_code == 0, r.output
    rect = {"image_points": IMAGE_CORNERS, "water_points": WATER_CORNERS,
            "meters_per_pixel": S}
    r = invoke("reconstruct", oblique, "-o", root / "oblique.h5", "--config",
               _config(root / "oblique.yaml", rectify=rect))
    assert r.exit_code == 0, r.output
    c_top = _median_correlation(root / "top.h5", truth)
    c_obl = _median_correlation(root / "oblique.h5", truth)
    assert c_top > 0.8  # the comparison means something only if the top-down one works
    assert c_obl >= c_top - 0.05, (c_obl, c_top)
    with h5py.File(root / "oblique.h5", "r") as f:
        assert f.attrs["meters_per_pixel"] == pytest.approx(S)
        assert (f.attrs["rows"], f.attrs["cols"]) == (ROWS, COLS)
        assert f["water_mask"][()].all()  # the bank lies outside the water corners
        assert f.attrs["quality_correlation_mean"] > 0.8


def test_without_rectification_the_oblique_view_is_worse(clips, invoke):
    """The control: cropping the oblique frame to the water's box does not recover the waves."""
    top, oblique, root = clips
    cfg = _config(root / "crop.yaml", roi=[5, 20, 191, 121])
    r = invoke("reconstruct", oblique, "-o", root / "crop.h5", "--config", cfg)
    assert r.exit_code == 0, r.output
    with h5py.File(root / "crop.h5", "r") as f:
        h = f["height"][()]
    eta = read_truth(top)["height"]
    # resample the truth onto the oblique crop to compare like with like
    plan = plan_rectification(IMAGE_CORNERS, WATER_CORNERS, meters_per_pixel=S)
    ys, xs = np.mgrid[20:141, 5:196]
    grid = np.linalg.solve(plan.grid_to_image, np.stack([xs.ravel(), ys.ravel(),
                                                         np.ones(xs.size)]))
    c, rr = grid[0] / grid[2], grid[1] / grid[2]
    inside = (c > 2) & (c < COLS - 3) & (rr > 2) & (rr < ROWS - 3)
    corr = []
    for k in range(len(h)):
        t = cv2.remap(eta[k].astype(np.float32), c.reshape(xs.shape).astype(np.float32),
                      rr.reshape(xs.shape).astype(np.float32), cv2.INTER_LINEAR).ravel()
        corr.append(np.corrcoef(h[k].ravel()[inside], t[inside])[0, 1])
    assert np.median(corr) < _median_correlation(root / "oblique.h5", read_truth(top)) - 0.1


def test_homography_matches_opencv_and_scale_follows_from_the_points():
    rng = np.random.default_rng(1)
    img = np.array(IMAGE_CORNERS) + rng.normal(0, 2, (4, 2))
    H = homography(np.array(WATER_CORNERS), img)
    ref = cv2.getPerspectiveTransform(np.array(WATER_CORNERS, np.float32),
                                      img.astype(np.float32))
    np.testing.assert_allclose(H, ref / ref[2, 2], rtol=1e-4, atol=1e-6)
    np.testing.assert_allclose(apply_homography(H, np.array(WATER_CORNERS)), img, atol=1e-8)
    # a camera straight overhead at 2 cm per pixel: the derived scale is exactly that
    water = np.array([[0.0, 1.0], [2.0, 1.0], [2.0, 0.0], [0.0, 0.0]])
    image = np.array([[10.0, 10.0], [110.0, 10.0], [110.0, 60.0], [10.0, 60.0]])
    plan = plan_rectification(image, water)
    assert plan.meters_per_pixel == pytest.approx(0.02)
    assert (plan.rows, plan.cols) == (51, 101)
    frame = rng.random((80, 130))
    warped, inside = warp_to_grid(frame, plan)
    assert inside.all()
    np.testing.assert_allclose(warped, frame[10:61, 10:111], atol=1e-9)


@pytest.mark.parametrize("rectify, needle", [
    ({"image_points": IMAGE_CORNERS}, "input.rectify.water_points"),
    ({"image_points": IMAGE_CORNERS[:3], "water_points": WATER_CORNERS},
     "input.rectify.image_points"),
    ({"image_points": IMAGE_CORNERS, "water_points": [[0, 0], [1, 0], [2, 0], [0, 1]]},
     "collinear"),
    ({"image_points": IMAGE_CORNERS, "water_points": WATER_CORNERS[::-1]}, "mirrored"),
    ({"image_points": IMAGE_CORNERS, "water_points": WATER_CORNERS, "scale": 1},
     "input.rectify.scale"),
    ({"image_points": IMAGE_CORNERS, "water_points": WATER_CORNERS, "meters_per_pixel": -1},
     "input.rectify.meters_per_pixel"),
])
def test_bad_rectify_is_a_one_line_error(tmp_path, tiny_waves, invoke, rectify, needle):
    cfg = _config(tmp_path / "bad.yaml", rectify=rectify)
    r = invoke("reconstruct", tiny_waves / "clip.mkv", "-o", tmp_path / "r.h5", "--config", cfg)
    assert_one_line_error(r, "input.rectify", needle)
    assert not (tmp_path / "r.h5").exists()


def test_run_completes_on_the_oblique_clip_with_rectify_and_mask(clips, invoke, tmp_path):
    """The whole chain as a user runs it on an oblique clip: rectified, masked, simulated."""
    _, oblique, _ = clips
    cfg = tmp_path / "run.yaml"
    cfg.write_text(yaml.safe_dump({
        "input": {"path": str(oblique), "frames": "0:3",
                  "rectify": {"image_points": IMAGE_CORNERS, "water_points": WATER_CORNERS},
                  # the far bank's strip of the grid is not water
                  "mask": [[0, 30], [199, 30], [199, 149], [0, 149]]},
        "workdir": str(tmp_path / "work"),
        "scene": {"fps": 25.0, "bed_depth_m": 0.1, "light_tilt_deg": 30.0,
                  "light_slant_deg": 45.0}}))
    r = invoke("run", cfg, "--to", "simulate")
    assert r.exit_code == 0, r.output
    assert "rectified from 200x150" in r.stdout and "shading explained r = " in r.stdout
    with h5py.File(tmp_path / "work" / "VELOCITY.h5", "r") as f:
        water = f["water_mask"][()]
        assert 0 < water.sum() < water.size and not water[0].any()  # the top rows: far bank
        u, v = f["u"][()], f["v"][()]
        assert np.all(u[:, ~water] == 0) and np.all(v[:, ~water] == 0)
        s = f.attrs["meters_per_pixel"]
    # the scale that follows from the points (no meters_per_pixel given) reaches the 3D stages
    with h5py.File(tmp_path / "work" / "SIM.h5", "r") as f:
        assert f.attrs["meters_per_pixel"] == pytest.approx(s) and f.attrs["frames_done"] == 3
