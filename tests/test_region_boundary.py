"""The active region's pieces: columns, margin, shell band, the shell's motion and its gaps, and
the shell as the boundary of a still region (no correction, so only the boundary holds it)."""
from __future__ import annotations

import h5py
import numpy as np
import pytest

from tests._region_scenes import DEPTH, FPS, R, column_tops, frames_of, wave_footage
from vidfluid_cli.config import SimulateConfig
from vidfluid_cli.region import (ColumnGrid, ShellHook, VideoShell, advance_interval,
                                 label_frame, mark, region_mask, shell_band)
from vidfluid_cli.region.columns import band_normals
from vidfluid_cli.region.shell import GAP_WEIGHT_MIN, fill_gaps
from vidfluid_cli.sph.constants import G
from vidfluid_cli.sph.solver import expected_speed
from vidfluid_cli.sph.solvers import make_solver
from vidfluid_cli.sph.state import FluidState
from vidfluid_cli.stages.simulate import dfsph_params, solver_params


def test_columns_are_centred_on_the_lattice():
    g = ColumnGrid.covering([-0.005, -0.005, 0], [0.4, 0.3, 0.1], 0.02, anchor=[0.01, 0.03])
    c = g.centres()
    # a lattice column at the anchor, and at every 2R from it, sits at a column centre
    assert np.any(np.all(np.isclose(c, [0.01, 0.03]), axis=-1))
    assert g.origin[0] <= -0.005 and g.origin[1] <= -0.005
    pts = np.array([[0.01, 0.03, 0.0], [0.05 - 1e-12, 0.07 + 1e-12, 0.0]])
    assert len(set(g.index(pts))) == 2
    assert g.index(np.zeros((0, 3))).shape == (0,)


@pytest.mark.parametrize("margin_cols", [0, 3, 7])
def test_region_is_a_disc_of_the_margin_and_the_shell_covers_the_support(margin_cols):
    g = ColumnGrid.covering([0, 0, 0], [1.0, 1.0, 0.1], 0.02)
    seeds = mark(g, np.array([[0.51, 0.51, 0.05]]))
    region = region_mask(g, seeds, margin=margin_cols * 0.02)
    c = g.centres()
    d = np.linalg.norm(c - c[seeds][0], axis=-1)
    np.testing.assert_array_equal(region, d <= margin_cols * 0.02 + 1e-12)
    h = 0.04
    band = shell_band(region, 0.02, h)
    assert not (band & region).any()
    # every point within h of a region column (Chebyshev, whole columns) is region or band
    grown = np.zeros_like(region)
    ix, iy = np.nonzero(region)
    for dx in range(-2, 3):
        for dy in range(-2, 3):
            grown[np.clip(ix + dx, 0, 49), np.clip(iy + dy, 0, 49)] = True
    np.testing.assert_array_equal(grown, region | band)
    n = band_normals(region)
    assert np.allclose(np.linalg.norm(n[band], axis=-1), 1.0)
    # outward: pointing away from the seed
    rel = c[band] - c[seeds][0]
    assert np.all((n[band][:, :2] * rel).sum(-1) > 0)


def test_shell_path_is_the_interpolated_video_velocity():
    x0 = np.array([[0.0, 0.0, 0.05]])
    v0 = np.array([[0.1, 0.0, 0.0]])
    v1 = np.array([[0.3, 0.0, -0.2]])
    tau = 0.04
    s = VideoShell(x0, v0, v1, psi=1e-6, duration=tau)
    steps = 400
    x = x0.copy()
    for _ in range(steps):  # midpoint integration of the velocity the shell reports
        v_a = s.velocity.copy()
        s.advance(tau / steps)
        x += 0.5 * (v_a + s.velocity) * tau / steps
    np.testing.assert_allclose(s.velocity, v1, atol=1e-12)
    np.testing.assert_allclose(s.position, x, atol=1e-9)
    np.testing.assert_allclose(s.position, x0 + tau * 0.5 * (v0 + v1), atol=1e-12)
    assert s.max_speed() == pytest.approx(np.linalg.norm(v1))


def test_shell_from_frames_takes_the_next_frames_nearest_velocity():
    x0 = np.array([[0.0, 0.0, 0.05], [1.0, 0.0, 0.05]])
    v0 = np.array([[0.5, 0.0, 0.0], [0.0, 0.0, 0.0]])
    nxt = np.array([[0.02, 0.0, 0.05], [5.0, 5.0, 5.0]])
    nv = np.array([[0.7, 0.1, 0.0], [9.0, 9.0, 9.0]])
    s = VideoShell.from_frames(x0, v0, nxt, nv, psi=1e-6, duration=0.04, search=0.03)
    np.testing.assert_allclose(s.v1[0], nv[0])
    np.testing.assert_allclose(s.v1[1], v0[1])  # no frame-(k+1) particle near: its own


def test_fill_gaps_leaves_no_gap_wider_than_a_spacing():
    sp = 0.02
    z = np.array([0.01, 0.03, 0.09, 0.01, 0.11])  # column 0: gap 0.06; column 1: gap 0.10
    x = np.array([0.0, 0.0, 0.0, 1.0, 1.0])
    p = np.column_stack([x, np.zeros(5), z])
    v = np.column_stack([np.zeros(5), np.zeros(5), z * 10])
    col = np.array([0, 0, 0, 1, 1])
    ep, ev, ew = fill_gaps(p, v, col, spacing=sp, bed_z=0.0)
    for c in (0, 1):
        zz = np.sort(np.r_[0.0, z[col == c], ep[np.isclose(ep[:, 0], float(c)), 2]])
        assert np.diff(zz).max() <= 1.25 * sp + 1e-12, zz
    np.testing.assert_allclose(ev[:, 2], ep[:, 2] * 10)  # velocity interpolated in height
    assert np.all(np.isclose(ep[:, 0], 0.0) | np.isclose(ep[:, 0], 1.0))
    # the gaps' missing volume, in lattice particles: column 0 (0.06 - 0.02) / 0.02 = 2 over
    # 2 particles, column 1 (0.10 - 0.02) / 0.02 = 4 over 4; bed gaps (0.02 below the first
    # particle) none; no particle below the floor
    x0 = np.isclose(ep[:, 0], 0.0)
    assert ew[x0].sum() == pytest.approx(2.0) and ew[~x0].sum() == pytest.approx(4.0)
    assert ew.min() >= GAP_WEIGHT_MIN
    _, _, w3 = fill_gaps(np.array([[0, 0, 0.01], [0, 0, 0.04]]), np.zeros((2, 3)),
                         np.zeros(2, int), spacing=sp, bed_z=0.0)
    assert w3 == pytest.approx([GAP_WEIGHT_MIN])  # a 1.5-spacing gap lacks 0.5, floored
    ep2, _, _ = fill_gaps(p[:2], v[:2], col[:2], spacing=sp, bed_z=0.0)
    assert len(ep2) == 0


class _Probe:
    """A fixed seed point for the region, far above the water (a harness stand-in for a solid:
    one boundary particle with a vanishing volume, so it acts on nothing)."""

    def __init__(self, point):
        self.p = np.asarray([point], float)

    def boundary_particles(self):
        return self.p, np.zeros_like(self.p), np.full(1, 1e-15)

    def apply(self, fluid, force, dt):
        pass

    def max_speed(self):
        return 0.0


def _run(footage, margin_r, frames):
    with h5py.File(footage) as f:
        lo, hi = f.attrs["domain_min"], f.attrs["domain_max"]
    pos, vel = frames_of(footage), frames_of(footage, "velocity")
    video = [dict(position=p.astype(float), velocity=v.astype(float)) for p, v in zip(pos, vel)]
    sc = SimulateConfig()
    c = 10 * expected_speed(video[0]["position"], video[0]["velocity"], 0.0)
    solver = make_solver(sc.solver, lo, hi, solver_params(sc, spacing=2 * R, sound_speed=c),
                         dfsph_params(sc))
    hook = _Probe([0.2, 0.2, DEPTH + 0.09])
    state = FluidState(video[0]["position"], video[0]["velocity"], solver.mass)
    label_frame(solver, state, hook, 1 / FPS, margin_r * R)
    n0 = int((state.origin != 1).sum())
    top, vmax = [], 0.0
    for k in range(frames):
        state, _, _, rs = advance_interval(solver, state, hook, video[k], video[k + 1],
                                           duration=1 / FPS, time=k / FPS, margin=margin_r * R,
                                           mass=solver.mass, correct=None)
        sph = state.origin != 1
        if k >= 10:  # after the lattice's start-up settling (0.4 s)
            vmax = max(vmax, float(np.linalg.norm(state.velocity[sph], axis=1).max()))
        lo_c = np.array([-R, 0.0])
        d = (column_tops(state.position, lo_c, (20, 20))
             - column_tops(video[k + 1]["position"], lo_c, (20, 20)))
        mask = column_tops(state.position[sph], lo_c, (20, 20))
        top.append(d[np.isfinite(mask)])
    return dict(n0=n0, n=int((state.origin != 1).sum()), vmax=vmax, shell=rs.shell,
                rms=float(np.sqrt(np.mean(np.concatenate(top) ** 2))))


def test_the_shell_holds_a_still_region_like_the_full_box(tmp_path):
    """Still footage, no correction, 1 s: the region's water is held by the shell alone. It
    keeps every particle (236 of 339 when the shell's columns keep the footage's 3 R gap
    under the surface particle, 334 with gap particles of the exact missing volume), stays
    about as calm after the lattice's start-up as the whole box simulated (top speed within
    1.5 x the box's; measured 0.050 against 0.039 m/s, 6.5 % and 5.1 % of sqrt(g d)), and its
    surface stays where the full box's does. In the product the correction runs after every
    interval and refills the region's columns from the footage, so the shell has to hold the
    water for one interval only."""
    footage = wave_footage(tmp_path / "still.h5", frames=26, amplitude_px=0.0)
    region = _run(footage, 12, 25)
    whole = _run(footage, 1e3, 25)  # margin beyond the box: every column is SPH, no shell
    assert region["shell"] > 0 and whole["shell"] == 0
    assert region["n"] == region["n0"] and region["n0"] < whole["n0"]
    assert region["vmax"] <= 1.5 * whole["vmax"] <= 0.1 * np.sqrt(G * DEPTH), (region, whole)
    assert region["rms"] <= whole["rms"] + 0.25 * R, (region, whole)


@pytest.mark.parametrize("solver_name", ["wcsph", "dfsph"])
def test_walls_restricted_to_the_region_are_bit_identical(solver_name):
    """``restrict_walls``: the sub-steps merge only the box's wall particles near the region's
    columns (O(region), not O(walls)); a patch of water in a corner of a wide box, one
    sub-interval with and one without, gives the same bits, also when a particle is thrown
    out of the kept columns mid-way (those sub-steps fall back to every wall)."""
    spacing = 2 * R
    sc = SimulateConfig(solver=solver_name)
    params = solver_params(sc, spacing=spacing, sound_speed=10.0)
    lo, hi = np.zeros(3), np.array([0.6, 0.5, 0.1])
    g = np.arange(0.5, 6) * spacing
    water = np.stack(np.meshgrid(g, g, np.arange(0.5, 3) * spacing, indexing="ij"),
                     -1).reshape(-1, 3)
    runs = []
    for restricted in (False, True):
        for thrown in (False, True):
            solver = make_solver(solver_name, lo, hi, params, dfsph_params(sc))
            vel = np.zeros_like(water)
            if thrown:  # one particle leaves the kept columns within the interval
                vel[-1] = [6.0, 0.0, 1.0]
            state = FluidState(water, vel, solver.mass)
            every = []  # per sub-step: whether it merged every wall
            if restricted:
                kept = solver.restrict_walls(water)
                assert 0 < kept < 0.25 * len(solver.static_pos)
                walls = solver._walls
                solver._walls = lambda cs: every.append((w := walls(cs))[0] is
                                                        solver.static_pos) or w
            solver.advance(state, 0.02, None)
            solver.restrict_walls(None)
            if restricted:  # the kept walls served, and all of them once the particle left
                assert not every[0] and any(every) == thrown, every
            runs.append((thrown, state))
    for thrown in (False, True):
        a, b = [s for t, s in runs if t == thrown]
        for name in ("position", "velocity", "density", "pressure"):
            np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
