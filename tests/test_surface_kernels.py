"""Surface kernels: Zhu-Bridson field, marching cubes, solid meshes (issue 8 mesh acceptance)."""
from __future__ import annotations

import numpy as np
import pytest
import trimesh
from skimage.measure import marching_cubes as skimage_marching_cubes

from vidfluid_cli.store import load_mesh
from vidfluid_cli.surface.field import grid_around, zhu_bridson_field
from vidfluid_cli.surface.marching import marching_cubes
from vidfluid_cli.surface.solids import (SolidMesh, body_mesh, box_mesh, particles_mesh,
                                         posed_vertices, quaternion_matrix, sphere_mesh,
                                         vertex_normals)

from _simfiles import lattice

R = 0.01  # particle radius, m


def _trimesh(mesh: SolidMesh) -> trimesh.Trimesh:
    """The arrays as a trimesh object, to check them with trimesh's own properties."""
    return trimesh.Trimesh(mesh.vertices, mesh.faces, vertex_normals=mesh.normals,
                           process=False)


def _mesh(points, *, cell_radii=0.5, kernel_radii=3.0, method="numba"):
    phi, grid = zhu_bridson_field(points, R, cell=cell_radii * R, kernel_radius=kernel_radii * R)
    v, f, n = marching_cubes(phi, grid, method=method)
    return trimesh.Trimesh(v, f, vertex_normals=n, process=False), n


def test_single_particle_is_a_sphere_of_radius_R():
    phi, grid = zhu_bridson_field(np.array([[0.3, -0.2, 0.1]]), R, cell=0.25 * R,
                                  kernel_radius=3 * R)
    v, _, _ = marching_cubes(phi, grid)
    r = np.linalg.norm(v - [0.3, -0.2, 0.1], axis=1)
    assert len(v) > 100
    np.testing.assert_allclose(r, R, rtol=0.02)


def test_field_sign_and_far_value():
    pts = lattice((0, 0, 0), (0.1, 0.1, 0.1), 2 * R)
    phi, grid = zhu_bridson_field(pts, R, cell=R, kernel_radius=3 * R)
    centre = tuple(int(round((0.05 - o) / grid.cell)) for o in grid.origin)
    assert phi[centre] < 0
    assert phi[0, 0, 0] == pytest.approx(3 * R)  # no particle within reach: "outside"
    assert phi.dtype == np.float32


@pytest.mark.parametrize("method", ["numba", "skimage"])
@pytest.mark.parametrize("kernel_radii", [3.0, 4.0])
@pytest.mark.parametrize("cell_radii", [0.5, 1.0])
def test_closed_blob_is_watertight_and_keeps_its_volume(kernel_radii, cell_radii, method):
    g = lattice((-0.1,) * 3, (0.1,) * 3, 2 * R)
    blob = g[np.linalg.norm(g, axis=1) < 0.09]
    mesh, normals = _mesh(blob, cell_radii=cell_radii, kernel_radii=kernel_radii, method=method)
    assert mesh.is_watertight
    assert mesh.is_winding_consistent
    assert mesh.euler_number == 2  # one closed surface of genus 0
    assert mesh.volume > 0  # outward winding
    # each particle stands for a cube of side 2R: the blob's water volume
    water = len(blob) * (2 * R) ** 3
    assert abs(mesh.volume / water - 1) < 0.1
    # vertex normals point away from the blob's centre
    radial = mesh.vertices / np.linalg.norm(mesh.vertices, axis=1, keepdims=True)
    assert np.mean(np.sum(normals * radial, axis=1)) > 0.9


@pytest.mark.parametrize("method", ["numba", "skimage"])
@pytest.mark.parametrize("kernel_radii", [3.0, 4.0])
def test_flat_water_surface_lies_on_the_plane(kernel_radii, method):
    """Lattice of spacing 2R from Z = 0 to Z = d: surface at Z = d + R within 0.5 R.

    Each particle stands for a cube of side 2R (its volume m / rho0), so the water of a
    column of particles reaches R above the top particle's centre.
    """
    d = 0.08
    pts = lattice((0, 0, 0), (0.3, 0.3, d), 2 * R)
    mesh, normals = _mesh(pts, kernel_radii=kernel_radii, method=method)
    v = mesh.vertices
    interior = (v[:, 0] > 0.05) & (v[:, 0] < 0.25) & (v[:, 1] > 0.05) & (v[:, 1] < 0.25)
    top = interior & (v[:, 2] > d / 2)
    assert top.sum() > 500
    err = (v[top, 2] - (d + R)) / R
    assert np.max(np.abs(err)) < 0.5, (err.min(), err.max())
    assert np.min(normals[top, 2]) > 0.99  # flat, no blobby ripples
    bottom = interior & (v[:, 2] < d / 2)
    assert np.max(np.abs(v[bottom, 2] + R)) < 0.5 * R


def test_skimage_mesher_equals_scikit_image():
    rng = np.random.default_rng(3)
    pts = rng.uniform(0, 0.1, (300, 3))
    phi, grid = zhu_bridson_field(pts, R, cell=0.7 * R, kernel_radius=3 * R)
    v, f, n = marching_cubes(phi, grid, method="skimage")
    v_ref, f_ref, _, _ = skimage_marching_cubes(phi, 0.0, spacing=(grid.cell,) * 3)
    v_ref = v_ref + grid.origin
    assert len(v) == len(v_ref) and len(f) == len(f_ref)
    np.testing.assert_allclose(np.sort(v, axis=0), np.sort(v_ref, axis=0), atol=1e-6)
    assert trimesh.Trimesh(v, f, process=False).volume == pytest.approx(
        trimesh.Trimesh(v_ref, f_ref, process=False).volume, rel=1e-5)


def test_numba_mesher_matches_scikit_image_on_a_smooth_field():
    """Same crossing points on the same edges: the same vertices, area and volume."""
    x, y, z = np.meshgrid(*[np.arange(n, dtype=np.float32) for n in (30, 26, 22)],
                          indexing="ij")
    phi = np.sqrt((x - 14.2) ** 2 + (y - 12.7) ** 2 + 2 * (z - 10.1) ** 2) - 8 + \
        0.8 * np.sin(x / 2.0)
    grid = grid_around(np.zeros((1, 3)), 0.01, 0.0)
    grid = type(grid)(origin=np.array([0.1, 0.2, 0.3]), cell=0.01, shape=phi.shape)
    a = trimesh.Trimesh(*marching_cubes(phi, grid, method="numba")[:2], process=False)
    b = trimesh.Trimesh(*marching_cubes(phi, grid, method="skimage")[:2], process=False)
    assert len(a.vertices) == len(b.vertices)
    np.testing.assert_allclose(np.sort(a.vertices, axis=0), np.sort(b.vertices, axis=0),
                               atol=1e-6)
    assert a.volume == pytest.approx(b.volume, rel=1e-3)  # other diagonals in some cells
    assert a.area == pytest.approx(b.area, rel=2e-3)  # cells may split into triangles apart
    assert a.is_watertight and a.is_winding_consistent and a.volume > 0


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_numba_mesher_is_watertight_on_a_random_cloud(seed):
    """Random particles make ambiguous faces: the face-consistent table leaves no crack."""
    pts = np.random.default_rng(seed).uniform(-0.1, 0.1, (400, 3))
    phi, grid = zhu_bridson_field(pts, R, cell=0.7 * R, kernel_radius=3 * R)
    v, f, n = marching_cubes(phi, grid)
    mesh = trimesh.Trimesh(v, f, process=False)
    assert mesh.is_watertight and mesh.is_winding_consistent and mesh.volume > 0
    assert len(np.unique(np.sort(f, axis=1), axis=0)) == len(f)  # no doubled triangles
    # ... and the volume is scikit-image's to within the ambiguous cells
    ref = trimesh.Trimesh(*marching_cubes(phi, grid, method="skimage")[:2], process=False)
    assert mesh.volume == pytest.approx(ref.volume, rel=0.03)
    # outward normals: along the faces' own normals
    assert np.mean(np.sum(mesh.vertex_normals * n, axis=1)) > 0.8


@pytest.mark.parametrize("method", ["numba", "skimage"])
def test_marching_cubes_of_an_empty_field(method):
    grid = grid_around(np.zeros((1, 3)), 0.1, 0.5)
    for value in (1.0, -1.0):
        v, f, n = marching_cubes(np.full(grid.shape, value, np.float32), grid, method=method)
        assert v.shape == (0, 3) and f.shape == (0, 3)
    # an unknown mesher name is config's to refuse (tests/test_config.py, mesh.mesher)


# --------------------------------------------------------------------------- solids
def test_quaternion_matrix_is_a_rotation():
    q = np.array([np.cos(np.pi / 4), 0, 0, np.sin(np.pi / 4)])  # 90 deg about Z
    m = quaternion_matrix(q)
    np.testing.assert_allclose(m @ [1, 0, 0], [0, 1, 0], atol=1e-12)
    rng = np.random.default_rng(0)
    for _ in range(5):
        m = quaternion_matrix(rng.normal(size=4) * 3)  # unnormalised on purpose
        np.testing.assert_allclose(m @ m.T, np.eye(3), atol=1e-12)
        assert np.linalg.det(m) == pytest.approx(1.0)


@pytest.mark.parametrize("attrs, volume", [
    (dict(shape="box", size=[0.3, 0.2, 0.1]), 0.3 * 0.2 * 0.1),
    (dict(shape="sphere", radius=0.15), 4 / 3 * np.pi * 0.15 ** 3),
])
def test_primitive_meshes_match_the_volume(attrs, volume):
    mesh, source = body_mesh(attrs, None, R, cell=0.5 * R, kernel_radius=3 * R)
    assert source == attrs["shape"]
    assert isinstance(mesh, SolidMesh)
    assert mesh.vertices.dtype == np.float64 and mesh.faces.dtype == np.int64
    tm = _trimesh(mesh)
    assert tm.is_watertight and tm.is_winding_consistent and tm.euler_number == 2
    assert mesh.volume == pytest.approx(tm.volume, rel=1e-12)
    assert abs(mesh.volume / volume - 1) < 0.05
    assert abs(mesh.volume / volume - 1) < 1e-6  # in fact exact
    q = np.array([0.9, 0.1, -0.3, 0.2])
    v, n = posed_vertices(mesh, np.array([1.0, 2.0, 0.5]), q)
    moved = trimesh.Trimesh(v, mesh.faces, process=False)
    assert moved.volume == pytest.approx(mesh.volume, rel=1e-5)
    np.testing.assert_allclose(moved.center_mass, [1.0, 2.0, 0.5], atol=1e-5)
    np.testing.assert_allclose(np.linalg.norm(n, axis=1), 1, atol=1e-5)


def test_mesh_file_solid(tmp_path):
    path = tmp_path / "rock.obj"
    # a cone: its centre of mass (a quarter up) is not its bounding box's centre (half way)
    cone = trimesh.creation.cone(radius=1.0, height=2.0)
    cone.apply_translation([5, 5, 5])
    cone.export(path)
    mesh, source = body_mesh(dict(shape="mesh", file="rock.obj", scale=0.1), None, R, cell=R,
                             kernel_radius=3 * R, mesh_arrays=load_mesh(path, 0.1))
    assert source == "mesh file"
    tm = _trimesh(mesh)
    assert tm.is_watertight
    assert mesh.volume == pytest.approx(cone.volume * 1e-3, rel=1e-6)  # OBJ keeps ~8 digits
    np.testing.assert_allclose(tm.center_mass, 0, atol=1e-12)  # body frame: centre of mass
    np.testing.assert_allclose(tm.bounds[:, 2], [-0.05, 0.15], atol=1e-7)
    # angle-weighted vertex normals, as trimesh computes them
    np.testing.assert_allclose(mesh.normals, tm.vertex_normals, atol=1e-12)


def test_box_and_sphere_meshes_are_trimesh_s():
    """The box is trimesh's (same vertex order, faces and normals); the icosphere has the same
    vertices, and normals within its discretisation of the radial ones."""
    box = box_mesh([0.3, 0.2, 0.1])
    ref = trimesh.creation.box(extents=[0.3, 0.2, 0.1])
    np.testing.assert_array_equal(box.vertices, ref.vertices)
    np.testing.assert_array_equal(box.faces, ref.faces)
    np.testing.assert_allclose(box.normals, ref.vertex_normals, atol=1e-12)
    for n in (0, 1, 4):
        sphere = sphere_mesh(0.2, subdivisions=n)
        ico = trimesh.creation.icosphere(subdivisions=n)
        assert sphere.vertices.shape == (10 * 4 ** n + 2, 3) and len(sphere.faces) == 20 * 4 ** n
        ico.vertices *= (4 / 3 * np.pi / ico.volume) ** (1 / 3) * 0.2
        order = np.lexsort(np.round(sphere.vertices, 9).T)
        np.testing.assert_allclose(sphere.vertices[order],
                                   ico.vertices[np.lexsort(np.round(ico.vertices, 9).T)],
                                   atol=1e-12)
        np.testing.assert_allclose(sphere.normals,
                                   sphere.vertices / np.linalg.norm(sphere.vertices, axis=1,
                                                                    keepdims=True), atol=1e-12)
        tm = _trimesh(sphere)
        assert tm.is_watertight and tm.is_winding_consistent and tm.euler_number == 2
    # outward: the face-derived normals agree with the radial ones to within the facets
    cos = np.sum(vertex_normals(sphere.vertices, sphere.faces) * sphere.normals, axis=1)
    assert cos.min() > np.cos(0.01)


@pytest.mark.parametrize("shape", ["box", "sphere"])
def test_particle_fallback_matches_the_primitive_volume(shape):
    """A body known only by particles (spacing 2R inside the shape) is meshed within 5 %."""
    g = lattice((-0.09,) * 3, (0.09,) * 3, 2 * R)
    if shape == "box":
        inside = np.all(np.abs(g) < 0.06, axis=1)  # centres -0.05..0.05: a 0.12 m cube
        volume = 0.12 ** 3
    else:
        inside = np.linalg.norm(g, axis=1) < 0.08
        volume = inside.sum() * (2 * R) ** 3  # the particles' voxelised sphere
    mesh, source = body_mesh(dict(shape=shape), g[inside], R, cell=0.5 * R,
                             kernel_radius=3 * R)
    assert source == "particles"
    assert _trimesh(mesh).is_watertight
    assert abs(mesh.volume / volume - 1) < 0.05


def test_sphere_mesh_volume_is_exact():
    assert sphere_mesh(0.2, subdivisions=2).volume == pytest.approx(4 / 3 * np.pi * 0.008)


def test_particles_mesh_rejects_nothing_to_mesh():
    with pytest.raises(ValueError):
        body_mesh(dict(shape="box"), None, R, cell=R, kernel_radius=3 * R)
    assert _trimesh(particles_mesh(np.zeros((1, 3)), R, cell=0.5 * R,
                                   kernel_radius=3 * R)).is_watertight


def test_field_matches_a_direct_evaluation():
    """The numba splat equals phi = |x - xbar| - R summed directly with a k-d tree."""
    from scipy.spatial import cKDTree
    rng = np.random.default_rng(7)
    pts = rng.uniform(0, 0.08, (150, 3))
    h = 3 * R
    phi, grid = zhu_bridson_field(pts, R, cell=0.8 * R, kernel_radius=h)
    idx = np.stack(np.meshgrid(*[np.arange(n) for n in grid.shape], indexing="ij"), -1)
    nodes = (grid.origin + grid.cell * idx).reshape(-1, 3)
    ref = np.full(len(nodes), np.nan)
    for n, near in enumerate(cKDTree(pts).query_ball_point(nodes, h)):
        if near:
            x = pts[near]
            w = np.maximum(0, 1 - np.sum((x - nodes[n]) ** 2, axis=1) / h ** 2) ** 3
            if w.sum() > 1e-6:  # away from the support's rim (see _splat_sums)
                ref[n] = np.linalg.norm(nodes[n] - w @ x / w.sum()) - R
    ok = np.isfinite(ref)
    assert ok.sum() > 1000
    np.testing.assert_allclose(phi.reshape(-1)[ok], ref[ok], atol=2e-6)
