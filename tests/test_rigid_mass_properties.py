"""Polyhedral mass properties (Eberly) against closed forms and against trimesh."""
from __future__ import annotations

import numpy as np
import pytest
import trimesh

from vidfluid_cli.rigid import sampling
from vidfluid_cli.rigid.body import box_inertia, sample_solid
from vidfluid_cli.rigid.mass_properties import polyhedron_mass_properties, signed_volume
from vidfluid_cli.rigid.scene import SolidSpec
from vidfluid_cli.surface.solids import box_mesh, quaternion_matrix, sphere_mesh


def test_box_is_exact():
    size = np.array([0.3, 0.2, 0.1])
    mesh = box_mesh(size)
    volume, centre, inertia = polyhedron_mass_properties(mesh.vertices, mesh.faces)
    assert volume == pytest.approx(0.006, rel=1e-14)
    np.testing.assert_allclose(centre, 0, atol=1e-16)
    # unit density: the box's closed form m/12 (b²+c², a²+c², a²+b²) with m = V
    np.testing.assert_allclose(inertia, box_inertia(volume, size), rtol=1e-13, atol=1e-19)
    np.testing.assert_allclose(np.diag(inertia),
                               0.006 / 12 * np.array([0.05, 0.1, 0.13]), rtol=1e-13)


def test_shifted_and_rotated_box():
    """A box far from the origin and turned: the centre moves with it, the tensor is R I Rᵀ."""
    size = np.array([0.3, 0.2, 0.1])
    rot = quaternion_matrix(np.array([0.9, 0.1, -0.3, 0.2]))
    shift = np.array([120.0, -35.0, 7.5])      # far off: cancellation would show here
    mesh = box_mesh(size)
    volume, centre, inertia = polyhedron_mass_properties(mesh.vertices @ rot.T + shift,
                                                         mesh.faces)
    assert volume == pytest.approx(0.006, rel=1e-10)
    np.testing.assert_allclose(centre, shift, rtol=0, atol=1e-12)
    np.testing.assert_allclose(inertia, rot @ box_inertia(0.006, size) @ rot.T, rtol=0,
                               atol=1e-9 * np.abs(box_inertia(0.006, size)).max())
    assert not np.allclose(inertia, np.diag(np.diag(inertia)))  # the test sees off-diagonals


def test_icosphere_is_a_sphere_within_its_facets():
    """The icosphere's volume is the ball's by construction; its inertia converges to 2/5 m r²
    (the error falls ~16x per subdivision: volume-matched facets, O(h⁴))."""
    r = 0.2
    ball = 4 / 3 * np.pi * r ** 3
    errors = []
    for subdivisions in (1, 2, 3, 4):
        mesh = sphere_mesh(r, subdivisions=subdivisions)
        volume, centre, inertia = polyhedron_mass_properties(mesh.vertices + [1, 2, 3],
                                                             mesh.faces)
        assert volume == pytest.approx(ball, rel=1e-12)
        np.testing.assert_allclose(centre, [1, 2, 3], atol=1e-12)
        ref = 0.4 * ball * r ** 2
        assert np.abs(inertia - np.diag(np.diag(inertia))).max() < 1e-12 * ref
        errors.append(np.abs(np.diag(inertia) / ref - 1).max())
    assert errors[-1] < 1e-6
    assert all(10 < a / b < 20 for a, b in zip(errors, errors[1:])), errors


def test_matches_trimesh_on_a_non_convex_mesh():
    ring = trimesh.creation.annulus(r_min=0.5, r_max=1.0, height=0.6)
    ring.apply_transform(trimesh.transformations.rotation_matrix(0.7, [1, 2, 0.5]))
    ring.apply_translation([3, 1, 2])
    volume, centre, inertia = polyhedron_mass_properties(ring.vertices, ring.faces)
    assert volume == pytest.approx(ring.volume, rel=1e-12)
    assert signed_volume(ring.vertices, ring.faces) == pytest.approx(ring.volume, rel=1e-12)
    np.testing.assert_allclose(centre, ring.center_mass, atol=1e-12)
    np.testing.assert_allclose(inertia, ring.moment_inertia, rtol=0, atol=1e-12)


def test_unusable_meshes_raise_value_error():
    mesh = box_mesh([1, 1, 1])
    for vertices, faces in ((None, None), (mesh.vertices, np.zeros((0, 3), np.int64))):
        with pytest.raises(ValueError, match="no mesh triangles"):
            polyhedron_mass_properties(vertices, faces)
    with pytest.raises(ValueError, match="wound outward"):
        polyhedron_mass_properties(mesh.vertices, mesh.faces[:, ::-1])
    with pytest.raises(ValueError, match="out of range"):
        polyhedron_mass_properties(mesh.vertices[:4], mesh.faces)
    assert signed_volume(mesh.vertices, mesh.faces[:, ::-1]) == pytest.approx(-1.0)
    assert signed_volume(mesh.vertices, np.zeros((0, 3), np.int64)) == 0.0


def test_sample_solid_weighs_a_mesh_with_them():
    """A mesh solid's mass, centre and tensor (kg m², at its density) are trimesh's, and one
    built without its triangles is a ValueError (config validation loads them)."""
    cone = trimesh.creation.cone(radius=0.05, height=0.1)
    cone.apply_translation([0.3, -0.2, 0.1])
    spec = SolidSpec(name="cone", shape="mesh", density=700.0, center=np.zeros(3),
                     mesh_vertices=np.asarray(cone.vertices), mesh_faces=np.asarray(cone.faces))
    sample = sample_solid(spec, 0.01)
    assert sample.mass == pytest.approx(700.0 * cone.volume, rel=1e-12)
    np.testing.assert_allclose(sample.center_of_mass, cone.center_mass, atol=1e-14)
    np.testing.assert_allclose(sample.inertia, 700.0 * cone.moment_inertia, rtol=1e-12,
                               atol=1e-12 * 700.0 * np.abs(cone.moment_inertia).max())
    # the particles sit inside the cone, in the body frame (origin at the centre of mass)
    p = sample.offsets + sample.center_of_mass - [0.3, -0.2, 0.1]   # the cone's own frame
    inside = (p[:, 2] > 0) & (np.hypot(p[:, 0], p[:, 1]) < 0.05 * (1 - p[:, 2] / 0.1))
    assert len(p) > 10 and inside.all()
    with pytest.raises(ValueError, match="no mesh triangles"):
        sample_solid(SolidSpec(name="bare", shape="mesh", density=1.0, center=np.zeros(3)), 0.01)


def test_sample_mesh_falls_back_to_the_centre_of_mass():
    """A lattice too coarse to land inside a ring (one point, in its hole) keeps one particle,
    at the ring's centre of mass: computed, or the caller's."""
    ring = trimesh.creation.annulus(r_min=0.5, r_max=1.0, height=0.2)
    ring.apply_translation([0.0, 0.0, 3.0])
    got = sampling.sample_mesh(ring.vertices, ring.faces, 5.0)
    np.testing.assert_allclose(got, [ring.center_mass], atol=1e-12)
    np.testing.assert_allclose(sampling.sample_mesh(ring.vertices, ring.faces, 5.0,
                                                    centre=np.array([1.0, 2, 3])), [[1, 2, 3]])
    assert len(sampling.sample_mesh(ring.vertices, ring.faces, 0.05)) > 100
