"""Stage ``simulate``: VOLUME.h5 → SIM.h5 (contract.md), WCSPH + moving solids + correction.

Each finished frame is made durable in the sidecar ``SIM.h5.partial/`` (one small file per frame,
renamed in; :mod:`vidfluid_cli.store.simpartial`) and SIM.h5 is assembled from it at the end, so
a run killed at any moment keeps every finished frame and ``--resume`` (and ``vidfluid run``)
continues it; the file layout, the resume slots and the skip-or-resume-or-refuse rule live in
:mod:`vidfluid_cli.store`. Since every sub-step depends only on the state in the last slot (the
adaptive step is recomputed from it, the neighbour sort is stable and the parallel loops gather
per particle), a continued run is bit-identical to an uninterrupted one.

``simulate.region: auto`` (the default, with correction on) runs the SPH only in the columns
near the solids and splash and takes the rest of every frame from the video: one call per
frame to :func:`vidfluid_cli.region.advance_interval` (docs/region.md); ``full``, and any run
without correction, simulates the whole box.
"""
from __future__ import annotations

import contextlib
import dataclasses

import logging
import math
import sys
import time
from pathlib import Path
from typing import Callable

import numpy as np
from tqdm import tqdm

from ..config import Config, to_dict
from ..config_scene import mesh_inputs, scene_solids
from ..correct import CorrectionParams, correct_toward_video
from ..correct.merge import ORIGIN_VIDEO
from ..errors import ConfigError, InputError, RunFailure
from ..grid.cellgrid import GridTooLarge
from ..limits import check_allocation, memory_budget
from ..region import advance_interval, label_frame, margin_metres
from ..rigid import load_scene
from ..rigid.placement import PlacementError, place_solids
from ..sph.solver import RHO0, BlowUp, SolverParams, WCSPHSolver, expected_speed  # noqa: F401
from ..sph.solver_dfsph import DFSPHParams
from ..sph.solvers import make_solver
from ..sph.state import FluidState
from ..store import describe_inputs, open_stage, require_finite, simpartial
from ..store.simfile import STATE_FIELDS
from ..volume.checks import scan_rows
from . import StageResult
from .banks import add_bank_walls, read_volume_mask

log = logging.getLogger(__name__)

#: Bytes per SPH neighbour-grid cell (cell_start of the fluid and the boundary sort, int64).
BYTES_PER_GRID_CELL = 24
#: Bytes per wall or solid sample while it is built and sorted (float64 positions, velocities,
#: normals, psi, sort keys and the meshgrid temporaries).
BYTES_PER_SAMPLE = 160


# --------------------------------------------------------------------------- inputs
def _read_volume(path: Path, keep: "_KeptRows | None" = None):
    """VOLUME.h5's attributes (``info``), frame 0's positions and velocities (N, 3) float64,
    the file checked first (:func:`_require_sound_frames`, whose row blocks go to ``keep``)."""
    vol = open_stage(path, "volumize")
    try:
        a = vol.attrs
        info = dict(fps=vol.fps, meters_per_pixel=vol.meters_per_pixel, rows=vol.rows,
                    cols=vol.cols, n_frames=vol.n_frames,
                    particle_radius=float(a["particle_radius"]),
                    domain_min=np.asarray(a["domain_min"], dtype=np.float64),
                    domain_max=np.asarray(a["domain_max"], dtype=np.float64),
                    bed_depth_m=float(a.get("bed_depth_m", np.nan)))
        info["volume_top"] = float(info["domain_max"][2])
        info["water_mask"], info["particle_radius_px"] = read_volume_mask(vol, path, info)
        sl = vol.frame_slice(0)
        pos = vol["position"][sl].astype(np.float64)
        vel = vol["velocity"][sl].astype(np.float64)
        info["frame_offsets"], info["fastest"] = _require_sound_frames(
            vol, info["domain_min"], info["domain_max"], kept=keep)
    finally:
        vol.close()
    if len(pos) == 0:
        raise InputError(f"{path}: position: frame 0 holds no particles")
    _require_spread(pos, info["particle_radius"], path)
    return info, pos, vel


#: most particles of frame 0 that one cube of side 2R (the spacing) may hold: volumize's
#: lattice puts one there (up to 8 where the cube straddles lattice points) and the blow-up
#: limit (density 1.5 rho0) about two; more is not a fluid at that spacing but stacked or
#: unwritten particles (a file declaring 10^6 particles it never wrote reads as 10^6 copies of
#: the origin), whose neighbour loops are quadratic
MAX_PER_SPACING_CUBE = 16


def _require_spread(pos: np.ndarray, radius: float, path: Path) -> None:
    """Refuse a frame 0 whose particles (N, 3) m pile up beyond :data:`MAX_PER_SPACING_CUBE`
    in one cube of side 2 ``radius`` (m)."""
    if len(pos) <= MAX_PER_SPACING_CUBE:
        return
    cubes = np.floor((pos - pos.min(axis=0)) / (2.0 * radius)).astype(np.int64)
    _, counts = np.unique(cubes, axis=0, return_counts=True)
    worst = int(counts.max())
    if worst > MAX_PER_SPACING_CUBE:
        raise InputError(f"{path}: position: {worst} particles of frame 0 lie in one cube of "
                         f"side 2 particle_radius = {2 * radius:.4g} m (at most "
                         f"{MAX_PER_SPACING_CUBE} make a fluid at that spacing): overlapping "
                         f"or unwritten particles")


def _require_sound_frames(vol, lo: np.ndarray, hi: np.ndarray, block: int = 1 << 18,
                          kept: "_KeptRows | None" = None) -> tuple[np.ndarray, np.ndarray]:
    """Refuse NaN/inf in any frame of VOLUME.h5, and positions outside the box ``lo``..``hi``
    (m), naming the first bad frame and dataset.

    Returns ``frame_offsets`` (F + 1,) int64 and each frame's fastest particle speed (F,) m/s
    (what the velocity cap needs to know whether a frame can be copied as it is stored).

    Checked once when the file is opened, before any work: the correction reads frame k + 1
    only after k intervals were simulated, so a bad late frame would otherwise fail minutes in
    (or feed NaN into ICP, or one particle 10^17 m away into its grid). Read in blocks of rows,
    so memory stays bounded; the blocks go to ``kept`` (:class:`_KeptRows`, which holds the
    first of them, up to its limit, for the run's frame reads).
    """
    offsets = np.asarray(vol["frame_offsets"][()], dtype=np.int64)
    if kept is not None:
        kept.set_offsets(offsets)

    def frame_of(row: int) -> int:
        return int(np.searchsorted(offsets, row, side="right")) - 1

    fastest = np.zeros(max(len(offsets) - 1, 0))
    lo, hi = (np.ascontiguousarray(x, dtype=np.float64) for x in (lo, hi))
    none = np.zeros(0)

    for name in ("position", "velocity", "normal"):
        if name not in vol:
            continue
        ds = vol[name]
        for start in range(0, ds.shape[0], block):
            rows = ds[start:start + block]
            if kept is not None:
                kept.offer(name, start, rows)
            rows = rows.reshape(len(rows), -1)
            if rows.dtype not in (np.float32, np.float64):  # the kernel's two (native order)
                rows = rows.astype(np.float64)
            # one pass of a numba kernel (finite, inside the box, speeds), not numpy's six
            speed = np.empty(len(rows)) if name == "velocity" else none
            bad, out = scan_rows(rows, lo, hi, name == "position", speed)
            if bad >= 0:
                require_finite(np.array([np.nan]), vol.path, name, frame_of(start + bad))
            if out >= 0:
                k = frame_of(start + out)
                raise InputError(f"{vol.path}: position: particles of frame {k} lie "
                                 f"outside the box domain_min..domain_max")
            if name == "velocity" and len(rows):
                # the fastest speed of each frame the block touches
                k0, k1 = frame_of(start), frame_of(start + len(rows) - 1)
                cuts = np.clip(offsets[k0:k1 + 1] - start, 0, len(rows))
                cuts[0] = 0
                keep = cuts < len(rows)
                top = np.maximum.reduceat(speed, cuts[keep])
                ks = np.arange(k0, k1 + 1)[keep]
                fastest[ks] = np.maximum(fastest[ks], top)
    return offsets, fastest


def _check_memory(path: Path, info: dict, spacing: float, support: float, solids,
                  scene_src: str) -> float:
    """Refuse (exit 2) a box wall or solid whose particle samples exceed the memory budget;
    returns the box walls' bytes (the neighbour grid gets the budget they leave).

    The counts are those of the samplers (``sph.boundary_akinci2012.sample_box``: ``layers``
    shells of the box at the spacing; ``rigid.sampling``: the solid's lattice), computed in
    closed form before anything is allocated. The neighbour grid is capped in the solver
    (``SolverParams.max_grid_cells``).
    """
    s = spacing
    layers = max(1, math.ceil(support / s))
    ext = (np.asarray(info["domain_max"]) - np.asarray(info["domain_min"])) / s + 2 * layers
    shell = float(np.prod(ext)) - float(np.prod(np.maximum(ext - 2 * layers, 0)))
    check_allocation(shell, BYTES_PER_SAMPLE, what=f"the box walls ({shell:.3g} boundary "
                     f"particles at spacing {s:.3g} m)",
                     where=f"{path}: domain_min/domain_max",
                     fix="use a smaller box or a larger particle_radius")
    for sp in solids:
        if sp.shape == "box":
            n = float(np.prod(np.maximum(np.round(np.asarray(sp.size, float) / s), 1)))
        elif sp.shape == "sphere":
            n = float(2 * math.ceil(sp.radius / s) + 1) ** 3
        else:
            v = np.asarray(sp.mesh_vertices, float)
            n = float(np.prod(np.ceil((v.max(axis=0) - v.min(axis=0)) / s) + 1))
        check_allocation(n, BYTES_PER_SAMPLE, what=f"solid '{sp.name}' ({n:.3g} particles at "
                         f"spacing {s:.3g} m)", where=f"{scene_src}: solids: {sp.name}",
                         fix="make the solid smaller (size/radius/scale) or the particles larger")
        if sp.fixed or sp.motion_times is not None:
            continue  # no wall contact: an obstacle may reach beyond the box (a pier, a weir)
        # A free solid is kept inside the box by wall contacts; one that cannot fit in any
        # orientation touches the walls with its whole shell at every sub-step, forever.
        if sp.shape == "box":
            ext = np.sort(np.asarray(sp.size, float))
        elif sp.shape == "sphere":
            ext = np.full(3, 2.0 * sp.radius)
        else:
            v = np.asarray(sp.mesh_vertices, float)
            ext = np.sort(v.max(axis=0) - v.min(axis=0))
        box = np.asarray(info["domain_max"]) - np.asarray(info["domain_min"])
        if ext[0] > box.min() or ext[-1] > float(np.linalg.norm(box)):
            raise InputError(f"{scene_src}: solids: {sp.name}: a free solid of extents "
                             f"{np.round(ext, 4).tolist()} m cannot fit in the fluid's box "
                             f"{np.round(box, 4).tolist()} m (domain_min..domain_max of "
                             f"{path.name}); make it smaller, or fixed: true")
    return shell * BYTES_PER_SAMPLE


#: bytes of VOLUME.h5's rows that the check (:func:`_require_sound_frames`) keeps for the run's
#: frame reads (:class:`_KeptRows`; at most an eighth of the memory budget): a paper-scale
#: clip's 50 frames of positions, velocities and normals are 67 MB
KEEP_VOLUME_BYTES = 128 << 20


class _KeptRows:
    """The first blocks of rows of VOLUME.h5's ``position``, ``velocity`` and ``normal`` as the
    check read them (stored dtype), so that the run's frame reads do not read and decompress
    them a second time (decompressing is most of a frame read: ~5 ms a paper-scale frame).

    Each dataset keeps its blocks from row 0 on while its share (``limit`` / 3 bytes) lasts;
    frames are read in increasing order, and a block is dropped once the frame read passes
    it, so the memory held shrinks as the run goes on and never exceeds ``limit``. A frame
    outside the kept rows is read from the file, as before.

    Parameters
    ----------
    limit : int
        Bytes at most, over the three datasets.
    frames : int, optional
        The run's last frame (its interval count, ``--frames``): the blocks of later rows,
        which no frame read asks for, are not kept. Default: every frame.
    """

    NAMES = ("position", "velocity", "normal")

    def __init__(self, limit: int, frames: int | None = None) -> None:
        self.share = max(int(limit), 0) // len(self.NAMES)
        self.frames = frames
        self.stop_row: int | None = None  # rows from here on are not kept (set_offsets)
        self.blocks: dict[str, list[tuple[int, np.ndarray]]] = {n: [] for n in self.NAMES}
        self.nbytes = dict.fromkeys(self.NAMES, 0)
        self._closed: set[str] = set()  # a block was refused: no later one (rows from 0 on)

    def set_offsets(self, offsets: np.ndarray) -> None:
        """VOLUME.h5's ``frame_offsets`` (F + 1,): the rows of frames beyond ``frames`` are
        not kept."""
        if self.frames is not None and len(offsets):
            self.stop_row = int(offsets[min(max(int(self.frames), 0) + 1, len(offsets) - 1)])

    def offer(self, name: str, start: int, rows: np.ndarray) -> None:
        """Rows ``start``.. of dataset ``name`` as read, kept while ``name``'s share lasts."""
        if name not in self.blocks or name in self._closed:
            return
        if self.stop_row is not None and start >= self.stop_row:
            return
        if self.nbytes[name] + rows.nbytes > self.share:
            self._closed.add(name)
            return
        self.blocks[name].append((int(start), rows))
        self.nbytes[name] += rows.nbytes

    def clear(self) -> None:
        """Drop every kept block."""
        for name in self.NAMES:
            self.blocks[name].clear()
            self.nbytes[name] = 0

    def take(self, name: str, a: int, b: int) -> np.ndarray | None:
        """Rows ``a``..``b`` of ``name`` as stored, or None where they are not all kept; the
        blocks wholly before row ``a`` are dropped."""
        blocks = self.blocks.get(name)
        if not blocks:
            return None
        while blocks and blocks[0][0] + len(blocks[0][1]) <= a:
            self.nbytes[name] -= blocks.pop(0)[1].nbytes
        if not blocks or blocks[0][0] > a:
            return None
        parts = []
        for start, rows in blocks:
            if start >= b:
                break
            parts.append(rows[max(a - start, 0):b - start])
        if sum(len(p) for p in parts) != b - a:
            return None
        return parts[0] if len(parts) == 1 else np.concatenate(parts)


class _VolumeFrames:
    """VOLUME.h5's frames for one run of the stage, read through one open reader.

    The file is checked against the contract once, and HDF5's chunk cache lives with the open
    datasets, so a chunk two consecutive frames share (a 65536-row chunk holds one and a half
    paper-scale frames) is decompressed once; opening the file for every frame checked it and
    decompressed the shared chunk again. Opened at the first read (a run that only copies the
    footage by reference reads none); :meth:`close` at the end of the run.
    """

    def __init__(self, path: Path, kept: _KeptRows | None = None) -> None:
        self.path = path
        self._vol = None
        self.kept = kept

    def read(self, k: int, *, surface: bool = True) -> dict[str, np.ndarray]:
        """Frame ``k``: position, velocity and, with ``surface``, normal and surface flags (the
        correction's; copying the footage needs only the first two)."""
        if self._vol is None:
            self._vol = open_stage(self.path, "volumize")
        vol = self._vol
        sl = vol.frame_slice(k)

        def rows(name: str) -> np.ndarray:
            # the rows the check kept (as stored), else the file's
            got = None if self.kept is None else self.kept.take(name, sl.start, sl.stop)
            return (vol[name][sl] if got is None else got).astype(np.float64)

        out = {"position": rows("position"), "velocity": rows("velocity")}
        n = len(out["position"])
        if not surface:
            return out
        out["normal"] = rows("normal") if "normal" in vol else np.zeros((n, 3))
        out["surface"] = (vol["surface"][sl].astype(bool) if "surface" in vol
                          else np.zeros(n, dtype=bool))
        return out

    def close(self) -> None:
        if self._vol is not None:
            self._vol.close()
            self._vol = None


# --------------------------------------------------------------------------- the stage
def solver_params(sc, *, spacing: float, sound_speed: float,
                  av_sound_speed: float | None = None) -> SolverParams:
    """The solver's parameters from the ``simulate`` config section.

    Parameters
    ----------
    sc : SimulateConfig
    spacing : float
        Particle spacing 2R, m.
    sound_speed : float
        m/s.
    av_sound_speed : float, optional
        The sound speed the artificial viscosity's alpha refers to, m/s (the fluid's own
        10 x expected speed, before solids raise ``sound_speed``); default ``sound_speed``.
    """
    return SolverParams(spacing=spacing, smoothing=sc.smoothing_length, kernel=sc.kernel,
                        boundary=sc.boundary, cfl=sc.cfl, dt_max=sc.dt_max,
                        adaptive=sc.adaptive_dt, sound_speed=sound_speed,
                        viscosity=sc.viscosity, viscosity_model=sc.viscosity_model,
                        artificial_viscosity=sc.artificial_viscosity,
                        wall_pressure=sc.wall_pressure,
                        gradient_correction=sc.gradient_correction,
                        wall_viscosity=sc.wall_viscosity,
                        max_density_ratio=sc.max_density_ratio, av_sound_speed=av_sound_speed,
                        neighbour_skin=sc.neighbour_skin,
                        max_grid_cells=max(int(memory_budget() // BYTES_PER_GRID_CELL), 1))


def dfsph_params(sc) -> DFSPHParams:
    """The DFSPH solver's own parameters from the ``simulate`` config section.

    Parameters
    ----------
    sc : SimulateConfig
    """
    return DFSPHParams(cfl=sc.dfsph_cfl, dt_max=sc.dfsph_dt_max, tolerance=sc.dfsph_tolerance)


def sound_speeds(sc, position: np.ndarray, velocity: np.ndarray, bed_z: float,
                 solid_speed: float = 0.0) -> tuple[float, float]:
    """The sound speeds the stage runs a scene at, m/s: ``(c, c_flow)``.

    ``c_flow`` is 10 x the fluid's expected speed (:func:`~..sph.solver.expected_speed`: free
    fall from its top above ``bed_z`` m, or its fastest particle), ``c`` the solver's:
    ``simulate.sound_speed`` when set, else ``c_flow`` raised to 10 x the fastest solid's
    ``solid_speed`` m/s. The artificial viscosity keeps ``c_flow`` (``solver_params``'s
    ``av_sound_speed``): a fast solid raises c, not the water's viscosity.

    Parameters
    ----------
    sc : SimulateConfig
    position, velocity : (N, 3) float arrays
        The fluid at the start, m and m/s.
    bed_z : float
    solid_speed : float
    """
    c_flow = 10.0 * expected_speed(position, velocity, bed_z)
    return float(sc.sound_speed or max(c_flow, 10.0 * solid_speed)), float(c_flow)


def build_solver(sc, domain_min, domain_max, params: SolverParams):
    """The pressure solver ``simulate.solver`` names, in the box [domain_min, domain_max] m, with
    ``params`` (:func:`solver_params`): how the stage, and every benchmark that reports the
    stage's figures, builds it."""
    return make_solver(sc.solver, domain_min, domain_max, params, dfsph_params(sc))


def correction_params(sc) -> CorrectionParams:
    """The correction's parameters from the ``simulate`` config section (``sc.correct``).

    Parameters
    ----------
    sc : SimulateConfig
    """
    c = sc.correct
    return CorrectionParams(match_radius=c.match_radius, drop_radius=c.drop_radius,
                            protect_radius=c.protect_radius, splash_radius=c.splash_radius,
                            icp_max_iterations=c.icp_max_iterations,
                            icp_tolerance=c.icp_tolerance, icp_apply=c.icp_apply,
                            merge_position=c.merge_position,
                            fill_protected=c.fill_protected,
                            min_matched_fraction=c.min_matched_fraction)


#: with the correction on, the fluid's velocity is the video's estimate: speeds above this many
#: sqrt(g H) (Froude 2, beyond any flow the video stages can see) are capped, so that a runaway
#: estimate sets neither the sound speed nor the time step (issue 14)
SOUND_SPEED_MAX_FROUDE = 2.0


def _speed_cap(position: np.ndarray, bed_z: float) -> float:
    """SOUND_SPEED_MAX_FROUDE sqrt(g H), m/s (H: the fluid's height above the bed, m)."""
    from ..sph.constants import G
    height = max(float(position[:, 2].max() - bed_z), 0.0) if len(position) else 0.0
    return SOUND_SPEED_MAX_FROUDE * math.sqrt(G * height)


def _bounded_velocity(velocity: np.ndarray, cap: float, *, what: str,
                      warned: list[bool]) -> np.ndarray:
    """Velocities (N, 3) m/s with speeds above ``cap`` scaled down to it; the first capping of a
    run warns (``warned`` holds whether it did), later ones log at debug level."""
    if not len(velocity) or cap <= 0:
        return velocity
    speed = np.sqrt((np.asarray(velocity, np.float64) ** 2).sum(axis=1))
    fastest = float(speed.max())
    if fastest <= cap:
        return velocity
    say = log.debug if warned[0] else log.warning
    say("%s: fluid speeds up to %.3g m/s exceed %.0f sqrt(g H) = %.3g m/s, the fastest flow the "
        "video plausibly shows; capped there, and the sound speed is set for %.3g m/s (check "
        "the velocity stage's plausibility warning)", what, fastest, SOUND_SPEED_MAX_FROUDE, cap,
        cap)
    warned[0] = True
    scale = np.minimum(1.0, cap / np.maximum(speed, 1e-300))[:, None]
    return (velocity * scale).astype(velocity.dtype, copy=False)


def run(input_path: Path, output_path: Path, cfg: Config, *, overwrite: bool = False,
        resume: bool = False, frames: int | None = None, correction: bool | None = None,
        scene_path: Path | None = None, corrector: Callable | None = None, hook=None,
        progress: bool = True, replace_stale: bool = False) -> StageResult:
    """Simulate VOLUME.h5 into SIM.h5.

    Parameters
    ----------
    input_path, output_path : Path
        VOLUME.h5 (volumize stage file, hand-written ones included) and SIM.h5.
    cfg : Config
        Reads ``cfg.simulate``.
    overwrite : bool
        Simulate from frame 0 whatever SIM.h5 holds (``--overwrite``).
    resume : bool
        Continue an interrupted (or shorter) SIM.h5 of the same inputs and parameters from its
        last complete frame (``--resume``); a SIM.h5 with more frames done than asked for is
        refused, never truncated.
    frames : int, optional
        Video-frame intervals to simulate (``--frames``); default ``simulate.frames``, else the
        volume's frame count - 1.
    correction : bool, optional
        Override ``simulate.correction`` (``--no-correction`` passes False).
    scene_path : Path, optional
        Solids YAML, or a CONFIG.yaml whose ``simulate.scene`` is used (``--scene``); default
        the ``simulate.scene`` section of ``cfg``.
    corrector : callable, optional
        Stand-in for ``vidfluid_cli.correct.correct_toward_video`` (tests inject one).
    hook : StepHook, optional
        Moving solids built by the caller instead of from the scene.
    replace_stale : bool
        Replace a SIM.h5 that is neither current nor resumable instead of refusing
        (``vidfluid run``, which owns its work folder).

    Returns
    -------
    StageResult
        ``extra`` holds ``frames``, ``particles``, ``substeps``, ``dt_min``, ``dt_max`` and
        ``resumed_from`` (frames_done found in a resumed SIM.h5, 0 for a fresh run),
        ``intervals_simulated`` (by this call), ``region`` ("auto" or "full", the mode that
        ran), ``particle_steps`` (SPH particles x sub-steps over this call's intervals) and
        ``region_sph_mean`` (auto: SPH particles per interval).
    """
    t_start = time.perf_counter()
    input_path, output_path = Path(input_path), Path(output_path)
    sc = cfg.simulate
    # the correction reads every frame, except in a run that only copies the footage (region
    # auto, no solid): for it the check keeps the rows it reads (the config's own scene is
    # validated with the config, so reading it here raises nothing new)
    reads = (sc.correction if correction is None else correction) and not (
        sc.region == "auto" and hook is None and scene_path is None
        and not scene_solids(cfg, None)[0])
    kept = _KeptRows(min(KEEP_VOLUME_BYTES, memory_budget() // 8) if reads else 0,
                     frames=frames if frames is not None else sc.frames)
    info, pos0, vel0 = _read_volume(input_path, keep=kept)
    n_intervals = frames if frames is not None else sc.frames
    if n_intervals is None:
        if info["n_frames"] < 2:
            raise InputError(f"{input_path}: frame_offsets: one volume frame only; say how many "
                             f"frame intervals to simulate with --frames N (or simulate.frames)")
        n_intervals = info["n_frames"] - 1
    if n_intervals < 1:
        raise InputError(f"--frames: {n_intervals}, expected >= 1")
    correct_on = (sc.correction if correction is None else correction) and info["n_frames"] > 1
    # without correction there is no video to take the water outside the region from: the
    # auto region is then the whole box, which is the full mode (docs/region.md)
    region_auto = sc.region == "auto" and correct_on
    corrector = corrector or correct_toward_video

    spacing = 2.0 * info["particle_radius"]
    bed_z = float(info["domain_min"][2])
    solids, scene_src = scene_solids(cfg, scene_path)
    # before anything is sampled: the solids' and the box walls' particle counts
    _check_memory(input_path, info, spacing, sc.smoothing_length * spacing, solids, scene_src)
    if hook is None and solids:
        # built before the solver: placement may grow the box the solver is made for
        hook = load_scene(solids, particle_radius=info["particle_radius"],
                          smoothing_length=sc.smoothing_length * spacing,
                          domain_min=info["domain_min"], domain_max=info["domain_max"],
                          rho0=RHO0, beta=sc.beta, kernel=sc.kernel,
                          forcing_gap=sc.forcing_gap)
    # ---- placement of the solids (rigid/placement.py, docs/rigid.md "Placement") ----------
    # Before the first step: refuse solids outside the footprint, across a wall or into each
    # other; grow the box upward to hold them; remove the fluid they displace; and let the
    # fastest solid set the sound speed. Deterministic from frame 0, so a resumed run redoes it.
    solid_speed, solid_attrs, placed_note = 0.0, {}, ""
    if getattr(hook, "solids", None):
        try:
            placed = place_solids([s.spec for s in hook.solids], [s.body for s in hook.solids],
                                  pos0, particle_radius=info["particle_radius"],
                                  smoothing_length=sc.smoothing_length * spacing,
                                  domain_min=info["domain_min"], domain_max=info["domain_max"],
                                  source=scene_src)
        except PlacementError as e:
            raise ConfigError(str(e)) from None
        pos0, vel0 = pos0[placed.keep], vel0[placed.keep]
        if len(pos0) == 0:
            raise InputError(f"{scene_src}: solids: they displace every fluid particle of "
                             f"{input_path}")
        info["domain_max"] = placed.domain_max
        hook.domain_max = placed.domain_max.copy()
        solid_speed = placed.max_speed
        removed = int(placed.removed_count.sum())
        placed_note = ((f", solids displaced {removed} fluid particles" if removed else "")
                       + (f", box top raised to {placed.domain_max[2]:.3g} m"
                          if placed.domain_max[2] > float(info["volume_top"]) else ""))
        solid_attrs = {name: placed.attrs(k) for k, name in enumerate(placed.names)}
        for k, name in enumerate(placed.names):
            log.debug("solid %s: removed %d fluid particles (%.3g m^3) it displaces", name,
                     placed.removed_count[k], placed.removed_volume[k])
        if placed.domain_max[2] > float(info["volume_top"]):
            log.debug("domain top raised from %.4g m to %.4g m to hold the solids",
                     info["volume_top"], placed.domain_max[2])
    # ---------------------------------------------------------------------------------------
    # with the correction on, the fluid's velocity is the video's estimate, bounded by physics;
    # a hand-set initial state (--no-correction) is taken as given
    speed_cap = _speed_cap(pos0, bed_z) if correct_on else math.inf
    cap_warned = [False]
    if correct_on:
        vel0 = _bounded_velocity(vel0, speed_cap, what=f"{input_path}: frame 0",
                                 warned=cap_warned)
    # the artificial viscosity keeps the fluid's own c_flow: a fast solid raises c, not nu
    c, c_flow = sound_speeds(sc, pos0, vel0, bed_z, solid_speed)
    params = solver_params(sc, spacing=spacing, sound_speed=c, av_sound_speed=c_flow)
    record = to_dict(sc)
    record.update(frames=int(n_intervals), correction=bool(correct_on),
                  scene=[s.as_params() for s in solids], sound_speed_used=c,
                  av_sound_speed_used=params.av_reference)
    # a solid's mesh file is an input: editing it reruns the stage
    inputs = describe_inputs({"volume": input_path, "scene": scene_path, **mesh_inputs(solids)})
    # the box may have grown to hold the solids: its walls and grid are checked again
    walls = _check_memory(input_path, info, spacing, params.h, solids, scene_src)
    # the grid gets what the walls leave of the budget: each alone may fit while both do not
    # (a deep box whose grid of cells h + skin passed the cap alone ran out of memory
    # sampling its walls)
    params = dataclasses.replace(
        params, max_grid_cells=max(int((memory_budget() - walls) // BYTES_PER_GRID_CELL), 1))
    try:
        solver = build_solver(sc, info["domain_min"], info["domain_max"], params)
    except GridTooLarge as e:
        raise InputError(f"{input_path}: domain_min/domain_max: SPH neighbour grid: {e} "
                         f"(the cell is the kernel support plus the neighbour skin, from "
                         f"particle_radius; the grid gets the budget the box walls leave)"
                         ) from None
    # the banks (water_mask false) are static walls up to the box top (docs/footage.md)
    bank_walls = add_bank_walls(solver, info, input_path)

    stage_attrs = dict(frames_done=np.int64(0), substeps=np.int64(0), dt_min=np.nan,
                       dt_max=np.nan, particle_radius=info["particle_radius"],
                       smoothing_length=solver.h, sound_speed=c, particle_mass=solver.mass,
                       correction_applied=bool(correct_on), domain_min=info["domain_min"],
                       domain_max=info["domain_max"], bank_wall_particles=np.int64(bank_walls),
                       region="auto" if region_auto else "full",
                       region_margin=float(sc.region_margin))
    root = dict(params=record, inputs=inputs, fps=info["fps"],
                meters_per_pixel=info["meters_per_pixel"], rows=info["rows"], cols=info["cols"])

    # skip, resume or (re)write (store.existing.decide); frames go to the sidecar SIM.h5.partial/
    out = simpartial.open_output(output_path, root=root, stage_attrs=stage_attrs,
                                 solid_attrs=solid_attrs, overwrite=overwrite, resume=resume,
                                 replace_stale=replace_stale, video=input_path)
    if out is None:
        return StageResult(output_path, skipped=True, summary=f"{output_path}: current, skipped")
    done = resumed_from = out.frames_done
    fps = info["fps"]
    margin = margin_metres(sc.region_margin, info["particle_radius"])
    region_sph = region_frames = particle_steps = 0

    # No solid (auto): every frame the footage has is the video's, copied (the region is
    # empty: no solid to seed it, and a copy holds no splash). Such a frame is written as a
    # reference to its VOLUME.h5 rows (store.simpartial.SimWriter.write_video_frame) without
    # being read, unless the velocity cap changes it; the state is rebuilt only when the SPH
    # needs it (past the footage's last frame).
    copy_only = region_auto and hook is None
    if copy_only:
        kept.clear()  # (a --scene file without solids) no frame is read
    offsets = info["frame_offsets"]

    def copied(k: int) -> bool:
        """Whether output frame k is video frame k exactly as VOLUME.h5 stores it."""
        return copy_only and k < info["n_frames"] and float(info["fastest"][k]) <= speed_cap

    frames = _VolumeFrames(input_path, kept)

    def video_frame(k: int, surface: bool = True) -> dict:
        """VOLUME.h5 frame k, its velocities bounded (the correction's input)."""
        video = frames.read(k, surface=surface)
        # the frame's fastest speed is known from the check (volume.checks.scan_rows, the same
        # to the bit as _bounded_velocity's): a frame within the cap is not scanned again
        if float(info["fastest"][k]) > speed_cap:
            video["velocity"] = _bounded_velocity(video["velocity"], speed_cap,
                                                  what=f"{input_path}: frame {k}",
                                                  warned=cap_warned)
        return video

    # left early: the sidecar is kept for --resume (unstable: the frames done kept)
    with out, contextlib.closing(frames):
        state = None  # None: the last frame was a copy written by reference
        if done == 0 and copied(0):
            out.write_video_frame(0, 0.0, (offsets[0], offsets[1]), solver.mass, substeps=0,
                                  dt_min=np.nan, dt_max=np.nan)
            n_particles = int(offsets[1] - offsets[0])
            done = 1
        elif done == 0:
            state = FluidState(pos0, vel0, solver.mass)
            if region_auto:
                # frame 0 is the video's: outside the first region it stays the video's
                label_frame(solver, state, hook, 1.0 / fps, margin)
            else:
                solver.compute_forces(state, hook)  # density/pressure of frame 0 for the record
            _record_frame(out, 0, 0.0, state, hook, {}, 0, 0, np.nan, np.nan)
            done = 1
        else:
            fields, hook_state = out.read_state()
            state = FluidState(**fields)
            if hook is not None and hook_state is not None:
                hook.restore(hook_state)
            # what the solver carries between sub-steps (DFSPH's warm starts): without it a
            # resumed dfsph run is not the uninterrupted one
            solver.restore(out.read_solver_state())
        substeps, wall_hits, dt_lo, dt_hi = out.totals()
        if state is not None:
            n_particles = state.n
        bar = tqdm(total=n_intervals, initial=done - 1, unit="frame", file=sys.stderr,
                   disable=(None if progress else True), desc="simulate")
        video_now = None
        for k in range(done - 1, n_intervals):
            t0 = k / fps
            if hook is not None and hasattr(hook, "set_time"):
                hook.set_time(t0)  # scripted solids exact at frame times; per-frame force mean
            cstats: dict = {}
            tail = None  # the frame's last rows as VOLUME.h5 stores them (region auto)
            if copied(k + 1):
                out.write_video_frame(k + 1, (k + 1) / fps, (offsets[k + 1], offsets[k + 2]),
                                      solver.mass, substeps=substeps, dt_min=dt_lo,
                                      dt_max=dt_hi)
                state, video_now = None, None
                n_particles = int(offsets[k + 2] - offsets[k + 1])
                bar.update(1)
                continue
            if state is None:  # after a copied frame: the video's frame k, as the copy is
                video_now = video_frame(k, surface=False)
                state = FluidState(video_now["position"], video_now["velocity"], solver.mass,
                                   origin=np.full(len(video_now["position"]), ORIGIN_VIDEO,
                                                  np.uint8))
            try:
                if region_auto:
                    # the region's one call per frame (vidfluid_cli/region, docs/region.md)
                    # past the footage's last frame there is no video: the whole box is
                    # simulated (video_next None); no solid: the next frame is only copied
                    more = k + 1 < info["n_frames"]
                    if more and video_now is None:
                        video_now = video_frame(k, surface=hook is not None)
                    video_next = video_frame(k + 1, surface=hook is not None) if more else None
                    state, stats, cstats, rstats = advance_interval(
                        solver, state, hook, video_now, video_next, duration=1.0 / fps,
                        time=t0, margin=margin, mass=solver.mass,
                        correct=lambda fluid, video: _correct(fluid, corrector, video, info, sc,
                                                              hook, solver.mass))
                    video_now = video_next
                    if (rstats.video_tail is not None
                            and float(info["fastest"][k + 1]) <= speed_cap):
                        # the video's particles outside the region, uncapped: the sidecar
                        # refers to their rows of VOLUME.h5 (35k of 37k rows at paper scale)
                        tail = (int(offsets[k + 1]), int(offsets[k + 2]), rstats.video_tail)
                    region_sph += rstats.sph
                    region_frames += 1
                    particle_steps += rstats.particle_steps
                else:
                    n_sph = state.n
                    stats = solver.advance(state, 1.0 / fps, hook, time=t0)
                    particle_steps += n_sph * stats.substeps
                    if correct_on and k + 1 < info["n_frames"]:
                        cstats = _correct(state, corrector, video_frame(k + 1), info, sc,
                                          hook, solver.mass)
            except BlowUp as e:
                raise RunFailure(
                    f"{output_path}: frame {k + 1}: simulation became unstable at "
                    f"t = {e.time:.4f} s: {e.cause}; frames 0..{k} are kept (frames_done "
                    f"{k + 1})") from None
            hits = 0
            if stats is not None:  # None: nothing simulated (the region was empty)
                substeps += stats.substeps
                hits = stats.wall_hits
                wall_hits += hits
                dt_lo = stats.dt_min if math.isnan(dt_lo) else min(dt_lo, stats.dt_min)
                dt_hi = stats.dt_max if math.isnan(dt_hi) else max(dt_hi, stats.dt_max)
            _record_frame(out, k + 1, (k + 1) / fps, state, hook, cstats, hits, substeps,
                          dt_lo, dt_hi, video_tail=tail, solver_state=solver.state())
            n_particles = state.n
            bar.update(1)
            if stats is not None:
                bar.set_postfix(dt=f"{stats.dt_min:.2e}", n=state.n, refresh=False)
        bar.close()
        out.finish()  # SIM.h5 assembled from the sidecar, renamed into place
    secs = time.perf_counter() - t_start
    ran = n_intervals - max(resumed_from - 1, 0)
    resumed = (f"resumed at frames_done {resumed_from}: simulated {ran} of {n_intervals} "
               f"intervals, " if resumed_from else "")
    if not region_auto:
        region_note = ""
    elif substeps == 0:
        region_note = ", no solids: the video's particles copied, no SPH (region auto)"
    else:
        region_note = (f", region auto: SPH on {region_sph / max(region_frames, 1):.0f} "
                       f"particles per frame (margin {sc.region_margin:g} R)")
    return StageResult(output_path, seconds=secs,
                       summary=f"{resumed}{n_intervals + 1} frames ({n_intervals} intervals), "
                               f"{n_particles} particles, {substeps} sub-steps"
                               + (f", dt {dt_lo:.2e}..{dt_hi:.2e} s" if substeps else "")
                               + f"{placed_note}{region_note}"
                               + (f", {bank_walls} bank wall particles" if bank_walls else "")
                               + (f", {wall_hits} wall hits (particles clamped at the box; "
                                  f"see SIM.h5 wall_hits)" if wall_hits else ""),
                       extra=dict(frames=n_intervals, particles=n_particles, substeps=substeps,
                                  wall_hits=wall_hits, bank_wall_particles=bank_walls,
                                  dt_min=dt_lo, dt_max=dt_hi, resumed_from=resumed_from,
                                  intervals_simulated=ran, region="auto" if region_auto
                                  else "full", particle_steps=particle_steps,
                                  region_sph_mean=region_sph / max(region_frames, 1)))


def _record_frame(out: simpartial.SimWriter, k: int, t: float, state: FluidState, hook,
                  cstats: dict, wall_hits: int, substeps: int, dt_lo: float, dt_hi: float,
                  video_tail: tuple[int, int, np.ndarray] | None = None,
                  solver_state: dict | None = None) -> None:
    """Frame ``k``'s data and its resume state, durable in the sidecar (running totals to k);
    ``video_tail`` and ``solver_state`` as
    :meth:`~vidfluid_cli.store.simpartial.SimWriter.write_frame` takes them."""
    hook_state = hook.state() if hook is not None else None
    out.write_frame(k, t, state, hook_state, cstats, wall_hits=wall_hits, substeps=substeps,
                    dt_min=dt_lo, dt_max=dt_hi, video_tail=video_tail,
                    solver_state=solver_state)


def _correct(state: FluidState, corrector: Callable, video: dict, info: dict, sc, hook,
             mass: float) -> dict:
    """Apply the corrector's result to ``state`` (particles matched, dropped, added)."""
    solid_positions = hook.boundary_particles()[0] if hook is not None else None
    res = corrector(state.position, state.velocity, video["position"], video["velocity"],
                    video["normal"], video["surface"], particle_radius=info["particle_radius"],
                    params=correction_params(sc), solid_positions=solid_positions,
                    acceleration=state.acceleration, video_acceleration=None,
                    origin=state.origin)
    n = len(res.position)
    new = FluidState(res.position, res.velocity, np.full(n, mass), origin=res.origin)
    if getattr(res, "acceleration", None) is not None:
        new.acceleration = np.ascontiguousarray(res.acceleration, dtype=np.float64)
    for field in STATE_FIELDS:
        setattr(state, field, getattr(new, field))
    return {k: v for k, v in dict(res.stats).items()
            if isinstance(v, (int, float, bool, np.integer, np.floating))}
