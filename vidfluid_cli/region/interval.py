"""One video-frame interval of the active region (docs/region.md): SPH near the solids only.

:func:`advance_interval` is the simulate stage's one call per frame in ``simulate.region:
auto``. From the fluid of output frame k (the region's SPH particles and the video's particles
around them, as SIM.h5 holds it) it

1. recomputes the region: the columns within ``margin`` of every solid boundary particle and
   of every splash particle (origin 2), each at its position now and along its velocity over
   the interval (:mod:`.columns`);
2. takes the fluid of those columns as the SPH particles: what the region held last frame
   stays SPH, columns that joined it bring the video's particles of frame k (water entering
   the region is taken from the video); SPH particles in columns that left it are dropped
   (handed back: the video holds those columns from now on);
3. builds the shell, the video particles of frame k in the columns around the region, and
   advances the SPH particles by one interval with the solids' hook and the shell
   (:mod:`.shell`);
4. corrects them toward video frame k + 1 restricted to the region's columns (the caller's
   ``correct``, the full mode's correction on a smaller set);
5. returns the whole scene's fluid of frame k + 1: the corrected SPH particles in the region
   (and splash wherever it flies), and the video's particles of frame k + 1 everywhere else
   (origin 1).

With no solid and no splash the region is empty: frame k + 1 is video frame k + 1, copied.
Without a next video frame (past the end of the footage, or no correction) there is nothing
to take from the video: the region is the whole box and the interval is the full mode's.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from ..correct.merge import ORIGIN_SPLASH, ORIGIN_VIDEO
from ..grid.cellgrid import bounding_box
from ..sph.state import FluidState
from .columns import (ColumnGrid, band_normals, mark, near_columns, region_mask, shell_band,
                      swept_points)
from .shell import ShellHook, VideoShell, fill_gaps

STATE_FIELDS = ("position", "velocity", "mass", "density", "pressure", "acceleration", "origin",
                "active")


@dataclass
class RegionStats:
    """What the region did in one interval.

    Attributes
    ----------
    columns : int
        Columns in the region.
    sph : int
        SPH particles advanced (at the start of the interval).
    shell : int
        Shell (video boundary) particles.
    fluid : int
        Particles of the returned frame (region and video together).
    particle_steps : int
        ``sph`` x sub-steps: the work of the interval.
    walls : int
        Static wall particles the region's sub-steps merged (of the box's, near the region).
    whole : bool
        True when the region was the whole box (no next video frame).
    mask : (nx, ny) bool array
        The region's columns.
    video_tail : (M,) bool array or None
        Which rows of video frame k + 1 (its M particles, in order) end the returned fluid:
        its last ``video_tail.sum()`` particles are those rows as ``video_next`` gave them,
        origin 1, no density, pressure or acceleration, each of ``mass``. The stage uses it
        to make the frame durable by reference to the video's rows instead of copying them
        (store/simpartial.py). None when the fluid has no such tail (the whole box simulated).
    """

    columns: int = 0
    sph: int = 0
    shell: int = 0
    fluid: int = 0
    particle_steps: int = 0
    walls: int = 0
    whole: bool = False
    mask: np.ndarray = field(default=None, repr=False)  # type: ignore[assignment]
    video_tail: np.ndarray | None = field(default=None, repr=False)


def _subset(state: FluidState, mask: np.ndarray) -> FluidState:
    return FluidState(**{f: getattr(state, f)[mask] for f in STATE_FIELDS})


def _video_state(video: dict, mass: np.ndarray | float) -> FluidState:
    n = len(video["position"])
    return FluidState(video["position"], video["velocity"], np.broadcast_to(mass, (n,)),
                      origin=np.full(n, ORIGIN_VIDEO, np.uint8))


def _concat(a: FluidState, b: FluidState) -> FluidState:
    return FluidState(**{f: np.concatenate([getattr(a, f), getattr(b, f)])
                         for f in STATE_FIELDS})


def _columns(solver, video_position: np.ndarray) -> ColumnGrid:
    """The region's columns over the solver's box, centred on the video's lattice columns."""
    # the lowest x, y in one numba pass (numpy's axis-0 min of ~40k rows costs ~1 ms a frame)
    anchor = bounding_box(video_position)[0][:2] if len(video_position) else None
    return ColumnGrid.covering(solver.lo, solver.hi, solver.p.spacing, anchor=anchor)


def seeds(grid: ColumnGrid, state: FluidState, hook, duration: float
          ) -> tuple[np.ndarray, np.ndarray]:
    """The columns that seed the region: ((nx, ny) bool, (nx, ny) bool) for the solids'
    boundary particles and for the splash particles (origin 2), each now and along its
    velocity over the next ``duration`` s."""
    solid = np.zeros(grid.shape, dtype=bool)
    if hook is not None:
        bpos, bvel, _ = hook.boundary_particles()
        solid = mark(grid, swept_points(bpos, bvel, duration))
    splash = state.origin == ORIGIN_SPLASH
    drops = np.zeros(grid.shape, dtype=bool)
    if splash.any():
        drops = mark(grid, swept_points(state.position[splash], state.velocity[splash],
                                        duration))
    return solid, drops


def region_of(grid: ColumnGrid, state: FluidState, hook, duration: float, margin: float,
              support: float) -> np.ndarray:
    """(nx, ny) bool: the region's columns for the next interval.

    The columns within ``margin`` (m) of a solid, and within ``min(margin, support)`` of a
    splash particle. Origin 2 also flags the fluid the correction protects near a solid
    (within ``protect_radius``); those particles lie inside the solid's margin when the
    margin is at least the protect radius, so a splash particle adds columns only where it
    flies beyond it, and there one kernel support around it is enough: the SPH that catches
    the drop when it lands (with the full margin, the protected water alone grew the region
    by the protect radius all round: 172 columns instead of 113 around a probe in waves).
    """
    solid, drops = seeds(grid, state, hook, duration)
    region = region_mask(grid, solid, margin=margin)
    drops &= ~region
    if drops.any():
        region |= region_mask(grid, drops, margin=min(margin, support))
    return region


def advance_interval(solver, state: FluidState, hook, video_now: dict, video_next: dict | None,
                     *, duration: float, time: float, margin: float, mass: float,
                     correct: Callable[[FluidState, dict], dict] | None
                     ) -> tuple[FluidState, object, dict, RegionStats]:
    """Advance the fluid of one frame by one interval in the active region.

    Parameters
    ----------
    solver : WCSPHSolver or DFSPHSolver
        Made for the whole box; its ``advance(state, duration, hook, time=)`` runs the SPH.
    state : FluidState
        The whole fluid of output frame k (not modified).
    hook : StepHook or None
        The solids; None without solids.
    video_now : dict or None
        Video frame k: ``position``, ``velocity`` (M, 3) m, m/s (VOLUME.h5 frame k); unused
        (may be None) when ``video_next`` is None.
    video_next : dict or None
        Video frame k + 1 (``position``, ``velocity``, ``normal``, ``surface``), or None
        when there is none (then the region is the whole box).
    duration : float
        The interval, s.
    time : float
        Simulation time at frame k, s.
    margin : float
        Region margin around the solids and splash, m.
    mass : float
        Particle mass, kg (of the video particles that join the fluid).
    correct : callable or None
        ``correct(fluid, video) -> stats``: corrects ``fluid`` (a FluidState, in place) toward
        ``video`` (a dict like ``video_next``); None for no correction.

    Returns
    -------
    (FluidState, IntervalStats, dict, RegionStats)
        The whole fluid of frame k + 1, the solver's statistics (``None`` when nothing was
        simulated), the correction's statistics, and the region's.
    """
    rs = RegionStats()
    if video_next is None:
        # nothing to take from the video: the whole box is simulated, as in the full mode
        fluid = state.copy()
        stats = solver.advance(fluid, duration, hook, time=time)
        grid = _columns(solver, fluid.position)
        rs.columns = grid.shape[0] * grid.shape[1]
        rs.sph = rs.fluid = fluid.n
        rs.particle_steps = int(fluid.n) * int(stats.substeps)
        rs.whole = True
        rs.mask = np.ones(grid.shape, dtype=bool)
        return fluid, stats, {}, rs

    grid = _columns(solver, video_now["position"])
    region = region_of(grid, state, hook, duration, margin, solver.h)
    rs.mask = region
    rs.columns = int(region.sum())
    flat = region.ravel()
    cols_next = grid.index(video_next["position"])
    vnext_in = flat[cols_next]
    if not region.any():
        # no solid, no splash: the footage is the fluid (the cost of a copy)
        fluid = _video_state(video_next, mass)
        rs.fluid = fluid.n
        rs.video_tail = np.ones(fluid.n, dtype=bool)
        return fluid, None, {}, rs

    inside = flat[grid.index(state.position)]
    fluid = _subset(state, inside)
    fluid.active[:] = True
    band = shell_band(region, grid.spacing, solver.h).ravel()
    cols_now = grid.index(video_now["position"])
    in_band = band[cols_now]
    spos, svel = video_now["position"][in_band], video_now["velocity"][in_band]
    extra_p, extra_v, extra_w = fill_gaps(spos, svel, cols_now[in_band],
                                          spacing=solver.p.spacing, bed_z=float(solver.lo[2]))
    psi = (mass / solver.p.rho0) * np.concatenate([np.ones(len(spos)), extra_w])
    spos, svel = np.concatenate([spos, extra_p]), np.concatenate([svel, extra_v])
    # the shell's search in frame k + 1 reads only the columns near its particles' paths (the
    # same nearest particles: a subset in order keeps the lowest-index ties)
    search = 2.0 * solver.p.spacing
    near = near_columns(grid, spos + duration * svel, search).ravel()[cols_next]
    shell = VideoShell.from_frames(spos, svel, video_next["position"][near],
                                   np.asarray(video_next["velocity"])[near],
                                   psi=psi, duration=duration, search=search,
                                   normal=band_normals(region).reshape(-1, 3)[grid.index(spos)])
    rs.sph, rs.shell = fluid.n, len(shell)
    # the box's walls far from the region cannot reach its fluid: the solver merges only
    # those near the region and its shell into each sub-step's boundary (bit-identical)
    restrict = getattr(solver, "restrict_walls", None)
    if restrict is not None:
        rs.walls = restrict(np.concatenate([fluid.position, spos]))
    try:
        stats = solver.advance(fluid, duration, ShellHook(hook, shell), time=time)
    finally:
        if restrict is not None:
            restrict(None)
    rs.particle_steps = int(rs.sph) * int(stats.substeps)

    cstats: dict = {}
    if correct is not None:
        sub = {k: np.asarray(v)[vnext_in] for k, v in video_next.items()}
        cstats = correct(fluid, sub)
    # outside the region the video's frame k + 1 holds the water; an SPH particle that ended
    # there is dropped unless it flies (splash), or it would double the footage's water
    keep = flat[grid.index(fluid.position)] | (fluid.origin == ORIGIN_SPLASH)
    if not keep.all():
        fluid = _subset(fluid, keep)
    outside = {k: np.asarray(video_next[k])[~vnext_in] for k in ("position", "velocity")}
    out = _concat(fluid, _video_state(outside, mass))
    rs.fluid = out.n
    rs.video_tail = ~vnext_in
    return out, stats, cstats, rs


def margin_metres(margin_radii: float, particle_radius: float) -> float:
    """The region margin in m from ``simulate.region_margin`` (particle radii R) and R (m)."""
    if not (math.isfinite(margin_radii) and margin_radii >= 0):
        raise ValueError(f"region margin = {margin_radii!r} R, expected >= 0")
    return float(margin_radii) * float(particle_radius)


def label_frame(solver, state: FluidState, hook, duration: float, margin: float) -> np.ndarray:
    """Flag output frame 0 for the auto region (in place): particles outside the first
    interval's region get origin 1 (the video's), those inside keep theirs (0, the SPH's
    start). Returns the region mask (nx, ny) bool."""
    grid = _columns(solver, state.position)
    region = region_of(grid, state, hook, duration, margin, solver.h)
    outside = ~region.ravel()[grid.index(state.position)]
    state.origin[outside] = ORIGIN_VIDEO
    return region
