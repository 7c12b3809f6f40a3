"""SIM.h5 (docs/contract.md "SIM.h5"): its layout, resume slots, solids.

The functions here write the contract's layout onto an open file: :func:`create` (root and
stage attributes, empty resizable datasets), then :func:`write_frames` (per output frame:
``position``/``velocity``/``origin`` rows, ``frame_offsets``, ``time``, ``wall_hits``,
``correction/…`` statistics, ``solids/<name>/…``), :func:`fill_slot` (a frame's
full-precision solver state, in ``resume/slot<k % 2>``), :func:`end_frame` and :func:`finish`. The simulate stage does not call them on SIM.h5 while it runs: HDF5 is not
crash-safe when appended in place, so its frames go to the sidecar ``SIM.h5.partial/``
(:mod:`.simpartial`, one small file per frame, renamed in), and SIM.h5 is assembled from there
with these functions when the run ends.

The solids record (``solids/<name>/{position,orientation,velocity,angular_velocity}`` (F, ·)
float64, ``body_particles`` and the shape attributes) is written by :func:`write_frames`
from :meth:`RigidHook.state` snapshots and read back by :func:`read_solids` (for the mesher) and
:func:`read_solids_frame` (one frame's state).
"""
from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any, Iterable, Mapping

import h5py
import numpy as np

from ..errors import StageFileError
from .stagefile import (RowAppender, _decode, canonical_json, create_dataset, require_finite,
                        write_root_attrs)
from .existing import same_inputs

#: Root attributes that :func:`~vidfluid_cli.store.stagefile.write_root_attrs` writes (the rest
#: of SIM.h5's root attributes are the stage's own).
ROOT_ATTR_NAMES = ("vidfluid_stage", "schema_version", "vidfluid_version", "params", "inputs",
                   "fps", "meters_per_pixel", "rows", "cols", "complete")
#: Solver state fields of a resume slot (those of ``sph.state.FluidState``).
STATE_FIELDS = ("position", "velocity", "mass", "density", "pressure", "acceleration", "origin",
                "active")
#: Per-frame correction statistics under ``correction/`` (NaN where a frame had none).
CORRECTION_STATS = ("iterations", "residual", "matched", "dropped", "added", "splash",
                    "converged", "skipped", "filled")
#: Per-frame (F, ·) float64 series of a solid (``force``/``torque`` where the hook gives them).
SOLID_SERIES = ("position", "orientation", "velocity", "angular_velocity", "force", "torque")
#: Attributes of a solid's group (those its shape has): exact primitives for the mesher.
SOLID_ATTRS = ("mass", "density", "shape", "volume", "size", "radius", "file", "scale",
               "mesh_center_of_mass", "fixed", "scripted")


# --------------------------------------------------------------------------- creating
def create(path: str | os.PathLike, root: Mapping[str, Any], stage_attrs: Mapping[str, Any]
           ) -> h5py.File:
    """Create an empty SIM.h5 (``complete`` false, no frames) and return it open for appending.

    Parameters
    ----------
    path : path-like
        SIM.h5; an existing file is replaced.
    root : mapping
        Keyword arguments of :func:`~vidfluid_cli.store.stagefile.write_root_attrs`.
    stage_attrs : mapping
        The simulate stage's own root attributes (``frames_done``, ``substeps``, …).
    """
    path = Path(path)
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
    create_dataset(f, "wall_hits", (0,), "i8", maxshape=(None,), chunks=(4096,))
    g = f.require_group("correction")
    for name in CORRECTION_STATS:
        create_dataset(g, name, (0,), "f8", maxshape=(None,), chunks=(4096,))
    f.require_group("resume")
    return f


# --------------------------------------------------------------------------- one frame
def write_frames(f: h5py.File, frames: Iterable[Mapping[str, Any]], *,
                 rows_in_place: bool = False) -> int:
    """Append output frames: their particle rows, ``frame_offsets``, ``time``, ``wall_hits``,
    ``correction/…`` statistics and the solids' series (``solids/<name>/…``, created with
    ``body_particles`` and the shape attributes on first sight).

    For assembling SIM.h5 (:mod:`.simpartial`): the particle rows of each frame are written as
    they come, each full chunk compressed on a thread pool while the next frames are read
    (:class:`~.stagefile.RowAppender`), and the per-frame scalars and the solids' series are
    written once at the end (:class:`FrameWriter`, which takes the frames one at a time).

    Parameters
    ----------
    f : h5py.File
        SIM.h5 made by :func:`create` (without ``wall_hits`` for a file from before it).
    frames : iterable of mapping
        Per frame: ``t`` (s), ``position``, ``velocity`` ((N, 3) m, m/s; stored float32),
        ``origin`` (N,), ``solids`` (a :meth:`RigidHook.state`-like snapshot or None),
        ``correction`` (statistics named in :data:`CORRECTION_STATS`; missing = NaN) and
        ``wall_hits`` (clamped moves in the interval ending at the frame).
    rows_in_place : bool
        The particle rows are already in ``f`` (:func:`copy_video_rows`): each frame gives
        ``n``, its row count, instead of ``position``/``velocity``/``origin``, and only the
        offsets, scalars and series are written.

    Returns
    -------
    int
        Frames written.
    """
    with FrameWriter(f, rows_in_place=rows_in_place) as w:
        for fr in frames:
            w.append(fr)
    return w.frames


class FrameWriter:
    """Output frames appended to SIM.h5 one at a time, as :func:`write_frames` writes them.

    The particle rows go to a :class:`~.stagefile.RowAppender` as each frame comes (memory:
    a few chunks, whatever the frame count); the per-frame scalars and the solids' series
    (a few numbers a frame) are kept and written by :meth:`close`. ``simulate`` appends each
    frame while it runs (:class:`~.simpartial.SimWriter`), so SIM.h5 is not assembled by
    reading every frame back at the end. Use as a context manager; leaving it with an
    exception writes nothing more (the file is the caller's to discard).

    Parameters
    ----------
    f : h5py.File
        SIM.h5 made by :func:`create` (without ``wall_hits`` for a file from before it).
    rows_in_place : bool
        As for :func:`write_frames`.

    Attributes
    ----------
    frames : int
        Frames appended so far.
    """

    def __init__(self, f: h5py.File, *, rows_in_place: bool = False) -> None:
        self.f, self.rows_in_place = f, rows_in_place
        self._offsets = [int(f["frame_offsets"][-1])]
        self._times: list[float] = []
        self._hits: list[int] = []
        self._stats: list[list[float]] = []
        self._series: dict[str, dict[str, list[np.ndarray]]] = {}
        # body_particles (first frame) and attributes (last)
        self._extra: dict[str, dict[str, Any]] = {}
        self._rows = RowAppender({} if rows_in_place else
                                 {name: f[name] for name in ("position", "velocity", "origin")})
        self._open = True

    @property
    def frames(self) -> int:
        return len(self._times)

    def append(self, fr: Mapping[str, Any]) -> None:
        """One frame's record, as :func:`write_frames` takes each."""
        n0 = self._offsets[-1]
        if self.rows_in_place:
            self._offsets.append(n0 + int(fr["n"]))
        else:
            for name in ("position", "velocity", "origin"):
                self._rows.append(name, fr[name])
            self._offsets.append(n0 + len(fr["position"]))
        _collect(fr, self._times, self._hits, self._stats, self._series, self._extra)

    def __enter__(self) -> "FrameWriter":
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()

    def abort(self) -> None:
        """Stop without writing what is left (the compression threads end)."""
        if self._open:
            self._open = False
            self._rows.__exit__(RuntimeError, None, None)

    def close(self) -> None:
        """Write the remaining rows, the offsets, scalars and series; the frames are then in
        ``f`` as :func:`write_frames` leaves them."""
        if not self._open:
            return
        self._open = False
        self._rows.close()
        f = self.f
        n_new = len(self._times)

        def extend(ds: h5py.Dataset, data: np.ndarray) -> None:
            n = ds.shape[0]
            ds.resize(n + len(data), axis=0)
            ds[n:] = data

        extend(f["frame_offsets"], np.array(self._offsets[1:], dtype=np.int64))
        extend(f["time"], np.array(self._times, dtype=np.float64))
        if "wall_hits" in f:
            extend(f["wall_hits"], np.array(self._hits, dtype=np.int64))
        table = np.array(self._stats, dtype=np.float64).reshape(n_new, len(CORRECTION_STATS))
        for j, name in enumerate(CORRECTION_STATS):
            extend(f["correction"][name], table[:, j])
        for name, ser in self._series.items():
            g = f.require_group(f"solids/{name}")
            for key, values in ser.items():
                v = np.stack(values)
                if key not in g:
                    create_dataset(g, key, (0, v.shape[1]), "f8", maxshape=(None, v.shape[1]),
                                   chunks=(1024, v.shape[1]))
                extend(g[key], v)
            ex = self._extra[name]
            if "body_particles" not in g and "body_particles" in ex:
                g.create_dataset("body_particles", data=ex.pop("body_particles"))
            ex.pop("body_particles", None)
            for key, v in ex.items():
                g.attrs[key] = v


def _collect(fr: Mapping[str, Any], times: list, hits: list, stats: list, series: dict,
             extra: dict) -> None:
    """One frame's scalars and solids' series into the lists :func:`write_frames` writes at
    the end."""
    times.append(float(fr["t"]))
    hits.append(int(fr.get("wall_hits", 0)))
    c = fr.get("correction") or {}
    stats.append([float(c[n]) if c.get(n) is not None else np.nan
                  for n in CORRECTION_STATS])
    for name, sd in ((fr.get("solids") or {}).get("solids", {})).items():
        ser, ex = series.setdefault(name, {}), extra.setdefault(name, {})
        for key in SOLID_SERIES:
            if key in sd:
                ser.setdefault(key, []).append(np.asarray(sd[key], np.float64).reshape(-1))
        if "body_particles" in sd and "body_particles" not in ex:
            ex["body_particles"] = np.asarray(sd["body_particles"], dtype=np.float32)
        ex.update({key: sd[key] for key in SOLID_ATTRS if key in sd})


def _filters(ds: h5py.Dataset) -> list[tuple]:
    plist = ds.id.get_create_plist()
    return [plist.get_filter(i)[:3] for i in range(plist.get_nfilters())]


def copy_video_rows(f: h5py.File, volume: h5py.File, stop: int, origin: int) -> bool:
    """Rows ``0:stop`` of VOLUME.h5's ``position`` and ``velocity`` as the particle rows of the
    empty SIM.h5 ``f``, ``origin`` (N,) all ``origin``: the output of a run whose every frame is
    a verbatim copy of the video's (simulate, no solid, docs/region.md).

    The chunks that lie wholly below ``stop`` are copied as they are stored (h5py's
    ``read_direct_chunk``/``write_direct_chunk``: no decompression and no recompression, the
    largest cost of assembling a copied run); the rest is read and written. Only when both
    files lay the rows out alike (dtype, chunk shape and filter pipeline, which
    :func:`create` and volumize's writer share); else nothing is written.

    Parameters
    ----------
    f : h5py.File
        SIM.h5 made by :func:`create`, no frame written yet.
    volume : h5py.File
        VOLUME.h5, open for reading.
    stop : int
        Rows to copy.
    origin : int
        The ``origin`` code of every row (1: taken from the video).

    Returns
    -------
    bool
        True when the rows were copied, False when the layouts differ (nothing written).
    """
    pairs = [(f[name], volume[name]) for name in ("position", "velocity")]
    for dst, src in pairs:
        if (dst.shape[0] != 0 or src.dtype != dst.dtype or src.chunks != dst.chunks
                or src.shape[1:] != dst.shape[1:] or src.shape[0] < stop
                or dst.chunks[1:] != dst.shape[1:] or _filters(src) != _filters(dst)):
            return False
    for dst, src in pairs:
        step = dst.chunks[0]
        whole = stop // step  # chunks wholly below stop
        dst.resize(stop, axis=0)
        for c in range(whole):
            at = (c * step,) + (0,) * (dst.ndim - 1)
            mask, data = src.id.read_direct_chunk(at)
            dst.id.write_direct_chunk(at, data, mask)
        if whole * step < stop:
            dst[whole * step:stop] = src[whole * step:stop]
    ds = f["origin"]
    ds.resize(stop, axis=0)
    ds[:] = np.full(stop, origin, dtype=ds.dtype)
    return True


def write_solid_attrs(f: h5py.File | h5py.Group, attrs: Mapping[str, Mapping[str, Any]]) -> None:
    """Per-run attributes of each solid (``{name: {attr: value}}``, e.g. placement's
    ``fluid_removed_count``) into ``solids/<name>``."""
    for name, values in attrs.items():
        g = f.require_group(f"solids/{name}")
        for key, v in values.items():
            g.attrs[key] = v


def end_frame(f: h5py.File, frames_done: int, substeps: int, dt_min: float, dt_max: float
              ) -> None:
    """Record that ``frames_done`` frames are complete (after their slot) and flush."""
    f.attrs["substeps"] = np.int64(substeps)
    f.attrs["dt_min"] = float(dt_min)
    f.attrs["dt_max"] = float(dt_max)
    f.attrs["frames_done"] = np.int64(frames_done)
    f.flush()


def finish(f: h5py.File) -> None:
    """Mark SIM.h5 complete (the very last write) and flush."""
    f.attrs["complete"] = True
    f.flush()


# --------------------------------------------------------------------------- resume slots
def _write_tree(group: h5py.Group, tree: Mapping[str, Any]) -> None:
    """A nested dict of arrays/scalars/strings as datasets (numbers) and attributes (strings)."""
    for key, value in tree.items():
        if isinstance(value, Mapping):
            _write_tree(group.require_group(key), value)
        elif isinstance(value, str):
            group.attrs[key] = value
        else:
            if key in group:
                del group[key]
            group.create_dataset(key, data=np.asarray(value))


def _read_tree(group: h5py.Group) -> dict[str, Any]:
    out: dict[str, Any] = {k: (v.decode() if isinstance(v, bytes) else v)
                           for k, v in group.attrs.items()}
    for key, obj in group.items():
        if isinstance(obj, h5py.Group):
            out[key] = _read_tree(obj)
        else:
            v = obj[()]
            out[key] = v.item() if np.ndim(v) == 0 else v
    return out


def fill_slot(g: h5py.Group, k: int, state: Mapping[str, np.ndarray] | Any,
              hook_state: Mapping[str, Any] | None,
              solver_state: Mapping[str, Any] | None = None) -> None:
    """Write the solver state of frame ``k`` into the empty group ``g`` (a resume slot).

    ``state`` is anything with the :data:`STATE_FIELDS` as attributes (a ``FluidState``);
    ``hook_state`` goes to ``hook/`` and ``solver_state`` (what the pressure solver carries
    between sub-steps besides the fluid state, ``solver.state()``: DFSPH's warm starts; None
    for WCSPH) to ``solver/`` (arrays as datasets, strings as attributes). The ``frame``
    attribute is written last: a slot without it (killed mid-write) is never trusted.
    """
    for field in STATE_FIELDS:
        g.create_dataset(field, data=getattr(state, field))
    if hook_state is not None:
        _write_tree(g.require_group("hook"), hook_state)
    if solver_state is not None:
        _write_tree(g.require_group("solver"), solver_state)
    g.attrs["frame"] = k


def read_slot_solver(g: h5py.Group) -> dict[str, Any] | None:
    """The pressure solver's carried state of a slot group (``solver/``, :func:`fill_slot`),
    None where it has none (WCSPH, a copied frame, a file written before it was recorded)."""
    return _read_tree(g["solver"]) if "solver" in g else None


def read_slot_group(g: h5py.Group) -> tuple[dict[str, np.ndarray], dict[str, Any] | None]:
    """The solver state fields and the hook state (None without solids) of a slot group."""
    fields = {field: g[field][()] for field in STATE_FIELDS}
    return fields, (_read_tree(g["hook"]) if "hook" in g else None)


def read_slot(f: h5py.File, k: int) -> tuple[dict[str, np.ndarray], dict[str, Any] | None]:
    """The solver state fields and the hook state (None without solids) of frame ``k``."""
    return read_slot_group(f[f"resume/slot{k % 2}"])


# --------------------------------------------------------------------------- resume
def resume_problem_attrs(attrs: Mapping[str, Any], done: int, params: Mapping[str, Any],
                         inputs: Mapping[str, Any]) -> str | None:
    """None when a run with root attributes ``attrs`` and ``done`` frames done can be continued
    into a run of ``params`` from ``inputs``, else why not.

    It can when it is a simulate run of the same inputs (by digest) and the same parameters
    except ``frames``, at least one frame is done, and no more frames are done than the new run
    has (``frames`` + 1: a shorter ``--frames`` than what is done is refused, never truncated).
    """
    a = {k: _decode(v) for k, v in attrs.items()}
    if a.get("vidfluid_stage") != "simulate":
        return "vidfluid_stage: not a simulate file"
    try:
        old = json.loads(a.get("params", "{}"))
        old_inputs = json.loads(a.get("inputs", "{}"))
    except (TypeError, ValueError):
        return "params/inputs: unreadable"
    if not isinstance(old, dict) or not isinstance(old_inputs, dict):
        return "params/inputs: unreadable"
    new = json.loads(canonical_json(params))
    old.pop("frames", None)
    frames_new = new.pop("frames", None)
    if old != new:
        return "params: made with other parameters"
    if not same_inputs(old_inputs, json.loads(canonical_json(inputs))):
        return "inputs: made from other inputs"
    if done < 1:
        return "frames_done: 0, nothing to resume"
    if frames_new is not None and done > int(frames_new) + 1:
        return (f"frames_done: {done} frames are done, more than the {int(frames_new)} "
                f"intervals (+1) asked for")
    return None


def resume_problem(path: str | os.PathLike, params: Mapping[str, Any],
                   inputs: Mapping[str, Any]) -> str | None:
    """None when the SIM.h5 at ``path`` can be continued into a run of ``params``, else why not.

    :func:`resume_problem_attrs` on its root attributes and ``frames_done``, and the file holds
    ``frame_offsets`` for every frame done and the resume slot of its last frame.
    """
    path = Path(path)
    try:
        with h5py.File(path, "r") as f:
            if "frames_done" not in f.attrs:
                return "vidfluid_stage: not a simulate file"
            try:
                done = int(_decode(f.attrs["frames_done"]))
            except (TypeError, ValueError):
                return "frames_done: unreadable"
            why = resume_problem_attrs(f.attrs, done, params, inputs)
            if why is not None:
                return why
            off = f.get("frame_offsets")
            if not isinstance(off, h5py.Dataset) or off.ndim != 1 or off.shape[0] < done + 1:
                return f"frame_offsets: fewer entries than frames_done {done} + 1"
            for name in ("position", "velocity", "origin", "time", "correction"):
                if name not in f:
                    return f"{name}: missing"
            slot = f.get(f"resume/slot{(done - 1) % 2}")
            if slot is None or int(slot.attrs.get("frame", -1)) != done - 1:
                return f"resume: no solver state for frame {done - 1}"
    except OSError as e:
        return f"not a readable HDF5 file ({e})"
    return None


# --------------------------------------------------------------------------- reading solids
def read_solids_frame(f: h5py.File | h5py.Group, k: int) -> dict[str, Any]:
    """The recorded state of every solid at output frame ``k``: ``{"solids": {name: {...}}}``."""
    out: dict[str, Any] = {}
    for name, g in (f["solids"].items() if "solids" in f else ()):
        out[name] = {key: np.asarray(g[key][k]) for key in SOLID_SERIES if key in g}
    return {"solids": out}


def read_solids(f: h5py.File, path: str | os.PathLike, n_frames: int) -> list[dict[str, Any]]:
    """Every solid of a SIM.h5, validated, for the mesher.

    Returns
    -------
    list of dict
        ``name``; ``position`` (F, 3) m; ``orientation`` (F, 4) unit quaternions (w, x, y, z);
        ``attrs`` (the group's attributes, strings decoded); ``body_particles`` (K, 3) m in the
        body frame or None.

    Raises
    ------
    StageFileError
        A series is missing, of the wrong shape, not finite, or holds a zero quaternion.
    """
    out: list[dict[str, Any]] = []
    if "solids" not in f:
        return out
    for name, g in f["solids"].items():
        if not isinstance(g, h5py.Group):
            continue
        for ds in ("position", "orientation"):
            if ds not in g:
                raise StageFileError(f"{path}: dataset 'solids/{name}/{ds}' missing")
        pos = np.asarray(g["position"][()], dtype=np.float64)
        rot = np.asarray(g["orientation"][()], dtype=np.float64)
        if pos.shape != (n_frames, 3) or rot.shape != (n_frames, 4):
            raise StageFileError(f"{path}: solids/{name}: position {pos.shape} and "
                                 f"orientation {rot.shape} must be ({n_frames}, 3) and "
                                 f"({n_frames}, 4)")
        require_finite(pos, path, f"solids/{name}/position")
        require_finite(rot, path, f"solids/{name}/orientation")
        if np.any(np.linalg.norm(rot, axis=1) < 1e-9):
            raise StageFileError(f"{path}: dataset 'solids/{name}/orientation' holds a zero "
                                 f"quaternion, expected unit (w, x, y, z)")
        attrs = {k: _decode(v) for k, v in g.attrs.items()}
        body = (np.asarray(g["body_particles"][()], dtype=np.float64)
                if "body_particles" in g else None)
        out.append(dict(name=name, position=pos, orientation=rot, attrs=attrs,
                        body_particles=body))
    return out
