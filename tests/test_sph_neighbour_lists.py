"""WCSPH's Verlet lists (``simulate.neighbour_skin``): reused over sub-steps, they give the
forces, densities and solid reaction of the per-step 27-cell search to round-off, and are
rebuilt exactly when a pair within h could be missing."""
from __future__ import annotations

import dataclasses

import numpy as np

from vidfluid_cli.config import SimulateConfig
from vidfluid_cli.scenarios.volumes import lattice_block
from vidfluid_cli.sph.neighbours import sort_by_cell
from vidfluid_cli.sph.solver import WCSPHSolver
from vidfluid_cli.sph.state import FluidState
from vidfluid_cli.stages.simulate import solver_params

DX = 0.02
LO, HI = np.zeros(3), np.array([0.4, 0.2, 0.4])


class Paddle:
    """A plate of boundary particles the test moves by hand (the part of a step hook the
    force pass reads)."""

    def __init__(self):
        g = np.arange(0.03, 0.17, DX)
        y, z = np.meshgrid(g, g, indexing="ij")
        self.pos = np.stack([np.full(y.size, 0.2), y.ravel(), z.ravel()], 1)
        self.vel = np.zeros_like(self.pos)
        self.vel[:, 0] = 0.3
        self.psi = np.full(len(self.pos), DX ** 3)

    def boundary_particles(self):
        return self.pos.copy(), self.vel.copy(), self.psi.copy()


def _solver(skin):
    sc = SimulateConfig()
    p = dataclasses.replace(solver_params(sc, spacing=DX, sound_speed=20.0),
                            neighbour_skin=skin)
    return WCSPHSolver(LO, HI, p)


def test_reused_lists_give_the_per_step_search_forces():
    """Moving fluid and solid by less than the skin between force passes reuses the lists
    (no re-sort); moving them further rebuilds them; either way density, acceleration and
    the reaction on the solid equal the 27-cell search's of cells h to round-off."""
    rng = np.random.default_rng(3)
    pos = lattice_block([0.02, 0.02, 0.02], [0.38, 0.18, 0.3], DX)
    pos = pos + rng.uniform(-0.2, 0.2, pos.shape) * DX
    vel = rng.normal(0, 0.1, pos.shape)
    listed, ref = _solver(0.1), _solver(0.0)
    assert listed.skin == 0.1 * listed.h and ref.skin == 0.0
    hook = Paddle()
    state = FluidState(pos, vel, listed.mass)
    builds = []
    # per pass each fluid particle moves 0.12 of the skin along its own direction and the
    # paddle 0.12 of it: a few passes reuse the lists, the cumulated displacement then forces
    # a rebuild; the last move is past the skin at once
    heading = rng.normal(size=pos.shape)
    heading /= np.linalg.norm(heading, axis=1)[:, None]
    steps = [0.12] * 8 + [1.0, 0.0]
    for k, move in enumerate(steps):
        order_before = state.position.copy()
        f_listed = listed.compute_forces(state, hook)
        builds.append(listed.builds)
        if k and builds[-1] == builds[-2]:
            # reused: the state was not re-sorted
            np.testing.assert_array_equal(state.position, order_before)
        copy = state.copy()
        order, _ = sort_by_cell(copy.position, ref.grid)
        f_ref = ref.compute_forces(copy, hook)
        np.testing.assert_allclose(state.density[order], copy.density, rtol=1e-12)
        np.testing.assert_allclose(state.acceleration[order], copy.acceleration, rtol=1e-9,
                                   atol=1e-9 * np.abs(copy.acceleration).max())
        np.testing.assert_allclose(f_listed, f_ref, rtol=1e-9,
                                   atol=1e-9 * np.abs(f_ref).max())
        assert np.abs(f_ref).max() > 0        # the paddle is in the water
        step = move * listed.skin
        state.position += heading * step
        hook.pos += np.array([step, 0, 0])
    reuses = sum(builds[k] == builds[k - 1] for k in range(1, len(builds)))
    rebuilds = len(builds) - 1 - reuses
    assert reuses >= 4 and rebuilds >= 2   # the cumulated moves and the last, large one
    assert builds[-1] > builds[-2]


def test_every_interval_starts_with_a_build():
    """advance() rebuilds at its start (the correction and the region change the fluid
    between intervals; a resume rebuilds where the uninterrupted run did)."""
    pos = lattice_block([0.02, 0.02, 0.02], [0.2, 0.18, 0.2], DX)
    s = _solver(0.1)
    state = FluidState(pos, np.zeros_like(pos), s.mass)
    s.compute_forces(state)
    assert s.builds == 1
    s.compute_forces(state)
    assert s.builds == 1                   # nothing moved: reused
    s.advance(state, 1e-4)
    assert s.builds == 2
