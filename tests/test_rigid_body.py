"""Rigid bodies, the parts that need no fluid: scene, sampling, mass properties, motion, contacts."""
from __future__ import annotations

import numpy as np
import pytest
import trimesh

from vidfluid_cli.errors import ConfigError
from vidfluid_cli.config_scene import load_scene_file, parse_scene
from vidfluid_cli.rigid import body as rb
from vidfluid_cli.rigid import contact, sampling
from vidfluid_cli.store import load_mesh
from vidfluid_cli.rigid.direct_forcing import direct_forcing


def _box(**kw):
    d = dict(name="crate", shape="box", size=[0.3, 0.3, 0.2], center=[1.7, 1.4, 0.8],
             density=500)
    d.update(kw)
    return d


# ---------------------------------------------------------------------------------- scene
def test_scene_parses_all_shapes(tmp_path):
    trimesh.creation.icosphere(subdivisions=2, radius=1.0).export(tmp_path / "rock.obj")
    scene = {"solids": [_box(velocity=[1, 0, 0], orientation=[2, 0, 0, 0]),
                        dict(name="ball", shape="sphere", radius=0.1, center=[0, 0, 1],
                             density=300),
                        dict(name="rock", shape="mesh", file="rock.obj", scale=0.1,
                             center=[0.5, 0.5, 0.5], density=2500)]}
    solids = parse_scene(scene, source="s.yaml", base_dir=tmp_path)
    assert [s.name for s in solids] == ["crate", "ball", "rock"]
    assert np.allclose(solids[0].orientation, [1, 0, 0, 0])
    assert np.allclose(solids[0].velocity, [1, 0, 0])
    assert np.allclose(solids[1].velocity, 0) and solids[1].radius == 0.1
    assert solids[2].file == tmp_path / "rock.obj" and solids[2].scale == 0.1
    assert parse_scene({}) == [] and parse_scene(None) == []


@pytest.mark.parametrize("change, needle", [
    (dict(shape="cone"), "solids[0] (crate).shape"),
    (dict(density=-1), "density"),
    (dict(density=None), "density"),
    (dict(size=[0.3, 0, 0.2]), "size"),
    (dict(size=[0.3, 0.2]), "size"),
    (dict(center="here"), "center"),
    (dict(orientation=[0, 0, 0, 0]), "orientation"),
    (dict(colour="red"), "colour"),
    (dict(name="a/b"), "name"),
    (dict(radius=0.1), "radius"),
])
def test_scene_rejects_bad_fields(change, needle):
    with pytest.raises(ConfigError) as e:
        parse_scene({"solids": [_box(**change)]}, source="scene.yaml")
    assert "scene.yaml" in str(e.value) and needle in str(e.value)


def test_scene_rejects_duplicates_missing_and_foreign(tmp_path):
    with pytest.raises(ConfigError, match="used by two solids"):
        parse_scene({"solids": [_box(), _box()]})
    with pytest.raises(ConfigError, match="size is required"):
        parse_scene({"solids": [{k: v for k, v in _box().items() if k != "size"}]})
    with pytest.raises(ConfigError, match="no such file"):
        parse_scene({"solids": [dict(name="m", shape="mesh", file="nope.stl", center=[0, 0, 0],
                                     density=1)]}, base_dir=tmp_path)
    with pytest.raises(ConfigError, match="unknown key 'bodies'"):
        parse_scene({"bodies": []})
    bad = tmp_path / "bad.yaml"
    bad.write_text("solids: [\n")
    with pytest.raises(ConfigError, match="not valid YAML"):
        load_scene_file(bad)
    cfg = tmp_path / "cfg.yaml"
    cfg.write_text("simulate:\n  scene:\n    solids:\n      - {name: a, shape: sphere, radius: 1,"
                   " center: [0, 0, 0], density: 10}\n")
    assert load_scene_file(cfg)[0].name == "a"


# ---------------------------------------------------------------------------------- sampling
def test_box_sampling_tiles_the_box():
    size, s = np.array([0.3, 0.21, 0.1]), 0.02
    pts = sampling.sample_box(size, s)
    n = np.round(size / s)
    assert len(pts) == np.prod(n)
    assert np.all(np.abs(pts) < size / 2)
    assert np.allclose(pts.mean(axis=0), 0, atol=1e-12)
    # the outermost particles are half a cell inside each face
    assert np.allclose(pts.max(axis=0), size / 2 - size / n / 2)


def test_sphere_and_mesh_sampling_volume():
    r, s = 0.2, 0.02
    pts = sampling.sample_sphere(r, s)
    vol = 4 / 3 * np.pi * r ** 3
    assert np.all(np.linalg.norm(pts, axis=1) < r)
    assert abs(len(pts) * s ** 3 / vol - 1) < 0.03
    mesh = trimesh.creation.icosphere(subdivisions=3, radius=r)
    mpts = sampling.sample_mesh(mesh.vertices, mesh.faces, s)
    assert abs(len(mpts) * s ** 3 / mesh.volume - 1) < 0.05
    assert np.all(np.linalg.norm(mpts, axis=1) < r)
    w = sampling.winding_number(np.array([[0, 0, 0.0], [0.3, 0, 0], [0.19, 0, 0]]),
                                mesh.triangles.astype(float))
    assert np.allclose(w, [1, 0, 1], atol=1e-9)


def test_mesh_not_watertight_is_a_clear_error(tmp_path):
    m = trimesh.creation.icosphere(subdivisions=2)
    band = np.abs(m.triangles_center[:, 2]) < 0.3    # a band cut out: two large holes
    trimesh.Trimesh(m.vertices, m.faces[~band]).export(tmp_path / "open.stl")
    with pytest.raises(ConfigError, match="not watertight"):
        load_mesh(tmp_path / "open.stl", 1.0, where="solid lid")
    (tmp_path / "junk.stl").write_bytes(b"\x00garbage" * 3)
    with pytest.raises(ConfigError, match="junk.stl"):
        load_mesh(tmp_path / "junk.stl", 1.0)


def test_shell_mask_marks_the_outer_layers():
    pts = sampling.sample_box(np.array([1.0, 1.0, 1.0]), 0.1)   # 10^3 lattice
    shell = sampling.shell_mask(pts, 0.1, 0.2)                    # two layers
    assert (~shell).sum() == 6 ** 3
    inner = pts[~shell]
    assert np.all(np.abs(inner) < 0.5 - 0.2)


# ---------------------------------------------------------------------------------- inertia
def test_particle_inertia_of_a_lattice_box_is_exact():
    size, s = np.array([0.3, 0.2, 0.1]), 0.02
    pts = sampling.sample_box(size, s)
    mass = 500 * np.prod(size)
    cell = size / np.round(size / s)
    got = rb.particle_inertia(pts, mass / len(pts), cell)
    assert np.allclose(got, rb.box_inertia(mass, size), rtol=1e-10, atol=1e-15)
    # the paper's scalar I = m_s Σ qᵀq (half the trace of the tensor) is not its diagonal
    scalar = mass / len(pts) * (pts ** 2).sum()
    assert not np.allclose(np.diag(got), scalar, rtol=0.05)


def test_particle_inertia_of_sphere_and_mesh_mass_properties():
    r, s = 0.2, 0.02
    pts = sampling.sample_sphere(r, s)
    mass = 300.0
    got = rb.particle_inertia(pts, mass / len(pts), np.full(3, s))
    assert np.allclose(got, rb.sphere_inertia(mass, r), rtol=0.06, atol=1e-9 * mass * r * r)
    assert np.abs(got - np.diag(np.diag(got))).max() < 1e-9
    # a rotated, off-centre mesh box: trimesh's exact tensor matches the closed form rotated
    size = np.array([0.4, 0.2, 0.1])
    rot = trimesh.transformations.rotation_matrix(0.7, [1, 2, 3])
    rot[:3, 3] = [1.0, -2.0, 0.5]
    mesh = trimesh.creation.box(extents=size, transform=rot)
    mesh.density = 1.0
    inertia = mesh.moment_inertia * 800
    r3 = rot[:3, :3]
    want = r3 @ rb.box_inertia(800 * size.prod(), size) @ r3.T
    assert np.allclose(inertia, want, rtol=1e-8, atol=1e-12)
    assert np.allclose(mesh.center_mass, [1.0, -2.0, 0.5])


# ---------------------------------------------------------------------------------- motion
def test_quaternion_helpers():
    q = rb.quat_from_rotation_vector(np.array([0, 0, np.pi / 2]))
    m = rb.quat_to_matrix(q)
    assert np.allclose(m @ [1, 0, 0], [0, 1, 0])
    assert np.allclose(m @ m.T, np.eye(3))
    a = rb.quat_from_rotation_vector(np.array([0.3, -0.2, 0.5]))
    b = rb.quat_from_rotation_vector(np.array([-0.1, 0.4, 0.2]))
    assert np.allclose(rb.quat_to_matrix(rb.quat_multiply(a, b)),
                       rb.quat_to_matrix(a) @ rb.quat_to_matrix(b))


def _spinner():
    inertia = np.diag([1.0, 2.0, 3.0])
    q0 = rb.quat_from_rotation_vector(np.array([0.4, 0.1, -0.3]))
    b = rb.RigidBody("s", np.zeros((1, 3)), 1.0, inertia, np.zeros(3), q0, np.zeros(3))
    b.set_angular_velocity(np.array([0.3, 4.0, 0.4]))   # near the unstable middle axis
    return b


def _spin(dt, t_end):
    b = _spinner()
    for _ in range(int(round(t_end / dt))):
        b.advance(np.zeros(3), np.zeros(3), dt)
    return b


def test_torque_free_spin_conserves_momentum_energy_and_converges():
    b0 = _spinner()
    L0, e0 = b0.angular_momentum.copy(), b0.kinetic_energy()
    b = _spin(1e-3, 2.0)
    assert np.allclose(b.angular_momentum, L0, rtol=1e-13)
    assert abs(b.kinetic_energy() / e0 - 1) < 1e-3
    assert abs(np.linalg.norm(b.orientation) - 1) < 1e-12
    # second order in dt: halving the step quarters the orientation error
    ref = rb.quat_to_matrix(_spin(1e-4, 0.5).orientation)
    e1 = np.abs(rb.quat_to_matrix(_spin(4e-3, 0.5).orientation) - ref).max()
    e2 = np.abs(rb.quat_to_matrix(_spin(2e-3, 0.5).orientation) - ref).max()
    assert 3.0 < e1 / e2 < 5.0, (e1, e2)


def test_shape_restored_and_rigid_velocities():
    pts = sampling.sample_box(np.array([0.2, 0.1, 0.1]), 0.02)
    b = rb.RigidBody("b", pts, 2.0, rb.box_inertia(2.0, [0.2, 0.1, 0.1]), [1, 2, 3],
                     [1, 0, 0, 0], [0.5, 0, 0])
    b.set_angular_velocity(np.array([0, 0, 3.0]))
    for _ in range(200):
        b.advance(np.array([0, 0, -9.81 * 2.0]), np.zeros(3), 1e-3)
    x = b.particle_positions()
    d0 = np.linalg.norm(pts[:, None] - pts[None], axis=2)
    assert np.allclose(np.linalg.norm(x[:, None] - x[None], axis=2), d0, atol=1e-12)
    assert np.allclose(x.mean(axis=0), b.position)
    v = b.particle_velocities(x)
    assert np.allclose(v.mean(axis=0), b.velocity)
    # free fall (symplectic Euler: exact velocity, position within g dt t / 2)
    assert np.isclose(b.velocity[2], -9.81 * 0.2)
    assert abs(b.position[2] - (3 - 0.5 * 9.81 * 0.04)) < 9.81 * 1e-3 * 0.2


# ---------------------------------------------------------------------------------- forcing
def _random_body(rng):
    a = rng.normal(size=(3, 3))
    inertia = a @ a.T + 3 * np.eye(3)          # a full, non-diagonal tensor
    return dict(pos=rng.normal(size=(1, 3)), vel=rng.normal(size=(1, 3)),
                omega=rng.normal(size=(1, 3)), mass=np.array([rng.uniform(0.5, 3)]),
                iinv=np.linalg.inv(inertia)[None])


@pytest.mark.parametrize("beta", [0.0, 0.5, 1.0])
def test_single_contact_cancels_normal_keeps_beta_tangential(beta):
    rng = np.random.default_rng(int(beta * 10))
    R = 0.01
    for trial in range(20):
        bd = _random_body(rng)
        xs = bd["pos"] + rng.normal(size=(1, 3)) * 0.05
        n = rng.normal(size=3)
        n /= np.linalg.norm(n)
        xa = xs + n * rng.uniform(0.5, 1.9) * R
        ma = rng.uniform(0.2, 2.0)
        xc = xs[0] + R * n
        r = xc - bd["pos"][0]
        vc = bd["vel"][0] + np.cross(bd["omega"][0], r)
        va = vc + rng.normal(size=3)
        va -= (max((va - vc) @ n, 0.0) + 0.2) * n          # make the pair approach
        vr = va - vc
        assert vr @ n < 0
        fv = va[None].copy()
        imp, ang, cnt = direct_forcing(xa, fv, np.array([ma]), xs, np.zeros(1, np.int64),
                                       bd["pos"], bd["vel"], bd["omega"], bd["mass"], bd["iinv"],
                                       radius=R, beta=beta)
        assert cnt[0] == 1
        # fluid + body linear momentum balance
        assert np.allclose(ma * (fv[0] - va) + imp[0], 0, atol=1e-12)
        assert np.allclose(ang[0], np.cross(r, imp[0]))
        v_new = bd["vel"][0] + imp[0] / bd["mass"][0]
        w_new = bd["omega"][0] + bd["iinv"][0] @ ang[0]
        vr_new = fv[0] - (v_new + np.cross(w_new, r))
        assert abs(vr_new @ n) < 1e-10 * (1 + np.linalg.norm(vr))
        tan_old = vr - (vr @ n) * n
        assert np.allclose(vr_new, beta * tan_old, atol=1e-10 * (1 + np.linalg.norm(vr)))


@pytest.mark.parametrize("beta", [0.0, 0.5, 1.0])
def test_speculative_contact_stops_the_approach_at_the_gap_and_leaves_slower_ones(beta):
    """With ``dt`` and ``min_gap``: a contact whose approach would cross ``min_gap`` within dt
    is brought to exactly that approach (normal relative velocity -(d - min_gap)/dt, to 1e-10),
    its tangential part to beta times the old one, momentum balanced; one that would not
    cross it is left alone."""
    rng = np.random.default_rng(11 + int(beta * 10))
    R, dt, gap = 0.01, 1e-3, 1.5 * 0.01
    corrected = skipped = 0
    for trial in range(80):
        bd = _random_body(rng)
        xs = bd["pos"] + rng.normal(size=(1, 3)) * 0.05
        n = rng.normal(size=3)
        n /= np.linalg.norm(n)
        d = rng.uniform(1.0, 1.95) * R
        xa = xs + n * d
        ma = rng.uniform(0.2, 2.0)
        xc = xs[0] + R * n
        r = xc - bd["pos"][0]
        vc = bd["vel"][0] + np.cross(bd["omega"][0], r)
        allowed = max(d - gap, 0.0) / dt
        vn_want = -rng.uniform(0.0, 2.0) * max(allowed, 1.0)   # either side of the bound
        tan = rng.normal(size=3)
        tan -= (tan @ n) * n
        va = vc + vn_want * n + tan
        vr = va - vc
        fv = va[None].copy()
        imp, ang, cnt = direct_forcing(xa, fv, np.array([ma]), xs, np.zeros(1, np.int64),
                                       bd["pos"], bd["vel"], bd["omega"], bd["mass"], bd["iinv"],
                                       radius=R, beta=beta, dt=dt, min_gap=gap)
        assert np.allclose(ma * (fv[0] - va) + imp[0], 0, atol=1e-12)
        if vr @ n >= -allowed:
            skipped += 1
            assert cnt[0] == 0 and np.array_equal(fv[0], va) and not imp.any()
            continue
        corrected += 1
        assert cnt[0] == 1
        v_new = bd["vel"][0] + imp[0] / bd["mass"][0]
        w_new = bd["omega"][0] + bd["iinv"][0] @ ang[0]
        vr_new = fv[0] - (v_new + np.cross(w_new, r))
        scale = 1e-10 * (1 + np.linalg.norm(vr) + allowed)
        assert abs(vr_new @ n + allowed) < scale
        assert np.allclose(vr_new - (vr_new @ n) * n, beta * tan, atol=scale)
    assert corrected >= 10 and skipped >= 10


def test_speculative_contact_needs_both_dt_and_gap():
    with pytest.raises(ValueError, match="both dt and min_gap"):
        direct_forcing(np.zeros((1, 3)), np.zeros((1, 3)), np.array([1.0]), np.ones((1, 3)),
                       np.zeros(1, np.int64), np.zeros((1, 3)), np.zeros((1, 3)),
                       np.zeros((1, 3)), np.array([1.0]), np.eye(3)[None], radius=0.01,
                       beta=0.5, dt=1e-3)


def test_forcing_skips_separating_and_distant_particles():
    R = 0.01
    body = dict(pos=np.zeros((1, 3)), vel=np.zeros((1, 3)), omega=np.zeros((1, 3)),
                mass=np.array([1.0]), iinv=np.eye(3)[None])
    xs = np.zeros((1, 3))
    xa = np.array([[0.015, 0, 0], [0.0, 0.025, 0.0]])
    fv = np.array([[1.0, 0.3, 0], [0, -1.0, 0]])       # leaving; approaching but too far
    before = fv.copy()
    imp, ang, cnt = direct_forcing(xa, fv, np.array([0.1]), xs, np.zeros(1, np.int64),
                                   body["pos"], body["vel"], body["omega"], body["mass"],
                                   body["iinv"], radius=R, beta=0.5)
    assert cnt[0] == 0 and np.array_equal(fv, before) and not imp.any()


def test_many_contacts_conserve_momentum_and_do_not_overshoot():
    R = 0.01
    # a light body (mass of 2 fluid particles) hit by a wall of 200 fluid particles
    xs = sampling.sample_box(np.array([0.2, 0.2, 0.02]), 2 * R)
    grid = np.stack(np.meshgrid(np.arange(10), np.arange(10), indexing="ij"), -1).reshape(-1, 2)
    xa = np.concatenate([np.c_[grid * 2 * R - 0.09, np.full(100, 0.019)],
                         np.c_[grid * 2 * R - 0.09, np.full(100, 0.025)]])
    fv = np.tile([0.0, 0.0, -1.0], (200, 1))
    ma = np.full(200, 0.008)
    imp, ang, cnt = direct_forcing(xa, fv, ma, xs, np.zeros(len(xs), np.int64),
                                   np.zeros((1, 3)), np.zeros((1, 3)), np.zeros((1, 3)),
                                   np.array([0.016]), np.eye(3)[None] * 100.0, radius=R,
                                   beta=0.5)
    assert cnt[0] == 100          # the first layer touches, the second (2.5 R away) does not
    dp_fluid = (ma[:, None] * (fv - [0, 0, -1.0])).sum(axis=0)
    assert np.allclose(dp_fluid + imp[0], 0, atol=1e-14)
    v_body = imp[0] / 0.016
    # the body may not be pushed faster than the fluid that pushes it (mass splitting)
    assert -1.0 - 1e-12 <= v_body[2] < 0
    assert np.all(fv[:, 2] <= 1e-12)   # no fluid particle bounced back


def test_forcing_finds_every_contact_of_a_brute_force_search():
    # solids 5 R apart, so each fluid particle has at most one solid within 2R and the count of
    # corrected contacts does not depend on the order the grid visits them in; fluid particles
    # also far outside the solids' box (rejected before the 27-cell loop)
    R = 0.01
    rng = np.random.default_rng(7)
    ax = np.arange(6) * 5 * R
    xs = np.stack(np.meshgrid(ax, ax, ax[:3], indexing="ij"), -1).reshape(-1, 3)
    xa = rng.uniform(-0.1, 0.35, (4000, 3))
    fv = rng.normal(0, 1, xa.shape)
    d = xa[:, None, :] - xs[None]
    dist = np.linalg.norm(d, axis=-1)
    touch = dist < 2 * R
    approaching = touch & (np.einsum("abk,ak->ab", d, fv) < 0)
    assert touch.sum(axis=1).max() == 1 and approaching.sum() > 20
    imp, ang, cnt = direct_forcing(xa, fv.copy(), np.array([0.01]), xs,
                                   np.zeros(len(xs), np.int64), np.full((1, 3), 0.1),
                                   np.zeros((1, 3)), np.zeros((1, 3)), np.array([1e3]),
                                   np.eye(3)[None], radius=R, beta=0.5)
    assert cnt[0] == approaching.sum()


def test_solid_contacts_equal_brute_force_pairs():
    R = 0.01
    rng = np.random.default_rng(8)
    pa = rng.uniform(0, 0.2, (600, 3))
    pb = rng.uniform(0.1, 0.3, (500, 3))
    pts, n, depth = contact.solid_contacts(pa, pb, R)
    dist = np.linalg.norm(pa[:, None] - pb[None], axis=-1)
    i, j = np.nonzero(dist < 2 * R)
    assert len(i) > 20 and len(pts) == len(i)
    want = np.sort(np.round(0.5 * (pa[i] + pb[j]), 12), axis=0)
    np.testing.assert_allclose(np.sort(pts, axis=0), want, atol=1e-12)
    np.testing.assert_allclose(np.sort(depth), np.sort(2 * R - dist[i, j]), atol=1e-14)


# ---------------------------------------------------------------------------------- walls, solids
def test_wall_contact_stops_a_body_in_the_bed():
    pts = sampling.sample_box(np.array([0.1, 0.1, 0.1]), 0.02)
    b = rb.RigidBody("b", pts, 1.0, rb.box_inertia(1.0, [0.1] * 3), [0.5, 0.5, 0.04],
                     rb.quat_from_rotation_vector(np.array([0.2, 0.1, 0])), [0.3, 0, -2.0])
    imp = contact.resolve_wall(b, b.particle_positions(), np.zeros(3), np.ones(3), 0.01,
                               friction=0.4)
    x = b.particle_positions()
    assert x[:, 2].min() >= 0.01 - 1e-12
    v = b.particle_velocities(x)
    low = x[:, 2] < x[:, 2].min() + 1e-9
    assert v[low, 2].min() > -1e-9          # no point moving into the bed
    assert imp[2] > 0
    # the top is open by default, closed on request
    b2 = rb.RigidBody("b", pts, 1.0, rb.box_inertia(1.0, [0.1] * 3), [0.5, 0.5, 0.98],
                      [1, 0, 0, 0], [0, 0, 1.0])
    assert not contact.resolve_wall(b2, b2.particle_positions(), np.zeros(3), np.ones(3),
                                    0.01).any()
    contact.resolve_wall(b2, b2.particle_positions(), np.zeros(3), np.ones(3), 0.01,
                         open_top=False)
    assert b2.velocity[2] <= 1e-9 and b2.particle_positions()[:, 2].max() <= 0.99 + 1e-12


def test_solid_solid_collision_conserves_momentum_and_separates():
    s = 0.02
    pts = sampling.sample_sphere(0.1, s)
    m = 4 / 3 * np.pi * 0.1 ** 3 * 500
    a = rb.RigidBody("a", pts, m, rb.sphere_inertia(m, 0.1), [0.0, 0.0, 0.0], [1, 0, 0, 0],
                     [1.0, 0.1, 0])
    b = rb.RigidBody("b", pts, 2 * m, rb.sphere_inertia(2 * m, 0.1), [0.17, 0.01, 0.0],
                     [1, 0, 0, 0], [-1.0, 0, 0])
    p0 = a.mass * a.velocity + b.mass * b.velocity
    imp = contact.resolve_pair(a, b, a.particle_positions(), b.particle_positions(), s / 2)
    assert imp[0] < 0
    assert np.allclose(a.mass * a.velocity + b.mass * b.velocity, p0, atol=1e-12)
    # after: no particle pair overlaps and the bodies no longer approach
    d = np.linalg.norm(a.particle_positions()[:, None] - b.particle_positions()[None], axis=2)
    assert d.min() >= s * (1 - 2e-3)
    n = (a.position - b.position) / np.linalg.norm(a.position - b.position)
    assert (a.velocity - b.velocity) @ n >= -1e-9
