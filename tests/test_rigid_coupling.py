"""Rigid bodies coupled to the SPH fluid, driven the way a user drives them.

Every physical scene is a still tank written as a VOLUME.h5 (``scenarios.volumes.write_volume``)
plus a scene YAML, run through the simulate stage at the shipped defaults
(:func:`vidfluid_cli.scenarios.tank.simulate_tank`: ``stages.simulate.run`` with
``--no-correction``) and read back from SIM.h5; the stage's placement removes the water the
solids displace and grows the box to hold them. The one exception is momentum conservation with
gravity off, which a scene cannot ask for (gravity is not a ``simulate`` or scene setting): it
steps the stage's own pieces in-process (``tank_with_solid``: ``solver_params`` of the default
``simulate`` section, ``rigid.load_scene``'s hook, ``place_solids``) with gravity zeroed.
Spacing 1 cm, 1-3k fluid particles; docs/rigid.md "Acceptance" has the full set as a benchmark.
"""
from __future__ import annotations

import numpy as np
import pytest

from vidfluid_cli.config_scene import load_scene_file, parse_scene, scene_solids
from vidfluid_cli.rigid import load_scene as hook_of_solids
from vidfluid_cli.scenarios.tank import simulate_tank, tank_with_solid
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
    tank_with_solid(solid, width=0.4, height=0.4,
                    gravity=(0, 0, 0),
                    fluid_box=([0.15, 0.15, 0.15], [0.25, 0.25, 0.25]), duration=0.1,
                    sample_every=0.01, on_sample=record)
    p0 = samples[0][0]
    body = np.array([s[1][0] for s in samples])
    assert body[-1] < 0.7 * body[0]           # a real collision: the body gave momentum away
    for total, _ in samples:
        assert np.linalg.norm(total - p0) <= 0.01 * np.linalg.norm(p0)


#: The Archimedes tank: a flat 12 x 12 x 8 cm box (it floats upright at any density) in a
#: 20 x 20 cm tank, 10 cm of water, placed half-immersed (the stage removes the water it
#: displaces); benchmarks/bench_rigid_acceptance.py runs it for 300, 500, 700 and 900 kg/m^3
ARCHIMEDES = dict(size=[0.12, 0.12, 0.08], width=0.20, depth=0.10)


def archimedes_scene(density: float) -> dict:
    """The half-immersed box of the Archimedes acceptance (contract "Scene" entry)."""
    w, d = ARCHIMEDES["width"], ARCHIMEDES["depth"]
    return dict(name="box", shape="box", size=ARCHIMEDES["size"], density=float(density),
                center=[w / 2, w / 2, d])


@pytest.mark.slow
@pytest.mark.parametrize("density, duration", [(500, 0.6), (900, 0.8)])
def test_archimedes_box_placed_half_immersed_settles_at_its_draft(tmp_path, density, duration):
    """Density 500 and 900 placed half-immersed: upright, the immersed fraction of its volume
    over the last 0.3 s within 0.05 of rho / rho0 below the far field's mass line (bed + the
    particles' volume per floor area away from the box, ``mass_level``: where the far field's
    pressure extrapolates to 0, the line buoyancy refers to), settled, at rest.

    Measured at the defaults: 500 0.516 (0.3-0.6 s), 900 0.895 (0.5-0.8 s; 0.923 at 1.5 s).
    The top fluid particles + R sit 3-5 mm lower (the free surface's top layer sags), so that
    line reads 0.484 and 0.856 here (docs/rigid.md "Acceptance"). With the paper's forcing
    rule (``forcing_gap: null``) the 900 box crept down for 1.5 s and read 0.80 on the top line
    over 0.5-0.8 s.
    """
    w, d = ARCHIMEDES["width"], ARCHIMEDES["depth"]
    run = simulate_tank(tmp_path, archimedes_scene(density), width=w, depth=d, height=d + 0.1,
                        duration=duration, fps=50)
    late = np.flatnonzero(run.time >= duration - 0.3 - 1e-9)
    mass = np.array([run.fraction_below(k, "box", run.mass_line(k, "box")) for k in late])
    top = np.array([run.fraction(k, "box") for k in late])
    assert abs(mass.mean() - density / 1000) < 0.05, mass
    assert top.mean() < mass.mean()                   # the top line sags below the mass line
    assert np.ptp(top) < 0.03                         # settled, not still moving through it
    assert abs(run.solids["box"]["velocity"][-1, 2]) < 0.05
    assert max(run.tilt(k, "box") for k in range(len(run.time))) < 5.0   # floats upright


@pytest.mark.slow
def test_light_sphere_dropped_from_above_plunges_rises_back_and_floats(tmp_path):
    """Density 400, r = 3 cm, its bottom 0.3 m above 8 cm of water: the stage grows the box to
    hold it, it falls freely, lands fast, plunges with its centre more than 0.4 r under the water
    line, rises back by more than 0.4 r, and floats with its centre within r of the water line,
    at rest.

    Measured (spacing 1 cm, 2048 fluid particles, the defaults: the artificial viscosity
    referred to the fluid's own sound speed, speculative direct forcing with forcing_gap 1.75):
    impact at 2.35 m/s, lowest centre 0.065 m against a water line of 0.080 m (0.50 r under),
    floating at 0.079 m. Before, alpha referred to the c = 25 m/s the drop raises and the
    paper's forcing rule: stopped within 1 cm, lowest centre 3 mm (0.1 r) above the water line (this
    test's xfail); the viscosity fix alone: 0.31 r under (docs/rigid.md "Acceptance").
    """
    r, w, d = 0.03, 0.16, 0.08
    solid = dict(name="ball", shape="sphere", radius=r, density=400,
                 center=[w / 2, w / 2, d + 0.3 + r])
    run = simulate_tank(tmp_path, solid, width=w, depth=d, height=d + 0.05, duration=0.8, fps=50)
    assert run.domain_max[2] > d + 0.3 + 2 * r          # placement grew the box to hold it
    z = run.solids["ball"]["position"][:, 2]
    vz = run.solids["ball"]["velocity"][:, 2]
    # free fall until it reaches the water: -g t within 2 % at the last frame before impact
    k = int(np.argmax(z < d + r + 0.02)) - 1
    assert k > 5 and abs(vz[k] - (-9.81 * run.time[k])) < 0.02 * 9.81 * run.time[k]
    assert vz.min() < -2.0                              # landed fast
    level = run.surface(len(z) - 1, "ball")
    low = k + 1 + int(np.argmin(z[k + 1:]))
    assert z[low] < level - 0.4 * r, (z[low], level)    # plunged under the water line
    assert z[low:].max() > z[low] + 0.4 * r             # and rose back
    assert level - r < z[-1] < level + r                # floating, partly emerged
    assert abs(vz[-1]) < 0.05 and np.ptp(z[run.time >= 0.6]) < 0.005


@pytest.mark.slow
def test_dense_sphere_sinks_and_rests_on_the_bed(tmp_path):
    """Density 2500, r = 3 cm, placed half-immersed in 8 cm of water: it sinks and rests on the
    bed (its lowest particles one radius R above it, as the wall contact puts them) and stays.

    Measured: sinks at 0.2 m/s, rests at z = 0.025 m from 0.6 s (the sphere's lowest lattice
    particle sits 2 cm under its centre).
    """
    r, w, d = 0.03, 0.12, 0.08
    solid = dict(name="ball", shape="sphere", radius=r, density=2500, center=[w / 2, w / 2, d])
    run = simulate_tank(tmp_path, solid, width=w, depth=d, height=d + 0.05, duration=0.8, fps=50)
    g = run.solids["ball"]
    lowest = float(g["body_particles"][:, 2].min())     # body frame, m
    z = g["position"][:, 2]
    assert z[-1] < z[0] - 0.04                          # it sank
    rest = 0.005 - lowest                                # R above the bed
    assert abs(z[-1] - rest) < 0.005, (z[-1], rest)     # on the bed
    assert np.linalg.norm(g["velocity"][-1]) < 0.02
    assert np.ptp(z[run.time >= 0.6]) < 0.002           # and stays there
    assert all(np.all(np.isfinite(p)) for p in run.fluid)


@pytest.mark.slow
def test_two_bodies_collide_and_separate(tmp_path):
    """A sphere at 1.5 m/s hits a resting one off-centre (impact parameter r) just above the
    water: momentum passes along the line of centres, they never interpenetrate, and they move
    apart again (restitution 0: the tangential motion separates them).

    Measured: closest centres 0.0584 m (2 r = 0.06; the surface particles sit inside the shape),
    the struck sphere leaves at 0.61 m/s along x, centres 0.072 m apart 0.1 s later.
    """
    r, d = 0.03, 0.04
    z = d + r + 0.02
    solids = [dict(name="a", shape="sphere", radius=r, density=500, center=[0.05, 0.08, z],
                   velocity=[1.5, 0, 0]),
              dict(name="b", shape="sphere", radius=r, density=500, center=[0.12, 0.11, z])]
    run = simulate_tank(tmp_path, solids, width=(0.30, 0.16), depth=d, height=0.12,
                        duration=0.12, fps=100)
    pa, pb = run.solids["a"]["position"], run.solids["b"]["position"]
    va, vb = run.solids["a"]["velocity"], run.solids["b"]["velocity"]
    dist = np.linalg.norm(pa - pb, axis=1)
    k = int(np.argmin(dist))
    assert 2 * r - 0.01 < dist[k] < 2 * r + 0.005       # they touched, no interpenetration
    assert vb[k + 1, 0] > 0.3 and va[k + 1, 0] < 1.2     # the collision passed momentum on
    # momentum along x through the collision (before the water), both masses equal
    assert abs((va[k + 1, 0] + vb[k + 1, 0]) - 1.5) < 0.05
    assert dist[-1] > dist[k] + 0.01                    # and they separated

def test_solids_recorded_in_sim_h5_and_listed_by_info(tmp_path, invoke):
    from vidfluid_cli.store import simfile
    from vidfluid_cli.store.simfile import read_solids, read_solids_frame
    from vidfluid_cli.sph.state import FluidState

    scene = {"solids": [dict(name="crate", shape="box", size=[0.06, 0.04, 0.04],
                             center=[0.1, 0.1, 0.2], density=500),
                        dict(name="ball", shape="sphere", radius=0.02, center=[0.2, 0.1, 0.2],
                             density=300, velocity=[0.5, 0, 0])]}
    hook = load_scene(scene, particle_radius=0.005, smoothing_length=0.02,
                      domain_min=np.zeros(3), domain_max=np.full(3, 0.3), kernel="cubic")
    fluid = FluidState(np.zeros((0, 3)), np.zeros((0, 3)), 1.0)
    path = tmp_path / "SIM.h5"
    states = []
    for k in range(3):
        states.append(hook.state())
        for _ in range(10):
            hook.apply(fluid, np.zeros((len(hook.boundary_particles()[0]), 3)), 0.01)
    # the writer the stage assembles SIM.h5 with (store.simfile, through store.simpartial)
    root = dict(params={}, inputs={}, fps=10.0, meters_per_pixel=0.01, rows=30, cols=30)
    with simfile.create(path, root, {}) as w:
        empty = np.zeros((0, 3))
        simfile.write_frames(w, [dict(t=0.1 * k, position=empty, velocity=empty,
                                      origin=np.zeros(0, np.uint8), solids=st, correction={})
                                 for k, st in enumerate(states)])
        simfile.end_frame(w, 3, 30, 0.01, 0.01)
        simfile.finish(w)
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


def test_fast_body_shrinks_the_step_and_a_too_large_fixed_step_stops_with_a_message(tmp_path):
    from vidfluid_cli.scenarios.volumes import lattice_block
    from vidfluid_cli.config import SimulateConfig
    from vidfluid_cli.errors import RunFailure
    from vidfluid_cli.sph.solver import WCSPHSolver
    from vidfluid_cli.sph.state import FluidState
    from vidfluid_cli.stages.simulate import solver_params

    s = 0.01
    params = solver_params(SimulateConfig(), spacing=s, sound_speed=10.0)
    lo, hi = np.zeros(3), np.array([0.1, 0.1, 0.2])
    pos = lattice_block([0, 0, 0], [0.1, 0.1, 0.04], s)

    def first_dt(speed):
        scene = {"solids": [dict(name="b", shape="sphere", radius=0.02, density=2000,
                                 center=[0.05, 0.05, 0.15], velocity=[0, 0, -speed])]}
        hook = load_scene(scene, particle_radius=s / 2, smoothing_length=params.h,
                          domain_min=lo, domain_max=hi, kernel=params.kernel)
        solver = WCSPHSolver(lo, hi, params)
        fluid = FluidState(pos, np.zeros_like(pos), solver.mass)
        return solver.step(fluid, 1.0, hook)[0]

    slow, fast = first_dt(0.0), first_dt(8.0)
    assert fast < 0.8 * slow          # the body's speed enters the CFL condition
    # a heavy ball at 6 m/s into 4 cm of water with a fixed 2 ms step (a user's
    # ``adaptive_dt: false``): the stage stops with the solver's message instead of writing
    # garbage
    solid = dict(name="b", shape="sphere", radius=0.02, density=5000,
                 center=[0.05, 0.05, 0.07], velocity=[0, 0, -6.0])
    with pytest.raises(RunFailure, match="unstable") as e:
        simulate_tank(tmp_path, solid, width=0.1, depth=0.04, height=0.2, duration=0.1,
                      fps=20, simulate={"adaptive_dt": False, "dt_max": 2e-3})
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
