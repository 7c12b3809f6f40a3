"""Tracking acceptance of the correction (issue 7), with the SPH solver in the loop.

A small linear-wave scene (40 x 30 px, R = 5 mm, ~1.8k particles): SPH from the video's frame 0,
run with and without correction toward the exact frames; the surface measure is the highest
particle per video lattice column against the video's surface (m, RMS), taken after each SPH
interval and before correcting (the honest measure: right after a merge it is trivially small).
"""
from __future__ import annotations

import numpy as np
import pytest

from vidfluid_cli.scenarios.tracking import TrackingScene, run_tracking

pytestmark = pytest.mark.slow

SCENE = TrackingScene(rows=30, cols=40)
WIDE = TrackingScene(rows=30, cols=80)  # room for a far-from-the-ball region
FRAMES = 10
DIAMETER = 2 * SCENE.radius


@pytest.fixture(scope="module")
def runs():
    return {c: run_tracking(SCENE, FRAMES, correction=c) for c in (True, False)}


def test_correction_keeps_surface_near_video_and_count_bounded(runs):
    on, off = runs[True], runs[False]
    # without correction the SPH surface drifts out of the one-diameter band (measured: from
    # 0.36 D to 1.31 D over 10 frames at the simulate stage's solver settings) ...
    assert off.error_before.max() > 1.0 * DIAMETER
    # ... with it, it stays within one particle diameter RMS at every frame (the issue's
    # criterion; measured at most 0.41 D) and well under the uncorrected error
    assert np.all(on.error_before < 1.0 * DIAMETER)
    assert on.error_before.max() < 0.5 * off.error_before.max()
    # corrected frames were not skipped; with no solid there is no splash and the corrected
    # fluid has exactly the video's particle count (bounded: adds balance drops)
    assert all(not st["skipped"] for st in on.stats)
    assert np.all(on.count == on.video_count)


def test_ball_impact_leaves_splash_and_far_surface_tracks():
    d = WIDE.bed_depth_m
    r_ball = 4 * WIDE.radius
    lo, hi = WIDE.domain()
    # lowered at 0.3 m/s near one end of the tank until half immersed
    ball = dict(centre=[lo[0] + 0.06, (lo[1] + hi[1]) / 2, d + r_ball + 0.01], radius=r_ball,
                velocity=[0.0, 0.0, -0.3], stop_z=d)
    on = run_tracking(WIDE, FRAMES, correction=True, ball=ball)
    # particles the ball threw up or pushed aside survive its impact, flagged splash (origin 2)
    assert on.splash_near_solid[-1] > 0
    assert all(st["protected"] > 0 for st in on.stats)
    # beyond the ball's zone of influence (radius + splash_radius) the surface follows the video
    # as it does with no ball at all (same measure, before correcting)
    # (measured at most 0.43 D over 15 frames)
    assert np.all(on.error_far < 1.0 * (2 * WIDE.radius))
