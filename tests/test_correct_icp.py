"""Point-to-plane ICP (vidfluid_cli.correct); its nearest-neighbour search is tested in test_grid_cellgrid."""
from __future__ import annotations

import numpy as np
import pytest

from vidfluid_cli.correct.icp import _rotation_from_vector, point_to_plane_icp
from vidfluid_cli.synthetic.lattice import wave_surface_points


def wave_cloud(n: int):
    """(n*n, 3) points of a two-wave surface on a unit-spacing grid, with exact normals."""
    return wave_surface_points(n)


def known_transform(angle_deg: float, shift: float):
    axis = np.array([1.0, 2.0, 3.0]) / np.sqrt(14.0)
    rot = _rotation_from_vector(np.deg2rad(angle_deg) * axis)
    t = shift * np.array([0.6, -0.64, 0.48])  # unit length
    return rot, t


def angle_between(r1, r2) -> float:
    c = (np.trace(r1 @ r2.T) - 1) / 2
    return float(np.degrees(np.arccos(np.clip(c, -1, 1))))


def test_icp_recovers_known_transform_220k():
    """Acceptance: 2 deg and 1 spacing between two 220k-point clouds -> <= 0.01 deg, 0.01 spacing."""
    target, normal = wave_cloud(470)
    assert target.shape[0] >= 220_000
    rot, t = known_transform(2.0, 1.0)
    source = (target - t) @ rot  # R^T (x - t): the target moved back by the inverse transform
    res = point_to_plane_icp(source, target, normal, max_distance=5.0, max_iterations=30,
                             tolerance=1e-6)
    assert res.converged
    assert res.iterations < 30
    assert angle_between(res.rotation, rot) <= 0.01
    assert np.linalg.norm(res.translation - t) <= 0.01
    assert res.residual < 1e-3
    assert res.pairs > 0.99 * target.shape[0]
    # the convergence report: the residual falls
    assert res.history[0] > 10 * res.history[-1]


def test_icp_iteration_cap_is_reported():
    target, normal = wave_cloud(120)
    rot, t = known_transform(2.0, 1.0)
    source = (target - t) @ rot
    res = point_to_plane_icp(source, target, normal, max_distance=5.0, max_iterations=1,
                             coarse_points=0)
    assert res.iterations == 1
    assert not res.converged
    assert angle_between(res.rotation, rot) > 0.01


def test_icp_identity_and_flat_target_free_directions():
    """A plane constrains only 3 DoF: no motion along the free directions (min-norm solve)."""
    y, x = np.mgrid[0:60, 0:60].astype(np.float64)
    plane = np.column_stack([x.ravel(), y.ravel(), np.zeros(x.size)])
    normal = np.tile([0.0, 0.0, 1.0], (plane.shape[0], 1))
    res = point_to_plane_icp(plane + [0.0, 0.0, 0.5], plane, normal, max_distance=3.0)
    assert res.converged
    np.testing.assert_allclose(res.translation, [0.0, 0.0, -0.5], atol=1e-9)
    assert res.angle_deg < 1e-9


def test_icp_ignores_zero_normals_and_far_pairs():
    target, normal = wave_cloud(80)
    normal[::2] = 0.0  # interior particles: no plane
    far = target[:50] + [0.0, 0.0, 100.0]  # outliers beyond max_distance
    source = np.concatenate([target + [0.0, 0.0, 0.3], far])
    res = point_to_plane_icp(source, target, normal, max_distance=2.0)
    assert res.converged
    assert res.pairs <= target.shape[0] // 2 + 1
    np.testing.assert_allclose(res.apply(target[:3]), target[:3] - [0, 0, 0.3], atol=1e-6)


