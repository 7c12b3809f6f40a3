"""The software rasteriser: projection, z-buffer, culling, materials, paper camera."""
from __future__ import annotations

import math

import numpy as np
import pytest

from vidfluid_cli.io.video import side_by_side
from vidfluid_cli.surface.render import (SOLID, WATER, Camera, SceneMesh, Shading, paper_camera,
                                         render)
from vidfluid_cli.surface.solids import box_mesh, sphere_mesh


def _scene(mesh, material, offset=(0.0, 0.0, 0.0), flat=False):
    v = np.asarray(mesh.vertices, np.float32) + np.asarray(offset, np.float32)
    return SceneMesh(v, np.asarray(mesh.faces), np.asarray(mesh.normals, np.float32),
                     material, flat=flat)


CAM = Camera(position=(0.0, -5.0, 0.0), target=(0.0, 0.0, 0.0), fov_deg=40, width=160,
             height=120)
SKY = Shading()


def _covered(img):
    """Pixels that are not sky (the sky gradient is the same in every column)."""
    sky = render([], CAM, SKY)
    return np.any(np.abs(img.astype(int) - sky.astype(int)) > 2, axis=2)


def test_sphere_silhouette_has_the_projected_area():
    r = 1.0
    img = render([_scene(sphere_mesh(r), SOLID)], CAM, SKY)
    focal = 0.5 * CAM.height / math.tan(math.radians(CAM.fov_deg) / 2)
    # a sphere at distance D seen by a pinhole: a disc of angular radius asin(r / D)
    radius_px = focal * math.tan(math.asin(r / 5.0))
    area = _covered(img).sum()
    assert area == pytest.approx(math.pi * radius_px ** 2, rel=0.05)
    ys, xs = np.nonzero(_covered(img))
    assert xs.mean() == pytest.approx(CAM.width / 2, abs=1.0)
    assert ys.mean() == pytest.approx(CAM.height / 2, abs=1.0)


def test_empty_scene_is_the_sky_gradient():
    img = render([], CAM, SKY)
    assert img.shape == (120, 160, 3) and img.dtype == np.uint8
    assert np.all(img[0] == img[0, 0]) and not np.all(img[0] == img[-1])
    top_bgr = (np.array(SKY.sky_top)[::-1] * 255 + 0.5).astype(int)
    np.testing.assert_array_equal(img[0, 0], top_bgr)


def test_z_buffer_keeps_the_nearer_surface_and_materials_differ():
    near = _scene(sphere_mesh(0.5), SOLID, offset=(0, -1.0, 0))
    far = _scene(box_mesh([3, 0.2, 3]), WATER, offset=(0, 1.0, 0))
    for order in ([near, far], [far, near]):  # drawing order must not matter
        img = render(order, CAM, SKY).astype(int)
        centre = img[60, 80]
        edge = img[60, 10]  # only the water box there
        assert centre[2] > centre[0]  # solid: orange (red > blue in BGR)
        assert edge[0] > edge[2]  # water: blue
    a = render([near, far], CAM, SKY)
    b = render([far, near], CAM, SKY)
    np.testing.assert_array_equal(a, b)


def test_back_faces_are_culled_and_geometry_behind_the_camera_is_not_drawn():
    tri = np.array([[-1, 0, -1], [1, 0, -1], [0, 0, 1]], np.float32)  # in the plane Y = 0
    n = np.tile([0, -1, 0], (3, 1)).astype(np.float32)
    facing = SceneMesh(tri, np.array([[0, 1, 2]]), n, SOLID)  # CCW: normal -Y, to the camera
    away = SceneMesh(tri, np.array([[0, 2, 1]]), -n, SOLID)
    assert _covered(render([facing], CAM, SKY)).sum() > 500
    assert _covered(render([away], CAM, SKY)).sum() == 0
    behind = _scene(sphere_mesh(1.0), SOLID, offset=(0, -10.0, 0))
    assert _covered(render([behind], CAM, SKY)).sum() == 0


def test_lit_side_is_brighter():
    light = Shading(light=(1.0, 0.0, 0.0), ambient=0.1)
    img = render([_scene(sphere_mesh(1.0), SOLID)], CAM, light).astype(int)
    right, left = img[60, 95].sum(), img[60, 65].sum()  # +X is to the right of the image
    assert right > left + 100


def test_paper_camera_scales_to_the_scene():
    cam = paper_camera(288, 352, 1.0, 0.0)
    assert cam.position == pytest.approx((176 * 351 / 352, -50 * 287 / 288, 50 * 287 / 288))
    assert cam.target == pytest.approx((176 * 351 / 352, 144 * 287 / 288, 0.0))
    small = paper_camera(72, 96, 0.01, 0.1)
    assert small.target[0] == pytest.approx(0.5 * 95 * 0.01)
    assert small.target[2] == pytest.approx(0.1)
    assert small.position[2] > 0.1  # above the water, looking down at it


def test_side_by_side_panels():
    a = np.zeros((20, 30), np.uint8)
    b = np.zeros((40, 60, 3), np.uint8)
    img = side_by_side([a, None, b], 40, missing_aspect=1.5)
    assert img.shape == (40, 180, 3)
