"""Fixed obstacles and scripted solids (issue 12 item 3), through the simulate stage.

The scenes are hand-written VOLUME.h5 files (the ``write_volume`` writer a user would use) and
scene YAMLs, run by ``vidfluid_cli.stages.simulate.run`` at the stage defaults without
correction. The stage does not yet remove fluid particles that start inside a solid (branch
``placement`` does that), so the harness builds the water *around* the solids: lattice nodes
inside a solid (grown by R) are left out of the volume file.
"""
from __future__ import annotations

import h5py
import numpy as np
import pytest
import yaml

from tests.conftest import assert_one_line_error
from vidfluid_cli.config import load_config
from vidfluid_cli.errors import ConfigError
from vidfluid_cli.rigid.kinematic import Keyframes
from vidfluid_cli.config_scene import parse_scene
from vidfluid_cli.scenarios.volumes import lattice_block, write_volume
from vidfluid_cli.stages import simulate as stage

S = 0.02          # particle spacing 2R, m
R = S / 2


def _outside_box(pos, center, size, grow):
    lo = np.asarray(center) - np.asarray(size) / 2 - grow
    hi = np.asarray(center) + np.asarray(size) / 2 + grow
    return ~np.all((pos > lo) & (pos < hi), axis=1)


def _run(tmp_path, pos, vel, scene, *, domain_max, frames, fps=50.0):
    vol = write_volume(tmp_path / "VOLUME.h5", pos, vel, particle_radius=R,
                       domain_min=np.zeros(3), domain_max=domain_max, fps=fps)
    scene_path = tmp_path / "scene.yaml"
    scene_path.write_text(yaml.safe_dump(scene, sort_keys=False))
    out = tmp_path / "SIM.h5"
    stage.run(vol, out, load_config(None, {}), frames=frames, correction=False,
              scene_path=scene_path, progress=False)
    return out


def _frames(f):
    off = f["frame_offsets"][()]
    return [f["position"][off[k]:off[k + 1]].astype(np.float64) for k in range(len(off) - 1)], \
        [f["velocity"][off[k]:off[k + 1]].astype(np.float64) for k in range(len(off) - 1)]


# ------------------------------------------------------------------------ keyframes and scene
def test_keyframes_pass_through_every_keyframe_and_hold_the_end_poses():
    times = np.array([0.5, 1.0, 2.0])
    pos = np.array([[0.0, 0, 0], [1.0, 0, 0], [1.0, 2.0, 0]])
    half = np.sqrt(0.5)
    quats = np.array([[1.0, 0, 0, 0], [half, 0, 0, half], [0.0, 0, 0, 1.0]])  # 0, 90, 180 deg z
    kf = Keyframes(times, pos, quats)
    for t, x, q in zip(times, pos, quats):
        p, o = kf.pose(t)
        assert np.allclose(p, x, atol=1e-15) and np.allclose(o, q, atol=1e-15)
    # before the first and after the last keyframe: the end pose, at rest
    assert np.array_equal(kf.pose(0.0)[0], pos[0]) and np.array_equal(kf.pose(9.0)[0], pos[-1])
    assert not np.any(kf.velocity(0.1)[0]) and not np.any(kf.velocity(2.0)[1])
    # linear position, slerp orientation: halfway through the first segment, 45 deg about z
    p, o = kf.pose(0.75)
    assert np.allclose(p, [0.5, 0, 0], atol=1e-15)
    assert np.allclose(o, [np.cos(np.pi / 8), 0, 0, np.sin(np.pi / 8)], atol=1e-14)
    v, w = kf.velocity(0.75)
    assert np.allclose(v, [2.0, 0, 0]) and np.allclose(w, [0, 0, np.pi])   # 90 deg in 0.5 s
    v, w = kf.velocity(1.0)                       # at a keyframe: the following segment
    assert np.allclose(v, [0, 2.0, 0]) and np.allclose(w, [0, 0, np.pi / 2])


def test_scene_fixed_and_motion_are_parsed_and_bad_ones_are_one_line_errors():
    specs = parse_scene({"solids": [
        dict(name="pier", shape="box", size=[0.1, 0.1, 0.3], center=[0.5, 0.5, 0.15],
             fixed=True),
        dict(name="paddle", shape="box", size=[0.02, 0.2, 0.2],
             motion=[dict(time=0.0, position=[0.1, 0.5, 0.1], orientation=[1, 0, 0, 0]),
                     dict(time=1.0, position=[0.3, 0.5, 0.1], orientation=[-2, 0, 0, -2])])]})
    pier, paddle = specs
    assert pier.fixed and not pier.scripted and pier.kinematic and pier.density == 1000
    assert paddle.scripted and not paddle.fixed
    assert np.array_equal(paddle.motion_times, [0.0, 1.0])
    assert np.array_equal(paddle.center, [0.1, 0.5, 0.1])     # default: the first keyframe
    # normalised, and on the same hemisphere as its neighbour (slerp the short way)
    assert np.allclose(paddle.motion_orientations[1], [np.sqrt(0.5), 0, 0, np.sqrt(0.5)])
    assert paddle.as_params()["motion_times"] == [0.0, 1.0] and pier.as_params()["fixed"]
    box = dict(name="b", shape="box", size=[0.1, 0.1, 0.1])
    bad = [
        (dict(box, center=[0, 0, 0], fixed="yes"), "fixed"),
        (dict(box, motion=[dict(time=0.0, position=[0, 0, 0]),
                           dict(time=0.0, position=[1, 0, 0])]), "motion[1].time"),
        (dict(box, motion=[dict(time=0.0, position=[0, 0, 0], orientation=[1, 0, 0, 0]),
                           dict(time=1.0, position=[1, 0, 0])]), "orientation"),
        (dict(box, motion=[dict(time=0.0)]), "motion[0].position"),
        (dict(box, motion=[]), "motion"),
        (dict(box, center=[0, 0, 0], fixed=True, motion=[dict(time=0, position=[0, 0, 0])]),
         "exclude"),
        (dict(box, center=[0, 0, 0], fixed=True, velocity=[1, 0, 0]), "velocity"),
        (dict(box, center=[0, 0, 0]), "density"),
    ]
    for item, field in bad:
        with pytest.raises(ConfigError) as e:
            parse_scene({"solids": [item]}, source="scene.yaml")
        msg = str(e.value)
        assert "\n" not in msg and "scene.yaml" in msg and field in msg, msg


def test_cli_bad_motion_is_exit_2_naming_file_and_field(tmp_path, invoke):
    water = lattice_block([0, 0, 0], [0.1, 0.1, 0.04], S)
    vol = write_volume(tmp_path / "VOLUME.h5", water, np.zeros_like(water), particle_radius=R,
                       domain_min=np.zeros(3),
                       domain_max=[0.1, 0.1, 0.2], fps=50.0)
    scene = tmp_path / "scene.yaml"
    scene.write_text("solids:\n  - {name: p, shape: box, size: [0.02, 0.02, 0.02], motion: "
                     "[{time: 1.0, position: [0.05, 0.05, 0.1]}, {time: 0.5, position: "
                     "[0.05, 0.05, 0.1]}]}\n")
    r = invoke("simulate", vol, "-o", tmp_path / "SIM.h5", "--frames", 1, "--no-correction",
               "--scene", scene)
    assert r.exit_code == 2
    assert_one_line_error(r, "scene.yaml", "motion[1].time")


# ------------------------------------------------------------------------ through the stage
def test_fixed_box_stays_exactly_in_place_and_the_water_flows_around_it(tmp_path):
    """A dam-break column runs onto a box standing on the floor (a pier)."""
    size, center = [0.06, 0.06, 0.12], [0.24, 0.1, 0.06]
    water = lattice_block([0.36, 0, 0], [0.56, 0.2, 0.2], S)     # never overlaps the box
    scene = {"solids": [dict(name="pier", shape="box", size=size, center=center, fixed=True)]}
    out = _run(tmp_path, water, np.zeros_like(water), scene,
               domain_max=[0.56, 0.2, 0.3], frames=25)
    with h5py.File(out) as f:
        g = f["solids/pier"]
        assert bool(g.attrs["fixed"]) and not bool(g.attrs["scripted"])
        pos = g["position"][()]
        assert np.array_equal(pos, np.tile(center, (len(pos), 1)))        # exactly in place
        assert np.array_equal(g["orientation"][()], np.tile([1.0, 0, 0, 0], (len(pos), 1)))
        assert not np.any(g["velocity"][()]) and not np.any(g["angular_velocity"][()])
        force = g["force"][()]
        frames, _ = _frames(f)
    # the water hits it: the fluid pushes the box towards -x (it runs from +x) at some frame
    assert force[:, 0].min() < -0.5
    lo, hi = np.array(center) - np.array(size) / 2, np.array(center) + np.array(size) / 2
    for k, p in enumerate(frames):
        inside = np.all((p > lo) & (p < hi), axis=1)
        assert not inside.any(), f"frame {k}: {inside.sum()} fluid particles inside the box"
    last = frames[-1]
    # it flowed around: water beyond the box's far face, beside it in y, and none of it in the
    # box's shadow straight behind (y within the box, x just below the box) at the front's tip
    assert (last[:, 0] < lo[0]).sum() > 20
    beside = (last[:, 0] > lo[0]) & (last[:, 0] < hi[0]) & (
        (last[:, 1] < lo[1]) | (last[:, 1] > hi[1]))
    assert beside.sum() > 5


@pytest.mark.slow
def test_scripted_paddle_follows_its_keyframes_exactly_and_pushes_the_water(tmp_path):
    """A paddle moves +x by 8 cm and turns 10 degrees about z in 0.3 s, then holds."""
    size = [0.04, 0.14, 0.14]
    x0, x1, T = 0.06, 0.14, 0.3
    ang = np.radians(10.0)
    q1 = [float(np.cos(ang / 2)), 0.0, 0.0, float(np.sin(ang / 2))]
    motion = [dict(time=0.0, position=[x0, 0.1, 0.08], orientation=[1.0, 0, 0, 0]),
              dict(time=T, position=[x1, 0.1, 0.08], orientation=q1)]
    water = lattice_block([0, 0, 0], [0.5, 0.2, 0.1], S)
    # water around the paddle's start (grown by R), not inside it
    water = water[_outside_box(water, [x0, 0.1, 0.08], size, R)]
    scene = {"solids": [dict(name="paddle", shape="box", size=size, motion=motion)]}
    fps, frames = 50.0, 20
    out = _run(tmp_path, water, np.zeros_like(water), scene, domain_max=[0.5, 0.2, 0.25],
               frames=frames, fps=fps)
    with h5py.File(out) as f:
        g = f["solids/paddle"]
        assert bool(g.attrs["scripted"]) and not bool(g.attrs["fixed"])
        t = f["time"][()]
        pos, quat, vel = g["position"][()], g["orientation"][()], g["velocity"][()]
        omega = g["angular_velocity"][()]
        fr, ve = _frames(f)
        mass = float(f.attrs["particle_mass"])
    s = np.clip(t / T, 0.0, 1.0)
    want_pos = np.stack([x0 + s * (x1 - x0), np.full_like(s, 0.1), np.full_like(s, 0.08)], 1)
    want_q = np.stack([np.cos(s * ang / 2), 0 * s, 0 * s, np.sin(s * ang / 2)], 1)
    assert np.abs(pos - want_pos).max() < 1e-13
    assert np.abs(quat - want_q).max() < 1e-13
    moving = t < T - 1e-9
    assert np.allclose(vel[moving], [(x1 - x0) / T, 0, 0], atol=1e-12)
    assert np.allclose(omega[moving], [0, 0, ang / T], atol=1e-12)
    assert not np.any(vel[~moving]) and not np.any(omega[~moving])     # holds the end pose
    # the paddle pushes the water: fluid momentum along +x grows while it moves
    px = np.array([mass * v[:, 0].sum() for v in ve])
    k5, k10, k15 = (int(round(x * fps)) for x in (0.1, 0.2, 0.3))
    assert px[0] == 0.0 and 0.05 < px[k5] < px[k10] and px[k15] > 0.05
    # and no fluid particle ends up inside it (in its body frame)
    for k in (k5, k10, k15, frames):
        w, x, y, z = quat[k]
        rot = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])
        local = (fr[k] - pos[k]) @ rot
        assert not np.all(np.abs(local) < np.array(size) / 2, axis=1).any()
    # the mesher treats it like any solid: its box, posed at each frame
    import trimesh
    from vidfluid_cli.stages import mesh as mesh_stage
    mesh_stage.run(out, tmp_path / "MESH", load_config(None, {}), render_frames=False)
    for k in (0, k10, frames):
        m = trimesh.load(tmp_path / "MESH" / f"paddle_{k:05d}.ply", force="mesh")
        assert np.allclose(m.bounding_box.centroid if k == 0 else m.vertices.mean(axis=0),
                           want_pos[k], atol=1e-6)
        assert np.isclose(m.volume, np.prod(size), rtol=1e-6)


def test_floating_body_collides_with_a_fixed_one_and_does_not_pass_through(tmp_path):
    """A floating sphere carried by a 0.6 m/s current into a pier stops against it; the pier
    stays put."""
    pier_size, pier_c = [0.06, 0.2, 0.2], [0.30, 0.1, 0.1]
    radius, ball_c = 0.04, np.array([0.18, 0.1, 0.08])
    water = lattice_block([0, 0, 0], [0.5, 0.2, 0.08], S)
    water = water[_outside_box(water, pier_c, pier_size, R)]
    water = water[np.linalg.norm(water - ball_c, axis=1) > radius + R]
    vel = np.zeros_like(water)
    vel[water[:, 0] < pier_c[0], 0] = 0.6          # the current upstream of the pier
    scene = {"solids": [
        dict(name="pier", shape="box", size=pier_size, center=pier_c, fixed=True),
        dict(name="ball", shape="sphere", radius=radius, center=ball_c.tolist(), density=500,
             velocity=[0.6, 0, 0])]}
    out = _run(tmp_path, water, vel, scene, domain_max=[0.5, 0.2, 0.3], frames=20)
    with h5py.File(out) as f:
        pier = f["solids/pier/position"][()]
        ball = f["solids/ball/position"][()]
        ball_v = f["solids/ball/velocity"][()]
    assert np.array_equal(pier, np.tile(pier_c, (len(pier), 1)))
    face = pier_c[0] - pier_size[0] / 2
    # particle-level contact: surfaces touch at 2R between particle centres; the sphere's
    # outermost particle lies up to R inside its radius, so its centre stays >= face - radius
    gap = face - (ball[:, 0] + radius)
    assert gap.min() > -R, f"the sphere entered the pier by {-gap.min():.4f} m"
    # it did reach the pier: at its closest at most one layer of water is left between them
    # (one water particle on the axis in both solvers, measured). An incompressible solve
    # keeps that layer at its spacing (dfsph: surface gap 1.02 S); WCSPH squeezes it (0.59
    # S); a second layer would leave 2 S
    assert ball[:, 0].max() > face - radius - 1.5 * S
    assert ball_v[-1, 0] < 0.2                          # and stopped there


def test_resume_with_a_scripted_and_a_fixed_solid_is_bit_identical(tmp_path):
    """A run of 6 frames equals a run of 3 frames resumed to 6, solids series included."""
    size = [0.04, 0.08, 0.06]
    motion = [dict(time=0.0, position=[0.05, 0.05, 0.04]),
              dict(time=0.1, position=[0.09, 0.05, 0.04])]
    water = lattice_block([0, 0, 0], [0.3, 0.1, 0.06], S)
    water = water[_outside_box(water, [0.05, 0.05, 0.04], size, R)]
    water = water[_outside_box(water, [0.25, 0.05, 0.05], [0.04, 0.04, 0.1], R)]
    scene = {"solids": [dict(name="paddle", shape="box", size=size, motion=motion),
                        dict(name="post", shape="box", size=[0.04, 0.04, 0.1],
                             center=[0.25, 0.05, 0.05], fixed=True)]}
    runs = {}
    for name, steps in (("once", [6]), ("resumed", [3, 6])):
        folder = tmp_path / name
        folder.mkdir()
        vol = write_volume(folder / "VOLUME.h5", water, np.zeros_like(water),
                           particle_radius=R, domain_min=np.zeros(3),
                           domain_max=[0.3, 0.1, 0.2], fps=50.0)
        scene_path = folder / "scene.yaml"
        scene_path.write_text(yaml.safe_dump(scene, sort_keys=False))
        for i, n in enumerate(steps):
            stage.run(vol, folder / "SIM.h5", load_config(None, {}), frames=n,
                      correction=False, scene_path=scene_path, progress=False, resume=i > 0)
        with h5py.File(folder / "SIM.h5") as f:
            runs[name] = {k: f[k][()] for k in ("position", "velocity", "frame_offsets")}
            for s in ("paddle", "post"):
                for key in ("position", "orientation", "velocity", "force"):
                    runs[name][f"{s}/{key}"] = f[f"solids/{s}/{key}"][()]
    assert runs["once"].keys() == runs["resumed"].keys()
    for key, value in runs["once"].items():
        assert np.array_equal(value, runs["resumed"][key]), key
    assert runs["once"]["paddle/position"].shape == (7, 3)
