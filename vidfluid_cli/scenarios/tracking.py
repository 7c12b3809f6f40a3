"""Tracking experiment: SPH with and without correction against exact wave frames.

The validation behind the issue's tracking acceptance, shared by
``tests/test_scenarios_tracking.py`` and ``benchmarks/bench_correct_tracking.py``. It drives
:class:`~vidfluid_cli.sph.solver.WCSPHSolver` directly (one video-frame interval, then
:func:`correct_toward_video` toward the next frame), the way the simulate stage does, with video frames from :func:`~vidfluid_cli.synthetic.lattice.
wave_lattice` (exact linear waves, so the 'video' is the truth) and, optionally, a kinematic ball
pushed through the surface as the solid. Solver and correction settings are the simulate
stage's own (:func:`~vidfluid_cli.stages.simulate.solver_params` and
:func:`~vidfluid_cli.stages.simulate.correction_params` of a :class:`SimulateConfig`).

Surface measure: the highest fluid particle in each video lattice column (width 2R) against the
video's surface particle of that column; RMS over the columns, m.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from ..config import SimulateConfig
from ..correct import correct_toward_video
from ..sph.boundary_akinci2012 import boundary_volumes
from ..sph.constants import G
from ..sph.kernels import KERNEL_IDS
from ..sph.solver import WCSPHSolver, expected_speed
from ..sph.state import FluidState
from ..stages.simulate import correction_params, solver_params
from ..synthetic import LinearWaves, Wave
from ..synthetic.lattice import LatticeFrame, wave_lattice


@dataclass
class KinematicBall:
    """A ball of boundary particles moving at a prescribed velocity (a StepHook).

    The fluid sees it through the Akinci boundary terms; nothing acts back on it. It stands in
    for a rigid body in the correction's experiments (the rigid-body coupling is tested
    elsewhere). Positions m, velocity m/s.
    """

    offsets: np.ndarray
    psi: np.ndarray
    centre: np.ndarray
    speed: np.ndarray
    stop_z: float

    @classmethod
    def make(cls, centre, radius: float, spacing: float, h: float, kernel: int,
             velocity, stop_z: float) -> "KinematicBall":
        n = int(np.ceil(radius / spacing))
        g = np.mgrid[-n:n + 1, -n:n + 1, -n:n + 1].reshape(3, -1).T * spacing
        r = np.linalg.norm(g, axis=1)
        # a shell two spacings thick: the fluid only ever sees the outer layers
        off = g[(r <= radius) & (r > radius - 2 * spacing)].astype(np.float64)
        return cls(off, boundary_volumes(off, h, kernel), np.asarray(centre, float),
                   np.asarray(velocity, float), float(stop_z))

    def positions(self) -> np.ndarray:
        return self.centre + self.offsets

    def _velocity(self) -> np.ndarray:
        return self.speed if self.centre[2] > self.stop_z else np.zeros(3)

    def boundary_particles(self):
        pos = self.positions()
        return pos, np.broadcast_to(self._velocity(), pos.shape).copy(), self.psi

    def apply(self, fluid, boundary_force, dt: float) -> None:
        self.centre = self.centre + self._velocity() * dt

    def max_speed(self) -> float:
        return float(np.linalg.norm(self._velocity()))

    def state(self) -> dict:
        return {"centre": self.centre.copy()}

    def restore(self, state: dict) -> None:
        self.centre = np.asarray(state["centre"], float)


@dataclass
class TrackingScene:
    """A small wave scene (image units as in :mod:`vidfluid_cli.synthetic.waves`)."""

    rows: int = 40
    cols: int = 60
    meters_per_pixel: float = 0.005
    bed_depth_m: float = 0.06
    radius_px: float = 1.0
    fps: float = 30.0
    waves: list = field(default_factory=lambda: [Wave(2.0, 50.0, 15.0), Wave(1.0, 35.0, 100.0)])

    @property
    def radius(self) -> float:
        """Particle radius R, m."""
        return self.radius_px * self.meters_per_pixel

    def linear_waves(self) -> LinearWaves:
        s = self.meters_per_pixel
        return LinearWaves(list(self.waves), depth_px=self.bed_depth_m / s, g_px=G / s)

    def frame(self, k: int) -> LatticeFrame:
        return wave_lattice(self.linear_waves(), k / self.fps, rows=self.rows, cols=self.cols,
                            meters_per_pixel=self.meters_per_pixel,
                            bed_depth_m=self.bed_depth_m, radius_px=self.radius_px)

    def domain(self) -> tuple[np.ndarray, np.ndarray]:
        f = self.frame(0)
        r = self.radius
        lo = f.position.min(axis=0) - r
        hi = f.position.max(axis=0) + r
        lo[2] = 0.0
        hi[2] = 2.5 * self.bed_depth_m
        return lo, hi


def surface_error(position: np.ndarray, video: LatticeFrame, radius: float,
                  exclude_centre: np.ndarray | None = None,
                  exclude_radius: float = 0.0) -> tuple[float, int]:
    """RMS height difference (m) of the highest fluid particle per video column, and the number
    of video columns without any fluid particle (excluded from the RMS).

    Columns whose horizontal distance to ``exclude_centre`` is below ``exclude_radius`` (m) are
    left out (the far-from-the-solid measure).
    """
    top = video.position[video.surface]
    step = 2.0 * radius
    x0, y0 = top[:, 0].min(), top[:, 1].min()
    ix = np.rint((top[:, 0] - x0) / step).astype(np.int64)
    iy = np.rint((top[:, 1] - y0) / step).astype(np.int64)
    nx, ny = ix.max() + 1, iy.max() + 1
    px = np.rint((position[:, 0] - x0) / step).astype(np.int64)
    py = np.rint((position[:, 1] - y0) / step).astype(np.int64)
    ok = (px >= 0) & (px < nx) & (py >= 0) & (py < ny)
    best = np.full(nx * ny, -np.inf)
    np.maximum.at(best, px[ok] * ny + py[ok], position[ok, 2])
    sim = best[ix * ny + iy]
    use = np.ones(len(top), bool)
    if exclude_centre is not None:
        use = np.hypot(top[:, 0] - exclude_centre[0], top[:, 1] - exclude_centre[1]) >= exclude_radius
    have = use & np.isfinite(sim)
    err = sim[have] - top[have, 2]
    return float(np.sqrt(np.mean(err ** 2))) if have.any() else float("nan"), int(np.sum(use & ~np.isfinite(sim)))


@dataclass
class TrackingRun:
    """Per-frame record of :func:`run_tracking` (arrays of length ``frames``)."""

    error_before: np.ndarray   # RMS surface error after the SPH interval, before correcting, m
    error_after: np.ndarray    # ... after correcting (== before without correction), m
    error_far: np.ndarray      # before correcting, columns farther than exclude radius, m
    error_no_splash: np.ndarray  # before correcting, particles not flagged splash (origin != 2)
    count: np.ndarray          # fluid particles after the frame
    video_count: np.ndarray    # particles of the video frame
    splash_near_solid: np.ndarray  # origin-2 particles within 3 ball radii of the ball
    sph_seconds: np.ndarray
    correct_seconds: np.ndarray
    stats: list


def run_tracking(scene: TrackingScene, frames: int, *, correction: bool,
                 simulate: SimulateConfig | None = None, ball: dict | None = None,
                 sound_speed: float | None = None) -> TrackingRun:
    """Simulate ``frames`` video-frame intervals of ``scene`` from its frame 0.

    ``simulate``: the ``simulate`` config section whose solver and correction settings are used
    (default: the shipped defaults). ``ball``: ``dict(centre=(3,), radius=m, velocity=(3,),
    stop_z=m[, exclude=m])`` adds a kinematic ball; ``error_far`` leaves out the columns within
    ``exclude`` (default: ball radius + ``simulate.correct.splash_radius`` R) of it
    horizontally.
    """
    sim = simulate or SimulateConfig()
    corr = correction_params(sim)
    r = scene.radius
    f0 = scene.frame(0)
    lo, hi = scene.domain()
    c = sound_speed or 10 * expected_speed(f0.position, f0.velocity, 0.0)
    # the simulate stage's own solver settings, so the experiment measures what users run
    params = solver_params(sim, spacing=2 * r, sound_speed=c)
    solver = WCSPHSolver(lo, hi, params)
    hook = None
    if ball is not None:
        hook = KinematicBall.make(ball["centre"], ball["radius"], 2 * r, solver.h,
                                  KERNEL_IDS[params.kernel], ball["velocity"], ball["stop_z"])
    state = FluidState(f0.position, f0.velocity, solver.mass)
    rec = {k: [] for k in ("eb", "ea", "ef", "ens", "n", "nv", "sp", "ts", "tc")}
    stats = []
    dt = 1.0 / scene.fps
    for k in range(frames):
        t0 = time.perf_counter()
        solver.advance(state, dt, hook, time=k * dt)
        rec["ts"].append(time.perf_counter() - t0)
        video = scene.frame(k + 1)
        centre = hook.centre if hook is not None else None
        # the solid's zone of influence: its radius plus the splash radius, beyond which the
        # correction lets the video win (the far-from-the-solid measure)
        excl = (ball.get("exclude", ball["radius"] + corr.splash_radius * r)
                if ball is not None else 0.0)
        rec["eb"].append(surface_error(state.position, video, r)[0])
        rec["ef"].append(surface_error(state.position, video, r, centre, excl)[0])
        rec["ens"].append(surface_error(state.position[state.origin != 2], video, r)[0])
        tc = 0.0
        if correction:
            solid = hook.positions() if hook is not None else None
            t0 = time.perf_counter()
            res = correct_toward_video(state.position, state.velocity, video.position,
                                       video.velocity, video.normal, video.surface,
                                       particle_radius=r, params=corr, solid_positions=solid,
                                       acceleration=state.acceleration, origin=state.origin)
            tc = time.perf_counter() - t0
            state = FluidState(res.position, res.velocity, solver.mass,
                               acceleration=res.acceleration, origin=res.origin)
            stats.append(res.stats)
        rec["tc"].append(tc)
        rec["ea"].append(surface_error(state.position, video, r)[0])
        rec["n"].append(state.n)
        rec["nv"].append(len(video.position))
        if hook is not None:
            near = np.linalg.norm(state.position - hook.centre, axis=1) < 3 * ball["radius"]
            rec["sp"].append(int(np.sum(near & (state.origin == 2))))
        else:
            rec["sp"].append(0)
    a = {k: np.asarray(v) for k, v in rec.items()}
    return TrackingRun(a["eb"], a["ea"], a["ef"], a["ens"], a["n"], a["nv"], a["sp"], a["ts"], a["tc"],
                       stats)
