"""Rigid bodies coupled to the SPH fluid: momentum, Archimedes, sinking, surfacing, stability.

Small scenes (1-4k fluid particles, spacing 1 cm) so the module runs in about two minutes on two
cores. Kernel ``cubic`` with penalty box walls (``first_core_simulate``, the first SPH core's
stable combination, see vidfluid_cli/scenarios/tank.py), except Archimedes, which runs at the
simulate stage's defaults (Müller kernels, Akinci walls, Monaghan alpha 1; docs/rigid.md).
"""
from __future__ import annotations

import numpy as np
import pytest

from vidfluid_cli.config_scene import load_scene_file, parse_scene, scene_solids
from vidfluid_cli.rigid import load_scene as hook_of_solids
from vidfluid_cli.scenarios.tank import first_core_simulate, tank_with_solid
from vidfluid_cli.sph.hooks import StepHook


def load_scene(scene, **kw):
    """The hook of a scene mapping or scene file, validated as the simulate stage does."""
    from pathlib import Path
    solids = load_scene_file(scene) if isinstance(scene, Path) else parse_scene(scene)
    return hook_of_solids(solids, **kw)


def test_hook_satisfies_the_step_hook_protocol_and_round_trips_state(tmp_path):
    scene = {"solids": [dict(name="crate", shape="box", size=[0.06, 0.04, 0.04],
                             center=[0.1, 0.1, 0.1], density=500, velocity=[0.1, 0, 0],
                             angular_velocity=[0, 0, 1.0]),
                        dict(name="ball", shape="sphere", radius=0.03, center=[0.2, 0.1, 0.1],
                             density=300)]}
    hook = load_scene(scene, particle_radius=0.005, smoothing_length=0.02,
                      domain_min=np.zeros(3), domain_max=np.full(3, 0.3), kernel="cubic")
    assert isinstance(hook, StepHook)
    pos, vel, psi = hook.boundary_particles()
    assert pos.shape == vel.shape and len(psi) == len(pos) and np.all(psi > 0)
    assert hook.max_speed() >= 0.1
    st = hook.state()["solids"]
    assert set(st) == {"crate", "ball"}
    assert st["crate"]["shape"] == "box" and np.allclose(st["crate"]["size"], [0.06, 0.04, 0.04])
    assert np.isclose(st["crate"]["mass"], 500 * 0.06 * 0.04 * 0.04)
    assert np.isclose(st["ball"]["radius"], 0.03)
    assert st["crate"]["body_particles"].shape[1] == 3
    snapshot = {k: {kk: np.copy(vv) for kk, vv in v.items()} for k, v in st.items()}
    from vidfluid_cli.sph.state import FluidState
    fluid = FluidState(np.zeros((0, 3)), np.zeros((0, 3)), 1.0)
    for _ in range(5):
        hook.apply(fluid, np.zeros_like(pos), 1e-3)
    assert not np.allclose(hook.body("crate").position, snapshot["crate"]["position"])
    hook.restore({"solids": snapshot})
    assert np.allclose(hook.body("crate").position, snapshot["crate"]["position"])
    assert np.allclose(hook.body("crate").angular_velocity, [0, 0, 1.0])
    assert load_scene({}, particle_radius=0.005, smoothing_length=0.02,
                      domain_min=np.zeros(3), domain_max=np.ones(3)) is None


def test_momentum_is_conserved_over_a_collision_with_gravity_off():
    """A sphere flies into a blob of water in a closed box, gravity off: fluid + body momentum."""
    samples = []

    def record(t, hook, fluid):
        samples.append((fluid.momentum() + hook.momentum(), hook.momentum()))

    solid = dict(name="ball", shape="sphere", radius=0.03, center=[0.09, 0.2, 0.2],
                 velocity=[1.0, 0, 0], density=800)
    tank_with_solid(solid, simulate=first_core_simulate(viscosity=0.01), width=0.4, height=0.4,
                    gravity=(0, 0, 0),
                    fluid_box=([0.15, 0.15, 0.15], [0.25, 0.25, 0.25]), duration=0.1,
                    sample_every=0.01, on_sample=record)
    p0 = samples[0][0]
    body = np.array([s[1][0] for s in samples])
    assert body[-1] < 0.7 * body[0]           # a real collision: the body gave momentum away
    for total, _ in samples:
        assert np.linalg.norm(total - p0) <= 0.01 * np.linalg.norm(p0)


def _late_mean(run, attr, start):
    t = np.asarray(run.time)
    return float(np.mean(np.asarray(getattr(run, attr))[t >= start]))


@pytest.mark.slow
@pytest.mark.parametrize("ratio", [0.5, 0.7])
def test_archimedes_box_floats_with_immersed_fraction_equal_to_density_ratio(ratio):
    """A box 12 particles tall released 0.1 of its height above its Archimedes draft settles
    with the immersed fraction of its height within 0.05 of its density ratio."""
    h, depth = 0.12, 0.16
    solid = dict(name="box", shape="box", size=[0.15, 0.06, h], density=1000 * ratio,
                 center=[0.12, 0.04, depth + (0.5 - (ratio - 0.1)) * h])
    # the fluid at the simulate stage's defaults (kernel, walls, viscosity, artificial viscosity)
    run, hook, fluid = tank_with_solid(solid, width=(0.24, 0.08), depth=depth, height=0.3,
                                       duration=0.7, sample_every=0.02,
                                       hook_options=dict(friction=0.0))
    frac = _late_mean(run, "fraction_surface", 0.4)
    assert abs(frac - ratio) < 0.05, (ratio, frac, run.fraction_surface)
    # it settled: no drift of the body against the water line at the end
    assert abs(run.body_vz[-1]) < 0.05
    assert max(run.max_density_ratio) < 1.1


@pytest.mark.slow
def test_heavy_body_dropped_into_shallow_water_is_stable_and_rests_on_the_bed():
    """Density 2500 dropped from 6 cm above 4 cm of water: no blow-up, it sinks and stays."""
    size = np.array([0.06, 0.06, 0.04])
    solid = dict(name="rock", shape="box", size=size.tolist(), density=2500,
                 center=[0.1, 0.1, 0.04 + 0.06 + 0.02])
    run, hook, fluid = tank_with_solid(solid, simulate=first_core_simulate(),
                                       width=0.2, depth=0.04, height=0.2,
                                       duration=0.6, sample_every=0.02)
    assert np.all(np.isfinite(fluid.position)) and np.all(np.isfinite(fluid.velocity))
    assert max(run.max_density_ratio) < 1.3
    body = hook.body("rock")
    # on the bed, at rest: the bottom face within one particle spacing of z = 0 (the sandwiched
    # fluid layer is squeezed from 1 cm to ~7 mm; penalty walls give no density, so one layer of
    # particles can stay trapped under a flat face)
    assert -1e-9 < body.position[2] - size[2] / 2 < 0.01
    assert np.linalg.norm(body.velocity) < 0.02
    late = np.asarray(run.body_z)[np.asarray(run.time) >= 0.4]
    assert np.ptp(late) < 0.002
    assert fluid.position[:, 2].max() < 0.2      # nothing thrown out of the box


@pytest.mark.slow
def test_light_sphere_pushed_under_surfaces():
    """A sphere of density 300 released 5 cm under the surface rises to float at it."""
    r, depth = 0.03, 0.12
    solid = dict(name="ball", shape="sphere", radius=r, density=300,
                 center=[0.08, 0.08, depth - 0.05])
    # 0.7 s: with the solver's energy-consistent pressure force (sph 10fea50) the rise is
    # slower than in the tuning runs; at 0.5 s the ball had risen 2.97 of the 3 cm asked
    run, hook, fluid = tank_with_solid(solid, simulate=first_core_simulate(),
                                       width=0.16, depth=depth, height=0.24,
                                       duration=0.7, sample_every=0.02)
    z = np.asarray(run.body_z)
    assert run.body_vz[3] > 0.05                 # pushed up by the pressure field
    assert z[-1] > z[0] + 0.03
    level = run.surface[-1]
    assert level - r < z[-1] < level + r         # floating at the surface, partly emerged
    assert max(run.max_density_ratio) < 1.2


def test_solids_recorded_in_sim_h5_and_listed_by_info(tmp_path, invoke):
    from vidfluid_cli.store.simfile import append_solids_frame, read_solids, read_solids_frame
    from vidfluid_cli.sph.state import FluidState
    from vidfluid_cli.store import StageWriter

    scene = {"solids": [dict(name="crate", shape="box", size=[0.06, 0.04, 0.04],
                             center=[0.1, 0.1, 0.2], density=500),
                        dict(name="ball", shape="sphere", radius=0.02, center=[0.2, 0.1, 0.2],
                             density=300, velocity=[0.5, 0, 0])]}
    hook = load_scene(scene, particle_radius=0.005, smoothing_length=0.02,
                      domain_min=np.zeros(3), domain_max=np.full(3, 0.3), kernel="cubic")
    fluid = FluidState(np.zeros((0, 3)), np.zeros((0, 3)), 1.0)
    path = tmp_path / "SIM.h5"
    states = []
    with StageWriter(path, "simulate", params={}, inputs={}, fps=10.0, meters_per_pixel=0.01,
                     rows=30, cols=30) as w:
        for name, shape, dtype in (("frame_offsets", (4,), "i8"), ("position", (0, 3), "f4"),
                                   ("velocity", (0, 3), "f4"), ("origin", (0,), "u1"),
                                   ("time", (3,), "f8")):
            w.create_dataset(name, shape, dtype)
        for k in range(3):
            states.append(hook.state())
            append_solids_frame(w.file, states[-1])
            for _ in range(10):
                hook.apply(fluid, np.zeros((len(hook.boundary_particles()[0]), 3)), 0.01)
        w.file["time"][:] = [0.0, 0.1, 0.2]
        w.attrs.update(frames_done=3, substeps=30, dt_min=0.01, dt_max=0.01)
    import h5py
    with h5py.File(path) as f:
        g = f["solids/crate"]
        assert g["position"].shape == (3, 3) and g["orientation"].shape == (3, 4)
        assert g.attrs["shape"] == "box" and np.allclose(g.attrs["size"], [0.06, 0.04, 0.04])
        assert np.isclose(f["solids/ball"].attrs["radius"], 0.02)
        # falling under gravity between frames
        assert g["position"][2, 2] < g["position"][0, 2]
        back = read_solids_frame(f, 1)
        solids = {r["name"]: r for r in read_solids(f, path, 3)}
        assert solids["crate"]["body_particles"].shape == g["body_particles"].shape
        assert np.allclose(solids["ball"]["position"][2], states[2]["solids"]["ball"]["position"])
    assert np.allclose(back["solids"]["ball"]["position"], states[1]["solids"]["ball"]["position"])
    res = invoke("info", path)
    assert res.exit_code == 0, res.output
    assert "solids" in res.output and "crate" in res.output and "ball" in res.output
    assert "shape=box" in res.output and "radius=0.02" in res.output


def test_mesh_solid_through_load_scene(tmp_path):
    import trimesh
    mesh = trimesh.creation.box(extents=[4.0, 2.0, 2.0])   # file units: cm
    mesh.apply_translation([10.0, 0, 0])
    mesh.export(tmp_path / "brick.stl")
    scene_file = tmp_path / "scene.yaml"
    scene_file.write_text("solids:\n  - {name: brick, shape: mesh, file: brick.stl, scale: 0.01,"
                          " center: [0.1, 0.1, 0.1], density: 2000}\n")
    hook = load_scene(scene_file, particle_radius=0.0025, smoothing_length=0.01,
                      domain_min=np.zeros(3), domain_max=np.full(3, 0.3), kernel="cubic")
    st = hook.state()["solids"]["brick"]
    assert np.isclose(st["mass"], 2000 * 0.04 * 0.02 * 0.02)
    assert np.allclose(st["mesh_center_of_mass"], [0.1, 0, 0])
    assert st["file"].endswith("brick.stl") and st["scale"] == 0.01
    # sampled inside at spacing 2R: 8 x 4 x 4 lattice points, centred on the centre of mass
    assert len(st["body_particles"]) == 128
    assert np.allclose(st["body_particles"].mean(axis=0), 0, atol=1e-12)
    # and the inertia is the box's
    from vidfluid_cli.rigid.body import box_inertia
    assert np.allclose(hook.body("brick").inertia_body, box_inertia(st["mass"], [0.04, 0.02, 0.02]))


@pytest.mark.slow
def test_two_bodies_stack_in_water_without_tunnelling():
    """A dense sphere dropped onto a dense box resting in shallow water: solid-solid contact."""
    solids = [dict(name="base", shape="box", size=[0.08, 0.08, 0.04], density=2000,
                   center=[0.08, 0.08, 0.025]),
              dict(name="ball", shape="sphere", radius=0.03, density=2000,
                   center=[0.08, 0.08, 0.13], velocity=[0, 0, -0.5])]
    run, hook, fluid = tank_with_solid(solids, simulate=first_core_simulate(),
                                       width=0.16, depth=0.03, height=0.2,
                                       duration=0.4, sample_every=0.02)
    base, ball = hook.body("base"), hook.body("ball")
    pa, pb = base.particle_positions(), ball.particle_positions()
    d = np.linalg.norm(pa[:, None] - pb[None], axis=2)
    assert d.min() > 0.9 * 0.01                  # touching, not overlapping (spacing 1 cm)
    # the ball rests on the box's top face (z = base top + ball radius, within a spacing)
    top = base.position[2] + 0.02
    assert abs(ball.position[2] - (top + 0.03)) < 0.01
    assert np.linalg.norm(ball.velocity) < 0.05 and np.linalg.norm(base.velocity) < 0.05
    assert np.all(np.isfinite(fluid.position))


def test_scene_of_simulate_scene_and_of_a_scene_file(tmp_path):
    from vidfluid_cli.config import load_config
    from vidfluid_cli.errors import ConfigError

    cfg_file = tmp_path / "config.yaml"
    cfg_file.write_text("simulate:\n  beta: 0.25\n  kernel: cubic\n  scene:\n    solids:\n"
                        "      - {name: a, shape: sphere, radius: 0.02, center: [0.1, 0.1, 0.1],"
                        " density: 400}\n")
    cfg = load_config(cfg_file)
    solids, _ = scene_solids(cfg)
    hook = hook_of_solids(solids, particle_radius=0.005, smoothing_length=0.02,
                          domain_min=np.zeros(3), domain_max=np.full(3, 0.3), beta=0.25)
    assert hook.beta == 0.25 and np.isclose(hook.h, 0.02)
    assert [s.spec.name for s in hook.solids] == ["a"] and solids[0].as_params()["radius"] == 0.02
    other = tmp_path / "scene.yaml"
    other.write_text("solids:\n  - {name: b, shape: box, size: [0.02, 0.02, 0.02],"
                     " center: [0.1, 0.1, 0.1], density: 400}\n")
    assert [s.name for s in scene_solids(cfg, other)[0]] == ["b"]
    # a whole CONFIG.yaml as the scene file: its simulate.scene
    assert [s.name for s in scene_solids(cfg, cfg_file)[0]] == ["a"]
    other.write_text("solids:\n  - {name: b, shape: box, center: [0, 0, 0], density: 1}\n")
    with pytest.raises(ConfigError, match="scene.yaml.*size is required"):
        scene_solids(cfg, other)


def test_fast_body_shrinks_the_step_and_a_too_large_fixed_step_stops_with_a_message():
    from vidfluid_cli.scenarios.volumes import lattice_block
    from vidfluid_cli.sph.solver import BlowUp, WCSPHSolver
    from vidfluid_cli.sph.state import FluidState
    from vidfluid_cli.stages.simulate import solver_params

    s = 0.01
    params = solver_params(first_core_simulate(viscosity=0.01), spacing=s, sound_speed=10.0)
    lo, hi = np.zeros(3), np.array([0.1, 0.1, 0.2])
    pos = lattice_block([0, 0, 0], [0.1, 0.1, 0.04], s)

    def first_dt(speed):
        scene = {"solids": [dict(name="b", shape="sphere", radius=0.02, density=2000,
                                 center=[0.05, 0.05, 0.15], velocity=[0, 0, -speed])]}
        hook = load_scene(scene, particle_radius=s / 2, smoothing_length=params.h,
                          domain_min=lo, domain_max=hi, kernel="cubic")
        solver = WCSPHSolver(lo, hi, params)
        fluid = FluidState(pos, np.zeros_like(pos), solver.mass)
        return solver.step(fluid, 1.0, hook)[0]

    slow, fast = first_dt(0.0), first_dt(8.0)
    assert fast < 0.8 * slow          # the body's speed enters the CFL condition
    # a heavy ball at 6 m/s into 4 cm of water with the paper's fixed 1 ms step: the solver
    # stops with its message instead of writing garbage
    solid = dict(name="b", shape="sphere", radius=0.02, density=5000,
                 center=[0.05, 0.05, 0.07], velocity=[0, 0, -6.0])
    with pytest.raises(BlowUp) as e:
        tank_with_solid(solid, simulate=first_core_simulate(adaptive_dt=False, dt_max=2e-3),
                        width=0.1, depth=0.04, height=0.2, duration=0.1, sample_every=0.05,
                        sound_speed=10.0)
    assert "density" in str(e.value) or "speed" in str(e.value) or "NaN" in str(e.value)


def test_vidfluid_simulate_with_a_scene_writes_solids(tmp_path, invoke):
    """End to end: `vidfluid simulate --scene` on a hand-written tank; SIM.h5 solids and info."""
    import h5py
    from vidfluid_cli.scenarios.volumes import hydrostatic_tank

    vol = hydrostatic_tank(tmp_path / "VOLUME.h5", depth=0.04, width=0.06, spacing=0.01,
                           headroom=1.5, fps=20.0)
    scene = tmp_path / "scene.yaml"
    scene.write_text("solids:\n  - {name: crate, shape: box, size: [0.02, 0.02, 0.02], "
                     "center: [0.03, 0.03, 0.08], density: 500}\n")
    out = tmp_path / "SIM.h5"
    r = invoke("simulate", vol, "-o", out, "--frames", 2, "--no-correction", "--scene", scene)
    assert r.exit_code == 0, r.output
    with h5py.File(out) as f:
        g = f["solids/crate"]
        assert g["position"].shape == (3, 3) and g["orientation"].shape == (3, 4)
        assert g["position"][2, 2] < g["position"][0, 2]          # falling
        assert g.attrs["shape"] == "box" and np.allclose(g.attrs["size"], 0.02)
        assert np.isclose(g.attrs["mass"], 500 * 0.02 ** 3)
        assert g["body_particles"].shape == (8, 3)
    info = invoke("info", out)
    assert "crate" in info.output and "shape=box" in info.output
