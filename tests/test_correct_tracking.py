"""Tracking acceptance of the correction (issue 7), with the SPH solver in the loop.

A small linear-wave scene (40 x 30 px, R = 5 mm, ~1.8k particles): SPH from the video's frame 0,
run with and without correction toward the exact frames; the surface measure is the highest
particle per video lattice column against the video's surface (m, RMS), taken after each SPH
interval and before correcting (the honest measure: right after a merge it is trivially small).
"""
from __future__ import annotations

import numpy as np
import pytest

from vidfluid_cli.correct.tracking import TrackingScene, run_tracking

pytestmark = pytest.mark.slow

SCENE = TrackingScene(rows=30, cols=40)
FRAMES = 6
DIAMETER = 2 * SCENE.radius


@pytest.fixture(scope="module")
def runs():
    return {c: run_tracking(SCENE, FRAMES, correction=c) for c in (True, False)}


def test_correction_keeps_surface_near_video_and_count_bounded(runs):
    on, off = runs[True], runs[False]
    # without correction the SPH surface drifts away from the footage ...
    assert off.error_before[-1] > 2.0 * DIAMETER
    # ... with it, the drift is cut to well under half at the end and stays below 2 diameters
    assert on.error_before[-1] < 0.5 * off.error_before[-1]
    assert np.all(on.error_before < 2.0 * DIAMETER)
    # corrected frames were not skipped, and the particle count follows the video's
    assert all(not st["skipped"] for st in on.stats)
    assert np.all(np.abs(on.count - on.video_count) < 0.1 * on.video_count)


@pytest.mark.xfail(strict=True, reason="the SPH core (sph 4fea503) is not at rest in a still "
                   "tank: its surface moves ~0.4 D RMS in one frame interval with no waves, so "
                   "a frame of SPH alone leaves the one-diameter band; see docs/correct.md")
def test_tracking_within_one_diameter_every_frame(runs):
    """The issue's criterion: within one particle diameter RMS at every frame."""
    assert np.all(runs[True].error_before <= DIAMETER)


def test_ball_impact_leaves_splash_and_far_surface_tracks():
    d = SCENE.bed_depth_m
    r_ball = 4 * SCENE.radius
    lo, hi = SCENE.domain()
    centre = [(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, d + r_ball + 0.01]
    # lowered at 0.3 m/s until half immersed
    ball = dict(centre=centre, radius=r_ball, velocity=[0.0, 0.0, -0.3], stop_z=d)
    on = run_tracking(SCENE, FRAMES, correction=True, ball=ball)
    # particles the ball threw up or pushed aside survive its impact, flagged splash (origin 2)
    assert on.splash_near_solid[-1] > 0
    assert max(st["protected"] for st in on.stats) > 0
    # far from the ball the surface still follows the video as closely as without a ball
    base = run_tracking(SCENE, FRAMES, correction=True)
    assert np.all(on.error_far < 2.0 * DIAMETER)
    assert on.error_far[-1] < 1.5 * base.error_before[-1] + 0.5 * DIAMETER
