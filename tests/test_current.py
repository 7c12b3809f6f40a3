"""The river's current (issue 17): surface velocimetry, the current in VELOCITY.h5 and VOLUME.h5.

Ground truth comes from the synthetic generator (waves carried by a uniform current, a texture
carried with them) and from textures translated by hand; the acceptance tests drive
reconstruct -> velocity -> volumize at the shipped defaults.
"""
from __future__ import annotations

import math

import h5py
import numpy as np
import pytest
from scipy.ndimage import gaussian_filter, map_coordinates

from vidfluid_cli.config import load_config
from vidfluid_cli.stages import reconstruct, simulate, velocity, volumize
from vidfluid_cli.store import open_stage
from vidfluid_cli.synthetic import make_clip
from vidfluid_cli.synthetic.render import ShadingParams, render_frame
from vidfluid_cli.synthetic.scenes import default_waves
from vidfluid_cli.synthetic.waves import LinearWaves
from vidfluid_cli.vision.velocimetry import (MIN_TEXTURE_BINS, fit_current,
                                             normalised_median_test, speed_direction,
                                             surface_current)
from vidfluid_cli.volume.lattice import lattice_columns, volume_particles

FPS = 25.0
#: the acceptance current, m/s along +column and +row (0.32 m/s, Froude 0.33 in 0.1 m)
CURRENT = (0.3, -0.12)
#: the one setting the current needs (the default is ``none``: docs/current.md says why)
VELOCIMETRY = {"velocity.current": "velocimetry"}


def translated_texture(U, T=40, H=72, W=96, seed=0):
    """A smooth random texture moved by U (px/s) per frame: (T, H, W)."""
    rng = np.random.default_rng(seed)
    big = gaussian_filter(rng.standard_normal((H + 200, W + 200)), 2.0)
    y, x = np.mgrid[0:H, 0:W].astype(np.float64)
    return np.stack([map_coordinates(big, [y + 100 - U[1] * k / FPS, x + 100 - U[0] * k / FPS],
                                     order=3) for k in range(T)])


def still_waves(T=40, H=72, W=96):
    """The project's crossing waves on still water, rendered (no texture), and c (px/s)."""
    m = LinearWaves(default_waves(H, W), depth_px=10.0, g_px=981.0)
    x, y = m.grid(H, W)
    shading = ShadingParams(tilt_deg=30.0, slant_deg=45.0, albedo=0.7, ambient=0.1)
    rng = np.random.default_rng(0)
    frames = np.stack([render_frame(m.height(k / FPS, x, y), *m.slopes(k / FPS, x, y), shading,
                                    rng)[0] for k in range(T)])
    return frames, m.celerity


@pytest.mark.parametrize("U", [(30.0, -12.0), (-8.0, 20.0)])
def test_fit_follows_a_translated_texture(U):
    frames = translated_texture(U)
    fit = fit_current(frames, fps=FPS, celerity_px=99.0)
    assert math.hypot(fit.u - U[0], fit.v - U[1]) < 0.05 * math.hypot(*U), fit
    assert fit.texture > 0.5 and fit.explained_at_rest < 0.4


@pytest.mark.parametrize("dispersive", [False, True])
def test_still_waves_report_no_current(dispersive):
    frames, c = still_waves()
    extra = dict(g_px=981.0, depth_px=10.0) if dispersive else {}
    cf = surface_current(frames, fps=FPS, celerity_px=c, **extra)
    assert not cf.measured
    assert cf.texture < 0.05  # measured 0.003: the waves lie on the cone, not the plane
    assert np.all(cf.u == 0) and np.all(cf.v == 0)
    assert np.all(cf.windows[:, 7] == 0)


def translated_lines(U, T=40, H=72, W=96):
    """Three sinusoids moved by U (px/s): a 'texture' of three spectral lines, what the shading's
    products of a few wave trains look like to the fit (T, H, W)."""
    y, x = np.mgrid[0:H, 0:W].astype(np.float64)
    ks = [(0.5, 0.1), (0.2, -0.45), (-0.35, 0.3)]  # rad/px
    return np.stack([sum(np.cos(kx * (x - U[0] * k / FPS) + ky * (y - U[1] * k / FPS) + j)
                         for j, (kx, ky) in enumerate(ks)) for k in range(T)])


def test_texture_must_fill_its_plane():
    """A broadband texture spreads its plane's energy over hundreds of bins and is a current;
    three translated sinusoids put the same share on a plane in a few bins and are not."""
    U = (30.0, -12.0)
    broad = fit_current(translated_texture(U), fps=FPS, celerity_px=99.0)
    lines = fit_current(translated_lines(U), fps=FPS, celerity_px=99.0)
    # measured: 224 bins against 46 (each Hann-windowed line spreads over ~15 bins)
    assert broad.texture_bins > 2 * MIN_TEXTURE_BINS, broad
    assert lines.texture > 0.5 and lines.texture_bins < 0.7 * MIN_TEXTURE_BINS, lines
    assert surface_current(translated_texture(U), fps=FPS, celerity_px=99.0).measured
    cf = surface_current(translated_lines(U), fps=FPS, celerity_px=99.0)
    assert not cf.measured and not cf.u.any() and np.all(cf.windows[:, 7] == 0)
    assert np.all(cf.windows[:, 6] > 0.5)  # the texture share alone would have passed them


def test_fit_wraps_temporal_aliasing():
    """A texture moving 6 px per frame (beyond half its 2-px-scale wavelengths) is placed right."""
    U = (150.0, 0.0)
    fit = fit_current(translated_texture(U), fps=FPS, celerity_px=400.0)
    assert abs(fit.u - 150.0) < 7.5 and abs(fit.v) < 7.5, fit


def test_normalised_median_test_flags_the_odd_vector():
    u = np.full((3, 4), 10.0) + np.random.default_rng(1).normal(0, 0.1, (3, 4))
    v = np.zeros((3, 4))
    u[1, 2] = 40.0
    ok = normalised_median_test(u, v, np.ones((3, 4), bool), eps=2.5)
    assert not ok[1, 2] and ok.sum() == 11


def test_waves_on_a_current_obey_the_doppler_shift():
    """The generator's truth: eta_t is the time derivative of eta, u carries the current."""
    U = (30.0, -12.0)
    m = LinearWaves(default_waves(40, 50), depth_px=10.0, g_px=981.0, current=U)
    x, y = m.grid(40, 50)
    dt = 1e-5
    fd = (m.height(0.1 + dt, x, y) - m.height(0.1 - dt, x, y)) / (2 * dt)
    assert np.allclose(fd, m.height_t(0.1, x, y), atol=1e-5 * np.abs(fd).max())
    still = LinearWaves(default_waves(40, 50), depth_px=10.0, g_px=981.0)
    u, v = m.velocity(0.1, x, y)
    u0, v0 = still.velocity(0.1, x - U[0] * 0.1, y - U[1] * 0.1)
    assert np.allclose(u, u0 + U[0]) and np.allclose(v, v0 + U[1])


def test_volume_particles_follow_the_power_law():
    """Flat water on a current: particle speed u_c (Z / H)^(1/7); no current: bit-identical."""
    H, W = 24, 30
    eta = np.zeros((H, W))
    cu, cv = np.full((H, W), 20.0), np.full((H, W), -10.0)
    kw = dict(radius_px=1.5, meters_per_pixel=0.01, bed_depth_m=0.1)
    p = volume_particles(eta, eta, cu * 7 / 8, cv * 7 / 8, current_u=cu, current_v=cv, **kw)
    z = p["position"][:, 2].astype(np.float64)
    f = (z / 0.1) ** (1 / 7)
    assert np.allclose(p["velocity"][:, 0], 0.2 * f, atol=1e-6)
    assert np.allclose(p["velocity"][:, 1], 0.1 * f, atol=1e-6)  # world Y points up the rows
    u = np.random.default_rng(2).normal(0, 5, (H, W))
    a = volume_particles(eta, eta, u, u, **kw)
    b = volume_particles(eta, eta, u, u, current_u=np.zeros((H, W)),
                         current_v=np.zeros((H, W)), **kw)
    assert np.array_equal(a["velocity"], b["velocity"])


@pytest.fixture(scope="module")
def current_clip(tmp_path_factory):
    """96x72, 40 frames: the default waves carried by CURRENT, with a 5 % texture, through
    reconstruct -> velocity -> volumize at the defaults but ``velocity.current: velocimetry``."""
    out = make_clip(tmp_path_factory.mktemp("current"), "waves", rows=72, cols=96, frames=40,
                    current_m_s=CURRENT, texture=0.05)
    cfg = load_config(out / "config.yaml", VELOCIMETRY)
    reconstruct.run(out / "clip.mkv", out / "RECON.h5", cfg)
    result = velocity.run(out / "RECON.h5", out / "VELOCITY.h5", cfg)
    volumize.run(out / "VELOCITY.h5", out / "VOLUME.h5", cfg)
    return out, result


def test_acceptance_current_within_10_percent_and_5_degrees(current_clip):
    out, result = current_clip
    with h5py.File(out / "VELOCITY.h5") as f:
        s = float(f.attrs["meters_per_pixel"])
        assert f.attrs["current"] == "velocimetry" and f.attrs["current_measured"]
        mu, mv = float(f.attrs["current_mean_u"]) * s, float(f.attrs["current_mean_v"]) * s
        u = f["u"][()] * s
    speed, direction = speed_direction(mu, mv)
    true_speed, true_dir = speed_direction(*CURRENT)
    assert abs(speed - true_speed) < 0.10 * true_speed, (speed, true_speed)
    assert abs(direction - true_dir) < 5.0, (direction, true_dir)
    # the depth-averaged velocity carries the current's depth mean (7/8 of the surface value)
    assert abs(float(u.mean()) - 7 / 8 * mu) < 0.1 * abs(mu)
    assert "surface current" in result.summary


def test_acceptance_volume_particles_carry_the_current(current_clip):
    out, _ = current_clip
    with h5py.File(out / "VOLUME.h5") as f:
        o = f["frame_offsets"][()]
        vel = f["velocity"][o[0]:o[1]]
        surf = f["surface"][o[0]:o[1]]
    surface_mean = vel[surf, :2].mean(axis=0)
    # world frame: X along the columns, Y up the rows (method.md §0)
    truth = np.array([CURRENT[0], -CURRENT[1]])
    assert np.linalg.norm(surface_mean - truth) < 0.15 * np.linalg.norm(truth), surface_mean


def test_acceptance_still_water_clip_has_no_current(tmp_path):
    """The project's own still-water wave clip (velocimetry on): no current is reported."""
    out = make_clip(tmp_path / "still", "waves", rows=72, cols=96, frames=40)
    cfg = load_config(out / "config.yaml", VELOCIMETRY)
    reconstruct.run(out / "clip.mkv", out / "RECON.h5", cfg)
    result = velocity.run(out / "RECON.h5", out / "VELOCITY.h5", cfg)
    with h5py.File(out / "VELOCITY.h5") as f:
        assert not f.attrs["current_measured"]
        assert not f["current_u"][()].any() and not f["current_v"][()].any()
    assert "no current measured" in result.summary
    none = load_config(out / "config.yaml", {"velocity.current": "none"})
    velocity.run(out / "RECON.h5", out / "V2.h5", none)
    with h5py.File(out / "V2.h5") as f, h5py.File(out / "VELOCITY.h5") as g:
        assert "current_u" not in f and f.attrs["current"] == "none"
        assert np.array_equal(f["u"][()], g["u"][()])  # adding a zero current changes nothing


def test_velocimetry_refuses_a_recon_without_intensity(current_clip, tmp_path):
    import shutil

    from vidfluid_cli.errors import InputError
    out, _ = current_clip
    recon = tmp_path / "R.h5"
    shutil.copy(out / "RECON.h5", recon)
    with h5py.File(recon, "a") as f:
        del f["intensity"]
    cfg = load_config(out / "config.yaml", VELOCIMETRY)
    with pytest.raises(InputError, match="intensity"):
        velocity.run(recon, tmp_path / "V.h5", cfg)
    assert not (tmp_path / "V.h5").exists()


def test_volumize_refuses_a_current_of_the_wrong_shape(current_clip, tmp_path):
    import shutil

    from vidfluid_cli.errors import InputError
    out, _ = current_clip
    vel = tmp_path / "V.h5"
    shutil.copy(out / "VELOCITY.h5", vel)
    with h5py.File(vel, "a") as f:
        del f["current_u"]
        f.create_dataset("current_u", data=np.zeros((3, 4), np.float32))
    with pytest.raises(InputError, match="current_u"):
        volumize.run(vel, tmp_path / "VOL.h5", load_config(out / "config.yaml"))


def test_cli_current_option(current_clip, invoke, tmp_path):
    out, _ = current_clip
    r = invoke("velocity", out / "RECON.h5", "-o", tmp_path / "V.h5", "--config",
               out / "config.yaml", "--current", "velocimetry")
    assert r.exit_code == 0, r.output
    with h5py.File(tmp_path / "V.h5") as f:
        assert f.attrs["current"] == "velocimetry" and f.attrs["current_measured"]
    r = invoke("velocity", out / "RECON.h5", "-o", tmp_path / "V.h5", "--current", "river")
    assert r.exit_code == 2


def test_shifted_lattice_keeps_its_cells_in_the_frame():
    """A lattice moved by o (mod 2R): the centred lattice's columns plus o, none outside."""
    R = 1.5
    for n_px in (96, 97, 100):
        x0, _ = lattice_columns(10, n_px, R)
        for o in (0.7, 2.9, -1.2, 3.0 + 0.7):
            xs, _ = lattice_columns(10, n_px, R, (o, 0.0))
            assert np.all(xs - R >= -0.5 - 1e-9) and np.all(xs + R <= n_px - 0.5 + 1e-9)
            assert np.allclose(np.diff(xs), 2 * R) and len(x0) - 1 <= len(xs) <= len(x0) + 1
            shift = np.fmod(xs[0] - x0[0], 2 * R)
            assert min(abs(shift - math.fmod(o, 2 * R)) % (2 * R),
                       2 * R - abs(shift - math.fmod(o, 2 * R)) % (2 * R)) < 1e-9
    xs, ys = lattice_columns(72, 96, R, (0.0, 0.0))
    assert np.array_equal(xs, lattice_columns(72, 96, R)[0])


def test_volume_lattice_moves_with_the_current(current_clip):
    """Frame k's particles are frame 0's lattice carried k / fps by the surface current."""
    out, _ = current_clip
    with h5py.File(out / "VELOCITY.h5") as f:
        mean = np.array([f.attrs["current_mean_u"], f.attrs["current_mean_v"]])
        s = float(f.attrs["meters_per_pixel"])
    with h5py.File(out / "VOLUME.h5") as f:
        drift = f.attrs["lattice_drift_px_s"]
        o = f["frame_offsets"][()]
        x = [np.unique(f["position"][o[k]:o[k + 1], 0]) for k in (0, 1)]
        y = [np.unique(f["position"][o[k]:o[k + 1], 1]) for k in (0, 1)]
        spacing = 2 * float(f.attrs["particle_radius"])
    assert np.allclose(drift, mean)
    # world X along +column, world Y against +row; compare modulo one spacing
    for axis, got, want in ((0, x, drift[0]), (1, y, -drift[1])):
        step = float(np.fmod(got[1][0] - got[0][0] + 10 * spacing, spacing))
        expect = float(np.fmod(want * s / FPS + 10 * spacing, spacing))
        assert min(abs(step - expect), spacing - abs(step - expect)) < 1e-5, (axis, step, expect)


def test_acceptance_a_dropped_ball_drifts_with_the_current(current_clip, tmp_path):
    """Issue 17: a ball dropped into the synthetic current drifts at the surface speed within
    20 % after 1 s. simulate at its defaults (region auto, correction on) with a scene holding
    a floating ball (r 4 cm, 500 kg/m^3) set down at rest on the surface. The ball's velocity
    at one instant swings with the waves (+-0.1 m/s over a frame), so the measure is its mean
    velocity over 0.48-1.00 s (frames 12 to 25: its displacement over that time), against the
    truth current; the first half-second is its spin-up from rest (docs/current.md)."""
    out, _ = current_clip
    scene = tmp_path / "scene.yaml"
    scene.write_text("solids:\n  - {name: ball, shape: sphere, radius: 0.04, density: 500, "
                     "center: [0.3, 0.36, 0.1]}\n")
    cfg = load_config(out / "config.yaml", VELOCIMETRY)
    simulate.run(out / "VOLUME.h5", tmp_path / "SIM.h5", cfg, frames=25, scene_path=scene,
                 progress=False)
    with open_stage(tmp_path / "SIM.h5", "simulate") as f:
        assert f.attrs["region"] == "auto" and f.attrs["correction_applied"]
        p = f["solids/ball/position"][()]
    mean = (p[25, :2] - p[12, :2]) / (13 / FPS)
    speed, direction = speed_direction(mean[0], -mean[1])  # world Y points up the rows
    true_speed, true_dir = speed_direction(*CURRENT)
    # measured: 0.331 m/s toward 25.3 deg (+2 %, +3.5 deg) against 0.323 m/s toward 21.8 deg;
    # on the fixed lattice (before it moved with the current) 0.261 m/s toward 23.2 deg (-19 %),
    # with region full toward 3.8 deg; other drop points -30 to -43 % (docs/current.md)
    assert abs(speed - true_speed) < 0.20 * true_speed, (speed, true_speed)
    assert abs(direction - true_dir) < 10.0, (direction, true_dir)


def test_the_velocity_tests_wave_clip_has_no_current(tmp_path):
    """88x72, 24 frames, 2 cm/px, crossing waves (tests/test_stage_velocity.py's clip), its
    noiseless intensity: the whole water alone once claimed a current of 0.38 m/s here."""
    from vidfluid_cli.synthetic import read_truth
    from vidfluid_cli.synthetic.waves import Wave
    waves = [Wave(amplitude=0.05 * lam / (2 * np.pi), wavelength=lam, direction_deg=dd, phase=ph)
             for lam, dd, ph in [(64.0, 10.0, 0.0), (44.0, 65.0, 1.3), (34.0, -35.0, 2.6)]]
    clip = make_clip(tmp_path / "w", "waves", rows=72, cols=88, frames=24,
                     meters_per_pixel=0.02, bed_depth_m=0.1, waves=waves)
    t = read_truth(clip)
    g, d = 9.81 / 0.02, 0.1 / 0.02
    c = math.sqrt(g * d)
    cf = surface_current(t["intensity"], fps=FPS, celerity_px=c, max_speed_px=0.5 * c,
                         g_px=g, depth_px=d)
    assert not cf.measured and len(cf.windows) == 4
