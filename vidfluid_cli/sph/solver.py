"""WCSPHSolver: one video-frame interval of weakly compressible SPH, sub-stepped adaptively.

Sequences the pure kernels of :mod:`.wcsph`, the wall models and the step hook (see
:mod:`.hooks` for the order of a sub-step). No I/O: the simulate stage writes the frames.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from . import wcsph
from .boundary_akinci2012 import WALL_PRESSURE, box_normals, sample_box
from .boundary_penalty import penalty_acceleration
from .hooks import StepHook
from .kernels import KERNEL_IDS, gradient_normalisation, lattice_mass
from .neighbours import Grid, sort_by_cell
from .state import FluidState
from .timestep import cfl_timestep, split_remaining

GRAVITY = (0.0, 0.0, -9.81)
RHO0 = 1000.0


class BlowUp(Exception):
    """The simulation became unstable; ``cause`` says what was detected and the likely reason."""

    def __init__(self, cause: str, time: float) -> None:
        super().__init__(cause)
        self.cause = cause
        self.time = time


def expected_speed(position: np.ndarray, velocity: np.ndarray, bed_z: float) -> float:
    """Largest speed the scene is expected to reach, m/s: max(sqrt(2 g H), max |v0|).

    H is the fluid's height above the bed (free fall from the top of the fluid).
    """
    height = float(position[:, 2].max() - bed_z) if len(position) else 0.0
    v0 = float(np.sqrt((velocity ** 2).sum(axis=1)).max()) if len(velocity) else 0.0
    return max(math.sqrt(2 * 9.81 * max(height, 0.0)), v0, 1e-3)


def effective_viscosity(viscosity: float, alpha: float, sound_speed: float, h: float,
                        rho0: float = RHO0) -> float:
    """Dynamic viscosity (Pa s) for the Müller term: physical mu plus a Laplacian stand-in for
    Monaghan's artificial viscosity (the first core's scheme, kept for the benchmarks that build
    their own parameters; the simulate stage now uses the pairwise Monaghan term,
    ``SolverParams.artificial_viscosity``).

    Monaghan's (1992) artificial viscosity alpha acts like a kinematic viscosity
    nu = alpha c h_s / 10 in 3D (h_s = h/2, Monaghan's smoothing length for support h), so
    mu_art = alpha rho0 c (h/2) / 10. Without it WCSPH at these resolutions keeps the acoustic
    waves of its start-up and of every impact, and they grow until the run blows up (measured:
    a still tank reached 6 m/s within 0.2 s at mu = 0.01 Pa s, alpha = 0).
    """
    return viscosity + alpha * rho0 * sound_speed * 0.5 * h / 10.0


@dataclass
class SolverParams:
    """Numerical parameters (SI). ``spacing`` is the particle spacing 2R, m."""

    spacing: float
    smoothing: float = 2.0          # h in spacings
    kernel: str = "muller2003"
    boundary: str = "akinci2012"    # or "penalty"
    pressure_force: str = "monaghan"  # or "muller2003" (method.md's formula, see wcsph)
    cfl: float = 0.4
    dt_max: float = 1e-3
    adaptive: bool = True           # False: the paper's fixed step dt_max
    sound_speed: float = 20.0
    viscosity: float = 0.01         # Pa s
    wall_viscosity: float = 0.0     # Pa s, boundary friction (0: free slip)
    # The four below default to the first SPH core's scheme (no artificial viscosity, Akinci's
    # published wall term), which vidfluid_cli.correct.tracking and the rigid tests build on; the
    # simulate stage passes SimulateConfig's (Monaghan alpha 1, hydrostatic walls, corrected
    # gradient), see docs/simulate.md.
    artificial_viscosity: float = 0.0  # Monaghan alpha, approaching pairs only (wcsph)
    wall_artificial_viscosity: bool = True  # the same alpha against the box walls (normal part)
    wall_pressure: str = "akinci2012"  # or "mirror", "hydrostatic" (boundary_akinci2012)
    gradient_correction: bool = False  # divide grad p by the rest lattice's normalisation
    max_density_ratio: float = 1.5  # blow-up when rho / rho0 exceeds this
    rho0: float = RHO0
    gravity: tuple = GRAVITY
    max_grid_cells: int | None = None  # cap on the neighbour grid (the stage's memory budget)

    @property
    def h(self) -> float:
        return self.smoothing * self.spacing


@dataclass
class IntervalStats:
    """What :meth:`WCSPHSolver.advance` did in one interval."""

    substeps: int = 0
    dt_min: float = math.inf
    dt_max: float = 0.0
    wall_hits: int = 0
    dts: list = field(default_factory=list)


#: box wall models (``simulate.boundary``): boundary particles (:mod:`.boundary_akinci2012`)
#: or the paper's spring-damper (:mod:`.boundary_penalty`)
BOUNDARY_MODELS = ("akinci2012", "penalty")


class WCSPHSolver:
    """WCSPH in the box [domain_min, domain_max] (m) with boundary particles or penalty walls."""

    def __init__(self, domain_min, domain_max, params: SolverParams) -> None:
        self.p = params
        self.lo = np.asarray(domain_min, dtype=np.float64).copy()
        self.hi = np.asarray(domain_max, dtype=np.float64).copy()
        self.kernel = KERNEL_IDS[params.kernel]
        self.pressure_form = wcsph.PRESSURE_FORMS[params.pressure_force]
        self.wall_mode = WALL_PRESSURE[params.wall_pressure]
        self.h = params.h
        self.stiffness = params.rho0 * params.sound_speed ** 2 / 7.0
        # alpha c h_s, h_s = h / 2 the smoothing length of Monaghan's kernels for support h
        self.av = params.artificial_viscosity * params.sound_speed * 0.5 * params.h
        gamma = (gradient_normalisation(params.spacing, self.h, self.kernel)
                 if params.gradient_correction else 1.0)
        # gamma = 0 when no lattice neighbour lies inside the support (h <= spacing, the
        # paper's setting): nothing to correct
        self.gscale = 1.0 / gamma if gamma > 1e-6 else 1.0
        self.av_wall = self.av if params.wall_artificial_viscosity else 0.0
        self.gravity = np.asarray(params.gravity, dtype=np.float64)
        self.mass = lattice_mass(params.spacing, self.h, self.kernel, params.rho0)
        self.layers = max(1, math.ceil(self.h / params.spacing))
        margin = (self.layers + 1) * params.spacing + self.h
        self.grid = Grid.covering(self.lo - margin, self.hi + margin, self.h,
                                  max_cells=params.max_grid_cells)
        if params.boundary == "akinci2012":
            b, cell = sample_box(self.lo, self.hi, params.spacing, self.layers)
            # The box sampling continues the fluid lattice through the walls, so each boundary
            # particle stands for one lattice cell: psi = cell volume x (m / rho0) / spacing^3,
            # what Akinci's 1 / sum W gives inside an unbounded lattice. Evaluating that sum on
            # the finite wall would inflate psi at the outer layer, edges and corners.
            psi = np.full(len(b), np.prod(cell) / params.spacing ** 3 * self.mass / params.rho0)
            nrm = box_normals(b, self.lo, self.hi)
        else:
            b = np.zeros((0, 3))
            psi = np.zeros(0)
            nrm = np.zeros((0, 3))
        order, self._static_cs = sort_by_cell(b, self.grid)
        self.static_pos = np.ascontiguousarray(b[order])
        self.static_psi = np.ascontiguousarray(psi[order])
        self.static_vel = np.zeros_like(self.static_pos)
        self.static_nrm = np.ascontiguousarray(nrm[order])
        self._gravity_off = not np.any(self.gravity)
        # the safety net sits a hair inside the walls so clamped particles stay in the grid box
        eps = 1e-6 * params.spacing
        self.box_lo = self.lo + eps
        self.box_hi = self.hi - eps

    # ------------------------------------------------------------------ one sub-step pieces
    def _boundary(self, hook: StepHook | None):
        if hook is None:
            return (self.static_pos, self.static_vel, self.static_psi, self.static_nrm,
                    self._static_cs, None)
        mpos, mvel, mpsi = hook.boundary_particles()
        mpos = np.ascontiguousarray(mpos, dtype=np.float64).reshape(-1, 3)
        mvel = np.ascontiguousarray(mvel, dtype=np.float64).reshape(-1, 3)
        mpsi = np.ascontiguousarray(mpsi, dtype=np.float64).reshape(-1)
        allpos = np.concatenate([self.static_pos, mpos])
        order, cs = sort_by_cell(allpos, self.grid)
        return (np.ascontiguousarray(allpos[order]),
                np.ascontiguousarray(np.concatenate([self.static_vel, mvel])[order]),
                np.ascontiguousarray(np.concatenate([self.static_psi, mpsi])[order]),
                np.ascontiguousarray(np.concatenate([self.static_nrm,
                                                     np.zeros_like(mpos)])[order]), cs,
                (mpos, mvel, mpsi))

    def compute_forces(self, state: FluidState, hook: StepHook | None = None):
        """Sort, density, pressure and accelerations of ``state`` (in place).

        Returns the (K, 3) N reaction on the hook's boundary particles (or None).
        """
        p, g = self.p, self.grid
        order, cs = sort_by_cell(state.position, g)
        state.permute(order)
        bpos, bvel, bpsi, bnrm, bcs, moving = self._boundary(hook)
        inv = 1.0 / g.cell
        wcsph.density_pressure(state.position, state.mass, cs, bpos, bpsi, bcs, g.origin, inv,
                               g.dims, self.h, self.kernel, p.rho0, self.stiffness,
                               state.density, state.pressure)
        wcsph.accelerations(state.position, state.velocity, state.mass, state.density,
                            state.pressure, cs, bpos, bvel, bpsi, bnrm, bcs, g.origin, inv, g.dims,
                            self.h, self.kernel, p.rho0, p.viscosity, p.wall_viscosity,
                            self.gravity, self.pressure_form, self.av, self.av_wall, self.wall_mode,
                            self.gscale,                             state.acceleration)
        if p.boundary == "penalty":
            c_h = p.sound_speed / self.h
            penalty_acceleration(state.position, state.velocity, state.acceleration, self.lo,
                                 self.hi, 0.5 * p.spacing, c_h * c_h, 2.0 * c_h)
        if moving is None:
            return None
        force = np.zeros_like(moving[0])
        wcsph.boundary_reaction(moving[0], moving[1], moving[2], np.zeros_like(moving[0]),
                                state.position, state.velocity,
                                state.mass, state.density, state.pressure, cs, g.origin, inv,
                                g.dims, self.h, self.kernel, p.rho0, p.wall_viscosity,
                                self.pressure_form, self.av_wall, self.wall_mode, self.gravity,
                                self.gscale,
                                force)
        return force

    def step(self, state: FluidState, remaining: float, hook: StepHook | None = None,
             time: float = 0.0) -> tuple[float, int]:
        """One sub-step of at most ``remaining`` seconds; returns (dt, wall hits)."""
        p = self.p
        reaction = self.compute_forces(state, hook)
        vmax, amax, rmax, bad = wcsph.extremes(state.velocity, state.acceleration,
                                               state.density)
        if bad:
            raise BlowUp("non-finite position, velocity or density (NaN/inf): the step was "
                         "too large for the particle size or the fluid was compressed too "
                         "hard (CFL)", time)
        if rmax > p.max_density_ratio * p.rho0:
            raise BlowUp(f"density reached {rmax / p.rho0:.2f} x rho0 (limit "
                         f"{p.max_density_ratio}): particles overran each other; the time step "
                         f"is too large for the particle size (CFL) or the sound speed too low",
                         time)
        if vmax > p.sound_speed:
            raise BlowUp(f"a particle moved at {vmax:.3g} m/s, above the speed of sound "
                         f"{p.sound_speed:.3g} m/s: the step breaks the CFL condition or the "
                         f"sound speed is too low for this scene", time)
        if p.adaptive:
            vmax_all = max(vmax, hook.max_speed() if hook is not None else 0.0)
            dt = cfl_timestep(h=self.h, sound_speed=p.sound_speed, max_speed=vmax_all,
                              max_accel=amax, viscosity=max(p.viscosity, p.wall_viscosity),
                              rho0=p.rho0, cfl=p.cfl, dt_max=p.dt_max)
        else:
            dt = p.dt_max
        dt = split_remaining(remaining, dt)
        wcsph.kick(state.velocity, state.acceleration, state.active, dt)
        if hook is not None:
            hook.apply(state, reaction, dt)
        hits = wcsph.drift(state.position, state.velocity, state.active, dt, self.box_lo,
                           self.box_hi)
        return dt, int(hits)

    def advance(self, state: FluidState, duration: float, hook: StepHook | None = None,
                time: float = 0.0,
                on_step: Callable[[float], None] | None = None) -> IntervalStats:
        """Advance ``state`` by exactly ``duration`` seconds (sub-stepped); returns the stats.

        Raises
        ------
        BlowUp
            NaN, density ratio beyond ``max_density_ratio`` or a speed above the sound speed.
        """
        stats = IntervalStats()
        elapsed = 0.0
        while duration - elapsed > 1e-12 * max(duration, 1e-9):
            dt, hits = self.step(state, duration - elapsed, hook, time + elapsed)
            elapsed += dt
            stats.substeps += 1
            stats.dt_min = min(stats.dt_min, dt)
            stats.dt_max = max(stats.dt_max, dt)
            stats.wall_hits += hits
            stats.dts.append(dt)
            if on_step is not None:
                on_step(dt)
        if not np.all(np.isfinite(state.position)):
            raise BlowUp("non-finite positions after the interval", time + duration)
        return stats
