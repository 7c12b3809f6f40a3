"""The particle merge and correct_toward_video (method.md §7), on exact wave lattices."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from vidfluid_cli.config import SimulateConfig
from vidfluid_cli.correct import (ORIGIN_SIMULATED, ORIGIN_SPLASH, ORIGIN_VIDEO,
                                  correct_toward_video)
from vidfluid_cli.grid import BinnedPoints
from vidfluid_cli.correct.icp import _rotation_from_vector
from vidfluid_cli.correct.merge import merge_particles
from vidfluid_cli.stages.simulate import correction_params
from vidfluid_cli.synthetic import LinearWaves, Wave
from vidfluid_cli.synthetic.lattice import wave_lattice

#: the correction's parameters at the shipped defaults, built as the simulate stage builds them
DEFAULTS = correction_params(SimulateConfig())
S, D, R_PX = 0.01, 0.1, 1.5
R = R_PX * S
WAVES = LinearWaves([Wave(2.0, 60.0, 20.0), Wave(1.0, 40.0, 110.0)], depth_px=D / S, g_px=9.81 / S)


def frame(t: float, rows: int = 60, cols: int = 80):
    return wave_lattice(WAVES, t, rows=rows, cols=cols, meters_per_pixel=S, bed_depth_m=D,
                        radius_px=R_PX)


def correct(pos, vel, f, params=None, **kw):
    return correct_toward_video(pos, vel, f.position, f.velocity, f.normal, f.surface,
                                particle_radius=R, params=params or DEFAULTS, **kw)


def test_identical_sets_merge_one_to_one():
    f = frame(0.0)
    res = correct(f.position, f.velocity, f)
    st = res.stats
    assert (st["matched"], st["dropped"], st["added"], st["splash"]) == (len(f.position), 0, 0, 0)
    assert not st["skipped"] and st["converged"]
    assert np.all(res.origin == ORIGIN_SIMULATED)
    np.testing.assert_allclose(np.sort(res.position, axis=0), np.sort(f.position, axis=0))


def test_merge_pairs_average_velocity_and_take_video_position():
    f = frame(0.0)
    grid = BinnedPoints.build(f.position, 2 * R)
    rng = np.random.default_rng(0)
    pos = f.position + rng.uniform(-0.3, 0.3, f.position.shape) * R
    vel = rng.normal(size=pos.shape)
    acc = rng.normal(size=pos.shape)
    vacc = rng.normal(size=pos.shape)
    for rule in ("video", "average"):
        m = merge_particles(pos, vel, grid, f.velocity, match_dist=R, drop_dist=3 * R,
                            acceleration=acc, video_acceleration=vacc, position_rule=rule)
        assert m.matched == len(pos) and m.added == m.dropped == 0
        # every SPH particle was jittered by < R from its own lattice node: pairs are the nodes
        order = np.lexsort(m.position.T) if rule == "video" else None
        if rule == "video":
            np.testing.assert_allclose(m.position[order], f.position[np.lexsort(f.position.T)])
        else:
            np.testing.assert_allclose(m.position, 0.5 * (f.position + pos))
            np.testing.assert_allclose(m.velocity, 0.5 * (f.velocity + vel))
            np.testing.assert_allclose(m.acceleration, 0.5 * (vacc + acc))


def test_unmatched_near_dropped_far_kept_video_added():
    f = frame(0.0)
    grid = BinnedPoints.build(f.position, 2 * R)
    top = f.position[f.surface]
    interior = f.position[~f.surface][:200]
    # between two lattice nodes (1 R from each, inside match radius of none after the winner):
    extra = interior + [0.0, 0.0, R]
    splash = top[:50] + [0.0, 0.0, 10 * R]
    pos = np.concatenate([f.position[50:], extra, splash])  # first 50 video particles unmatched
    vel = np.zeros_like(pos)
    m = merge_particles(pos, vel, grid, f.velocity, match_dist=R, drop_dist=3 * R)
    assert m.splash == 50
    np.testing.assert_allclose(m.position[m.origin == ORIGIN_SPLASH], splash)
    assert m.added == 50 and np.all(m.origin[-50:] == ORIGIN_VIDEO)
    assert m.matched == len(f.position) - 50
    assert m.dropped == 200  # the in-between particles lose the tie to the exact nodes
    assert len(m.position) == len(f.position) + 50


def test_particle_count_bounded_over_long_run():
    """100 frames of perturb-and-correct: adds balance drops, the count never grows."""
    rng = np.random.default_rng(5)
    pos, vel = frame(0.0).position, frame(0.0).velocity
    counts = []
    dt = 1 / 30
    for k in range(100):
        f = frame((k + 1) * dt)
        # a crude 'simulation': advect, jitter, and lose/gain a few particles
        pos = pos + vel * dt + rng.normal(0, 0.3 * R, pos.shape)
        keep = rng.random(len(pos)) > 0.01
        pos = np.concatenate([pos[keep], pos[: 20] + rng.normal(0, 0.2 * R, (20, 3))])
        vel = np.concatenate([vel[keep], vel[:20]])
        res = correct(pos, vel, f)
        assert not res.stats["skipped"], res.stats["reason"]
        pos, vel = res.position, res.velocity
        counts.append(len(pos) - len(f.position))
    # no splash and no solids: the corrected set has exactly the video's count every frame
    assert max(abs(c) for c in counts) == 0


def test_solid_protects_wake_and_splash():
    f = frame(0.0)
    centre = np.array([0.4, 0.3, D])
    # a ball of solid particles (spacing 2R) half immersed at the surface
    g = np.mgrid[-4:5, -4:5, -4:5].reshape(3, -1).T * 2 * R
    ball = centre + g[np.linalg.norm(g, axis=1) <= 4 * 2 * R]
    rng = np.random.default_rng(2)
    pos = f.position + rng.uniform(-0.3, 0.3, f.position.shape) * R
    # the solid pushed the water out of its volume and threw a splash up beside it
    inside = np.linalg.norm(pos - centre, axis=1) < 9 * R
    splash = centre + [0.0, 10 * R, 8 * R] + rng.normal(0, R, (30, 3))
    pos = np.concatenate([pos[~inside], splash])
    vel = np.zeros_like(pos)
    cfg = DEFAULTS
    res = correct(pos, vel, f, cfg, solid_positions=ball)
    st = res.stats
    assert not st["skipped"]
    dist_solid = np.min(np.linalg.norm(res.position[:, None, :] - ball[None, :, :], axis=2),
                        axis=1)
    # no video water injected into the body: only where the fluid is emptier than the video
    # (the gap the body left), never within one spacing of its particles
    assert np.all(dist_solid[res.origin == ORIGIN_VIDEO] >= 2 * R - 1e-9)
    assert np.min(np.linalg.norm(res.position - centre, axis=1)) > 8 * R
    # the splash beside the body and the protected fluid survive unchanged, flagged 2
    kept = res.position[res.origin == ORIGIN_SPLASH]
    for p in splash:
        assert np.min(np.linalg.norm(kept - p, axis=1)) == 0.0
    assert st["protected"] > 0 and st["splash"] >= 30
    # far from the body the corrected fluid is the video's set
    far_v = np.linalg.norm(f.position - centre, axis=1) > 20 * R
    far_r = np.linalg.norm(res.position - centre, axis=1) > 20 * R
    assert far_v.sum() == far_r.sum()
    assert np.all(res.origin[far_r] != ORIGIN_SPLASH)


def test_cut_in_video_skips_frame_and_reports(caplog):
    f = frame(0.0)
    pos = f.position + [0.0, 0.0, 40 * R]  # nothing near the video data
    origin = np.zeros(len(pos), np.uint8)
    origin[::5] = ORIGIN_SPLASH  # in flight since an earlier frame
    origin[1::5] = ORIGIN_VIDEO  # added by the last correction
    with caplog.at_level("WARNING", logger="vidfluid_cli.correct"):
        res = correct(pos, f.velocity, f, origin=origin)
    assert "correction skipped" in caplog.text
    assert res.stats["skipped"]
    assert "matched" in res.stats["reason"]
    np.testing.assert_array_equal(res.position, pos)
    # a skipped frame merged nothing: splash stays splash, the rest is simulated
    np.testing.assert_array_equal(res.origin, np.where(origin == ORIGIN_SPLASH, ORIGIN_SPLASH,
                                                       ORIGIN_SIMULATED))


def test_icp_not_converged_is_damped_and_reported():
    f = frame(0.0)
    cfg = dataclasses.replace(DEFAULTS, icp_max_iterations=1)
    pos = f.position + [0.5 * R, 0.0, 0.5 * R]
    res = correct(pos, f.velocity, f, cfg)
    assert not res.stats["converged"] and not res.stats["transform_applied"]
    assert "did not converge" in res.stats["reason"]
    assert not res.stats["skipped"] and res.stats["matched"] > 0


@pytest.mark.parametrize("apply", ["near", "all", "none"])
def test_icp_transform_moves_near_fluid_not_splash(apply):
    """A rigid drift of the SPH set is undone before pairing; 'near' leaves the splash alone."""
    f = frame(0.0, rows=90, cols=120)
    rot = _rotation_from_vector(np.deg2rad(0.3) * np.array([0.0, 0.0, 1.0]))
    c = f.position.mean(axis=0)
    drift = (f.position - c) @ rot.T + c + [1.2 * R, -0.8 * R, 0.0]
    splash = f.position[f.surface][::40] + [0.0, 0.0, 12 * R]
    pos = np.concatenate([drift, splash])
    origin = np.zeros(len(pos), np.uint8)
    origin[len(drift):] = ORIGIN_SPLASH  # in flight since an earlier frame
    cfg = dataclasses.replace(DEFAULTS, icp_apply=apply)
    res = correct(pos, np.zeros_like(pos), f, cfg, origin=origin)
    st = res.stats
    assert st["converged"] and st["transform_applied"] == (apply != "none")
    if apply == "none":
        # without the alignment the drift leaves most video particles unpaired: frame skipped
        assert st["matched_fraction"] < 0.5 and st["skipped"]
        return
    # aligned before pairing: nearly every video particle finds its partner
    assert st["matched_fraction"] > 0.97
    kept = res.position[res.origin == ORIGIN_SPLASH]
    moved = np.min(np.linalg.norm(kept[:, None] - splash[None], axis=2), axis=0)
    if apply == "all":
        assert np.median(moved) > 0.3 * R  # the paper's choice moves the splash too
    else:
        assert np.all(moved == 0.0)


def test_empty_sph_takes_video_frame():
    f = frame(0.0)
    res = correct(np.zeros((0, 3)), np.zeros((0, 3)), f)
    assert len(res.position) == len(f.position) and np.all(res.origin == ORIGIN_VIDEO)


def test_far_particles_are_splash_only_where_a_solid_can_have_thrown_them():
    f = frame(0.0)
    top = f.position[f.surface]
    spray = top[::25] + [0.0, 0.0, 10 * R]  # far above the video surface
    pos = np.concatenate([f.position, spray])
    # no solid, not splash before: SPH spray the footage contradicts, dropped
    res = correct(pos, np.zeros_like(pos), f)
    assert res.stats["splash"] == 0 and res.stats["dropped_far"] == len(spray)
    # already splash last frame (in flight): kept
    origin = np.r_[np.zeros(len(f.position)), np.full(len(spray), ORIGIN_SPLASH)].astype(np.uint8)
    res = correct(pos, np.zeros_like(pos), f, origin=origin)
    assert res.stats["splash"] == len(spray)
    # a solid near some of them: those are kept (within splash_radius), the rest dropped
    solid = spray[:3] + [0.0, 0.0, 4 * R]
    res = correct(pos, np.zeros_like(pos), f, solid_positions=solid)
    near = np.min(np.linalg.norm(spray[:, None] - solid[None], axis=2), axis=1) < 20 * R
    kept = res.position[res.origin == ORIGIN_SPLASH]
    assert 0 < len(kept) and set(map(tuple, kept)) <= set(map(tuple, pos))
    assert len(kept) >= near.sum() and res.stats["dropped_far"] == (~near).sum()


@pytest.mark.parametrize("fill", [True, False])
def test_protected_zone_is_refilled_from_the_video_no_crater(fill):
    """A trough dug around a floating body (inside its protection zone) is refilled from the
    video with ``fill_protected`` (the default), never inside the body; without it the crater
    stays (what the README's demo frame showed before)."""
    f = frame(0.0)
    centre = np.array([0.4, 0.3, D])
    g = np.mgrid[-4:5, -4:5, -4:5].reshape(3, -1).T * 2 * R
    ball = centre + g[np.linalg.norm(g, axis=1) <= 4 * 2 * R]
    rng = np.random.default_rng(3)
    pos = f.position + rng.uniform(-0.2, 0.2, f.position.shape) * R
    rho = np.hypot(*(pos[:, :2] - centre[:2]).T)
    dug = (rho > 10 * R) & (rho < 14 * R) & (pos[:, 2] > D - 4 * R)  # two layers, in the zone
    body = np.linalg.norm(pos - centre, axis=1) < 9 * R
    pos = pos[~dug & ~body]
    params = dataclasses.replace(DEFAULTS, fill_protected=fill)
    res = correct(pos, np.zeros_like(pos), f, params, solid_positions=ball)
    in_ring = lambda p: ((np.hypot(*(p[:, :2] - centre[:2]).T) > 10 * R)  # noqa: E731
                         & (np.hypot(*(p[:, :2] - centre[:2]).T) < 14 * R)
                         & (p[:, 2] > D - 4 * R))
    video_ring = int(in_ring(f.position).sum())
    got = int(in_ring(res.position).sum())
    d_solid = np.min(np.linalg.norm(res.position[:, None, :] - ball[None, :, :], axis=2), axis=1)
    if fill:
        assert res.stats["filled"] > 0
        assert got >= 0.9 * video_ring           # the trough is water again
        assert got <= video_ring + 5             # and not overfilled
        added = res.origin == ORIGIN_VIDEO
        assert np.all(d_solid[added] >= 2 * R - 1e-9)  # nothing pushed into the body
    else:
        assert res.stats["filled"] == 0
        assert got < 0.5 * video_ring            # the crater the protected zone keeps
