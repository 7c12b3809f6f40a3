"""Outlier removal (grid k-NN vs exact cKDTree), hole filling, smoothing, remap, light."""
from __future__ import annotations

import numpy as np
import pytest

from vidfluid_cli.synthetic.render import ShadingParams, render_frame
from vidfluid_cli.synthetic.scenes import _truth_waves, default_waves
from vidfluid_cli.vision.cleanup import box_smooth, fill_holes, remove_mean
from vidfluid_cli.vision.light import estimate_light
from vidfluid_cli.vision.outliers import (highlight_mask, knn_mean_distance,
                                          statistical_outliers, statistical_outliers_kdtree)
from vidfluid_cli.vision.remap import colour_remap


def _spiky(h=60, w=72, seed=1, frac=0.02, amp=5.0):
    rng = np.random.default_rng(seed)
    y, x = np.mgrid[0:h, 0:w]
    z = 0.6 * np.sin(x / 7.0) + 0.4 * np.cos(y / 5.0) + 0.05 * rng.normal(size=(h, w))
    spikes = rng.random((h, w)) < frac
    z[spikes] += rng.normal(0, amp, spikes.sum())
    return z, spikes


def test_grid_knn_distances_equal_ckdtree():
    from scipy.spatial import cKDTree
    z, _ = _spiky(40, 50)
    yy, xx = np.mgrid[0:40, 0:50]
    pts = np.column_stack([xx.ravel(), yy.ravel(), z.ravel()])
    for k in (1, 8, 30):
        d, _ = cKDTree(pts).query(pts, k=k + 1)
        np.testing.assert_allclose(knn_mean_distance(z, k).ravel(), d[:, 1:].mean(axis=1),
                                   rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("amp,seed", [(5.0, 1), (40.0, 2)])
def test_outliers_match_exact_knn_on_999_per_mille(amp, seed):
    z, spikes = _spiky(seed=seed, amp=amp)
    ours = statistical_outliers(z, k=30, n_std=2.0)
    exact = statistical_outliers_kdtree(z, k=30, n_std=2.0)
    assert (ours == exact).mean() >= 0.999
    assert ours[spikes].mean() > 0.5  # the spikes are found


def test_fill_holes_leaves_no_hole_and_keeps_valid_pixels():
    z, spikes = _spiky()
    holes = spikes.copy()
    holes[10:25, 20:40] = True  # a big hole needs several passes
    f = fill_holes(z, holes, window=3)
    assert np.all(np.isfinite(f))
    np.testing.assert_array_equal(f[~holes], z[~holes])
    assert f[holes].min() >= z[~holes].min() and f[holes].max() <= z[~holes].max()
    # a single hole gets the mean of its 8 valid neighbours
    one = np.zeros((5, 5), bool)
    one[2, 2] = True
    g = np.arange(25.0).reshape(5, 5) ** 2
    assert fill_holes(g, one)[2, 2] == pytest.approx(np.delete(g[1:4, 1:4].ravel(), 4).mean())
    assert np.all(fill_holes(g, np.ones_like(one)) == 0)


def test_box_smooth_is_a_box_mean():
    rng = np.random.default_rng(0)
    z = rng.normal(size=(20, 30))
    s = box_smooth(z, window=3)
    assert s[5, 7] == pytest.approx(z[4:7, 6:9].mean())
    assert s[0, 0] == pytest.approx(z[0:2, 0:2].mean())
    ramp = np.add.outer(np.arange(20.0), 2 * np.arange(30.0))
    np.testing.assert_allclose(box_smooth(ramp)[1:-1, 1:-1], ramp[1:-1, 1:-1])
    np.testing.assert_allclose(box_smooth(z, window=1), z)
    assert abs(remove_mean(z).mean()) < 1e-12


def test_highlight_mask_finds_glints():
    rng = np.random.default_rng(0)
    E = 0.7 + 0.05 * rng.normal(size=(50, 60))
    glint = rng.random(E.shape) < 0.02
    E[glint] += 0.5
    m = highlight_mask(E, n_sigma=4.0)
    assert m[glint].all() and m[~glint].mean() < 0.001
    assert not highlight_mask(np.zeros((5, 5))).any()


def test_colour_remap_uses_frame_colours_and_is_monotone():
    rng = np.random.default_rng(0)
    h, w = 30, 40
    bgr = rng.integers(20, 230, (h, w, 3), dtype=np.uint8)
    import cv2
    grey = cv2.cvtColor(bgr, cv2.COLOR_BGR2YUV)[..., 0] / 255.0
    height = np.add.outer(np.linspace(-1, 1, h), np.zeros(w))
    out = colour_remap(height, bgr, grey)
    assert out.shape == (h, w, 3) and out.dtype == np.uint8
    frame_colours = {tuple(c) for c in bgr[..., ::-1].reshape(-1, 3)}
    assert {tuple(c) for c in out.reshape(-1, 3)} <= frame_colours
    y_out = cv2.cvtColor(out[..., ::-1].copy(), cv2.COLOR_BGR2YUV)[..., 0].astype(int)
    assert np.all(np.diff(y_out[:, 0]) >= -1)  # higher water, brighter grey
    assert y_out.min() <= grey.min() * 255 + 2 and y_out.max() >= grey.max() * 255 - 2


@pytest.mark.parametrize("tilt", [30.0, -40.0, 80.0])
def test_light_tilt_and_slant_estimates(tilt):
    H, W = 80, 96
    sh = ShadingParams(tilt_deg=tilt, slant_deg=45.0)
    frames = [render_frame(eta, p, q, sh, np.random.default_rng(0))[0]
              for eta, p, q, *_ in _truth_waves(H, W, np.arange(4) / 25, 10.0, 981.0,
                                                default_waves(H, W, 0.15))]
    est = estimate_light(frames, ambient=0.1, albedo=0.7)
    assert abs((est.tilt_deg - tilt + 90) % 180 - 90) < 20
    assert est.slant_deg == pytest.approx(45.0, abs=5)
    assert est.anisotropy > 0.1
    flat = estimate_light([f * 0 + 0.5 for f in frames])
    assert flat.anisotropy == 0.0 and flat.slant_assumed
