"""Solids start cleanly in any scene (issue 12): placement before the first step.

The pure functions of vidfluid_cli/rigid/placement.py, then ``vidfluid simulate`` at the defaults
on hand-written tanks: a half-immersed cube, a ball sticking out of the box's top, a ball across
the water's surface, refused scenes, and a sample of the random-scene generator.
"""
from __future__ import annotations

import h5py
import numpy as np
import pytest
import yaml

from tests.conftest import assert_one_line_error
from vidfluid_cli.config_scene import parse_scene
from vidfluid_cli.rigid.body import make_body
from vidfluid_cli.rigid.placement import (PlacementError, check_pairs, check_walls,
                                          displaced_fluid, fastest_speed, grown_top,
                                          place_solids)
from vidfluid_cli.scenarios.tank import random_scene
from vidfluid_cli.scenarios.volumes import lattice_block, write_volume

SP = 0.01  # 2R, m
FPS = 25.0


def _bodies(solids):
    specs = parse_scene({"solids": solids})
    return specs, [make_body(s, SP)[0] for s in specs]


def _tank(path, width=0.14, depth=0.07, height=0.12):
    lo, hi = np.zeros(3), np.array([width, width, height])
    pos = lattice_block(lo, [width, width, depth], SP)
    write_volume(path, pos, np.zeros_like(pos), particle_radius=SP / 2, domain_min=lo,
                 domain_max=hi, fps=FPS, bed_depth_m=depth)
    return path


def _scene(path, *solids):
    path.write_text(yaml.safe_dump({"solids": list(solids)}))
    return path


def _simulate(invoke, tmp_path, volume, scene, frames=5):
    out = tmp_path / "SIM.h5"
    r = invoke("simulate", volume, "-o", out, "--scene", scene, "--frames", frames)
    return r, out


# ------------------------------------------------------------------------------ pure functions
def test_displaced_fluid_is_the_lattice_under_the_cube():
    pos = lattice_block([0, 0, 0], [0.2, 0.2, 0.1], SP)
    # cube on the fluid lattice, bottom at z = 0.07: 3 of its 6 layers are under water
    specs, bodies = _bodies([dict(name="c", shape="box", size=[0.06] * 3,
                                  center=[0.1, 0.1, 0.1], density=500)])
    keep, removed = displaced_fluid(pos, bodies, particle_radius=SP / 2, specs=specs)
    assert removed.tolist() == [6 * 6 * 3]
    assert (~keep).sum() == removed[0]
    inside = np.all(np.abs(pos - [0.1, 0.1, 0.1]) < 0.03, axis=1)
    assert np.array_equal(~keep, inside)


def test_fluid_inside_a_shape_is_displaced_even_far_from_its_particles():
    # a sphere of r = 1.4 cm at 2R = 1 cm holds its centre and the 6 axis neighbours; a fluid
    # particle 1.39 cm out on the diagonal is 1.15 cm from all of them but inside the ball
    specs, bodies = _bodies([dict(name="b", shape="sphere", radius=0.014,
                                  center=[0.0, 0.0, 0.0], density=500)])
    assert len(bodies[0].offsets) == 7
    pos = np.array([np.full(3, 0.0139 / np.sqrt(3)), np.full(3, 0.0141 / np.sqrt(3))])
    keep, _ = displaced_fluid(pos, bodies, particle_radius=SP / 2)
    assert keep.tolist() == [True, True]
    keep, removed = displaced_fluid(pos, bodies, particle_radius=SP / 2, specs=specs)
    assert keep.tolist() == [False, True] and removed.tolist() == [1]


def test_overlapping_solids_refused_touching_allowed():
    a = dict(name="a", shape="box", size=[0.04] * 3, center=[0.1, 0.1, 0.1], density=500)
    touching = dict(name="b", shape="box", size=[0.04] * 3, center=[0.14, 0.1, 0.1],
                    density=500)
    specs, bodies = _bodies([a, touching])
    check_pairs(specs, bodies, particle_radius=SP / 2)
    into = dict(touching, center=[0.125, 0.1, 0.1])
    specs, bodies = _bodies([a, into])
    with pytest.raises(PlacementError, match=r"solids\[0\] \(a\) and solids\[1\] \(b\) overlap"):
        check_pairs(specs, bodies, particle_radius=SP / 2)


def test_walls_footprint_and_grown_top():
    lo, hi = np.zeros(3), np.array([0.2, 0.2, 0.15])
    kw = dict(particle_radius=SP / 2, domain_min=lo, domain_max=hi)
    on_bed = dict(name="s", shape="sphere", radius=0.03, center=[0.1, 0.1, 0.03], density=900)
    check_walls(*_bodies([on_bed]), **kw)
    with pytest.raises(PlacementError, match=r"\(s\) overlaps the bed"):
        check_walls(*_bodies([dict(on_bed, center=[0.1, 0.1, 0.02])]), **kw)
    with pytest.raises(PlacementError, match=r"\(s\) overlaps the x_max wall"):
        check_walls(*_bodies([dict(on_bed, center=[0.19, 0.1, 0.05])]), **kw)
    with pytest.raises(PlacementError, match=r"\(s\).center .* outside the video's footprint"):
        check_walls(*_bodies([dict(on_bed, center=[0.1, 0.3, 0.05])]), **kw)
    # sticking out of the top is no error: the box grows by the top + rise + margin
    up = dict(on_bed, center=[0.1, 0.1, 0.14], velocity=[0, 0, 2.0])
    specs, bodies = _bodies([up])
    check_walls(specs, bodies, **kw)
    top = grown_top(specs, bodies, particle_radius=SP / 2, smoothing_length=2 * SP,
                    domain_max=hi)
    assert top == pytest.approx(0.17 + 2.0 ** 2 / (2 * 9.81) + 2 * SP + 2 * SP)
    # a body 0.14 m above the bed, 0.09 m above the water (surface 0.05 m), at 2 m/s: the fall
    # to the surface, then under water only buoyancy-reduced gravity (none for a floating body)
    for density, g_water in ((500.0, 0.0), (2500.0, 9.81 * (1 - 1000 / 2500))):
        assert fastest_speed(bodies, [density], bed_z=0.0, surface_z=0.05,
                             particle_radius=SP / 2) == pytest.approx(
            np.sqrt(4 + 2 * 9.81 * 0.09 + 2 * g_water * 0.05))


def test_place_solids_keeps_the_box_when_solids_fit():
    pos = lattice_block([0, 0, 0], [0.2, 0.2, 0.05], SP)
    specs, bodies = _bodies([dict(name="s", shape="sphere", radius=0.02,
                                  center=[0.1, 0.1, 0.06], density=500)])
    p = place_solids(specs, bodies, pos, particle_radius=SP / 2, smoothing_length=2 * SP,
                     domain_min=[0, 0, 0], domain_max=[0.2, 0.2, 0.3])
    assert p.domain_max[2] == 0.3
    assert p.removed_count[0] == (~p.keep).sum() > 0
    assert p.removed_volume[0] == pytest.approx(p.removed_count[0] * SP ** 3)


# ------------------------------------------------------------------------------ the CLI
def test_half_immersed_light_cube_runs_and_records_the_removed_fluid(tmp_path, invoke):
    """Issue 12: a 6 cm cube of density 500 with 40 % of its height in still water."""
    volume = _tank(tmp_path / "VOLUME.h5")
    depth, side = 0.07, 0.06
    bottom = depth - 0.4 * side
    scene = _scene(tmp_path / "scene.yaml",
                   dict(name="cube", shape="box", size=[side] * 3,
                        center=[0.07, 0.07, bottom + side / 2], density=500))
    r, out = _simulate(invoke, tmp_path, volume, scene, frames=5)   # 0.2 s
    assert r.exit_code == 0, r.output
    with h5py.File(out, "r") as f:
        assert int(f.attrs["frames_done"]) == 6
        g = f["solids/cube"]
        count = int(g.attrs["fluid_removed_count"])
        vol = float(g.attrs["fluid_removed_volume_m3"])
        z = g["position"][:, 2]
        n0 = int(f["frame_offsets"][1])
    submerged = side * side * 0.4 * side
    assert vol == pytest.approx(count * SP ** 3)
    # within one particle layer over the immersed faces (bottom + four sides)
    layer = SP * (side * side + 4 * side * 0.4 * side)
    assert abs(vol - submerged) <= layer, (vol, submerged, layer)
    assert n0 == round(0.14 / SP) ** 2 * round(depth / SP) - count
    assert np.all(np.isfinite(z)) and np.ptp(z) < 0.03   # floats, no fling


def test_ball_sticking_out_of_the_box_top_runs(tmp_path, invoke):
    """Issue 12: a ball above the water straddling domain_max z blew up at t = 1 ms (the
    top-wall contact shoved it down into the water in one sub-step); the box now grows."""
    volume = _tank(tmp_path / "VOLUME.h5", height=0.12)
    # bottom 0.095 m, 2.5 cm above the water; top 0.175 m, 5.5 cm above the box
    scene = _scene(tmp_path / "scene.yaml",
                   dict(name="ball", shape="sphere", radius=0.04, center=[0.07, 0.07, 0.135],
                        density=700))
    r, out = _simulate(invoke, tmp_path, volume, scene, frames=5)
    assert r.exit_code == 0, r.output
    with h5py.File(out, "r") as f:
        top = float(f.attrs["domain_max"][2])
        z = f["solids/ball/position"][:, 2]
        p = f["position"][()]
    assert top >= 0.135 + 0.04 + 2 * SP
    assert np.all(z + 0.04 <= top + 1e-9)
    assert z[-1] < z[0]   # falls toward the water instead of being shoved into it
    assert p[:, 2].max() <= top


def test_ball_across_the_water_surface_runs(tmp_path, invoke):
    volume = _tank(tmp_path / "VOLUME.h5")
    scene = _scene(tmp_path / "scene.yaml",
                   dict(name="ball", shape="sphere", radius=0.025, center=[0.07, 0.07, 0.07],
                        density=1500, velocity=[0.5, 0, -1.0]))
    r, out = _simulate(invoke, tmp_path, volume, scene, frames=5)
    assert r.exit_code == 0, r.output
    with h5py.File(out, "r") as f:
        assert int(f["solids/ball"].attrs["fluid_removed_count"]) > 0
        assert f.attrs["complete"]


def test_overlapping_solids_exit_2_naming_both(tmp_path, invoke):
    volume = _tank(tmp_path / "VOLUME.h5")
    scene = _scene(tmp_path / "scene.yaml",
                   dict(name="crate", shape="box", size=[0.04] * 3, center=[0.05, 0.07, 0.08],
                        density=500),
                   dict(name="rock", shape="sphere", radius=0.02, center=[0.07, 0.07, 0.08],
                        density=2500))
    r, out = _simulate(invoke, tmp_path, volume, scene)
    assert_one_line_error(r, "scene.yaml", "(crate)", "(rock)", "overlap")
    assert not out.exists()


def test_solid_off_the_footprint_exit_2_naming_it(tmp_path, invoke):
    volume = _tank(tmp_path / "VOLUME.h5")
    scene = _scene(tmp_path / "scene.yaml",
                   dict(name="crate", shape="box", size=[0.04] * 3, center=[0.07, 0.07, 0.08],
                        density=500),
                   dict(name="stray", shape="sphere", radius=0.02, center=[0.3, 0.07, 0.08],
                        density=500))
    r, out = _simulate(invoke, tmp_path, volume, scene)
    assert_one_line_error(r, "scene.yaml", "solids[1] (stray)", "outside the video's footprint")
    assert not out.exists()


def test_random_scenes_run_or_are_refused(tmp_path, invoke):
    """The issue's generator, a small sample: each scene runs or is refused in one line."""
    volume = tmp_path / "VOLUME.h5"
    lo, hi = np.zeros(3), np.array([0.16, 0.16, 0.1])
    pos = lattice_block(lo, [0.16, 0.16, 0.03], SP)
    write_volume(volume, pos, np.zeros_like(pos), particle_radius=SP / 2, domain_min=lo,
                 domain_max=hi, fps=20.0, bed_depth_m=0.03)
    rng = np.random.default_rng(3)
    outcomes = []
    for i in range(6):
        scene = _scene(tmp_path / f"scene{i}.yaml",
                       *random_scene(rng, domain_min=lo, domain_max=hi,
                                     particle_radius=SP / 2)["solids"])
        r, out = _simulate(invoke, tmp_path, volume, scene, frames=5)   # 0.25 s
        if r.exit_code == 0:
            outcomes.append("ran")
            out.unlink()
        else:
            assert_one_line_error(r, f"scene{i}.yaml: solids[")
            outcomes.append("refused")
    assert outcomes.count("ran") >= 2, outcomes
