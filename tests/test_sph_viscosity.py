"""Laminar viscosity models (``simulate.viscosity_model``): the decay of a shear wave against the
analytic solution, for every model of the registry, and the model's way from config to solver.

A shear wave u_x = U sin(k z) in a fluid at rest otherwise decays as U exp(-nu k^2 t),
nu = mu / rho0 (the diffusion equation u_t = nu u_zz). The fluid is a free block in zero gravity,
measured away from its faces (a free face lets the profile relax differently, but only within a
diffusion length sqrt(nu t) ~ 1.4 spacings of it). The scheme is the stage's with two deliberate
changes: no gravity (a shear wave in a still block) and no artificial viscosity, whose damping of
the lattice's approaching diagonal pairs would add a numerical viscosity of the same order
(alpha c h_s / 10 = 2e-3 m^2/s here) and hide the laminar term under test.
"""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from vidfluid_cli.config import SimulateConfig, from_dict
from vidfluid_cli.errors import ConfigError
from vidfluid_cli.sph.constants import RHO0
from vidfluid_cli.scenarios.volumes import lattice_block
from vidfluid_cli.sph.solver import WCSPHSolver
from vidfluid_cli.sph.state import FluidState
from vidfluid_cli.sph.viscosity import VISCOSITY_MODELS
from vidfluid_cli.stages.simulate import solver_params

DX = 0.01            # m
LAMBDA = 0.2         # m, one wavelength over the block's height
MU = 1.0             # Pa s, nu = 1e-3 m^2/s: nu k^2 = 0.99 /s
U = 0.01             # m/s, small: the lattice stays regular, the pressure ~ 0


def shear_wave(model: str):
    """Solver and state of the shear-wave block (16 x 16 x 20 spacings)."""
    pos = lattice_block([0, 0, 0], [0.16, 0.16, LAMBDA], DX)
    params = dataclasses.replace(solver_params(SimulateConfig(), spacing=DX, sound_speed=2.0),
                                 viscosity=MU, viscosity_model=model, artificial_viscosity=0.0,
                                 gravity=(0.0, 0.0, 0.0), boundary="penalty")
    solver = WCSPHSolver([-0.1, -0.1, -0.1], [0.3, 0.3, 0.3], params)  # walls out of reach
    vel = np.zeros_like(pos)
    vel[:, 0] = U * np.sin(2 * np.pi / LAMBDA * pos[:, 2])
    return solver, FluidState(pos, vel, solver.mass)


def amplitude(state: FluidState, h: float) -> float:
    """Least-squares amplitude of u_x = A sin(k z) over the block's interior (m/s)."""
    x = state.position
    inner = (np.all((x[:, :2] > 3 * h) & (x[:, :2] < 0.16 - 3 * h), axis=1)
             & (x[:, 2] > 0.25 * LAMBDA) & (x[:, 2] < 0.75 * LAMBDA))
    s = np.sin(2 * np.pi / LAMBDA * x[inner, 2])
    return float(state.velocity[inner, 0] @ s / (s @ s))


@pytest.mark.parametrize("model", sorted(VISCOSITY_MODELS))
def test_shear_wave_decays_at_the_analytic_rate(model):
    solver, state = shear_wave(model)
    p0 = state.momentum()
    t = 0.15
    solver.advance(state, t)
    k = 2 * np.pi / LAMBDA
    rate = -np.log(amplitude(state, solver.h) / U) / t
    expected = MU / RHO0 * k * k
    # measured: 0.975 (muller2003) and 0.940 (morris1997) of nu k^2 at h = 2 spacings, k h = 0.63
    assert abs(rate / expected - 1) < 0.12, (rate, expected)
    # symmetric pair terms: total momentum kept (the wave's is zero by symmetry anyway)
    assert np.abs(state.momentum() - p0).max() < 1e-9 * np.abs(state.mass * U).sum()


def test_models_differ_and_the_choice_reaches_the_solver():
    """The config choice is the registry's, and each name runs its own term."""
    meta = {f.name: f.metadata for f in dataclasses.fields(SimulateConfig)}
    assert tuple(meta["viscosity_model"]["choices"]) == tuple(VISCOSITY_MODELS)
    cfg = from_dict({"simulate": {"viscosity_model": "morris1997"}})
    params = solver_params(cfg.simulate, spacing=DX, sound_speed=2.0)
    assert params.viscosity_model == "morris1997"
    acc = {}
    for model in VISCOSITY_MODELS:
        solver, state = shear_wave(model)
        assert solver.physics.viscosity_model == VISCOSITY_MODELS[model]
        solver.compute_forces(state)
        acc[model] = state.acceleration[:, 0].copy()
    a, b = acc.values()
    assert np.abs(a - b).max() > 1e-3 * np.abs(a).max()


def test_unknown_viscosity_model_is_refused():
    with pytest.raises(ConfigError, match="viscosity_model"):
        from_dict({"simulate": {"viscosity_model": "weiler2018"}})
