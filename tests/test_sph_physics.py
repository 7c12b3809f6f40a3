"""SPH physics: dam break against Martin & Moyce (1952), a hydrostatic tank at rest, momentum
conservation, wall safety. All at the solver's defaults (those of the simulate stage)."""
from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from vidfluid_cli.scenarios.volumes import lattice_block
from vidfluid_cli.config import SimulateConfig
from vidfluid_cli.sph.constants import G
from vidfluid_cli.sph.solver import BlowUp, WCSPHSolver, expected_speed
from vidfluid_cli.sph.state import FluidState
from vidfluid_cli.sph.viscosity import VISCOSITY_MODELS
from vidfluid_cli.sph.solvers import make_solver
from vidfluid_cli.stages.simulate import dfsph_params, solver_params

DATA = Path(__file__).parent / "data"


class MovingSolidHook:
    """A step hook whose boundary particles ``solid`` (K, 3) m stand still but report a
    velocity of 0.1 m/s on every axis, with volume ``dx``^3 each; records the boundary force
    (K, 3) N the solver hands it in ``force``."""

    def __init__(self, solid: np.ndarray, dx: float) -> None:
        self.solid, self.dx = solid, dx

    def boundary_particles(self):
        s = self.solid
        return s, np.full_like(s, 0.1), np.full(len(s), self.dx ** 3)

    def apply(self, fluid, force, dt):
        self.force = force

    def max_speed(self):
        return 0.1

    def state(self):
        return {}

    def restore(self, s):
        pass


def martin_moyce_n2_2() -> np.ndarray:
    """(T, Z) of the n^2 = 2 surge front, Martin & Moyce 1952 (as shipped by lethe)."""
    return np.loadtxt(DATA / "martin_moyce_1952_n2_2_front_lethe.csv", delimiter=",",
                      skiprows=2)


def run_dam_break(*, a=0.05715, resolution=20, depth_layers=4, t_end_T=3.1, step_T=0.1,
                  alpha=None, kernel=None, smoothing=2.0, adaptive=True, dt_max=None,
                  stop_on_blowup=False, solver=None, sc=None, **over):
    """Front Z(T) of an n^2 = 2 dam break in a frictionless slab; returns (T, Z, substeps).

    The stage's scheme; ``over`` replaces further :class:`SolverParams` fields (``cfl``).
    ``dt_max`` None keeps the stage's. With ``stop_on_blowup`` a :class:`BlowUp` ends the run
    and the arrays end at the last frame before it (``T[-1] < t_end_T``). ``solver`` names
    ``simulate.solver`` (None: the shipped one), built as the stage builds it. ``sc`` a
    :class:`SimulateConfig` to build from (None: the defaults); ``kernel`` and ``alpha`` None
    take its ``kernel`` and ``artificial_viscosity``.
    """
    dx = a / resolution
    pos = lattice_block([0, 0, 0], [a, depth_layers * dx, 2 * a], dx)
    c = 10 * expected_speed(pos, np.zeros_like(pos), 0.0)
    sc = SimulateConfig() if sc is None else sc
    alpha = sc.artificial_viscosity if alpha is None else alpha
    kernel = sc.kernel if kernel is None else kernel
    # the stage's scheme; water's viscosity 1e-3 Pa s instead of the shipped 0.01 (the
    # experiment's fluid), and the kernel/step arguments the callers vary
    params = stage_params(pos, dx, smoothing=smoothing, kernel=kernel, sound_speed=c,
                          viscosity=1e-3, artificial_viscosity=alpha, adaptive=adaptive,
                          dt_max=sc.dt_max if dt_max is None else dt_max, sc=sc, **over)
    solver = stage_solver(solver, [0, 0, 0], [6 * a, depth_layers * dx, 2.5 * a], params,
                          sc=sc)
    state = FluidState(pos, np.zeros_like(pos), solver.mass)
    tscale = np.sqrt(2 * G / a)
    T, Z, substeps = [0.0], [1.0], 0
    while T[-1] < t_end_T:
        try:
            substeps += solver.advance(state, step_T / tscale).substeps
        except BlowUp:
            if not stop_on_blowup:
                raise
            break
        T.append(T[-1] + step_T)
        Z.append((state.position[:, 0].max() + dx / 2) / a)
    return np.array(T), np.array(Z), substeps


def front_error(T, Z, ref, lo=0.8, hi=3.0):
    """Mean relative error of Z(T) against the reference over lo <= T <= hi."""
    m = (ref[:, 0] >= lo) & (ref[:, 0] <= hi)
    zi = np.interp(ref[m, 0], T, Z)
    return float(np.mean(np.abs(zi - ref[m, 1]) / ref[m, 1]))


@pytest.mark.slow
def test_dam_break_front_matches_martin_moyce():
    T, Z, _ = run_dam_break()
    err = front_error(T, Z, martin_moyce_n2_2())
    assert err < 0.10, f"mean relative front error {err:.3f}"
    assert np.all(np.diff(Z) >= -1e-9)  # the front never retreats before the far wall


def stage_params(pos, spacing, sc=None, **over):
    """SolverParams as the simulate stage builds them (``solver_params`` of ``sc``, None:
    SimulateConfig's defaults), with the fields ``over`` a test deliberately changes."""
    sc = SimulateConfig() if sc is None else sc
    c = sc.sound_speed or 10.0 * expected_speed(pos, np.zeros_like(pos), 0.0)
    return dataclasses.replace(solver_params(sc, spacing=spacing, sound_speed=c), **over)


def stage_solver(name, lo, hi, params, sc=None):
    """The solver ``simulate.solver`` = ``name`` (None: ``sc``'s) as the stage builds it
    (``make_solver`` with ``dfsph_params`` of ``sc``, None: SimulateConfig's defaults)."""
    sc = SimulateConfig() if sc is None else sc
    if name is not None:
        sc = dataclasses.replace(sc, solver=name)
    return make_solver(sc.solver, lo, hi, params, dfsph_params(sc))


def measure_tank(*, depth=0.1, width=0.08, spacing=0.01, settle=1.0, window=1.0,
                 solver=None, sc=None, **over):
    """Still water ``depth`` m deep on a ``width`` x ``width`` floor (m), lattice start at
    ``spacing`` m, the stage's scheme with the fields ``over`` changed; ``settle`` s of
    settling, then a ``window`` s window sampled every 20 ms. ``solver`` and ``sc`` as
    :func:`run_dam_break`'s.

    Returns a dict: ``drift_settled``, ``drift_start`` (relative change of the mean particle
    height), ``vmax`` (m/s, top speed in the window), ``vlimit`` = 0.05 sqrt(g H), ``ratio``
    (pressure / rho g d of the deep two-layer slabs, see the test), ``substeps``.
    """
    pos = lattice_block([0, 0, 0], [width, width, depth], spacing)
    params = stage_params(pos, spacing, sc=sc, **over)
    solver = stage_solver(solver, [0, 0, 0], [width, width, 1.3 * depth], params, sc=sc)
    state = FluidState(pos, np.zeros_like(pos), solver.mass)
    z_start = pos[:, 2].mean()
    h = solver.h
    substeps = solver.advance(state, settle).substeps
    z_settled = state.position[:, 2].mean()
    nslab = int(depth // h) + 1
    psum = np.zeros(nslab)
    zsum = np.zeros(nslab)
    count = np.zeros(nslab)
    zmeans, vmax = [], 0.0
    for _ in range(int(round(window / 0.02))):
        substeps += solver.advance(state, 0.02).substeps
        p = state.position
        zmeans.append(p[:, 2].mean())
        vmax = max(vmax, float(np.sqrt((state.velocity ** 2).sum(axis=1)).max()))
        inner = np.all((p[:, :2] > h) & (p[:, :2] < width - h), axis=1)
        k = np.minimum((p[inner, 2] // h).astype(int), nslab - 1)
        psum += np.bincount(k, state.pressure[inner], nslab)
        zsum += np.bincount(k, p[inner, 2], nslab)
        count += np.bincount(k, minlength=nslab)
    height = 2.0 * np.mean(zmeans)
    zc = zsum / np.maximum(count, 1)
    deep = (count > 0) & (height - zc > 2 * h)
    ratio = psum[deep] / count[deep] / (params.rho0 * G * (height - zc[deep]))
    return dict(drift_settled=float(zmeans[-1] / z_settled - 1),
                drift_start=float(zmeans[-1] / z_start - 1), vmax=vmax,
                vlimit=float(0.05 * np.sqrt(G * height)), ratio=ratio, substeps=substeps)


def test_hydrostatic_tank_at_rest():
    """Still water 0.1 m deep (8 x 8 x 10 particles) at the stage's defaults, from the lattice
    start (no damping phase): after 1 s of settling, over the next second (sampled every 20 ms)
    the mean height drifts < 2 % (from the settled state and from the start), the top speed stays
    < 0.05 sqrt(g H), and the pressure at depth is within 5 % of rho g d.

    Pressure: the time mean over the window of the particles' pressure in horizontal slabs one
    kernel support h (two layers) thick, away from the side walls (columns more than h from
    them), for the slabs deeper than 2 h under the surface; d is measured from the surface
    H = 2 x the particles' mean height (a uniform column). Per layer the pressure alternates by
    up to +-10 % (a static odd-even mode of the layered lattice), which the two-layer slab
    averages out, as any kernel-scale measurement does.
    """
    r = measure_tank()
    assert abs(r["drift_settled"]) < 0.02
    assert abs(r["drift_start"]) < 0.02
    assert r["vmax"] < r["vlimit"], r["vmax"]
    assert len(r["ratio"]) >= 2
    assert np.all(np.abs(r["ratio"] - 1) < 0.05), r["ratio"]


@pytest.mark.parametrize("model", sorted(VISCOSITY_MODELS))
def test_momentum_conserved_without_gravity(model):
    """A closed system (no gravity, no wall contact): total momentum stays at round-off, with
    every viscosity model (the stage's scheme otherwise; strong viscosity so it acts)."""
    rng = np.random.default_rng(3)
    dx = 0.01
    pos = lattice_block([0.3, 0.3, 0.3], [0.5, 0.5, 0.5], dx) * 0.95 + 0.02
    pos += rng.normal(0, 0.05 * dx, pos.shape)
    vel = rng.normal(0, 0.05, pos.shape)
    params = stage_params(pos, dx, sound_speed=5.0, viscosity=0.5, viscosity_model=model,
                          gravity=(0, 0, 0))
    solver = WCSPHSolver([0, 0, 0], [1, 1, 1], params)
    state = FluidState(pos, vel, solver.mass)
    p0 = state.momentum()
    scale = np.abs(state.mass[:, None] * vel).sum()
    stats = solver.advance(state, 0.02)
    assert stats.substeps > 5
    assert np.abs(state.momentum() - p0).max() < 1e-12 * scale
    assert np.abs(state.velocity - vel).max() > 1e-3  # forces did act


def test_reaction_on_moving_boundary_balances_fluid():
    """Forces on hook boundary particles are minus what the fluid felt from them."""
    dx = 0.01
    pos = lattice_block([0.3, 0.3, 0.3], [0.5, 0.5, 0.5], dx)
    solid = lattice_block([0.42, 0.42, 0.42], [0.46, 0.46, 0.46], dx)
    keep = ~np.all((pos > 0.41) & (pos < 0.47), axis=1)
    pos = pos[keep]

    # the stage's scheme with friction on (its default is free slip) and no gravity
    params = stage_params(pos, dx, sound_speed=5.0, viscosity=0.5, wall_viscosity=0.5,
                          gravity=(0, 0, 0))
    solver = WCSPHSolver([0, 0, 0], [1, 1, 1], params)
    state = FluidState(pos * 0.98 + 0.008, np.zeros_like(pos), solver.mass)
    hook = MovingSolidHook(solid, dx)
    solver.advance(state, 0.002, hook)
    fluid_force = (state.mass[:, None] * state.acceleration).sum(axis=0)
    total = hook.force.sum(axis=0)
    assert np.abs(total).max() > 1e-6
    np.testing.assert_allclose(fluid_force, -total, rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize("solver_name", ["wcsph", "dfsph"])
def test_reaction_computed_only_for_the_particles_the_hook_reads(solver_name):
    """A hook with ``reaction_count`` K' (the active region's: solids, then the video shell)
    gets the (K', 3) reaction of its first K' particles, the very rows the whole reaction has."""
    dx = 0.01
    pos = lattice_block([0.3, 0.3, 0.3], [0.5, 0.5, 0.5], dx)
    solid = lattice_block([0.42, 0.42, 0.42], [0.46, 0.46, 0.46], dx)
    pos = pos[~np.all((pos > 0.41) & (pos < 0.47), axis=1)]

    class FirstRows(MovingSolidHook):
        def reaction_count(self):
            return 20

    forces = []
    for hook in (MovingSolidHook(solid, dx), FirstRows(solid, dx)):
        params = stage_params(pos, dx, sound_speed=5.0, viscosity=0.5, wall_viscosity=0.5,
                              gravity=(0, 0, 0))
        solver = make_solver(solver_name, [0, 0, 0], [1, 1, 1], params,
                             dfsph_params(SimulateConfig()) if solver_name == "dfsph" else None)
        state = FluidState(pos * 0.98 + 0.008, np.zeros_like(pos), solver.mass)
        solver.advance(state, 0.001, hook)
        forces.append(hook.force)
    assert forces[0].shape == (len(solid), 3) and forces[1].shape == (20, 3)
    assert np.abs(forces[0][:20]).max() > 0
    np.testing.assert_array_equal(forces[1], forces[0][:20])


@pytest.mark.parametrize("boundary", ["akinci2012", "penalty"])
def test_no_particle_leaves_the_box(boundary):
    dx = 0.01
    pos = lattice_block([0, 0, 0], [0.1, 0.04, 0.1], dx)
    vel = np.zeros_like(pos)
    vel[:, 0] = 1.5  # thrown at the far wall
    c = 10 * expected_speed(pos, vel, 0.0)
    params = stage_params(pos, dx, sound_speed=c, boundary=boundary, viscosity=1e-3)
    solver = WCSPHSolver([0, 0, 0], [0.2, 0.04, 0.2], params)
    state = FluidState(pos, vel, solver.mass)
    solver.advance(state, 0.15)
    assert np.all(state.position >= 0) and np.all(state.position <= [0.2, 0.04, 0.2])
    # the fluid hit the far wall and did not rebound as a block
    assert state.position[:, 0].max() > 0.18
    assert state.velocity[:, 0].mean() < 1.0


def test_box_walls_sampled_without_the_tanks_interior():
    """The walls of a tank much larger than its water are sampled slice by slice: the same
    particles, in the same order, as filtering the whole lattice, at a small part of its memory
    (the whole lattice made the solver's build peak at 1.8 kB per water particle in
    benchmarks/bench_solvers.py's tank, 30x the water's volume)."""
    import tracemalloc
    from vidfluid_cli.sph.boundary_akinci2012 import sample_box
    lo, hi, s, layers = np.zeros(3), np.array([0.8, 0.5, 0.4]), 0.01, 2
    tracemalloc.start()
    walls, cell = sample_box(lo, hi, s, layers)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    n_in = np.round((hi - lo) / s).astype(int)
    axes = [lo[d] + (np.arange(-layers, n_in[d] + layers) + 0.5) * (hi[d] - lo[d]) / n_in[d]
            for d in range(3)]
    lattice = np.stack([a.ravel() for a in np.meshgrid(*axes, indexing="ij")], axis=1)
    outside = np.any((lattice < lo) | (lattice > hi), axis=1)
    assert np.array_equal(walls, lattice[outside])
    assert peak < 2.5 * walls.nbytes < 0.5 * lattice.nbytes
