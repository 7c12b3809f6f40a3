"""Stage ``simulate``: VOLUME.h5 → SIM.h5 (contract.md), WCSPH + moving solids + correction.

The output is appended frame by frame with ``frames_done`` (complete false until the end), so a
killed run keeps every finished frame and ``--resume`` continues it. Per frame, in this order:
frame data (``position``/``velocity``/``origin`` rows, ``frame_offsets``, ``time``, solids,
correction statistics), then the full-precision solver state of that frame into resume slot
``resume/slot<k % 2>``, then ``frames_done`` and a flush. A kill at any point leaves the previous
frame's slot intact, and resume first trims any rows beyond ``frames_done``; since every
sub-step depends only on that state (the adaptive step is recomputed from it, the neighbour
sort is stable and the parallel loops gather per particle), the continued run is bit-identical
to an uninterrupted one.
"""
from __future__ import annotations

import json
import logging
import math
import sys
import time
from pathlib import Path
from typing import Any, Callable

import h5py
import numpy as np
import yaml
from tqdm import tqdm

from ..config import Config, to_dict
from ..errors import InputError, OutputExistsError, RunFailure
from ..sph.solver import (RHO0, BlowUp, SolverParams, WCSPHSolver,
                          expected_speed)
from ..sph.state import FluidState
from ..store import (canonical_json, create_dataset, describe_inputs, is_current, open_stage,
                     require_finite, should_write, write_root_attrs)
from . import StageResult

log = logging.getLogger(__name__)

STATE_FIELDS = ("position", "velocity", "mass", "density", "pressure", "acceleration", "origin",
                "active")
CORRECTION_STATS = ("iterations", "residual", "matched", "dropped", "added", "splash",
                    "converged", "skipped")
SOLID_SERIES = ("position", "orientation", "velocity", "angular_velocity")


# --------------------------------------------------------------------------- inputs
def _read_volume(path: Path):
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
        sl = vol.frame_slice(0)
        pos = vol["position"][sl].astype(np.float64)
        vel = vol["velocity"][sl].astype(np.float64)
    finally:
        vol.close()
    if len(pos) == 0:
        raise InputError(f"{path}: position: frame 0 holds no particles")
    require_finite(pos, path, "position", 0)
    require_finite(vel, path, "velocity", 0)
    lo, hi = info["domain_min"], info["domain_max"]
    outside = np.any((pos < lo) | (pos > hi), axis=1)
    if outside.any():
        raise InputError(f"{path}: position: {int(outside.sum())} particles of frame 0 lie "
                         f"outside the box domain_min..domain_max")
    return info, pos, vel


def _video_frame(path: Path, k: int) -> dict[str, np.ndarray]:
    with open_stage(path, "volumize") as vol:
        sl = vol.frame_slice(k)
        out = {"position": vol["position"][sl].astype(np.float64),
               "velocity": vol["velocity"][sl].astype(np.float64)}
        n = len(out["position"])
        out["normal"] = (vol["normal"][sl].astype(np.float64) if "normal" in vol
                         else np.zeros((n, 3)))
        out["surface"] = (vol["surface"][sl].astype(bool) if "surface" in vol
                          else np.zeros(n, dtype=bool))
    return out


def _scene_solids(cfg: Config, scene_path: Path | None) -> dict:
    if scene_path is None:
        return dict(cfg.simulate.scene or {})
    if not scene_path.exists():
        raise InputError(f"{scene_path}: no such file (--scene)")
    try:
        data = yaml.safe_load(scene_path.read_text()) or {}
    except yaml.YAMLError as e:
        raise InputError(f"{scene_path}: not valid YAML ({e})") from None
    if not isinstance(data, dict):
        raise InputError(f"{scene_path}: expected a mapping with a 'solids' list")
    return data


def _load_hook(scene: dict, scene_src: str, h: float, kernel: str, info: dict, beta: float,
               base_dir: Path | None = None):
    if not scene.get("solids"):
        return None
    try:
        from ..rigid import load_scene  # lazy: the rigid-body package may not be installed
    except ImportError:
        raise InputError(f"{scene_src}: solids: this vidfluid has no rigid-body support "
                         f"(vidfluid_cli.rigid is missing); remove the solids or install a "
                         f"version with it") from None
    return load_scene(scene, particle_radius=info["particle_radius"],
                      smoothing_length=h, domain_min=info["domain_min"],
                      domain_max=info["domain_max"], rho0=RHO0, beta=beta,
                      kernel=kernel, base_dir=base_dir, source=scene_src)


# --------------------------------------------------------------------------- HDF5 helpers
def _append(ds: h5py.Dataset, data: np.ndarray) -> None:
    n = ds.shape[0]
    ds.resize(n + len(data), axis=0)
    ds[n:] = data


def _write_tree(group: h5py.Group, tree: dict) -> None:
    """A nested dict of arrays/scalars/strings as datasets (numbers) and attributes (strings)."""
    for key, value in tree.items():
        if isinstance(value, dict):
            _write_tree(group.require_group(key), value)
        elif isinstance(value, str):
            group.attrs[key] = value
        else:
            if key in group:
                del group[key]
            group.create_dataset(key, data=np.asarray(value))


def _read_tree(group: h5py.Group) -> dict:
    out: dict[str, Any] = {k: (v.decode() if isinstance(v, bytes) else v)
                           for k, v in group.attrs.items()}
    for key, obj in group.items():
        if isinstance(obj, h5py.Group):
            out[key] = _read_tree(obj)
        else:
            v = obj[()]
            out[key] = v.item() if np.ndim(v) == 0 else v
    return out


def _create_output(path: Path, root: dict, stage_attrs: dict) -> h5py.File:
    path.parent.mkdir(parents=True, exist_ok=True)
    f = h5py.File(path, "w", track_order=True)
    write_root_attrs(f, "simulate", **root)
    for k, v in stage_attrs.items():
        f.attrs[k] = v
    create_dataset(f, "frame_offsets", (1,), "i8", maxshape=(None,), chunks=(4096,))
    f["frame_offsets"][0] = 0
    for name in ("position", "velocity"):
        create_dataset(f, name, (0, 3), "f4", maxshape=(None, 3), chunks=(65536, 3))
    create_dataset(f, "origin", (0,), "u1", maxshape=(None,), chunks=(65536,))
    create_dataset(f, "time", (0,), "f8", maxshape=(None,), chunks=(4096,))
    g = f.require_group("correction")
    for name in CORRECTION_STATS:
        create_dataset(g, name, (0,), "f8", maxshape=(None,), chunks=(4096,))
    f.require_group("resume")
    return f


def _trim_to_frames_done(f: h5py.File) -> int:
    """Drop rows written after the last complete frame (a kill mid-frame); returns frames_done."""
    done = int(f.attrs["frames_done"])
    if done < 1:
        raise InputError(f"{f.filename}: frames_done: 0, nothing to resume; rerun with "
                         f"--overwrite")
    off = f["frame_offsets"]
    if off.shape[0] < done + 1:
        raise InputError(f"{f.filename}: frame_offsets: {off.shape[0]} entries for "
                         f"frames_done {done}; the file is damaged, rerun with --overwrite")
    off.resize(done + 1, axis=0)
    n = int(off[done])
    for name in ("position", "velocity", "origin"):
        f[name].resize(n, axis=0)
    f["time"].resize(done, axis=0)
    for name in CORRECTION_STATS:
        f["correction"][name].resize(done, axis=0)
    if "solids" in f:
        for g in f["solids"].values():
            for s in SOLID_SERIES:
                if s in g:
                    g[s].resize(done, axis=0)
    slot = f.get(f"resume/slot{(done - 1) % 2}")
    if slot is None or int(slot.attrs.get("frame", -1)) != done - 1:
        raise InputError(f"{f.filename}: resume: no solver state for frame {done - 1}; rerun "
                         f"with --overwrite")
    return done


def _write_frame(f: h5py.File, k: int, t: float, state: FluidState, hook, cstats: dict,
                 solid_attrs: dict | None = None) -> None:
    _append(f["position"], state.position.astype(np.float32))
    _append(f["velocity"], state.velocity.astype(np.float32))
    _append(f["origin"], state.origin)
    _append(f["frame_offsets"], np.array([f["position"].shape[0]], dtype=np.int64))
    _append(f["time"], np.array([t]))
    for name in CORRECTION_STATS:
        v = cstats.get(name, np.nan)
        _append(f["correction"][name], np.array([float(v) if v is not None else np.nan]))
    if hook is not None:
        for name, s in hook.state().get("solids", {}).items():
            g = f.require_group(f"solids/{name}")
            for key in SOLID_SERIES:
                v = np.asarray(s[key], dtype=np.float64).reshape(1, -1)
                if key not in g:
                    create_dataset(g, key, (0, v.shape[1]), "f8", maxshape=(None, v.shape[1]),
                                   chunks=(1024, v.shape[1]))
                _append(g[key], v)
            if "body_particles" not in g and "body_particles" in s:
                g.create_dataset("body_particles",
                                 data=np.asarray(s["body_particles"], dtype=np.float32))
            # size (box) / radius (sphere) / file + scale (mesh): exact primitives for the mesher
            for key in ("mass", "density", "shape", "volume", "size", "radius", "file", "scale",
                        "mesh_center_of_mass"):
                if key in s:
                    g.attrs[key] = s[key]
            for key, v in (solid_attrs or {}).get(name, {}).items():  # placement's record
                g.attrs[key] = v


def _write_slot(f: h5py.File, k: int, state: FluidState, hook, extra: dict) -> None:
    name = f"resume/slot{k % 2}"
    if name in f:
        del f[name]
    g = f.require_group(name)
    for field in STATE_FIELDS:
        g.create_dataset(field, data=getattr(state, field))
    if hook is not None:
        _write_tree(g.require_group("hook"), hook.state())
    for key, v in extra.items():
        g.attrs[key] = v
    g.attrs["frame"] = k  # last: a slot without it (killed mid-write) is never trusted


def _read_slot(f: h5py.File, k: int) -> tuple[FluidState, dict | None, dict]:
    g = f[f"resume/slot{k % 2}"]
    state = FluidState(**{field: g[field][()] for field in STATE_FIELDS})
    hook_state = _read_tree(g["hook"]) if "hook" in g else None
    return state, hook_state, {k: v for k, v in g.attrs.items()}


# --------------------------------------------------------------------------- the stage
def solver_params(sc, *, spacing: float, sound_speed: float) -> SolverParams:
    """The solver's parameters from the ``simulate`` config section.

    Parameters
    ----------
    sc : SimulateConfig
    spacing : float
        Particle spacing 2R, m.
    sound_speed : float
        m/s.
    """
    return SolverParams(spacing=spacing, smoothing=sc.smoothing_length, kernel=sc.kernel,
                        boundary=sc.boundary, cfl=sc.cfl, dt_max=sc.dt_max,
                        adaptive=sc.adaptive_dt, sound_speed=sound_speed,
                        viscosity=sc.viscosity, artificial_viscosity=sc.artificial_viscosity,
                        wall_pressure=sc.wall_pressure,
                        gradient_correction=sc.gradient_correction,
                        wall_viscosity=sc.wall_viscosity,
                        max_density_ratio=sc.max_density_ratio)


def run(input_path: Path, output_path: Path, cfg: Config, *, overwrite: bool = False,
        resume: bool = False, frames: int | None = None, correction: bool | None = None,
        scene_path: Path | None = None, corrector: Callable | None = None, hook=None,
        progress: bool = True) -> StageResult:
    """Simulate VOLUME.h5 into SIM.h5.

    Parameters
    ----------
    input_path, output_path : Path
        VOLUME.h5 (volumize stage file, hand-written ones included) and SIM.h5.
    cfg : Config
        Reads ``cfg.simulate``.
    overwrite, resume : bool
        Replace an existing output / continue an interrupted one from its last complete frame.
    frames : int, optional
        Video-frame intervals to simulate (``--frames``); default ``simulate.frames``, else the
        volume's frame count - 1.
    correction : bool, optional
        Override ``simulate.correction`` (``--no-correction`` passes False).
    scene_path : Path, optional
        Solids YAML (``--scene``); default the ``simulate.scene`` section.
    corrector : callable, optional
        Stand-in for ``vidfluid_cli.correct.correct_toward_video`` (tests inject one).
    hook : StepHook, optional
        Moving solids built by the caller instead of from the scene.
    """
    t_start = time.perf_counter()
    input_path, output_path = Path(input_path), Path(output_path)
    sc = cfg.simulate
    info, pos0, vel0 = _read_volume(input_path)
    n_intervals = frames if frames is not None else sc.frames
    if n_intervals is None:
        if info["n_frames"] < 2:
            raise InputError(f"{input_path}: frame_offsets: one volume frame only; say how many "
                             f"frame intervals to simulate with --frames N (or simulate.frames)")
        n_intervals = info["n_frames"] - 1
    if n_intervals < 1:
        raise InputError(f"--frames: {n_intervals}, expected >= 1")
    correct_on = (sc.correction if correction is None else correction) and info["n_frames"] > 1
    if correct_on and corrector is None:
        try:
            from ..correct import correct_toward_video as corrector  # noqa: N813
        except ImportError:
            log.warning("correction toward the video is not available in this vidfluid "
                        "(vidfluid_cli.correct is missing): simulating freely")
            correct_on = False

    spacing = 2.0 * info["particle_radius"]
    bed_z = float(info["domain_min"][2])
    scene = _scene_solids(cfg, scene_path)
    scene_src = str(scene_path or "config: simulate.scene")
    if hook is None:
        hook = _load_hook(scene, scene_src, sc.smoothing_length * spacing, sc.kernel, info,
                          sc.beta, scene_path.parent if scene_path is not None else cfg.base_dir)
    # ---- placement of the solids (rigid/placement.py, docs/rigid.md "Placement") ----------
    # Before the first step: refuse solids outside the footprint, across a wall or into each
    # other; grow the box upward to hold them; remove the fluid they displace; and let the
    # fastest solid set the sound speed. Deterministic from frame 0, so a resumed run redoes it.
    solid_speed, solid_attrs = 0.0, {}
    if getattr(hook, "solids", None):
        from ..rigid.placement import place_solids
        placed = place_solids([s.spec for s in hook.solids], [s.body for s in hook.solids],
                              pos0, particle_radius=info["particle_radius"],
                              smoothing_length=sc.smoothing_length * spacing,
                              domain_min=info["domain_min"], domain_max=info["domain_max"],
                              source=scene_src)
        pos0, vel0 = pos0[placed.keep], vel0[placed.keep]
        if len(pos0) == 0:
            raise InputError(f"{scene_src}: solids: they displace every fluid particle of "
                             f"{input_path}")
        info["domain_max"] = placed.domain_max
        hook.domain_max = placed.domain_max.copy()
        solid_speed = placed.max_speed
        solid_attrs = {name: placed.attrs(k) for k, name in enumerate(placed.names)}
        for k, name in enumerate(placed.names):
            log.info("solid %s: removed %d fluid particles (%.3g m^3) it displaces", name,
                     placed.removed_count[k], placed.removed_volume[k])
        if placed.domain_max[2] > float(info["volume_top"]):
            log.info("domain top raised from %.4g m to %.4g m to hold the solids",
                     info["volume_top"], placed.domain_max[2])
    # ---------------------------------------------------------------------------------------
    c = sc.sound_speed or 10.0 * max(expected_speed(pos0, vel0, bed_z), solid_speed)
    params = solver_params(sc, spacing=spacing, sound_speed=c)
    record = to_dict(sc)
    record.update(frames=int(n_intervals), correction=bool(correct_on), scene=scene,
                  sound_speed_used=c)
    inputs = describe_inputs({"volume": input_path, "scene": scene_path})
    solver = WCSPHSolver(info["domain_min"], info["domain_max"], params)

    stage_attrs = dict(frames_done=np.int64(0), substeps=np.int64(0), dt_min=np.nan,
                       dt_max=np.nan, particle_radius=info["particle_radius"],
                       smoothing_length=solver.h, sound_speed=c, particle_mass=solver.mass,
                       correction_applied=bool(correct_on), domain_min=info["domain_min"],
                       domain_max=info["domain_max"])
    root = dict(params=record, inputs=inputs, fps=info["fps"],
                meters_per_pixel=info["meters_per_pixel"], rows=info["rows"], cols=info["cols"])

    f, done = _open_output(output_path, record, inputs, root, stage_attrs, overwrite, resume)
    if f is None:
        return StageResult(output_path, skipped=True, summary=f"{output_path}: current, skipped")
    fps = info["fps"]
    try:
        if done == 0:
            state = FluidState(pos0, vel0, solver.mass)
            solver.compute_forces(state, hook)  # density/pressure of frame 0 for the record
            _write_frame(f, 0, 0.0, state, hook, {}, solid_attrs)
            _write_slot(f, 0, state, hook, {})
            done = 1
            f.attrs["frames_done"] = np.int64(done)
            f.flush()
        else:
            state, hook_state, _ = _read_slot(f, done - 1)
            if hook is not None and hook_state is not None:
                hook.restore(hook_state)
        substeps = int(f.attrs["substeps"])
        dt_lo, dt_hi = float(f.attrs["dt_min"]), float(f.attrs["dt_max"])
        bar = tqdm(total=n_intervals, initial=done - 1, unit="frame", file=sys.stderr,
                   disable=(None if progress else True), desc="simulate")
        for k in range(done - 1, n_intervals):
            t0 = k / fps
            try:
                stats = solver.advance(state, 1.0 / fps, hook, time=t0)
            except BlowUp as e:
                raise RunFailure(
                    f"{output_path}: frame {k + 1}: simulation became unstable at "
                    f"t = {e.time:.4f} s: {e.cause}; frames 0..{k} are kept (frames_done "
                    f"{k + 1})") from None
            cstats: dict = {}
            if correct_on and k + 1 < info["n_frames"]:
                cstats = _correct(state, corrector, _video_frame(input_path, k + 1), info, sc,
                                  hook, solver.mass)
            substeps += stats.substeps
            dt_lo = stats.dt_min if math.isnan(dt_lo) else min(dt_lo, stats.dt_min)
            dt_hi = stats.dt_max if math.isnan(dt_hi) else max(dt_hi, stats.dt_max)
            _write_frame(f, k + 1, (k + 1) / fps, state, hook, cstats, solid_attrs)
            _write_slot(f, k + 1, state, hook, {})
            f.attrs["substeps"] = np.int64(substeps)
            f.attrs["dt_min"] = dt_lo
            f.attrs["dt_max"] = dt_hi
            f.attrs["frames_done"] = np.int64(k + 2)
            f.flush()
            bar.update(1)
            bar.set_postfix(dt=f"{stats.dt_min:.2e}", n=state.n, refresh=False)
        bar.close()
        f.attrs["complete"] = True
        f.flush()
    finally:
        f.close()
    secs = time.perf_counter() - t_start
    return StageResult(output_path, seconds=secs,
                       summary=f"{n_intervals + 1} frames ({n_intervals} intervals), {state.n} "
                               f"particles, {substeps} sub-steps, dt {dt_lo:.2e}..{dt_hi:.2e} s",
                       extra=dict(frames=n_intervals, particles=state.n, substeps=substeps,
                                  dt_min=dt_lo, dt_max=dt_hi))


def _open_output(path: Path, record: dict, inputs: dict, root: dict, stage_attrs: dict,
                 overwrite: bool, resume: bool):
    """Open SIM.h5 for writing: (file, frames_done), or (None, 0) when it is current."""
    if resume and path.exists() and not overwrite:
        if is_current(path, "simulate", params=record, inputs=inputs):
            return None, 0
        f = _open_for_resume(path, record, inputs)
        return f, _trim_to_frames_done(f)
    if not should_write(path, "simulate", params=record, inputs=inputs, overwrite=overwrite):
        return None, 0
    return _create_output(path, root, stage_attrs), 0


def _open_for_resume(path: Path, record: dict, inputs: dict) -> h5py.File:
    try:
        f = h5py.File(path, "r+")
    except OSError as e:
        raise InputError(f"{path}: not a readable HDF5 file ({e}); rerun with --overwrite") \
            from None
    a = f.attrs
    stage = a.get("vidfluid_stage")
    stage = stage.decode() if isinstance(stage, bytes) else stage
    if stage != "simulate" or "frames_done" not in a:
        f.close()
        raise InputError(f"{path}: vidfluid_stage: not a simulate file, cannot --resume it")
    old = json.loads(a.get("params", "{}"))
    new = json.loads(canonical_json(record))
    # a longer run may resume a shorter one: only the frame count may differ
    old.pop("frames", None)
    frames_new = new.pop("frames")
    if old != new:
        f.close()
        raise OutputExistsError(f"{path}: params: made with other parameters, cannot --resume; "
                                f"pass --overwrite to start again")
    if json.loads(a.get("inputs", "{}")) != json.loads(canonical_json(inputs)):
        f.close()
        raise OutputExistsError(f"{path}: inputs: made from other inputs, cannot --resume; "
                                f"pass --overwrite to start again")
    new["frames"] = frames_new
    a["params"] = canonical_json(new)
    a["complete"] = False
    return f


def _correct(state: FluidState, corrector: Callable, video: dict, info: dict, sc, hook,
             mass: float) -> dict:
    """Apply the corrector's result to ``state`` (particles matched, dropped, added)."""
    solid_positions = hook.boundary_particles()[0] if hook is not None else None
    res = corrector(state.position, state.velocity, video["position"], video["velocity"],
                    video["normal"], video["surface"], particle_radius=info["particle_radius"],
                    cfg=sc.correct, solid_positions=solid_positions,
                    acceleration=state.acceleration, video_acceleration=None)
    n = len(res.position)
    new = FluidState(res.position, res.velocity, np.full(n, mass), origin=res.origin)
    if getattr(res, "acceleration", None) is not None:
        new.acceleration = np.ascontiguousarray(res.acceleration, dtype=np.float64)
    for field in STATE_FIELDS:
        setattr(state, field, getattr(new, field))
    return {k: v for k, v in dict(res.stats).items()
            if isinstance(v, (int, float, bool, np.integer, np.floating))}
