"""Validation scenes for the rigid coupling, shared by the tests and the benchmarks.

* :func:`simulate_tank`: a still tank through the simulate stage, the way a user runs it (a
  VOLUME.h5 and a scene YAML, ``vidfluid simulate --no-correction`` at the shipped defaults),
  read back from SIM.h5. The rigid acceptance tests and benchmarks/bench_rigid_acceptance.py
  use it.
* :func:`tank_with_solid`: the same tank stepped in-process with the stage's own pieces
  (``solver_params`` of a ``simulate`` section, ``rigid.load_scene``, the stage's
  ``place_solids``), for what a scene cannot say: gravity off (momentum conservation) and the
  per-sub-step timing of benchmarks/bench_rigid.py.
* :func:`water_level`: the free-surface height away from the solids;
* :func:`immersed_fraction`: the share of a box's height below the water line.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np

from ..config import SimulateConfig
from ..config_scene import parse_scene
from ..rigid.hook import RigidHook
from ..rigid.placement import place_solids
from ..sph.constants import G, GRAVITY, RHO0
from ..sph.solver import expected_speed
from ..sph.solvers import make_solver
from ..sph.state import FluidState
from ..stages.simulate import dfsph_params, solver_params
from .volumes import lattice_block


@dataclass
class TankRun:
    """Time series of a tank run (SI units)."""

    time: list = field(default_factory=list)
    body_z: list = field(default_factory=list)         # centre of mass height, m
    body_vz: list = field(default_factory=list)        # m/s
    level: list = field(default_factory=list)          # hydrostatic water line, m
    surface: list = field(default_factory=list)        # top particles + R away from the body, m
    fraction: list = field(default_factory=list)       # immersed fraction (hydrostatic line)
    fraction_surface: list = field(default_factory=list)   # immersed fraction (top particles)
    max_density_ratio: list = field(default_factory=list)


def water_level(position: np.ndarray, spacing: float, exclude_center: np.ndarray,
                exclude_half: np.ndarray) -> float:
    """Free-surface height (m): mean over lattice columns of the top particle + R.

    Columns within ``exclude_half`` (2,) + one spacing of ``exclude_center`` (x, y) are left out
    (the water there is disturbed by the body).
    """
    col = np.floor(position[:, :2] / spacing).astype(np.int64)
    key = col[:, 0] * 1_000_003 + col[:, 1]
    order = np.lexsort((position[:, 2], key))
    k = key[order]
    last = np.r_[k[1:] != k[:-1], True]
    tops = position[order][last]
    far = np.any(np.abs(tops[:, :2] - exclude_center[:2]) > exclude_half[:2] + 2 * spacing,
                 axis=1)
    return float(tops[far, 2].mean() + 0.5 * spacing) if far.any() else float("nan")


def hydrostatic_level(position: np.ndarray, pressure: np.ndarray, spacing: float,
                      exclude_center: np.ndarray, exclude_half: np.ndarray, *,
                      rho0: float = RHO0, g: float = G) -> float:
    """Water line (m) where the far-field hydrostatic pressure vanishes: median of z + p/(rho0 g).

    Over the fluid away from the body (as :func:`water_level`) and away from the bed and the free
    surface (two spacings), where WCSPH's pressure is hydrostatic. This is the level the body's
    buoyancy refers to: a body of density ratio r in equilibrium has p = r rho0 g H at its bottom
    face, so its bottom lies r H below this line when the coupling transmits the pressure right.
    The top-particle level of :func:`water_level` sits lower by the sag of the free-surface layer
    (its particles miss neighbours, so they sink into the layer below until their density is rho0).
    """
    far = np.any(np.abs(position[:, :2] - exclude_center[:2]) > exclude_half[:2] + 2 * spacing,
                 axis=1)
    top = position[far, 2].max() if far.any() else 0.0
    band = far & (position[:, 2] > 2 * spacing) & (position[:, 2] < top - 2 * spacing)
    if not band.any():
        return float("nan")
    return float(np.median(position[band, 2] + pressure[band] / (rho0 * g)))


def mass_level(position: np.ndarray, spacing: float, particle_volume: float,
               exclude_center: np.ndarray, exclude_half: np.ndarray, *,
               bed_z: float = 0.0) -> float:
    """Water line (m) from the far field's mass: bed + (particles x V0) / (their floor area).

    ``particle_volume`` is m / rho0 (m^3, :func:`~vidfluid_cli.sph.kernels.lattice_mass` / rho0).
    Far field as :func:`water_level` (lattice columns of ``spacing`` whose centres lie more than
    ``exclude_half`` + 2 spacings from ``exclude_center`` in x or y), the area their columns
    cover. The bed carries the weight of the water above it, so in the time mean the far
    field's pressure extrapolates to 0 here (:func:`hydrostatic_level`, which one frame of
    WCSPH scatters by c dv / g, centimetres, with the acoustic noise); unlike the top particles
    + R it does not sag with the free-surface layer. Measured on the 12 x 12 x 8 cm box runs
    of docs/rigid.md "Acceptance": within the standard error of the time-mean hydrostatic
    line for the 500-900 boxes (0.4-2.4 mm apart; 3 mm above it for 300), 3.7-5.6 mm above
    the top line.
    """
    col = np.floor(position[:, :2] / spacing).astype(np.int64)
    centre = (col + 0.5) * spacing
    far = np.any(np.abs(centre - exclude_center[:2]) > exclude_half[:2] + 2 * spacing, axis=1)
    if not far.any():
        return float("nan")
    columns = len(np.unique(col[far], axis=0))
    return float(bed_z + far.sum() * particle_volume / (columns * spacing * spacing))


def immersed_fraction(level: float, body_z: float, height: float) -> float:
    """Share of a box of ``height`` (m, axis-aligned, centre ``body_z``) below ``level``."""
    return float(np.clip((level - (body_z - 0.5 * height)) / height, 0.0, 1.0))


def tank_with_solid(solid: dict | list, *, simulate: SimulateConfig | None = None,
                    spacing: float = 0.01, width=0.2, depth: float = 0.1, height: float = 0.25,
                    duration: float = 1.5, sample_every: float = 0.01,
                    sound_speed: float | None = None, gravity=None,
                    fluid_box: tuple | None = None, hook_options: dict | None = None,
                    on_sample=None) -> tuple[TankRun, RigidHook, FluidState]:
    """Run a tank of water (``width`` x ``width`` floor, ``depth`` deep) with one solid.

    The stage's placement (:func:`vidfluid_cli.rigid.placement.place_solids`) removes the fluid
    the solids displace and grows the box to hold them, as ``vidfluid simulate`` does.

    Parameters
    ----------
    solid : dict or list of dict
        Scene entries (contract "Scene"), world metres; the time series follow the first.
    simulate : SimulateConfig, optional
        The ``simulate`` section: kernel, walls, viscosities, time stepping and ``beta``, turned
        into solver settings by the stage's :func:`~vidfluid_cli.stages.simulate.solver_params`.
        Default: the shipped defaults.
    spacing : float
        Particle spacing 2R, m.
    width : float or (2,)
        Floor size, m.
    depth, height : float
        Water depth and box height, m.
    duration, sample_every : float
        Run length and sampling interval, s.
    sound_speed : float, optional
        m/s; default ten times the largest expected speed.
    gravity : (3,), optional
        m/s^2, for fluid and bodies; default the solver's.
    fluid_box : ((3,), (3,)), optional
        Box the water fills instead of the full floor up to ``depth``.
    hook_options : dict, optional
        Further :class:`~vidfluid_cli.rigid.hook.RigidHook` options (friction, ...).
    on_sample : callable(time, hook, fluid), optional
        Called at every sample.
    """
    sim = simulate if simulate is not None else SimulateConfig()
    wx, wy = (width, width) if np.isscalar(width) else width
    lo = np.zeros(3)
    hi = np.array([wx, wy, height])
    flo, fhi = fluid_box if fluid_box is not None else ([0, 0, 0], [wx, wy, depth])
    pos = lattice_block(flo, fhi, spacing)
    specs = parse_scene({"solids": solid if isinstance(solid, list) else [solid]})
    g_vec = tuple(float(g) for g in gravity) if gravity is not None else GRAVITY
    h = sim.smoothing_length * spacing
    hook = RigidHook(specs, particle_radius=0.5 * spacing, smoothing_length=h,
                     domain_min=lo, domain_max=hi, beta=sim.beta, forcing_gap=sim.forcing_gap,
                     gravity=g_vec, kernel=sim.kernel, **(hook_options or {}))
    placed = place_solids([s.spec for s in hook.solids], [s.body for s in hook.solids], pos,
                          particle_radius=0.5 * spacing, smoothing_length=h,
                          domain_min=lo, domain_max=hi)
    pos = pos[placed.keep]
    hi = placed.domain_max
    hook.domain_max = hi.copy()
    # the stage's rule (stages/simulate.py): the solids raise c, the artificial viscosity
    # keeps the fluid's own c_flow
    c_flow = 10.0 * expected_speed(pos, np.zeros_like(pos), 0.0)
    if sound_speed is None:
        sound_speed = sim.sound_speed or max(c_flow, 10.0 * placed.max_speed)
    params = dataclasses.replace(solver_params(sim, spacing=spacing, sound_speed=sound_speed,
                                               av_sound_speed=c_flow), gravity=g_vec)
    solver = make_solver(sim.solver, lo, hi, params, dfsph_params(sim))
    fluid = FluidState(pos, np.zeros_like(pos), solver.mass)
    run = TankRun()
    b = hook.solids[0]
    size = b.spec.size if b.spec.size is not None else np.full(3, 2 * (b.spec.radius or 0.0))
    t = 0.0
    n = int(round(duration / sample_every))
    for k in range(n + 1):
        if k > 0:
            solver.advance(fluid, sample_every, hook, time=t)
            t += sample_every
        body = b.body
        surf = water_level(fluid.position, spacing, body.position, 0.5 * size)
        if k == 0:
            level = surf   # no pressure field before the first step
        else:
            level = hydrostatic_level(fluid.position, fluid.pressure, spacing, body.position,
                                      0.5 * size,
                                      g=float(np.linalg.norm(params.gravity)) or G)
        run.time.append(t)
        run.body_z.append(float(body.position[2]))
        run.body_vz.append(float(body.velocity[2]))
        run.level.append(level)
        run.surface.append(surf)
        run.fraction.append(immersed_fraction(level, body.position[2], float(size[2])))
        run.fraction_surface.append(immersed_fraction(surf, body.position[2], float(size[2])))
        run.max_density_ratio.append(float(fluid.density.max() / 1000.0) if k else 1.0)
        if on_sample is not None:
            on_sample(t, hook, fluid)
    return run, hook, fluid


def random_scene(rng: np.random.Generator, *, domain_min, domain_max, particle_radius: float,
                 max_solids: int = 3, max_speed: float = 3.0, spill: float = 0.15,
                 p_anywhere: float = 0.25) -> dict:
    """A random scene (contract "Scene" mapping) for the robustness runs (issue 12).

    1 to ``max_solids`` solids (one in half the scenes); shape box or sphere; box edges and sphere
    diameters 2 to 20 particle radii; density 100 to 3000 kg/m^3 (log-uniform, so light and heavy
    bodies are as common); random orientation (boxes); speed up to ``max_speed`` m/s in a random
    direction. A solid's centre is, with probability ``p_anywhere``, anywhere in the box grown by
    ``spill`` of its size on every side (so it may cross a wall or the bed or lie off the
    footprint); otherwise where its bounding sphere clears the side walls and the bed, from the
    bed up to 30 % of the box height above its top (in, on or above the water, sticking out of
    the top). Either way it may overlap the water and the other solids.

    Parameters
    ----------
    rng : numpy Generator
    domain_min, domain_max : (3,) arrays
        The volume's box, m.
    particle_radius : float
        R, m.

    Returns
    -------
    dict
        ``{"solids": [...]}`` with plain floats (YAML-ready).
    """
    lo = np.asarray(domain_min, dtype=np.float64)
    hi = np.asarray(domain_max, dtype=np.float64)
    ext = hi - lo
    r = float(particle_radius)
    n = 1 if rng.random() < 0.5 else int(rng.integers(2, max(max_solids, 2) + 1))
    solids = []
    for i in range(n):
        shape = "box" if rng.random() < 0.5 else "sphere"
        s: dict = dict(name=f"s{i}", shape=shape)
        if shape == "box":
            size = rng.uniform(2 * r, 20 * r, size=3)
            s["size"] = [float(v) for v in size]
            q = rng.normal(size=4)
            s["orientation"] = [float(v) for v in q / np.linalg.norm(q)]
            half = 0.5 * float(np.linalg.norm(size))
        else:
            s["radius"] = float(rng.uniform(r, 10 * r))
            half = s["radius"]
        if rng.random() < p_anywhere:
            center = lo - spill * ext + rng.random(3) * (1 + 2 * spill) * ext
        else:
            c_lo = lo + half
            c_hi = np.array([hi[0] - half, hi[1] - half, hi[2] + 0.3 * ext[2]])
            center = c_lo + rng.random(3) * np.maximum(c_hi - c_lo, 0.0)
        direction = rng.normal(size=3)
        direction /= np.linalg.norm(direction)
        s["center"] = [float(v) for v in center]
        s["density"] = float(np.exp(rng.uniform(np.log(100.0), np.log(3000.0))))
        s["velocity"] = [float(v) for v in direction * rng.uniform(0.0, max_speed)]
        solids.append(s)
    return {"solids": solids}


@dataclass
class StageTankRun:
    """What ``vidfluid simulate`` wrote for a tank scene (SIM.h5 read back, SI units).

    ``time`` (F,) s; ``solids`` name -> ``position`` / ``velocity`` (F, 3) and the group's
    attributes (``size``, ``radius``, ``mass``, ...); ``fluid`` the (N_k, 3) positions per
    frame; ``spacing`` 2R, m; ``domain_max`` the box the stage used (placement may grow it);
    ``result`` the stage's :class:`~vidfluid_cli.stages.StageResult`.
    """

    time: np.ndarray
    solids: dict
    fluid: list
    spacing: float
    domain_max: np.ndarray
    result: object
    seconds: float = 0.0
    sound_speed: float = 0.0                   # m/s, the run's (SIM.h5 attribute)
    simulate: dict | None = None               # the ``simulate`` overrides it ran with

    def surface(self, k: int, name: str) -> float:
        """Free surface (m) of frame ``k`` away from solid ``name``: :func:`water_level`."""
        s = self.solids[name]
        half = (0.5 * np.asarray(s["size"]) if "size" in s
                else np.full(3, float(s.get("radius", 0.0))))
        return water_level(self.fluid[k], self.spacing, s["position"][k], half)

    def mass_line(self, k: int, name: str) -> float:
        """:func:`mass_level` (m) of frame ``k`` away from solid ``name`` (bed at z = 0)."""
        from ..config import load_config
        from ..sph.kernels import KERNEL_IDS, lattice_mass
        sim = load_config(None, {f"simulate.{key}": v for key, v in
                                 (self.simulate or {}).items()}).simulate
        v0 = lattice_mass(self.spacing, sim.smoothing_length * self.spacing,
                          KERNEL_IDS[sim.kernel], 1.0)
        s = self.solids[name]
        half = (0.5 * np.asarray(s["size"]) if "size" in s
                else np.full(3, float(s.get("radius", 0.0))))
        return mass_level(self.fluid[k], self.spacing, v0, s["position"][k], half)

    def fraction_below(self, k: int, name: str, level: float) -> float:
        """Immersed share of solid ``name``'s volume at frame ``k`` below ``level`` (m), as
        :meth:`fraction`."""
        from ..rigid.body import quat_to_matrix
        s = self.solids[name]
        rot = quat_to_matrix(s["orientation"][k])
        z = (s["position"][k] + np.asarray(s["body_particles"], dtype=np.float64) @ rot.T)[:, 2]
        return float(np.clip((level - z) / self.spacing + 0.5, 0.0, 1.0).mean())

    def fraction(self, k: int, name: str) -> float:
        """Immersed share of solid ``name``'s volume at frame ``k`` below the water line of
        :meth:`surface`, whatever its orientation.

        Each body particle stands for a lattice cell 2R tall, immersed linearly from its bottom
        to its top face; for an upright box this is exactly the share of its height below
        the line.
        """
        from ..rigid.body import quat_to_matrix
        s = self.solids[name]
        rot = quat_to_matrix(s["orientation"][k])
        z = (s["position"][k] + np.asarray(s["body_particles"], dtype=np.float64) @ rot.T)[:, 2]
        level = self.surface(k, name)
        return float(np.clip((level - z) / self.spacing + 0.5, 0.0, 1.0).mean())

    def pressure(self, k: int) -> tuple[np.ndarray, np.ndarray]:
        """(position (N_k, 3) m, pressure (N_k,) Pa), both in the solver's cell order: frame
        ``k``'s fluid and its pressure recomputed from the recorded positions
        with the stage's solver (the run's sound speed and ``simulate`` settings, the box walls
        and every solid's particles at their recorded pose as boundary particles).

        WCSPH's density is a kernel sum over positions, so this is the run's pressure at those
        positions (the resume slot's is that of the sub-step before: measured 0.35 % apart at
        most, the hydrostatic line 0.2 mm); it gives :func:`hydrostatic_level` at every frame,
        not only at the last one.
        """
        from ..config import load_config
        from ..rigid.body import quat_to_matrix
        from ..sph.kernels import KERNEL_IDS, lattice_mass
        from ..sph.solver import WCSPHSolver
        from ..sph.state import FluidState

        sim = load_config(None, {f"simulate.{key}": v for key, v in
                                 (self.simulate or {}).items()}).simulate
        params = solver_params(sim, spacing=self.spacing, sound_speed=self.sound_speed)
        solver = WCSPHSolver(np.zeros(3), self.domain_max, params)
        parts = []
        for s in self.solids.values():
            rot = quat_to_matrix(s["orientation"][k])
            parts.append(s["position"][k] + np.asarray(s["body_particles"], np.float64) @ rot.T)
        spos = np.concatenate(parts) if parts else np.zeros((0, 3))
        # a body particle stands for one lattice cell, as in the hook (psi = V0)
        psi = np.full(len(spos), lattice_mass(self.spacing, solver.h, KERNEL_IDS[sim.kernel],
                                              1.0))

        class _Pose:
            def boundary_particles(self):
                return spos, np.zeros_like(spos), psi

        state = FluidState(self.fluid[k].copy(), np.zeros_like(self.fluid[k]), solver.mass)
        solver.compute_forces(state, _Pose())
        return state.position, state.pressure

    def fraction_hydrostatic_at(self, k: int, name: str) -> float:
        """As :meth:`fraction` at frame ``k``, against :meth:`hydrostatic_line`."""
        return self.fraction_below(k, name, self.hydrostatic_line(k, name))

    def hydrostatic_line(self, k: int, name: str) -> float:
        """:func:`hydrostatic_level` (m) of frame ``k`` away from solid ``name``."""
        s = self.solids[name]
        half = (0.5 * np.asarray(s["size"]) if "size" in s
                else np.full(3, float(s.get("radius", 0.0))))
        return hydrostatic_level(*self.pressure(k), self.spacing, s["position"][k], half)

    def tilt(self, k: int, name: str) -> float:
        """Angle (degrees) between solid ``name``'s body z axis and the vertical at frame ``k``."""
        from ..rigid.body import quat_to_matrix
        r = quat_to_matrix(self.solids[name]["orientation"][k])
        return float(np.degrees(np.arccos(np.clip(abs(r[2, 2]), 0.0, 1.0))))


def simulate_tank(folder, solids: dict | list, *, spacing: float = 0.01, width=0.2,
                  depth: float = 0.1, height: float = 0.25, duration: float = 1.0,
                  fps: float = 50.0, simulate: dict | None = None) -> StageTankRun:
    """A still tank through the simulate stage, the way a user runs it: VOLUME.h5 + scene YAML.

    Writes ``folder/VOLUME.h5`` (one frame: a lattice of still water ``depth`` m deep over a
    ``width`` floor, box ``height`` m tall; :func:`~.volumes.write_volume`) and
    ``folder/scene.yaml``, runs :func:`vidfluid_cli.stages.simulate.run` with
    ``--no-correction`` for ``duration`` s in frames of 1/``fps`` s (so every recorded frame is
    a sample), and reads SIM.h5 back. Placement (the stage's) removes the fluid the solids
    displace and grows the box to hold them; nothing is carved here.

    Parameters
    ----------
    folder : path-like
        Work folder (created).
    solids : dict or list of dict
        Scene entries (contract "Scene"), world metres.
    spacing : float
        Particle spacing 2R, m.
    width : float or (2,)
        Floor size, m.
    depth, height : float
        Water depth and box height, m.
    duration, fps : float
        Simulated time, s, and frame rate of the volume (the recorded samples), 1/s.
    simulate : dict, optional
        Dotted ``simulate.*`` overrides (default none: the shipped defaults).
    """
    import time as _time
    from pathlib import Path

    import h5py
    import yaml

    from ..config import load_config
    from ..stages.simulate import run as simulate_run
    from .volumes import write_volume

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    wx, wy = (width, width) if np.isscalar(width) else width
    pos = lattice_block([0, 0, 0], [wx, wy, depth], spacing)
    vol = write_volume(folder / "VOLUME.h5", pos, np.zeros_like(pos),
                       particle_radius=0.5 * spacing, domain_min=np.zeros(3),
                       domain_max=[wx, wy, height], fps=fps, bed_depth_m=depth,
                       params={"scene": "still_tank", "depth": depth, "spacing": spacing})
    scene = folder / "scene.yaml"
    scene.write_text(yaml.safe_dump({"solids": solids if isinstance(solids, list) else [solids]}))
    cfg = load_config(None, {f"simulate.{k}": v for k, v in (simulate or {}).items()})
    frames = max(1, int(round(duration * fps)))
    t0 = _time.perf_counter()
    res = simulate_run(vol, folder / "SIM.h5", cfg, frames=frames, correction=False,
                       scene_path=scene, overwrite=True, progress=False)
    secs = _time.perf_counter() - t0
    with h5py.File(folder / "SIM.h5") as f:
        off = f["frame_offsets"][()]
        allpos = f["position"][()].astype(np.float64)
        fluid = [allpos[off[k]:off[k + 1]] for k in range(len(off) - 1)]
        out = {}
        for name, g in f["solids"].items():
            rec = {k: np.asarray(v[()], dtype=np.float64) for k, v in g.items()
                   if k in ("position", "velocity", "orientation", "angular_velocity",
                            "force", "body_particles")}
            rec.update({k: v for k, v in g.attrs.items()})
            out[name] = rec
        run = StageTankRun(time=np.asarray(f["time"][()], dtype=np.float64), solids=out,
                           fluid=fluid, spacing=spacing,
                           domain_max=np.asarray(f.attrs["domain_max"], dtype=np.float64),
                           result=res, seconds=secs,
                           sound_speed=float(f.attrs["sound_speed"]), simulate=simulate)
    return run
