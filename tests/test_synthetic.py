"""Synthetic scenes: the truth really solves the equations it claims to."""
from __future__ import annotations

import numpy as np
import pytest

from vidfluid_cli.synthetic import LinearWaves, Wave, lambertian, make_clip, read_truth
from vidfluid_cli.synthetic.shallow_water import simulate_shallow_water


def central(f, t, dt=1e-4):
    return (f(t + dt) - f(t - dt)) / (2 * dt)


def test_linear_waves_solve_linear_shallow_water():
    """eta_t + d div(u) = 0 and u_t + g grad(eta) = 0, to finite-difference error."""
    w = LinearWaves([Wave(0.8, 60.0, 20.0, 0.3), Wave(0.5, 35.0, 110.0, 1.0)], depth_px=12.0,
                    g_px=981.0)
    x, y = w.grid(64, 80)
    t = 0.37
    eps = 1e-3
    eta_t = central(lambda s: w.height(s, x, y), t)
    np.testing.assert_allclose(eta_t, w.height_t(t, x, y), atol=1e-4)
    ux = (w.velocity(t, x + eps, y)[0] - w.velocity(t, x - eps, y)[0]) / (2 * eps)
    vy = (w.velocity(t, x, y + eps)[1] - w.velocity(t, x, y - eps)[1]) / (2 * eps)
    scale = np.abs(eta_t).max()
    assert np.abs(eta_t + w.depth_px * (ux + vy)).max() < 1e-5 * scale
    ut = central(lambda s: w.velocity(s, x, y)[0], t)
    vt = central(lambda s: w.velocity(s, x, y)[1], t)
    p, q = w.slopes(t, x, y)
    assert np.abs(ut + w.g_px * p).max() < 1e-5 * np.abs(ut).max()
    assert np.abs(vt + w.g_px * q).max() < 1e-5 * np.abs(vt).max()
    # slopes are the derivative of the height
    px = (w.height(t, x + eps, y) - w.height(t, x - eps, y)) / (2 * eps)
    np.testing.assert_allclose(px, p, atol=1e-6)


def test_clip_truth_is_consistent(small_waves):
    tr = read_truth(small_waves)
    d = tr["bed_depth_m"] / tr["meters_per_pixel"]
    # discrete check on the stored (float32) fields: eta_t + d div(u) ~ 0 (central differences)
    k = 3
    div = np.gradient(tr["u"][k], axis=1) + np.gradient(tr["v"][k], axis=0)
    res = tr["height_t"][k] + d * div
    assert np.abs(res[2:-2, 2:-2]).mean() < 0.02 * np.abs(tr["height_t"][k]).mean()
    assert tr["light_slant_deg"] == 45.0 and (small_waves / "config.yaml").exists()


def test_shallow_water_conserves_mass_and_is_at_rest_when_flat():
    g = 981.0
    y, x = np.mgrid[0:40, 0:50].astype(float)
    h0 = 10 + 3 * np.exp(-((x - 20) ** 2 + (y - 18) ** 2) / 30)
    h, u, v = simulate_shallow_water(h0, np.array([0.0, 0.05, 0.1]), g)
    np.testing.assert_allclose(h.sum(axis=(1, 2)), h0.sum(), rtol=1e-10)  # closed box
    assert np.abs(u[-1]).max() > 1.0  # the hump spreads
    # flat water stays flat and at rest
    hf, uf, vf = simulate_shallow_water(np.full((10, 12), 5.0), np.array([0.1]), g)
    assert np.abs(hf - 5).max() < 1e-12 and np.abs(uf).max() < 1e-12


def test_shallow_water_hump_truth_satisfies_mass_equation(tmp_path):
    """h_t + div(h u) = 0 on the stored truth, to a discretisation error that shrinks with the grid."""
    errors = []
    for n in (40, 80):
        clip = make_clip(tmp_path / str(n), "hump", rows=n, cols=int(1.2 * n), frames=3)
        tr = read_truth(clip)
        d = tr["bed_depth_m"] / tr["meters_per_pixel"]
        h = tr["height"][2] + d
        div = np.gradient(h * tr["u"][2], axis=1) + np.gradient(h * tr["v"][2], axis=0)
        res = tr["height_t"][2] + div
        errors.append(np.abs(res[3:-3, 3:-3]).mean() / np.abs(tr["height_t"][2]).mean())
    assert errors[1] < 0.02 and errors[1] < errors[0] / 3, errors


def test_lambertian_is_one_facing_the_light():
    ps, qs = 0.5, -0.3
    # normal (-p, -q, 1) parallel to the light direction (-ps, -qs, 1)
    assert lambertian(np.array(ps), np.array(qs), ps, qs) == pytest.approx(1.0)
    assert lambertian(np.array(0.0), np.array(0.0), 0.0, 0.0) == pytest.approx(1.0)
    assert lambertian(np.array(-10.0), np.array(0.0), 1.0, 0.0) == 0.0  # facing away


def test_glints_and_shadows_change_the_image(tmp_path):
    plain = read_truth(make_clip(tmp_path / "a", "waves", rows=32, cols=40, frames=1))
    glint = read_truth(make_clip(tmp_path / "b", "waves", rows=32, cols=40, frames=1,
                                 glint_fraction=0.02))
    shadow = read_truth(make_clip(tmp_path / "c", "waves", rows=32, cols=40, frames=1,
                                  slant_deg=85.0, max_slope=0.6, shadows=True))
    changed = np.abs(glint["intensity"] - plain["intensity"]) > 0.05
    assert 0.01 < changed.mean() < 0.04
    assert (shadow["intensity"] <= 0.1 + 1e-6).mean() > 0.01  # some pixels only get ambient
