"""volumize stage: particle count, surface, velocity profile, smoothing, file round trip, CLI."""
from __future__ import annotations

import numpy as np
import pytest

from vidfluid_cli.config import load_config
from vidfluid_cli.stages.volumize import default_radius, run
from vidfluid_cli.store import StageWriter, open_stage
from vidfluid_cli.volume.lattice import volume_particles
from vidfluid_cli.volume.smoothing import smooth_velocities

from conftest import assert_one_line_error

S, D, FPS = 0.01, 0.1, 25.0  # m/px, m, 1/s


def waves(T, H, W, amp=2.0):
    y, x = np.mgrid[0:H, 0:W].astype(np.float64)
    t = np.arange(T)[:, None, None] / FPS
    eta = amp * np.cos(2 * np.pi * x / 37.0 - 4.0 * t) + 0.5 * amp * np.sin(2 * np.pi * y / 23.0)
    eta -= eta.mean(axis=(1, 2), keepdims=True)
    u = 3.0 * np.cos(2 * np.pi * x / 37.0 - 4.0 * t) + 0 * y
    v = -1.5 * np.sin(2 * np.pi * y / 23.0) + 0 * x + 0 * t
    return eta, u, v


def write_velocity(path, eta, u, v, *, bed_depth_m=D):
    T, H, W = eta.shape
    with StageWriter(path, "velocity", params={}, inputs={}, fps=FPS, meters_per_pixel=S,
                     rows=H, cols=W) as w:
        for name, a in (("height", eta), ("u", u), ("v", v), ("accel_u", 0 * u),
                        ("accel_v", 0 * v)):
            w.create_dataset(name, (T, H, W), "f4", data=a)
        w.attrs["alpha"] = 1.0
        w.attrs["bed_depth_m"] = bed_depth_m
    return path


@pytest.fixture(scope="module")
def velocity_file(tmp_path_factory):
    eta, u, v = waves(3, 60, 72)
    return write_velocity(tmp_path_factory.mktemp("vol") / "VELOCITY.h5", eta, u, v)


def _cfg(**kw):
    return load_config(None, {f"volumize.{k}": v for k, v in kw.items()})


@pytest.mark.parametrize("radius_px, depth_m", [(1.5, 0.1), (1.5, 0.0633), (2.0, 0.173)])
def test_count_is_filled_volume_over_cell(radius_px, depth_m):
    eta, u, v = waves(1, 60, 72)  # 2R divides 60 and 72 for R = 1.5 and 2
    p = volume_particles(eta[0], 0 * eta[0], u[0], v[0], radius_px=radius_px,
                         meters_per_pixel=S, bed_depth_m=depth_m)
    volume = np.sum(depth_m + eta[0] * S) * S * S
    expected = volume / (2 * radius_px * S) ** 3
    assert len(p["position"]) == pytest.approx(expected, rel=0.01)
    # flat water whose depth is no multiple of 2R (plain rounding would be 10-15 % off)
    flat = np.zeros((60, 72))
    p = volume_particles(flat, flat, flat, flat, radius_px=radius_px, meters_per_pixel=S,
                         bed_depth_m=depth_m)
    expected = depth_m * (60 * 72 * S * S) / (2 * radius_px * S) ** 3
    assert len(p["position"]) == pytest.approx(expected, rel=0.01)


def test_surface_normals_and_linear_profile():
    eta, u, v = waves(1, 60, 72)
    eta_t = np.full((60, 72), 0.7)
    p = volume_particles(eta[0], eta_t, u[0], v[0], radius_px=1.5, meters_per_pixel=S,
                         bed_depth_m=D)
    pos, vel, surf, nrm = (p[k].astype(np.float64) for k in
                           ("position", "velocity", "surface", "normal"))
    surf = surf.astype(bool)
    # R = 1.5 px: the lattice columns sit on pixel centres (cols 1, 4, ...), so eta is exact
    col = np.rint(pos[:, 0] / S).astype(int)
    row = np.rint(59 - pos[:, 1] / S).astype(int)
    np.testing.assert_allclose(pos[:, 0] / S, col, atol=1e-3)
    assert np.count_nonzero(surf) == len(p["offsets"]) - 1  # one per column
    np.testing.assert_allclose(pos[surf, 2], D + eta[0][row[surf], col[surf]] * S, atol=1e-6)
    assert np.all(pos[~surf, 2] < pos[surf, 2].max()) and pos[:, 2].min() > 0
    # interior on the 2R lattice from the bed
    k = (pos[~surf, 2] / (1.5 * S) - 1) / 2
    np.testing.assert_allclose(k, np.rint(k), atol=1e-3)
    # normals: unit on the surface, zero inside, (-p, q, 1) from the gradient
    np.testing.assert_allclose(np.linalg.norm(nrm[surf], axis=1), 1, atol=1e-5)
    assert np.all(nrm[~surf] == 0)
    q_, p_ = np.gradient(eta[0])
    n = np.stack([-p_, q_, np.ones_like(p_)], -1)
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    np.testing.assert_allclose(nrm[surf], n[row[surf], col[surf]], atol=1e-5)
    # velocity linear in depth: surface value (u s, -v s, eta_t s) times Z / H
    depth = D + eta[0][row, col] * S
    frac = pos[:, 2] / depth
    np.testing.assert_allclose(vel[:, 0], u[0][row, col] * S * frac, atol=1e-6)
    np.testing.assert_allclose(vel[:, 1], -v[0][row, col] * S * frac, atol=1e-6)
    np.testing.assert_allclose(vel[:, 2], 0.7 * S * frac, atol=1e-6)


def test_smoothing_keeps_uniform_and_damps_noise():
    flat = np.zeros((30, 36))
    p = volume_particles(flat, flat, flat, flat, radius_px=1.5, meters_per_pixel=S,
                         bed_depth_m=0.06)
    r = 1.5 * S
    uniform = np.tile(np.float32([0.1, -0.2, 0.05]), (len(p["position"]), 1))
    out = smooth_velocities(p["position"], uniform, p["offsets"], p["columns"], radius_m=r,
                            support_m=4 * r)
    np.testing.assert_allclose(out, uniform, rtol=1e-5)
    noise = np.random.default_rng(0).normal(0, 1, uniform.shape).astype(np.float32)
    out = smooth_velocities(p["position"], noise, p["offsets"], p["columns"], radius_m=r,
                            support_m=4 * r)
    assert out.std() < 0.5 * noise.std()
    # brute-force check of one particle against the kernel over all particles
    i = len(out) // 2
    d = np.linalg.norm(p["position"].astype(np.float64) - p["position"][i], axis=1)
    x = np.minimum(d / (4 * r), 1)
    w = 1 - 1.5 * x + 0.5 * x ** 3
    np.testing.assert_allclose(out[i], (w[:, None] * noise).sum(0) / w.sum(), rtol=1e-4,
                               atol=1e-6)


def test_default_radius_keeps_counts_sensible():
    paper = np.zeros((1, 288, 352))
    assert default_radius(paper, meters_per_pixel=0.01, bed_depth_m=0.1,
                          max_particles=250000) == 1.5
    r = default_radius(paper, meters_per_pixel=0.01, bed_depth_m=1.0, max_particles=250000)
    assert r > 1.5
    p = volume_particles(paper[0], paper[0], paper[0], paper[0], radius_px=r,
                         meters_per_pixel=0.01, bed_depth_m=1.0)
    assert 200000 < len(p["position"]) <= 250000


def test_round_trip_and_cli(velocity_file, tmp_path, invoke):
    out = tmp_path / "VOLUME.h5"
    res = invoke("volumize", velocity_file, "-o", out, "--radius", "1.5")
    assert res.exit_code == 0, res.output
    eta, u, v = (a.astype(np.float32).astype(np.float64) for a in waves(3, 60, 72))
    with open_stage(out, "volumize") as r:
        assert r.n_frames == 3
        assert r.attrs["particle_radius"] == pytest.approx(0.015)
        assert r.attrs["bed_depth_m"] == pytest.approx(D)
        lo, hi = np.asarray(r.attrs["domain_min"]), np.asarray(r.attrs["domain_max"])
        for k in range(3):
            sl = r.frame_slice(k)
            pos = r["position"][sl]
            assert np.all(pos >= lo) and np.all(pos <= hi)
            assert hi[2] >= D + eta[k].max() * S + 0.5 * D  # room above the highest surface
            # the frame is the same as building it directly (smoothing on, as the stage does)
            p = volume_particles(eta[k], np.gradient(eta, 1 / FPS, axis=0)[k], u[k], v[k],
                                 radius_px=1.5, meters_per_pixel=S, bed_depth_m=D)
            np.testing.assert_allclose(pos, p["position"], atol=1e-6)
            np.testing.assert_array_equal(r["surface"][sl], p["surface"])
            sm = smooth_velocities(p["position"], p["velocity"], p["offsets"], p["columns"],
                                   radius_m=0.015, support_m=0.06)
            np.testing.assert_allclose(r["velocity"][sl], sm, rtol=1e-5, atol=1e-7)
    assert res.stdout.strip() == str(out)
    res = invoke("volumize", velocity_file, "-o", out, "--radius", "1.5")  # current: skip
    assert res.exit_code == 0
    res = invoke("volumize", velocity_file, "-o", out, "--radius", "2")
    assert_one_line_error(res, "--overwrite")


def test_default_run_and_bad_inputs(velocity_file, tmp_path, invoke):
    res = run(velocity_file, tmp_path / "V.h5", _cfg())
    assert res.extra["radius_px"] == 1.5 and max(res.extra["particles"]) < 20000
    out = tmp_path / "bad_out.h5"
    recon = tmp_path / "recon.h5"
    with StageWriter(recon, "reconstruct", params={}, inputs={}, fps=FPS, meters_per_pixel=S,
                     rows=4, cols=4) as w:
        for n in ("intensity", "height_raw", "height"):
            w.create_dataset(n, (1, 4, 4), "f4")
        w.create_dataset("outlier_mask", (1, 4, 4), "bool")
        w.create_dataset("remap", (1, 4, 4, 3), "u1")
        w.attrs.update(method="x", light_tilt_deg=0.0, light_slant_deg=0.0,
                       light_estimated=False, albedo=1.0)
    assert_one_line_error(invoke("volumize", recon, "-o", out), "recon.h5", "reconstruct")
    trunc = tmp_path / "trunc.h5"
    trunc.write_bytes(velocity_file.read_bytes()[:2000])
    assert_one_line_error(invoke("volumize", trunc, "-o", out), "trunc.h5")
    eta, u, v = waves(2, 20, 24, amp=20.0)  # troughs 0.2 m + below a 0.1 m bed
    shallow = write_velocity(tmp_path / "shallow.h5", eta, u, v)
    assert_one_line_error(invoke("volumize", shallow, "-o", out), "shallow.h5", "height")
    assert_one_line_error(invoke("volumize", velocity_file, "-o", out, "--radius", "0"),
                          "radius_px")
    assert not out.exists()
