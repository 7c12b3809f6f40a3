"""Crash-safe SIM.h5: progress in the sidecar ``SIM.h5.partial/``, assembled into SIM.h5 at the end.

HDF5 files are not crash-consistent: a process killed while it appends to a file in place can
leave the file's object headers half written ("bad object header version number"), and every
frame in it is lost. So ``simulate`` never writes SIM.h5 in place. Each finished output frame
is a small HDF5 file of its own in the sidecar folder beside SIM.h5, written under a temporary
name, fsync'ed and renamed (a rename is atomic: the file is there whole or not at all); the
frame's full-precision solver state likewise. SIM.h5 is assembled into
``.SIM.h5.<pid>.tmp.h5`` (each frame appended once it is durable in the sidecar, from memory;
the frames of an earlier, killed run read from its sidecar) and at the end fsync'ed and
renamed into place, with exactly the layout of docs/contract.md (the functions of
:mod:`.simfile` write it), and the sidecar is removed. The temporary is never what a run
resumes from: a kill leaves it to the dead-temporary cleanup, and the sidecar holds the run.

Sidecar layout (``NAME.partial/`` for an output ``NAME``; docs/contract.md "Additions",
docs/robustness.md):

``lock``
    ``flock``-ed by the process writing the sidecar (its pid inside). The kernel drops the lock
    when that process dies, so a sidecar whose lock is free belongs to no running process.
``header.h5``
    The run's root and stage attributes (exactly those SIM.h5 gets), the solids' placement
    attributes (``solids/<name>``) and ``sidecar.base_frames``.
``base.h5``
    Only when the run continues an existing SIM.h5 (``--resume`` of a finished or interrupted
    file): a hard link to it (a copy where links fail), whose first ``base_frames`` frames are
    this run's. The SIM.h5 at the output path stays untouched until the new one replaces it.
``frame_%06d.h5``
    Output frame k: its rows of ``position``/``velocity``/``origin``, ``time``, ``wall_hits``,
    the ``correction`` statistics and each solid's series, ``body_particles`` and attributes.
    A frame that is a verbatim copy of the video's (no solid in the scene: docs/region.md)
    holds no rows but the attribute ``video_rows`` = [start, stop], the rows of VOLUME.h5 it
    copies (positions and velocities as stored, ``origin`` 1 throughout;
    :meth:`SimWriter.write_video_frame`): a few kB instead of 0.9 MB at paper scale. Its frame
    and state files are one file (two hard links; a copy where links fail), holding both.
    A frame whose last rows are the video's (the active region's, docs/region.md: the SPH
    particles first, then the video's particles of the frame outside the region) holds only
    the rows before them, and the attribute ``video_tail`` = [start, stop, count] with the
    dataset ``video_tail`` (the bits, ``np.packbits``, of which of VOLUME.h5 rows
    start..stop follow, in order; ``count`` of them): 0.1 MB instead of 0.9 MB at paper
    scale. The rows are rebuilt from VOLUME.h5 when SIM.h5 is assembled (by a resumed run:
    the run that writes a frame also appends it to SIM.h5's temporary, below). A frame whose
    state is small (at most :data:`ONE_FILE_STATE_BYTES`: the active region's) holds its
    state too, and is its state file as well (two hard links, as a copied frame): one file
    written and fsync'ed a frame.
``state_%06d.h5``
    The resume slot of frame k (group ``slot``, as :func:`.simfile.fill_slot` writes it) and
    the running totals (``substeps``, ``dt_min``, ``dt_max``, ``wall_hits_total``); only the
    last two are kept. The slot of a copied frame holds only the attributes ``video_rows``,
    ``mass`` and ``frame``: its state is those VOLUME.h5 rows at full precision, ``mass`` each,
    ``origin`` 1, density, pressure and acceleration 0 (what the stage's copy is), rebuilt by
    :meth:`SimWriter.read_state` and written out whole into SIM.h5's resume slot. A slot
    whose last rows are the video's holds the fields of the rows before them, and
    ``video_tail`` as the frame file does plus the attribute ``video_tail_mass`` (kg): the
    tail's state is those VOLUME.h5 rows at full precision, ``video_tail_mass`` each, origin 1,
    density, pressure and acceleration 0, active. Referring to VOLUME.h5 is safe: it is the
    run's input, and a resumed run refuses a VOLUME.h5 whose digest differs from the run's
    (``inputs``).

``.SIM.h5.<pid>.tmp.h5`` (beside SIM.h5, not in the sidecar)
    SIM.h5 being assembled by the running process: each frame is appended to it once durable
    in the sidecar (from memory: nothing is read back), and at the end it gets the resume
    slots, is fsync'ed and renamed into place. A kill leaves it to the next run's
    dead-temporary cleanup; a resumed run assembles the frames of the sidecar it continues
    into its own.

``frames_done`` of a sidecar is the largest k + 1 for which frames 0..k all exist (in
``base.h5`` or as frame files) and frame k's state exists. A kill at any moment leaves the
sidecar at some ``frames_done`` (a frame file whose state is missing is written again), and
``--resume`` continues from there; :func:`open_output` applies the one rule for existing
outputs (:func:`.existing.decide`) with the sidecar counted as the output's unfinished state.
"""
from __future__ import annotations

import contextlib
import errno
import fcntl
import json
import logging
import os
import re
import shutil
import time
import types
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

import h5py
import numpy as np

from ..errors import InputError, OutputExistsError, RunFailure, StageFileError
from . import simfile
from .existing import RESUME, SKIP, decide, same_inputs, stage_file_staleness
from .stagefile import (_decode, _load_json_attr, remove_dead_temporaries, temporary_path,
                        write_root_attrs)

log = logging.getLogger(__name__)

#: Suffix of the sidecar folder: ``SIM.h5`` → ``SIM.h5.partial``.
SUFFIX = ".partial"
_FRAME, _STATE = "frame_{:06d}.h5", "state_{:06d}.h5"
#: ``origin`` of a particle taken from the video (docs/contract.md, SIM.h5 ``origin``)
VIDEO_ORIGIN = 1
_FRAME_RE, _STATE_RE = re.compile(r"^frame_(\d{6,})\.h5$"), re.compile(r"^state_(\d{6,})\.h5$")


def partial_path(path: str | os.PathLike) -> Path:
    """The sidecar folder of the SIM.h5 at ``path``: ``SIM.h5.partial`` beside it."""
    path = Path(path)
    return path.with_name(path.name + SUFFIX)


# --------------------------------------------------------------------------- durable files
def _fsync_dir(folder: Path) -> None:
    """Make a rename in ``folder`` durable (the directory entry itself is data)."""
    fd = os.open(folder, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _fsync_file(path: Path) -> None:
    with open(path, "rb") as fh:
        os.fsync(fh.fileno())


def _write_h5(*files: tuple[Path, Any], sync_folder: bool = True) -> None:
    """Write each ``(path, fill)`` whole or not at all, in order: ``fill(h5py.File)`` on a
    temporary, fsync'ed; then the renames, in order, and one fsync of their folder (unless
    ``sync_folder`` is false: the caller does it)."""
    tmps = [temporary_path(path) for path, _ in files]
    try:
        for tmp, (_, fill) in zip(tmps, files):
            with h5py.File(tmp, "w", track_order=True) as f:
                fill(f)
            _fsync_file(tmp)
        for tmp, (path, _) in zip(tmps, files):
            os.replace(tmp, path)
    finally:
        for tmp in tmps:
            tmp.unlink(missing_ok=True)
    if sync_folder:
        _fsync_dir(files[0][0].parent)


def _link_state(frame_path: Path, state_path: Path) -> None:
    """The frame file that holds its state, as the state file too: a hard link (a copy, renamed
    in, where links fail); the caller fsyncs the folder. The frame first: a kill between the
    two leaves a frame without its state, which does not count and is written again."""
    try:
        os.link(frame_path, state_path)
    except OSError:  # a file system without hard links
        tmp = temporary_path(state_path)
        shutil.copyfile(frame_path, tmp)
        _fsync_file(tmp)
        os.replace(tmp, state_path)


#: a frame's state (its fields, the rows before a video tail, and the solver's arrays) of at
#: most this many bytes is written into the frame's own file (:meth:`SimWriter.write_frame`):
#: the active region's ~1.5k SPH particles at paper scale (150 kB; the frame file keeps them,
#: ~0.3 GB over 2,000 frames), not a whole box's (37k particles, 3.6 MB a frame)
ONE_FILE_STATE_BYTES = 512 << 10


def _state_bytes(head: Any, solver_state: Mapping[str, Any] | None) -> int:
    """Bytes of a slot's fields and its solver state's arrays."""
    n = sum(np.asarray(getattr(head, f)).nbytes for f in simfile.STATE_FIELDS)

    def walk(tree: Mapping[str, Any]) -> int:
        return sum(walk(v) if isinstance(v, Mapping) else
                   (0 if isinstance(v, str) else np.asarray(v).nbytes) for v in tree.values())
    return n + (walk(solver_state) if solver_state is not None else 0)


class _Lock:
    """An exclusive ``flock`` on ``folder/lock``, held while this process writes the sidecar.

    Raises
    ------
    OutputExistsError
        Another running process holds it.
    """

    def __init__(self, folder: Path) -> None:
        self.folder = folder
        self.fd: int | None = os.open(folder / "lock", os.O_RDWR | os.O_CREAT | os.O_CLOEXEC,
                                      0o644)
        try:
            fcntl.flock(self.fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as e:
            owner = os.pread(self.fd, 32, 0).decode(errors="replace").strip() or "?"
            self.release()
            if e.errno in (errno.EWOULDBLOCK, errno.EACCES):
                raise OutputExistsError(f"{folder}: being written by another running vidfluid "
                                        f"(pid {owner}); wait for it to end or stop it") from None
            raise
        os.ftruncate(self.fd, 0)
        os.pwrite(self.fd, f"{os.getpid()}\n".encode(), 0)

    def release(self) -> None:
        if self.fd is not None:
            os.close(self.fd)  # closing the descriptor drops the flock
            self.fd = None


def _remove_folder(folder: Path) -> None:
    """Remove a sidecar: renamed first to ``.NAME.<pid>.old`` (atomic), then deleted, so a kill
    mid-delete leaves a temporary that the next run's dead-temporary cleanup removes."""
    output = folder.with_name(folder.name[:-len(SUFFIX)])
    old = output.with_name(f".{output.name}.{os.getpid()}.old")
    shutil.rmtree(old, ignore_errors=True)
    os.replace(folder, old)
    shutil.rmtree(old, ignore_errors=True)


@contextlib.contextmanager
def _reading(path: Path):
    """A sidecar file open for reading; a damaged one (never by a kill: each is renamed in
    whole) is an exit-2 error naming it."""
    try:
        with h5py.File(path, "r") as f:
            yield f
    except (OSError, KeyError, ValueError) as e:
        raise StageFileError(f"{path}: unreadable ({e}); the sidecar is damaged, rerun with "
                             f"--overwrite") from None


def _pack(g: h5py.Group | h5py.File, name: str, tree: Mapping[str, Any]) -> None:
    """Write a nested mapping of arrays, numbers and strings as one dataset ``name`` (uint8:
    every number's bytes, in order) and the attribute ``name`` (JSON: each leaf's path, dtype,
    shape and byte range, or its string), instead of one dataset per leaf: the sidecar's
    solids and hook state are ~40 small arrays a frame, and each HDF5 dataset costs ~0.1 ms to
    create (:func:`_unpack` reads it back to the bit)."""
    raw, index = _pack_bytes(tree)
    g.create_dataset(name, data=np.frombuffer(raw, dtype=np.uint8))
    g.attrs[name] = index


def _pack_bytes(tree: Mapping[str, Any]) -> tuple[bytes, str]:
    """(every number's bytes, the JSON index) of :func:`_pack`."""
    index: list = []
    parts: list[bytes] = []
    offset = 0

    def walk(prefix: list[str], node: Mapping[str, Any]) -> None:
        nonlocal offset
        for key, value in node.items():
            path = prefix + [str(key)]
            if isinstance(value, Mapping):
                index.append([path, "group"])
                walk(path, value)
            elif isinstance(value, str):
                index.append([path, "str", value])
            else:
                a = np.asarray(value)  # (not ascontiguousarray: it makes a scalar 1-d)
                if a.dtype.kind not in "biuf":
                    raise TypeError(f"{'/'.join(path)}: cannot pack dtype {a.dtype}")
                raw = a.tobytes(order="C")
                index.append([path, a.dtype.str, list(a.shape), offset, len(raw)])
                parts.append(raw)
                offset += len(raw)

    walk([], tree)
    return b"".join(parts), json.dumps(index)


def _unpack(g: h5py.Group | h5py.File, name: str, *, items: bool = True) -> dict[str, Any]:
    """The mapping :func:`_pack` wrote as ``name`` in ``g``; with ``items`` a 0-d number comes
    back as a Python scalar, as :func:`.simfile.read_slot_group` reads a dataset."""
    return _unpack_bytes(g[name][()].tobytes(), _decode(g.attrs[name]), items=items)


def _unpack_bytes(buf: bytes, index: str, *, items: bool = True) -> dict[str, Any]:
    """The mapping of :func:`_pack_bytes`'s ``(buf, index)``; ``items`` as :func:`_unpack`."""
    out: dict[str, Any] = {}
    for entry in json.loads(index):
        path, kind = entry[0], entry[1]
        node = out
        for key in path[:-1]:
            node = node[key]
        if kind == "group":
            node[path[-1]] = {}
        elif kind == "str":
            node[path[-1]] = entry[2]
        else:
            shape, start, size = entry[2], entry[3], entry[4]
            v = np.frombuffer(buf[start:start + size], dtype=np.dtype(kind)).reshape(shape).copy()
            node[path[-1]] = v.item() if items and v.ndim == 0 else v
    return out


def _tail_rows(g: h5py.Group | h5py.File) -> tuple[int, int, np.ndarray]:
    """(start, stop, (stop - start,) bool) of the video rows ``g``'s ``video_tail`` names."""
    start, stop, count = (int(x) for x in g.attrs["video_tail"])
    mask = np.unpackbits(g["video_tail"][()], count=stop - start).astype(bool)
    if int(mask.sum()) != count:
        raise StageFileError(f"{g.file.filename}: video_tail: {int(mask.sum())} rows marked, "
                             f"{count} recorded; the sidecar is damaged, rerun with --overwrite")
    return start, stop, mask


def _read_tail(video: h5py.File, rows: tuple[int, int, np.ndarray]
               ) -> tuple[np.ndarray, np.ndarray]:
    """VOLUME.h5's position and velocity (float32, as stored) of the rows ``rows`` names."""
    start, stop, mask = rows
    return video["position"][start:stop][mask], video["velocity"][start:stop][mask]


def _read_slot(g: h5py.Group, *, items: bool = True
               ) -> tuple[dict[str, np.ndarray], dict[str, Any] | None]:
    """The fields and hook state of a sidecar slot (its hook packed, :func:`_pack`, or a
    group as in SIM.h5); ``items`` as :func:`_unpack` takes it."""
    if "hook_packed" in g.attrs:
        return ({field: g[field][()] for field in simfile.STATE_FIELDS},
                _unpack(g, "hook_packed", items=items))
    return simfile.read_slot_group(g)


# --------------------------------------------------------------------------- reading a sidecar
@dataclass
class _Sidecar:
    folder: Path
    attrs: dict[str, Any]  # header.h5 root attributes, strings decoded
    base_frames: int
    frames_done: int
    lock: _Lock


def _frames_done(folder: Path, base_frames: int) -> int:
    """Frames whose data (base or frame files) and state are all present, counted from 0."""
    names = os.listdir(folder)
    frames = {int(m.group(1)) for m in map(_FRAME_RE.match, names) if m}
    states = {int(m.group(1)) for m in map(_STATE_RE.match, names) if m}
    end = base_frames
    while end in frames:
        end += 1
    for k in range(end - 1, base_frames - 1, -1):
        if k in states:
            return k + 1
    return base_frames  # the state of frame base_frames - 1 is base.h5's resume slot


def _open_sidecar(path: Path) -> _Sidecar | None:
    """The sidecar of ``path`` locked by this process, or None where there is none worth keeping.

    A sidecar that holds no complete frame (killed before frame 0 was written, or before
    ``base.h5`` was linked) or whose frames the SIM.h5 at ``path`` already holds (killed after
    SIM.h5 was renamed into place, before the sidecar was removed) is removed here.
    """
    folder = partial_path(path)
    if not folder.exists() and not folder.is_symlink():
        return None
    if folder.is_symlink() or not folder.is_dir():
        raise OutputExistsError(f"{folder}: exists and is not a sidecar folder vidfluid wrote; "
                                f"remove it")
    lock = _Lock(folder)
    try:
        for p in folder.iterdir():  # the lock is ours: any temporary in here is a dead run's
            if p.name.endswith(".tmp.h5"):
                p.unlink(missing_ok=True)
        try:
            with h5py.File(folder / "header.h5", "r") as f:
                attrs = {k: _decode(v) for k, v in f.attrs.items()}
                base_frames = int(f["sidecar"].attrs["base_frames"])
        except (OSError, KeyError, TypeError, ValueError):
            attrs, base_frames = {}, -1
        done = (_frames_done(folder, base_frames)
                if base_frames == 0 or (base_frames > 0 and (folder / "base.h5").is_file())
                else 0)
        if done < 1:
            log.info("removing %s: it holds no complete frame", folder)
        elif _holds_frames(path, attrs, done):
            log.info("removing %s: %s already holds its %d frames", folder, path, done)
            done = 0
        if done < 1:
            _remove_folder(folder)
            lock.release()
            return None
    except BaseException:
        lock.release()
        raise
    return _Sidecar(folder, attrs, base_frames, done, lock)


def _holds_frames(path: Path, attrs: Mapping[str, Any], done: int) -> bool:
    """Whether the SIM.h5 at ``path`` is the sidecar's run with at least ``done`` frames."""
    try:
        with h5py.File(path, "r") as f:
            a = {k: _decode(v) for k, v in f.attrs.items()}
        return (_load_json_attr(a.get("params")) == _load_json_attr(attrs.get("params"))
                and same_inputs(_load_json_attr(a.get("inputs")),
                                _load_json_attr(attrs.get("inputs")))
                and int(a.get("frames_done", -1)) >= done)
    except (OSError, TypeError, ValueError):
        return False


def progress(path: str | os.PathLike) -> int | None:
    """``frames_done`` of the sidecar of ``path`` (another process may be writing it), or None.

    For watching a run (tests, scripts); takes no lock and changes nothing.
    """
    folder = partial_path(path)
    try:
        with h5py.File(folder / "header.h5", "r", locking=False) as f:
            base_frames = int(f["sidecar"].attrs["base_frames"])
        return _frames_done(folder, base_frames)
    except (OSError, KeyError, TypeError, ValueError):
        return None


# --------------------------------------------------------------------------- the rule
def open_output(path: str | os.PathLike, *, root: Mapping[str, Any],
                stage_attrs: Mapping[str, Any], solid_attrs: Mapping[str, Mapping[str, Any]],
                overwrite: bool, resume: bool, replace_stale: bool,
                video: str | os.PathLike | None = None) -> "SimWriter | None":
    """Decide what to do with an existing SIM.h5 and its sidecar, and open the run's writer.

    The rule of :func:`.existing.decide`, with the sidecar counted as the output's unfinished
    state (it takes precedence over a SIM.h5 at ``path``, which is the previous result, kept
    until the new one replaces it): no output and no sidecar, or ``overwrite``, start from
    frame 0 (a stale sidecar is removed); a complete current SIM.h5 without a sidecar is
    skipped; with ``resume`` a sidecar (or, without one, a SIM.h5) of the same inputs and
    parameters except the frame count is continued; ``replace_stale`` starts again; anything
    else is refused (exit 2). Temporaries of dead processes beside ``path`` are removed first.

    Parameters
    ----------
    path : path-like
        SIM.h5.
    root : mapping
        Keyword arguments of :func:`~vidfluid_cli.store.stagefile.write_root_attrs`
        (``params``, ``inputs``, ``fps``, ``meters_per_pixel``, ``rows``, ``cols``).
    stage_attrs : mapping
        The simulate stage's own root attributes (as for :func:`.simfile.create`).
    solid_attrs : mapping
        ``{name: {attr: value}}`` per-run attributes of the solids (placement).
    overwrite, resume, replace_stale : bool
        ``--overwrite``, ``--resume``, and ``vidfluid run``'s replacing of stale outputs.
    video : path-like, optional
        VOLUME.h5, the run's input: the rows that copied frames
        (:meth:`SimWriter.write_video_frame`) refer to.

    Returns
    -------
    SimWriter or None
        None when SIM.h5 is current (skip it).

    Raises
    ------
    OutputExistsError
        The output may not be replaced, or another running process writes its sidecar.
    """
    path = Path(path)
    record, inputs = root["params"], root["inputs"]
    path.parent.mkdir(parents=True, exist_ok=True)
    remove_dead_temporaries(path)
    side = _open_sidecar(path)
    try:
        def staleness() -> str | None:
            if side is not None:
                return (f"it is incomplete: an interrupted run left {side.frames_done} frames "
                        f"in {side.folder.name}, which --resume continues")
            return stage_file_staleness(path, "simulate", record, inputs)

        def resumable() -> str | None:
            if side is not None:
                return simfile.resume_problem_attrs(side.attrs, side.frames_done, record,
                                                    inputs)
            return simfile.resume_problem(path, record, inputs)

        action = decide(path, overwrite=overwrite, replace_stale=replace_stale,
                        staleness=staleness, resumable=resumable if resume else None,
                        partial=side.folder if side is not None else None)
        if action == SKIP:
            if side is not None:
                side.lock.release()
            return None
        video_path = Path(video) if video is not None else None
        if action == RESUME and side is not None:
            return SimWriter._continue(path, side, root, stage_attrs, solid_attrs, video_path)
        if side is not None:  # replaced: start again
            _remove_folder(side.folder)
            side.lock.release()
            side = None
        if action == RESUME:
            return SimWriter._extend(path, root, stage_attrs, solid_attrs, video_path)
        return SimWriter._fresh(path, root, stage_attrs, solid_attrs, video_path)
    except BaseException:
        if side is not None:
            side.lock.release()
        raise


# --------------------------------------------------------------------------- writing a run
class SimWriter:
    """One simulate run's output: durable frames in the sidecar, then SIM.h5. Make it with
    :func:`open_output`; use as a context manager.

    Leaving the ``with`` block without :meth:`finish` keeps the sidecar for ``--resume``
    (interrupted: Ctrl-C, a kill, an error while running), except that a
    :class:`~vidfluid_cli.errors.RunFailure` (the simulation became unstable) assembles the
    frames done into an incomplete SIM.h5 (``complete`` false, ``frames_done``) at the output
    path, as the contract says, and an input error on a run that started from frame 0 removes
    the sidecar (a failed command leaves nothing behind).

    Attributes
    ----------
    path : Path
        SIM.h5.
    folder : Path
        The sidecar.
    frames_done : int
        Frames complete so far (0 for a fresh run).
    video : Path or None
        VOLUME.h5, which copied frames refer to.
    """

    def __init__(self, path: Path, folder: Path, lock: _Lock, base_frames: int,
                 frames_done: int, fresh: bool, video: Path | None = None) -> None:
        self.path, self.folder, self._lock, self.video = path, folder, lock, video
        self.base_frames, self.frames_done, self._fresh_run = base_frames, frames_done, fresh
        self._totals = dict(substeps=0, dt_min=np.nan, dt_max=np.nan, wall_hits=0)
        self._closed = False
        #: SIM.h5 being assembled while the run goes on (:meth:`write_frame`), else None
        self._live: _Assembly | None = None
        #: wall seconds spent making frames durable (:meth:`write_frame`) and assembling SIM.h5
        self.seconds = dict(frames=0.0, assembly=0.0)

    # -- making one -------------------------------------------------------------------------
    @staticmethod
    def _header(folder: Path, root: Mapping[str, Any], stage_attrs: Mapping[str, Any],
                solid_attrs: Mapping[str, Mapping[str, Any]], base_frames: int) -> None:
        def fill(f: h5py.File) -> None:
            write_root_attrs(f, "simulate", **root)
            for k, v in stage_attrs.items():
                f.attrs[k] = v
            simfile.write_solid_attrs(f, solid_attrs)
            f.create_group("sidecar").attrs["base_frames"] = np.int64(base_frames)
        _write_h5((folder / "header.h5", fill))

    @classmethod
    def _new_folder(cls, path: Path) -> tuple[Path, _Lock]:
        folder = partial_path(path)
        folder.mkdir(exist_ok=True)
        lock = _Lock(folder)
        for p in folder.iterdir():  # a folder left empty-handed by a kill before its header
            if p.name != "lock":
                shutil.rmtree(p) if p.is_dir() else p.unlink()
        return folder, lock

    @classmethod
    def _fresh(cls, path, root, stage_attrs, solid_attrs, video=None) -> "SimWriter":
        folder, lock = cls._new_folder(path)
        try:
            cls._header(folder, root, stage_attrs, solid_attrs, 0)
        except BaseException:
            lock.release()
            raise
        return cls(path, folder, lock, 0, 0, fresh=True, video=video)

    @classmethod
    def _extend(cls, path, root, stage_attrs, solid_attrs, video=None) -> "SimWriter":
        """Continue the SIM.h5 at ``path`` (:func:`.simfile.resume_problem` None): its first
        ``frames_done`` frames become the base of a new sidecar."""
        with h5py.File(path, "r") as f:
            done = int(f.attrs["frames_done"])
        folder, lock = cls._new_folder(path)
        try:
            cls._header(folder, root, stage_attrs, solid_attrs, done)
            base = folder / "base.h5"
            try:
                os.link(path, base)  # same folder, so same file system; O(1), never copied
            except OSError:
                tmp = temporary_path(base)
                shutil.copyfile(path, tmp)
                _fsync_file(tmp)
                os.replace(tmp, base)
            _fsync_dir(folder)
            w = cls(path, folder, lock, done, done, fresh=False, video=video)
            w._read_totals()
        except BaseException:
            lock.release()
            raise
        return w

    @classmethod
    def _continue(cls, path, side: _Sidecar, root, stage_attrs, solid_attrs, video=None
                  ) -> "SimWriter":
        """Continue a sidecar (its resume check passed): the header takes the new parameters
        (only the frame count may differ) and what lies beyond ``frames_done`` is dropped."""
        done = side.frames_done
        cls._header(side.folder, root, stage_attrs, solid_attrs, side.base_frames)
        for name in os.listdir(side.folder):
            m = _FRAME_RE.match(name)
            if m and int(m.group(1)) >= done:
                (side.folder / name).unlink()
            m = _STATE_RE.match(name)
            if m and not done - 2 <= int(m.group(1)) < done:
                (side.folder / name).unlink()
        w = cls(path, side.folder, side.lock, side.base_frames, done, fresh=False, video=video)
        w._read_totals()
        return w

    # -- reading the state to continue from -------------------------------------------------
    def _read_totals(self) -> None:
        k = self.frames_done - 1
        if k >= self.base_frames:
            with _reading(self.folder / _STATE.format(k)) as f:
                a = f.attrs
                self._totals = dict(substeps=int(a["substeps"]), dt_min=float(a["dt_min"]),
                                    dt_max=float(a["dt_max"]),
                                    wall_hits=int(a["wall_hits_total"]))
        else:
            with _reading(self.folder / "base.h5") as f:
                a = f.attrs
                self._totals = dict(substeps=int(a["substeps"]), dt_min=float(a["dt_min"]),
                                    dt_max=float(a["dt_max"]),
                                    wall_hits=int(np.sum(f["wall_hits"][:self.base_frames]))
                                    if "wall_hits" in f else 0)

    def totals(self) -> tuple[int, int, float, float]:
        """(substeps, wall_hits, dt_min, dt_max) over frames 0..frames_done - 1 (s for dt)."""
        t = self._totals
        return t["substeps"], t["wall_hits"], t["dt_min"], t["dt_max"]

    def read_state(self) -> tuple[dict[str, np.ndarray], dict[str, Any] | None]:
        """The solver state fields and hook state (None without solids) of the last frame done."""
        k = self.frames_done - 1
        if k >= self.base_frames:
            with _reading(self.folder / _STATE.format(k)) as f:
                g = f["slot"]
                rows = g.attrs.get("video_rows")
                if rows is None:
                    fields, hook = _read_slot(g)
                    if "video_tail" in g.attrs:
                        fields = self._with_tail(g, fields)
                    return fields, hook
                mass = float(g.attrs["mass"])
            return self._video_state(rows, mass), None
        with _reading(self.folder / "base.h5") as f:
            return simfile.read_slot(f, k)

    def read_solver_state(self) -> dict[str, Any] | None:
        """The pressure solver's carried state (``solver.state()``) of the last frame done, None
        where the slot has none (:func:`.simfile.read_slot_solver`)."""
        k = self.frames_done - 1
        if k >= self.base_frames:
            with _reading(self.folder / _STATE.format(k)) as f:
                return simfile.read_slot_solver(f["slot"])
        with _reading(self.folder / "base.h5") as f:
            return simfile.read_slot_solver(f[f"resume/slot{k % 2}"])

    def _video(self) -> h5py.File:
        """VOLUME.h5 open for reading (the rows copied frames refer to)."""
        if self.video is None:
            raise StageFileError(f"{self.folder}: holds frames copied from the video, and no "
                                 f"VOLUME.h5 was given to read them from")
        try:
            return h5py.File(self.video, "r")
        except OSError as e:
            raise StageFileError(f"{self.video}: unreadable ({e})") from None

    def _video_state(self, rows, mass: float) -> dict[str, np.ndarray]:
        """The solver state of a copied frame: VOLUME.h5 rows ``rows`` = [start, stop] at full
        precision, ``mass`` (kg) each, origin 1, density, pressure, acceleration 0."""
        a, b = int(rows[0]), int(rows[1])
        with self._video() as v:
            position = v["position"][a:b].astype(np.float64)
            velocity = v["velocity"][a:b].astype(np.float64)
        n = b - a
        return dict(position=position, velocity=velocity, mass=np.full(n, mass),
                    density=np.zeros(n), pressure=np.zeros(n), acceleration=np.zeros((n, 3)),
                    origin=np.full(n, VIDEO_ORIGIN, np.uint8), active=np.ones(n, dtype=bool))

    def _with_tail(self, g: h5py.Group | h5py.File, head: dict[str, np.ndarray],
                   video: h5py.File | None = None) -> dict[str, np.ndarray]:
        """The solver state of a slot ``g`` whose last rows are the video's: ``head`` (the
        fields of the rows before them) with the tail that ``g``'s ``video_tail`` names
        appended (VOLUME.h5 rows at full precision, ``video_tail_mass`` kg each, origin 1,
        density, pressure, acceleration 0, active)."""
        rows = _tail_rows(g)
        mass = float(g.attrs["video_tail_mass"])
        with contextlib.ExitStack() as stack:
            v = video if video is not None else stack.enter_context(self._video())
            position, velocity = _read_tail(v, rows)
        m = len(position)
        tail = dict(position=position.astype(np.float64), velocity=velocity.astype(np.float64),
                    mass=np.full(m, mass), density=np.zeros(m), pressure=np.zeros(m),
                    acceleration=np.zeros((m, 3)), origin=np.full(m, VIDEO_ORIGIN, np.uint8),
                    active=np.ones(m, dtype=bool))
        return {f: np.concatenate([np.asarray(head[f]), tail[f].astype(
            np.asarray(head[f]).dtype, copy=False)]) for f in simfile.STATE_FIELDS}

    # -- one frame ------------------------------------------------------------------------------
    def write_frame(self, k: int, t: float, state: Any, hook_state: Mapping[str, Any] | None,
                    correction: Mapping[str, Any], *, wall_hits: int, substeps: int,
                    dt_min: float, dt_max: float,
                    video_tail: tuple[int, int, np.ndarray] | None = None,
                    solver_state: Mapping[str, Any] | None = None) -> None:
        """Make output frame ``k`` durable: its data, then its resume state, each renamed in.

        Parameters
        ----------
        k : int
            Output frame, ``frames_done`` (frames are written in order).
        t : float
            Simulated time, s.
        state : FluidState
            Anything with the :data:`.simfile.STATE_FIELDS` as attributes; ``position``,
            ``velocity`` (N, 3) m and m/s, ``origin`` (N,) uint8.
        hook_state : mapping or None
            :meth:`RigidHook.state` snapshot, None without solids.
        correction : mapping
            The frame's correction statistics (:data:`.simfile.CORRECTION_STATS`).
        wall_hits : int
            Wall-clamp hits in the interval ending at frame ``k``.
        substeps : int
            Sub-steps so far (frames 0..k).
        dt_min, dt_max : float
            Smallest and largest sub-step so far, s (NaN at frame 0).
        video_tail : (start, stop, (stop - start,) bool array), optional
            The state's last rows are VOLUME.h5 rows ``start..stop`` where the mask is true,
            in order, exactly as the file stores them (positions and velocities, no cap
            applied), ``origin`` 1, no density, pressure or acceleration, active, one mass:
            the frame and its state refer to those rows instead of holding them (module
            docstring). A state whose tail is not such (checked here) is written whole.
        solver_state : mapping, optional
            What the pressure solver carries between sub-steps (``solver.state()``), into the
            slot's ``solver/`` (:func:`.simfile.fill_slot`); None for WCSPH.
        """
        if k != self.frames_done:
            raise ValueError(f"frame {k} written after {self.frames_done} frames")
        t_start = time.perf_counter()
        tail = self._tail(state, video_tail)
        head = state if tail is None else types.SimpleNamespace(
            **{f: getattr(state, f)[:state.position.shape[0] - tail[2]]
               for f in simfile.STATE_FIELDS})

        def refer(g: h5py.Group | h5py.File) -> None:
            g.attrs["video_tail"] = np.array(tail[:3], dtype=np.int64)
            g.create_dataset("video_tail", data=tail[3])

        solids: dict[str, dict[str, Any]] = {}
        for name, s in (hook_state or {}).get("solids", {}).items():
            sd = solids[name] = {}
            for key in simfile.SOLID_SERIES:
                if key in s:
                    sd[key] = np.asarray(s[key], dtype=np.float64).ravel()
            if "body_particles" in s:
                sd["body_particles"] = np.asarray(s["body_particles"], dtype=np.float32)
            for key in simfile.SOLID_ATTRS:
                if key in s:
                    sd[key] = s[key]

        def frame(f: h5py.File) -> None:
            f.attrs["time"] = float(t)
            f.attrs["wall_hits"] = np.int64(wall_hits)
            f.create_dataset("position", data=np.asarray(head.position, dtype=np.float32))
            f.create_dataset("velocity", data=np.asarray(head.velocity, dtype=np.float32))
            f.create_dataset("origin", data=np.asarray(head.origin))
            if tail is not None:
                refer(f)
            f.create_dataset("correction", data=np.array(
                [np.nan if correction.get(n) is None else float(correction[n])
                 for n in simfile.CORRECTION_STATS]))
            if hook_state is not None:
                _pack(f, "solids_packed", solids)  # one dataset, not ~7 a solid

        def slot(f: h5py.File) -> None:
            g = f.require_group("slot")
            if tail is not None:
                refer(g)
                g.attrs["video_tail_mass"] = tail[4]
            simfile.fill_slot(g, k, head, None, solver_state)
            if hook_state is not None:
                _pack(g, "hook_packed", hook_state)  # one dataset, not ~15 a solid
            total = self._totals["wall_hits"] + int(wall_hits)
            f.attrs.update(substeps=np.int64(substeps), dt_min=float(dt_min),
                           dt_max=float(dt_max), wall_hits_total=np.int64(total))

        frame_path, state_path = self.folder / _FRAME.format(k), self.folder / _STATE.format(k)
        if _state_bytes(head, solver_state) <= ONE_FILE_STATE_BYTES:
            # a small state (the active region's SPH particles) shares the frame's file: one
            # file written and fsync'ed a frame, not two (the frame keeps the state's bytes)
            def both(f: h5py.File) -> None:
                frame(f)
                slot(f)
            state_path.unlink(missing_ok=True)  # a dead run's (its frame file was removed)
            _write_h5((frame_path, both), sync_folder=False)
            _link_state(frame_path, state_path)
            _fsync_dir(self.folder)
        else:
            # the frame, then its state: a kill between the two renames leaves the frame
            # without its state, which does not count (frames_done stays k) and is written again
            _write_h5((frame_path, frame), (state_path, slot))
        self.frames_done = k + 1
        self._totals = dict(substeps=int(substeps), dt_min=float(dt_min), dt_max=float(dt_max),
                            wall_hits=self._totals["wall_hits"] + int(wall_hits))
        (self.folder / _STATE.format(k - 2)).unlink(missing_ok=True)  # resume needs 2 at most
        # the frame, durable, into SIM.h5's temporary too, from memory: what the assembly would
        # read back from the frame file (solids through the same pack and unpack) and, for a
        # video tail, from VOLUME.h5 (the state's tail holds those rows, as stored: see
        # video_tail above; float32 to float64 and back is exact)
        if self._live is None:
            self._live = _Assembly(self)
            self._copy_frames(self._live, k, in_place=False)  # this process's earlier frames
        self._live.append(k, dict(
            t=float(t), position=state.position, velocity=state.velocity, origin=state.origin,
            solids=None if hook_state is None else
            {"solids": _unpack_bytes(*_pack_bytes(solids), items=False)},
            correction=dict(zip(simfile.CORRECTION_STATS, np.array(
                [np.nan if correction.get(n) is None else float(correction[n])
                 for n in simfile.CORRECTION_STATS]))),
            wall_hits=int(wall_hits)))
        self.seconds["frames"] += time.perf_counter() - t_start

    def _tail(self, state: Any, video_tail) -> tuple[int, int, int, np.ndarray, float] | None:
        """(start, stop, count, packed bits, mass) of the video rows that end ``state``, or
        None where there are none or the state's tail is not the video's as stored."""
        if video_tail is None or self.video is None:
            return None
        start, stop, mask = int(video_tail[0]), int(video_tail[1]), np.asarray(video_tail[2])
        n, m = state.position.shape[0], int(np.count_nonzero(mask))
        if mask.dtype != bool or mask.shape != (stop - start,) or m == 0 or m > n:
            return None
        sl = slice(n - m, n)
        mass = float(state.mass[n - 1])
        # what the rebuilt tail is (_with_tail): anything else is written whole
        if not (np.all(state.mass[sl] == mass) and np.all(state.origin[sl] == VIDEO_ORIGIN)
                and np.all(state.active[sl]) and not np.any(state.density[sl])
                and not np.any(state.pressure[sl]) and not np.any(state.acceleration[sl])):
            return None
        return start, stop, m, np.packbits(mask), mass

    def write_video_frame(self, k: int, t: float, rows: tuple[int, int], mass: float, *,
                          substeps: int, dt_min: float, dt_max: float) -> None:
        """Make output frame ``k`` durable as a verbatim copy of the video's: VOLUME.h5 rows
        ``rows`` = (start, stop), positions and velocities as stored, ``origin`` 1, each
        particle of ``mass`` kg, no solid and no correction (the stage's copy when the scene
        has no solid, docs/region.md). The frame and its state refer to the rows instead of
        holding them (module docstring), so a frame costs two small files; SIM.h5 gets the
        rows when it is assembled. Otherwise as :meth:`write_frame`."""
        if k != self.frames_done:
            raise ValueError(f"frame {k} written after {self.frames_done} frames")
        if self.video is None:
            raise ValueError("write_video_frame needs the run's VOLUME.h5 (open_output video=)")
        t_start = time.perf_counter()
        span = np.array([int(rows[0]), int(rows[1])], dtype=np.int64)

        def both(f: h5py.File) -> None:
            # the frame's attributes and its slot in one file, which is both the frame file
            # and (a hard link) the state file: one file written and fsync'ed, not two
            f.attrs["time"] = float(t)
            f.attrs["wall_hits"] = np.int64(0)
            f.attrs["video_rows"] = span
            f.create_dataset("correction",
                             data=np.full(len(simfile.CORRECTION_STATS), np.nan))
            g = f.require_group("slot")
            g.attrs["video_rows"] = span
            g.attrs["mass"] = float(mass)
            g.attrs["frame"] = k  # last, as fill_slot writes it
            f.attrs.update(substeps=np.int64(substeps), dt_min=float(dt_min),
                           dt_max=float(dt_max),
                           wall_hits_total=np.int64(self._totals["wall_hits"]))

        frame_path, state_path = self.folder / _FRAME.format(k), self.folder / _STATE.format(k)
        state_path.unlink(missing_ok=True)  # a dead run's (its frame file was removed)
        # the frame, then its state: a kill between the rename and the link leaves the frame
        # without its state, which does not count (frames_done stays k) and is written again
        _write_h5((frame_path, both), sync_folder=False)
        _link_state(frame_path, state_path)
        _fsync_dir(self.folder)
        self.frames_done = k + 1
        self._totals = dict(substeps=int(substeps), dt_min=float(dt_min), dt_max=float(dt_max),
                            wall_hits=self._totals["wall_hits"])
        (self.folder / _STATE.format(k - 2)).unlink(missing_ok=True)  # resume needs 2 at most
        if self._live is not None:  # SIM.h5 is being assembled: the rows, read now
            for fr in self._frames(None, k + 1, self._live.video(), first=k):
                self._live.append(k, fr)
        self.seconds["frames"] += time.perf_counter() - t_start

    # -- the end --------------------------------------------------------------------------------
    def finish(self) -> None:
        """Assemble the complete SIM.h5, rename it into place, remove the sidecar."""
        self._assemble(complete=True)

    def _assemble(self, *, complete: bool) -> None:
        """SIM.h5 from base.h5 and the frame files, via :mod:`.simfile` (the contract's layout),
        written to ``.SIM.h5.<pid>.tmp.h5``, fsync'ed and renamed; then the sidecar goes.

        Where the frames were appended to that temporary while the run went on
        (:meth:`write_frame`), only the resume slots and the totals are left to write."""
        done = self.frames_done
        if done < 1:
            raise ValueError("no frame to assemble")
        t_start = time.perf_counter()
        asm, self._live = self._live, None
        if asm is not None and asm.done != done:  # (never: each frame is appended when durable)
            asm.abort()
            asm = None
        if asm is None:
            asm = _Assembly(self)
            try:
                self._copy_frames(asm, done)
            except BaseException:
                asm.abort()
                raise
        asm.commit(self, complete)
        _fsync_dir(self.path.parent)
        _remove_folder(self.folder)
        self.close()
        self.seconds["assembly"] = time.perf_counter() - t_start
        log.debug("%s: assembled from %d frames in %.3f s (the sidecar's frame writes took "
                 "%.3f s)", self.path, done, self.seconds["assembly"], self.seconds["frames"])

    def _copy_frames(self, asm: "_Assembly", done: int, *, in_place: bool = True) -> None:
        """Frames 0..done - 1, from base.h5 and the frame files, into ``asm`` (its
        :class:`.simfile.FrameWriter`, made here); with ``in_place`` (no frame appended
        after them), a run whose every frame is a copy of the video's has its rows copied
        chunk by chunk (:func:`.simfile.copy_video_rows`)."""
        base, f = asm.base, asm.f
        spans, tails = zip(*[self._video_rows(k) for k in range(self.base_frames, done)]) \
            if done > self.base_frames else ((), ())
        video = asm.video() if any(s is not None for s in spans + tails) else None
        # every frame a copy of the video's, in order from its first row (no solid): the
        # rows are VOLUME.h5's, copied chunk by chunk as stored (no recompression)
        if (in_place and base is None and spans and all(s is not None for s in spans)
                and spans[0][0] == 0 and all(a[1] == b[0] for a, b in zip(spans, spans[1:]))
                and simfile.copy_video_rows(f, video, int(spans[-1][1]), VIDEO_ORIGIN)):
            asm.start(rows_in_place=True)
            frames = self._frames(base, done, video, rows=False)
        else:
            asm.start()
            frames = self._frames(base, done, video)
        for k, fr in enumerate(frames):
            asm.append(k, fr)

    def _video_rows(self, k: int) -> tuple[np.ndarray | None, np.ndarray | None]:
        """[start, stop] of the VOLUME.h5 rows that sidecar frame ``k`` copies, and its
        ``video_tail`` attribute; each None where it has none."""
        with _reading(self.folder / _FRAME.format(k)) as fr:
            rows, tail = fr.attrs.get("video_rows"), fr.attrs.get("video_tail")
        return (None if rows is None else np.asarray(rows, dtype=np.int64),
                None if tail is None else np.asarray(tail, dtype=np.int64))

    def _frames(self, base: h5py.File | None, done: int, video: h5py.File | None = None,
                rows: bool = True, first: int | None = None):
        """Each frame's record for :func:`.simfile.write_frames`, in order (copied frames read
        from ``video``, VOLUME.h5; with ``rows`` false, their row count ``n`` only): base.h5's
        frames then the sidecar's up to ``done`` - 1, or with ``first`` the sidecar's
        ``first``..``done`` - 1 only."""
        if base is not None and first is None:
            off = base["frame_offsets"][:self.base_frames + 1]
            for k in range(self.base_frames):
                sl = slice(int(off[k]), int(off[k + 1]))
                solids = {}
                for name, g in (base["solids"].items() if "solids" in base else ()):
                    sd = {key: g[key][k] for key in simfile.SOLID_SERIES if key in g}
                    if "body_particles" in g:
                        sd["body_particles"] = g["body_particles"][()]
                    sd.update(g.attrs)
                    solids[name] = sd
                yield dict(t=base["time"][k], position=base["position"][sl],
                           velocity=base["velocity"][sl], origin=base["origin"][sl],
                           solids={"solids": solids} if "solids" in base else None,
                           correction={n: base["correction"][n][k]
                                       for n in simfile.CORRECTION_STATS
                                       if n in base["correction"]},
                           wall_hits=base["wall_hits"][k] if "wall_hits" in base else 0)
        for k in range(self.base_frames if first is None else first, done):
            with _reading(self.folder / _FRAME.format(k)) as fr:
                span = fr.attrs.get("video_rows")
                if span is not None:
                    frame = dict(t=fr.attrs["time"], solids=None, wall_hits=fr.attrs["wall_hits"],
                                 correction=dict(zip(simfile.CORRECTION_STATS,
                                                     fr["correction"][()])))
            if span is not None:  # a copied frame: its rows are VOLUME.h5's
                a, b = int(span[0]), int(span[1])
                if rows:
                    frame.update(position=video["position"][a:b],
                                 velocity=video["velocity"][a:b],
                                 origin=np.full(b - a, VIDEO_ORIGIN, np.uint8))
                else:
                    frame["n"] = b - a
                yield frame
                continue
            with _reading(self.folder / _FRAME.format(k)) as fr:
                solids = {}
                if "solids_packed" in fr.attrs:  # packed (_pack)
                    solids = _unpack(fr, "solids_packed", items=False)
                for name, g in (fr["solids"].items() if "solids" in fr else ()):
                    sd = {key: g[key][()] for key in g}
                    sd.update(g.attrs)
                    solids[name] = sd
                frame = dict(t=fr.attrs["time"], position=fr["position"][()],
                             velocity=fr["velocity"][()], origin=fr["origin"][()],
                             solids={"solids": solids} if ("solids" in fr or "solids_packed"
                                                          in fr.attrs) else None,
                             correction=dict(zip(simfile.CORRECTION_STATS,
                                                 fr["correction"][()])),
                             wall_hits=fr.attrs["wall_hits"])
                if "video_tail" in fr.attrs:  # the rows after these are VOLUME.h5's
                    position, velocity = _read_tail(video, _tail_rows(fr))
                    frame.update(position=np.concatenate([frame["position"], position]),
                                 velocity=np.concatenate([frame["velocity"], velocity]),
                                 origin=np.concatenate([frame["origin"], np.full(
                                     len(position), VIDEO_ORIGIN, np.uint8)]))
            yield frame

    def _copy_slots(self, f: h5py.File) -> None:
        """The resume slots of the last two frames, from their state files or base.h5."""
        for k in (self.frames_done - 2, self.frames_done - 1):
            if k < 0:
                continue
            name = f"slot{k % 2}"
            if k >= self.base_frames:
                with _reading(self.folder / _STATE.format(k)) as s:
                    rows = s["slot"].attrs.get("video_rows")
                    if rows is None and "video_tail" in s["slot"].attrs:
                        # its state written out whole, as fill_slot does, then its hook
                        g = s["slot"]
                        fields, hook = _read_slot(g, items=False)
                        simfile.fill_slot(f["resume"].create_group(name), int(g.attrs["frame"]),
                                          types.SimpleNamespace(**self._with_tail(g, fields)),
                                          hook, simfile.read_slot_solver(g))
                        continue
                    if rows is None:
                        if "hook_packed" in s["slot"].attrs:  # written out as fill_slot does
                            fields, hook = _read_slot(s["slot"], items=False)
                            simfile.fill_slot(f["resume"].create_group(name),
                                              int(s["slot"].attrs["frame"]),
                                              types.SimpleNamespace(**fields), hook,
                                              simfile.read_slot_solver(s["slot"]))
                        else:
                            s.copy(s["slot"], f["resume"], name=name)
                        continue
                    mass = float(s["slot"].attrs["mass"])
                # a copied frame's slot: its state written out whole, as fill_slot does
                state = self._video_state(rows, mass)
                simfile.fill_slot(f["resume"].create_group(name), k,
                                  types.SimpleNamespace(**state), None)
            else:
                with _reading(self.folder / "base.h5") as b:
                    src = b.get(f"resume/{name}")
                    if src is not None and int(src.attrs.get("frame", -1)) == k:
                        b.copy(src, f["resume"], name=name)

    def close(self) -> None:
        """Release the sidecar (kept on disk unless :meth:`finish` removed it)."""
        if self._live is not None:  # left before finish: SIM.h5's temporary is not kept
            self._live.abort()
            self._live = None
        if not self._closed:
            self._lock.release()
            self._closed = True

    def __enter__(self) -> "SimWriter":
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        try:
            if exc_type is not None and not self._closed:
                if issubclass(exc_type, RunFailure) and self.frames_done:
                    self._assemble(complete=False)  # the frames before the failure, kept
                elif issubclass(exc_type, InputError) and self._fresh_run:
                    _remove_folder(self.folder)
        finally:
            self.close()


class _Assembly:
    """SIM.h5 being assembled into its temporary ``.SIM.h5.<pid>.tmp.h5``
    (:meth:`SimWriter._assemble`).

    Made with the root, stage and solid attributes of the sidecar's header, base.h5 open where
    the run continues an existing SIM.h5 and VOLUME.h5 opened at the first need; frames are
    appended in order (:class:`.simfile.FrameWriter`), then :meth:`commit` writes the resume
    slots and totals, fsyncs the temporary and renames it into place, or :meth:`abort`
    removes it. A ``simulate`` run makes it at its first frame and appends every frame once it
    is durable in the sidecar, so the end of the run reads no frame back (and VOLUME.h5 not a
    third time); a kill leaves the temporary of a dead process, which the next run removes
    (:func:`.stagefile.remove_dead_temporaries`), and the sidecar is what it resumes from.

    Attributes
    ----------
    f : h5py.File
        The temporary, open for writing.
    base : h5py.File or None
        base.h5, open for reading.
    done : int
        Frames appended (0..done - 1).
    """

    def __init__(self, writer: SimWriter) -> None:
        self.writer = writer
        self.tmp = temporary_path(writer.path)
        self._stack = contextlib.ExitStack()
        self._video: h5py.File | None = None
        self.frames: simfile.FrameWriter | None = None
        self.f: h5py.File | None = None
        self.base: h5py.File | None = None
        self.done = 0
        try:
            with _reading(writer.folder / "header.h5") as h:
                a = {k: _decode(v) for k, v in h.attrs.items()}
                root = dict(params=_load_json_attr(a["params"]),
                            inputs=_load_json_attr(a["inputs"]), fps=a["fps"],
                            meters_per_pixel=a["meters_per_pixel"], rows=a["rows"],
                            cols=a["cols"])
                stage_attrs = {k: v for k, v in h.attrs.items()
                               if k not in simfile.ROOT_ATTR_NAMES}
                self.solid_attrs = {n: dict(g.attrs) for n, g in h["solids"].items()} \
                    if "solids" in h else {}
            self.f = simfile.create(self.tmp, root, stage_attrs)
            if writer.base_frames:
                with _reading(writer.folder / "base.h5"):  # readable (checked when resumed)
                    pass
                self.base = self._stack.enter_context(h5py.File(writer.folder / "base.h5", "r"))
                if "wall_hits" not in self.base:
                    del self.f["wall_hits"]  # a file from before wall_hits: resumed without it
        except BaseException:
            self.abort()
            raise

    def video(self) -> h5py.File:
        """VOLUME.h5, open for reading (the rows copied frames and video tails refer to)."""
        if self._video is None:
            self._video = self._stack.enter_context(self.writer._video())
        return self._video

    def start(self, *, rows_in_place: bool = False) -> None:
        """Begin appending frames (``rows_in_place`` as :class:`.simfile.FrameWriter` takes it)."""
        self.frames = simfile.FrameWriter(self.f, rows_in_place=rows_in_place)

    def append(self, k: int, frame: Mapping[str, Any]) -> None:
        """Frame ``k`` (the next), a record as :func:`.simfile.write_frames` takes it."""
        if self.frames is None:
            self.start()
        if k != self.done:
            raise ValueError(f"frame {k} appended after {self.done} frames")
        self.frames.append(frame)
        self.done = k + 1

    def commit(self, writer: SimWriter, complete: bool) -> None:
        """The frames' offsets and series, the solids' placement attributes, the resume slots
        and totals; fsync'ed and renamed to SIM.h5 (``complete`` as :func:`.simfile.finish`)."""
        try:
            if self.frames is None:
                self.start()
            self.frames.close()
            f = self.f
            simfile.write_solid_attrs(f, self.solid_attrs)
            writer._copy_slots(f)
            t = writer._totals
            simfile.end_frame(f, self.done, t["substeps"], t["dt_min"], t["dt_max"])
            if complete:
                simfile.finish(f)
            f.close()
            self._stack.close()
            _fsync_file(self.tmp)
            os.replace(self.tmp, writer.path)
        finally:
            self.abort()

    def abort(self) -> None:
        """Close everything and remove the temporary (nothing once :meth:`commit` renamed it)."""
        try:
            if self.frames is not None:
                self.frames.abort()
            if self.f is not None:
                self.f.close()
            self._stack.close()
        finally:
            self.tmp.unlink(missing_ok=True)
