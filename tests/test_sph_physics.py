"""SPH physics: dam break against Martin & Moyce (1952), momentum conservation, wall safety."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from vidfluid_cli.sph.scenes import lattice_block
from vidfluid_cli.sph.solver import SolverParams, WCSPHSolver, effective_viscosity, expected_speed
from vidfluid_cli.sph.state import FluidState

DATA = Path(__file__).parent / "data"
G = 9.81


def martin_moyce_n2_2() -> np.ndarray:
    """(T, Z) of the n^2 = 2 surge front, Martin & Moyce 1952 (as shipped by lethe)."""
    return np.loadtxt(DATA / "martin_moyce_1952_n2_2_front_lethe.csv", delimiter=",",
                      skiprows=2)


def run_dam_break(*, a=0.05715, resolution=20, depth_layers=4, t_end_T=3.1, step_T=0.1,
                  alpha=0.1, kernel="muller2003", smoothing=2.0, adaptive=True, dt_max=1e-3):
    """Front Z(T) of an n^2 = 2 dam break in a frictionless slab; returns (T, Z) arrays."""
    dx = a / resolution
    pos = lattice_block([0, 0, 0], [a, depth_layers * dx, 2 * a], dx)
    c = 10 * expected_speed(pos, np.zeros_like(pos), 0.0)
    h = smoothing * dx
    params = SolverParams(spacing=dx, smoothing=smoothing, kernel=kernel, sound_speed=c,
                          viscosity=effective_viscosity(1e-3, alpha, c, h), adaptive=adaptive,
                          dt_max=dt_max)
    solver = WCSPHSolver([0, 0, 0], [6 * a, depth_layers * dx, 2.5 * a], params)
    state = FluidState(pos, np.zeros_like(pos), solver.mass)
    tscale = np.sqrt(2 * G / a)
    T, Z = [0.0], [1.0]
    while T[-1] < t_end_T:
        solver.advance(state, step_T / tscale)
        T.append(T[-1] + step_T)
        Z.append((state.position[:, 0].max() + dx / 2) / a)
    return np.array(T), np.array(Z)


def front_error(T, Z, ref, lo=0.8, hi=3.0):
    """Mean relative error of Z(T) against the reference over lo <= T <= hi."""
    m = (ref[:, 0] >= lo) & (ref[:, 0] <= hi)
    zi = np.interp(ref[m, 0], T, Z)
    return float(np.mean(np.abs(zi - ref[m, 1]) / ref[m, 1]))


@pytest.mark.slow
def test_dam_break_front_matches_martin_moyce():
    T, Z = run_dam_break()
    err = front_error(T, Z, martin_moyce_n2_2())
    assert err < 0.10, f"mean relative front error {err:.3f}"
    assert np.all(np.diff(Z) >= -1e-9)  # the front never retreats before the far wall


def test_momentum_conserved_without_gravity():
    """A closed system (no gravity, no wall contact): total momentum stays at round-off."""
    rng = np.random.default_rng(3)
    dx = 0.01
    pos = lattice_block([0.3, 0.3, 0.3], [0.5, 0.5, 0.5], dx) * 0.95 + 0.02
    pos += rng.normal(0, 0.05 * dx, pos.shape)
    vel = rng.normal(0, 0.05, pos.shape)
    params = SolverParams(spacing=dx, sound_speed=5.0, viscosity=0.5, gravity=(0, 0, 0))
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

    class Hook:
        def boundary_particles(self):
            return solid, np.full_like(solid, 0.1), np.full(len(solid), dx ** 3)

        def apply(self, fluid, force, dt):
            self.force = force

        def max_speed(self):
            return 0.1

        def state(self):
            return {}

        def restore(self, s):
            pass

    params = SolverParams(spacing=dx, sound_speed=5.0, viscosity=0.5, wall_viscosity=0.5,
                          gravity=(0, 0, 0))
    solver = WCSPHSolver([0, 0, 0], [1, 1, 1], params)
    state = FluidState(pos * 0.98 + 0.008, np.zeros_like(pos), solver.mass)
    hook = Hook()
    solver.advance(state, 0.002, hook)
    fluid_force = (state.mass[:, None] * state.acceleration).sum(axis=0)
    total = hook.force.sum(axis=0)
    assert np.abs(total).max() > 1e-6
    np.testing.assert_allclose(fluid_force, -total, rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize("boundary", ["akinci2012", "penalty"])
def test_no_particle_leaves_the_box(boundary):
    dx = 0.01
    pos = lattice_block([0, 0, 0], [0.1, 0.04, 0.1], dx)
    vel = np.zeros_like(pos)
    vel[:, 0] = 1.5  # thrown at the far wall
    c = 10 * expected_speed(pos, vel, 0.0)
    params = SolverParams(spacing=dx, sound_speed=c, boundary=boundary,
                          viscosity=effective_viscosity(1e-3, 0.1, c, 2 * dx))
    solver = WCSPHSolver([0, 0, 0], [0.2, 0.04, 0.2], params)
    state = FluidState(pos, vel, solver.mass)
    solver.advance(state, 0.15)
    assert np.all(state.position >= 0) and np.all(state.position <= [0.2, 0.04, 0.2])
    # the fluid hit the far wall and did not rebound as a block
    assert state.position[:, 0].max() > 0.18
    assert state.velocity[:, 0].mean() < 1.0
