"""HDF5 stage files: schema, provenance, validated reading, atomic writing, skip-or-refuse.

Every stage reads its input and writes its output through this module, so the rules of
``docs/contract.md`` ("Files") live in one place:

* root attributes on every file: ``vidfluid_stage``, ``schema_version``, ``vidfluid_version``,
  ``params`` (JSON), ``inputs`` (JSON of paths and content digests), ``fps``,
  ``meters_per_pixel``, ``rows``, ``cols`` and ``complete`` (written true as the very last step);
* a finished file is written under a temporary name in the output's folder and renamed into place,
  so a killed or failed run never leaves a partial file at the output path;
* reading checks, in order, that the file exists, is HDF5, is not truncated, is a vidfluid file of
  the expected stage, has a supported schema version, is complete, and holds the required datasets
  with the expected dimensions, kinds and mutually consistent shapes. Anything else raises
  :class:`~vidfluid_cli.errors.StageFileError` (exit status 2) naming the file and the field.
"""
from __future__ import annotations

import hashlib
import json
import logging
import os
import re
import shutil
import zlib
from collections import deque
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterable, Mapping

import h5py
import numpy as np

from .. import __version__
from ..errors import StageFileError
from ..limits import check_allocation

log = logging.getLogger(__name__)

SCHEMA_VERSION = 1
SUPPORTED_SCHEMA_VERSIONS = (1,)

#: Root attributes that every stage file carries.
ROOT_ATTRS = ("vidfluid_stage", "schema_version", "vidfluid_version", "params", "inputs", "fps",
              "meters_per_pixel", "rows", "cols", "complete")
#: Root attributes that a file written by other means may leave out (they only record provenance).
OPTIONAL_ROOT_ATTRS = ("vidfluid_version", "params", "inputs")


@dataclass(frozen=True)
class DatasetSpec:
    """Dimensions and numpy dtype kind (``f`` float, ``b`` bool, ``u`` unsigned, ``i`` signed)."""

    ndim: int
    kind: str


#: Required datasets per stage (the contract's minimum; extra datasets are fine).
STAGE_DATASETS: dict[str, dict[str, DatasetSpec]] = {
    "reconstruct": {"intensity": DatasetSpec(3, "f"), "height_raw": DatasetSpec(3, "f"),
                    "outlier_mask": DatasetSpec(3, "b"), "height": DatasetSpec(3, "f"),
                    "remap": DatasetSpec(4, "u")},
    "velocity": {"height": DatasetSpec(3, "f"), "u": DatasetSpec(3, "f"), "v": DatasetSpec(3, "f"),
                 "accel_u": DatasetSpec(3, "f"), "accel_v": DatasetSpec(3, "f")},
    "volumize": {"frame_offsets": DatasetSpec(1, "i"), "position": DatasetSpec(2, "f"),
                 "velocity": DatasetSpec(2, "f"), "surface": DatasetSpec(1, "b"),
                 "normal": DatasetSpec(2, "f")},
    "simulate": {"frame_offsets": DatasetSpec(1, "i"), "position": DatasetSpec(2, "f"),
                 "velocity": DatasetSpec(2, "f"), "origin": DatasetSpec(1, "u"),
                 "time": DatasetSpec(1, "f")},
}
#: Datasets a hand-written file may leave out (``surface``/``normal`` only matter for correction).
STAGE_OPTIONAL_DATASETS: dict[str, tuple[str, ...]] = {"volumize": ("surface", "normal")}
#: Working memory per pixel of one frame (SFS, clean-up and the velocity operators make a few
#: float64 copies of a frame, padded) and per particle of one frame (particle stages hold one
#: frame of positions, velocities, neighbour lists and SPH fields), bytes.
BYTES_PER_FRAME_PIXEL = 64
BYTES_PER_FRAME_PARTICLE = 256
#: Required stage-specific root attributes.
STAGE_ATTRS: dict[str, tuple[str, ...]] = {
    "reconstruct": ("method", "light_tilt_deg", "light_slant_deg", "light_estimated", "albedo"),
    "velocity": ("alpha", "bed_depth_m"),
    "volumize": ("particle_radius", "domain_min", "domain_max", "bed_depth_m"),
    "simulate": ("frames_done", "substeps", "dt_min", "dt_max"),
}
STAGE_OPTIONAL_ATTRS: dict[str, tuple[str, ...]] = {"volumize": ("bed_depth_m",)}
#: the stage attributes that hold one number (checked by type when the file is opened)
STAGE_NUMBER_ATTRS: dict[str, tuple[str, ...]] = {
    "reconstruct": ("light_tilt_deg", "light_slant_deg", "albedo"),
    "velocity": ("alpha", "bed_depth_m"),
    "volumize": ("particle_radius", "bed_depth_m"),
    "simulate": ("frames_done", "substeps", "dt_min", "dt_max"),
}
IMAGE_STAGES = ("reconstruct", "velocity")
PARTICLE_STAGES = ("volumize", "simulate")


# --------------------------------------------------------------------------- provenance
def file_digest(path: str | os.PathLike, *, block: int = 1 << 22) -> str:
    """Content digest of a file, or of a folder's files sorted by name (frame folders).

    Returns ``"sha256:<hex>"``.
    """
    path = Path(path)
    h = hashlib.sha256()
    files = sorted(p for p in path.iterdir() if p.is_file()) if path.is_dir() else [path]
    for p in files:
        if path.is_dir():
            h.update(p.name.encode() + b"\0")
        with open(p, "rb") as fh:
            while chunk := fh.read(block):
                h.update(chunk)
    return "sha256:" + h.hexdigest()


def describe_inputs(inputs: Mapping[str, str | os.PathLike | None]) -> dict[str, dict[str, str]]:
    """Provenance record of a stage's inputs: ``{role: {"path": ..., "digest": ...}}``."""
    out = {}
    for role, p in inputs.items():
        if p is None:
            continue
        out[role] = {"path": str(Path(p).resolve()), "digest": file_digest(p)}
    return out


def canonical_json(obj: Any) -> str:
    """JSON with sorted keys and numpy scalars/arrays turned into plain Python values."""
    return json.dumps(obj, sort_keys=True, default=_json_default)


def _json_default(o: Any) -> Any:
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, os.PathLike):
        return str(o)
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


def _decode(value: Any) -> Any:
    # Invalid UTF-8 in a string attribute (h5py hands it over as bytes, or as str with
    # surrogate escapes) becomes U+FFFD: it must still print in a one-line error or `info`.
    if isinstance(value, bytes):
        return value.decode("utf-8", "replace")
    if isinstance(value, str):
        try:
            value.encode("utf-8")
        except UnicodeEncodeError:
            return value.encode("utf-8", "surrogateescape").decode("utf-8", "replace")
        return value
    if isinstance(value, np.ndarray) and value.dtype.kind in "SO":
        return [_decode(v) for v in value.tolist()]
    if isinstance(value, np.generic):
        return value.item()
    return value


def write_root_attrs(f: h5py.File, stage: str, *, params: Mapping[str, Any],
                     inputs: Mapping[str, Any], fps: float, meters_per_pixel: float,
                     rows: int, cols: int, complete: bool = False) -> None:
    """Write the contract's root attributes onto an open file (``complete`` false by default)."""
    if stage not in STAGE_DATASETS:
        raise ValueError(f"unknown stage {stage!r}")
    f.attrs["vidfluid_stage"] = stage
    f.attrs["schema_version"] = np.int64(SCHEMA_VERSION)
    f.attrs["vidfluid_version"] = __version__
    f.attrs["params"] = canonical_json(params)
    f.attrs["inputs"] = canonical_json(inputs)
    f.attrs["fps"] = float(fps)
    f.attrs["meters_per_pixel"] = float(meters_per_pixel)
    f.attrs["rows"] = np.int64(rows)
    f.attrs["cols"] = np.int64(cols)
    f.attrs["complete"] = bool(complete)


def default_chunks(shape: tuple[int, ...]) -> tuple[int, ...] | None:
    """Chunk shape for a stage dataset: one frame per chunk for images, ~64k rows for particles."""
    if len(shape) == 0 or 0 in shape:
        return None
    if len(shape) >= 3:  # (T, H, W[, C]): one frame per chunk, streamed frame by frame
        return (1,) + tuple(shape[1:])
    if len(shape) == 2:
        return (min(shape[0], 65536), shape[1])
    return (min(shape[0], 65536),)


def create_dataset(f: h5py.File | h5py.Group, name: str, shape: tuple[int, ...], dtype: Any, *,
                   maxshape: tuple[int | None, ...] | None = None,
                   chunks: tuple[int, ...] | None = None, data: Any = None) -> h5py.Dataset:
    """Create a chunked, gzip-compressed dataset (readable by any HDF5 tool, not only h5py)."""
    shape = tuple(int(s) for s in shape)
    if chunks is None:
        chunks = default_chunks(tuple(1 if m is None else s for s, m in
                                      zip(shape, maxshape or shape)) if maxshape else shape)
        if maxshape is not None and chunks is None:
            chunks = tuple(max(1, min(s if s else 1, 65536)) for s in shape)
    kwargs = dict(chunks=chunks, compression="gzip", compression_opts=1, shuffle=True) \
        if chunks else {}
    return f.create_dataset(name, shape=shape, dtype=dtype, maxshape=maxshape, data=data,
                            track_times=False, **kwargs)


def gzip_shuffle_chunk(array: np.ndarray, level: int = 1) -> bytes:
    """One HDF5 chunk as the shuffle + deflate filter pipeline of :func:`create_dataset` stores
    it (byte planes, then zlib at ``level``), for ``write_direct_chunk``.

    Compressing on a worker thread (zlib releases the GIL) and handing HDF5 the finished chunk
    takes the compression, the largest cost of writing, off the single writer thread. The file
    is the same standard gzip file any HDF5 tool reads.
    """
    a = np.ascontiguousarray(array)
    size = a.dtype.itemsize
    raw = a.view(np.uint8).reshape(-1, size).T.tobytes() if size > 1 else a.view(np.uint8).tobytes()
    return zlib.compress(raw, level)


def direct_chunk_writable(ds: h5py.Dataset) -> bool:
    """Whether ``ds`` has exactly :func:`create_dataset`'s filters (shuffle, gzip level 1, no
    checksum or scale-offset), so chunks from :func:`gzip_shuffle_chunk` may be written as is."""
    return (ds.chunks is not None and ds.compression == "gzip" and ds.compression_opts == 1
            and bool(ds.shuffle) and not ds.fletcher32 and ds.scaleoffset is None)


class RowAppender:
    """Rows appended to the datasets of :func:`create_dataset` whose chunks span rows
    (``chunks = (C, ...)``), compressed on a thread pool and written whole.

    HDF5 compresses a chunk on the writing thread when it leaves the chunk cache; assembling
    SIM.h5 (a paper-scale clip: 1.9 M rows a run) spent most of its time there, on one core.
    Here each full chunk of C rows is shuffled and deflated by :func:`gzip_shuffle_chunk` on
    ``workers`` threads while the caller reads the next rows, then written with
    ``write_direct_chunk``; the last, partial chunk is written zero-padded to C rows, as HDF5
    stores an edge chunk. The datasets read back exactly as if written row by row.

    Datasets that are not empty, or whose filters differ (:func:`direct_chunk_writable`), are
    appended to through h5py as before. Use as a context manager; :meth:`close` writes what is
    left and sets the datasets' final lengths.

    Parameters
    ----------
    datasets : mapping of str to h5py.Dataset
        Resizable along axis 0.
    workers : int, optional
        Compression threads (default: the CPUs, at most 4).
    """

    #: compressed chunks in flight per worker (bounds the memory: C rows each)
    QUEUE_PER_WORKER = 2

    def __init__(self, datasets: Mapping[str, h5py.Dataset], workers: int | None = None) -> None:
        self.datasets = dict(datasets)
        self.direct = {n: ds.shape[0] == 0 and direct_chunk_writable(ds)
                       for n, ds in self.datasets.items()}
        self.rows = {n: int(ds.shape[0]) for n, ds in self.datasets.items()}
        self._buf = {n: np.empty(ds.chunks, dtype=ds.dtype)
                     for n, ds in self.datasets.items() if self.direct[n]}
        self._fill = dict.fromkeys(self._buf, 0)
        self._chunk = dict.fromkeys(self._buf, 0)
        self.workers = workers or max(1, min(4, os.cpu_count() or 1))
        self._pool = ThreadPoolExecutor(self.workers) if self._buf else None
        self._pending: deque = deque()

    def __enter__(self) -> "RowAppender":
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.close()
        elif self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None

    def append(self, name: str, data: np.ndarray) -> None:
        """Rows ``data`` (n, ...) at the end of dataset ``name``."""
        ds = self.datasets[name]
        data = np.asarray(data, dtype=ds.dtype)
        n = len(data)
        if not self.direct[name]:
            ds.resize(self.rows[name] + n, axis=0)
            ds[self.rows[name]:] = data
            self.rows[name] += n
            return
        buf, at = self._buf[name], 0
        while at < n:
            take = min(n - at, len(buf) - self._fill[name])
            buf[self._fill[name]:self._fill[name] + take] = data[at:at + take]
            self._fill[name] += take
            self.rows[name] += take
            at += take
            if self._fill[name] == len(buf):
                self._submit(name)

    def _submit(self, name: str) -> None:
        buf = self._buf[name]
        chunk = buf.copy()
        chunk[self._fill[name]:] = 0  # an edge chunk's padding (never read)
        k = self._chunk[name]
        self._pending.append((name, k, self._pool.submit(gzip_shuffle_chunk, chunk)))
        self._chunk[name] += 1
        self._fill[name] = 0
        while len(self._pending) > self.QUEUE_PER_WORKER * self.workers:
            self._write_one()

    def _write_one(self) -> None:
        name, k, fut = self._pending.popleft()
        ds = self.datasets[name]
        c = ds.chunks[0]
        # a chunk is written only inside the dataset's extent
        if ds.shape[0] < (k + 1) * c:
            ds.resize(max(ds.shape[0], min((k + 1) * c, self.rows[name])), axis=0)
        ds.id.write_direct_chunk((k * c,) + (0,) * (ds.ndim - 1), fut.result())

    def close(self) -> None:
        """Write the remaining chunks and set each dataset's length to its rows."""
        if self._pool is None:
            return
        for name in self._buf:
            if self._fill[name]:
                self._submit(name)
        while self._pending:
            self._write_one()
        for name in self._buf:
            self.datasets[name].resize(self.rows[name], axis=0)
        self._pool.shutdown(wait=True)
        self._pool = None


# --------------------------------------------------------------------------- writing
class StageWriter:
    """Write one stage file atomically.

    Use as a context manager: datasets are created on a temporary file in the output's folder;
    on a clean exit ``complete`` is set true, the file is flushed, closed and renamed into place.
    On an exception the temporary file is removed and the output path is left untouched.

    Parameters
    ----------
    path : path-like
        Final output path.
    stage : str
        One of ``reconstruct``, ``velocity``, ``volumize``, ``simulate``.
    params, inputs : mapping
        Parameters used (JSON-able) and :func:`describe_inputs` of the inputs.
    fps : float
        Frames per second of the clip.
    meters_per_pixel : float
        Scene scale s, m/px.
    rows, cols : int
        Video frame size, px.

    Examples
    --------
    >>> with StageWriter(out, "reconstruct", params=p, inputs=i, fps=25, meters_per_pixel=0.01,
    ...                  rows=H, cols=W) as w:                                  # doctest: +SKIP
    ...     d = w.create_dataset("height", (T, H, W), "f4")
    ...     w.attrs["method"] = "fourier"
    """

    def __init__(self, path: str | os.PathLike, stage: str, *, params: Mapping[str, Any],
                 inputs: Mapping[str, Any], fps: float, meters_per_pixel: float, rows: int,
                 cols: int) -> None:
        self.path = Path(path)
        self.stage = stage
        self._root = dict(params=params, inputs=inputs, fps=fps,
                          meters_per_pixel=meters_per_pixel, rows=rows, cols=cols)
        self.tmp_path = temporary_path(self.path)
        self.file: h5py.File | None = None

    def __enter__(self) -> "StageWriter":
        self.path.parent.mkdir(parents=True, exist_ok=True)
        remove_dead_temporaries(self.path)
        self.file = h5py.File(self.tmp_path, "w", track_order=True)
        write_root_attrs(self.file, self.stage, **self._root)
        return self

    @property
    def attrs(self) -> h5py.AttributeManager:
        assert self.file is not None
        return self.file.attrs

    def create_dataset(self, name: str, shape: tuple[int, ...], dtype: Any, **kwargs: Any
                       ) -> h5py.Dataset:
        assert self.file is not None
        return create_dataset(self.file, name, shape, dtype, **kwargs)

    def require_group(self, name: str) -> h5py.Group:
        assert self.file is not None
        return self.file.require_group(name)

    def __exit__(self, exc_type, exc, tb) -> None:
        assert self.file is not None
        try:
            if exc_type is None:
                self.file.attrs["complete"] = True  # the very last write
                self.file.flush()
            self.file.close()
            if exc_type is None:
                with open(self.tmp_path, "rb") as fh:
                    os.fsync(fh.fileno())
                os.replace(self.tmp_path, self.path)
        finally:
            if self.tmp_path.exists() and (exc_type is not None or self.path.exists()):
                self.tmp_path.unlink(missing_ok=True)


def temporary_path(path: str | os.PathLike) -> Path:
    """Where ``path`` is written before it is renamed into place: ``.NAME.<pid>.tmp.h5``."""
    path = Path(path)
    return path.with_name(f".{path.name}.{os.getpid()}.tmp.h5")


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # alive, another user's
        return True
    return True


def remove_dead_temporaries(path: str | os.PathLike) -> list[Path]:
    """Remove temporaries of ``path`` left beside it by a killed run (whose pid is gone).

    Matches ``.NAME.<pid>.tmp.h5`` files and ``.NAME.<pid>.tmp`` / ``.NAME.<pid>.old`` folders
    (the mesh stage's); those of running processes, this one included, are left alone.

    Returns
    -------
    list of Path
        What was removed.
    """
    path = Path(path)
    if not path.parent.is_dir():
        return []
    pattern = re.compile(rf"^\.{re.escape(path.name)}\.(\d+)\.(tmp\.h5|tmp|old)$")
    removed = []
    for p in path.parent.iterdir():
        m = pattern.match(p.name)
        if m is None or int(m.group(1)) == os.getpid() or _pid_alive(int(m.group(1))):
            continue
        log.info("removing %s, left by a run (pid %s) that no longer exists", p, m.group(1))
        if p.is_dir() and not p.is_symlink():
            shutil.rmtree(p, ignore_errors=True)
        else:
            p.unlink(missing_ok=True)
        removed.append(p)
    return removed


# --------------------------------------------------------------------------- reading
class StageReader:
    """A validated, open stage file. Use :func:`open_stage` to make one.

    Datasets are returned as :class:`h5py.Dataset` so that stages can stream frame by frame.
    """

    def __init__(self, path: Path, f: h5py.File, stage: str) -> None:
        self.path = path
        self.file = f
        self.stage = stage
        self.attrs: dict[str, Any] = {k: _decode(v) for k, v in f.attrs.items()}
        self._offsets: np.ndarray | None = None  # frame_offsets, read on first use
        self._open: dict[str, Any] = {}

    def __getitem__(self, name: str) -> h5py.Dataset:
        # kept open: HDF5's chunk cache lives with the open dataset, so a frame-by-frame reader
        # that reopened it decompressed the same 64k-row chunk again for every frame (3 ms a
        # read on SIM.h5)
        obj = self._open.get(name)
        if obj is None:
            obj = self._open[name] = self.file[name]
        return obj

    def __contains__(self, name: str) -> bool:
        return name in self.file

    @property
    def params(self) -> dict[str, Any]:
        return _load_json_attr(self.attrs.get("params"))

    @property
    def inputs(self) -> dict[str, Any]:
        return _load_json_attr(self.attrs.get("inputs"))

    @property
    def fps(self) -> float:
        return float(self.attrs["fps"])

    @property
    def meters_per_pixel(self) -> float:
        return float(self.attrs["meters_per_pixel"])

    @property
    def rows(self) -> int:
        return int(self.attrs["rows"])

    @property
    def cols(self) -> int:
        return int(self.attrs["cols"])

    @property
    def n_frames(self) -> int:
        if self.stage in IMAGE_STAGES:
            return int(self.file["height"].shape[0])
        return int(self.file["frame_offsets"].shape[0]) - 1

    def frame_slice(self, k: int) -> slice:
        """Rows of frame ``k`` in the concatenated particle datasets."""
        if self._offsets is None:  # read once: two element reads per call were ~1 ms a frame
            self._offsets = np.asarray(self.file["frame_offsets"][...], dtype=np.int64)
        return slice(int(self._offsets[k]), int(self._offsets[k + 1]))

    def close(self) -> None:
        self.file.close()

    def __enter__(self) -> "StageReader":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()


def _load_json_attr(value: Any) -> dict[str, Any]:
    if value is None:
        return {}
    try:
        return json.loads(value)
    except (TypeError, ValueError):
        return {}


def _fail(path: Path, what: str) -> StageFileError:
    return StageFileError(f"{path}: {what}")


def open_stage(path: str | os.PathLike, stage: str, *, allow_incomplete: bool = False,
               mode: str = "r") -> StageReader:
    """Open a stage file for reading after checking it against the contract.

    Parameters
    ----------
    path : path-like
        The file.
    stage : str
        Expected ``vidfluid_stage``.
    allow_incomplete : bool
        Accept ``complete`` false (``simulate --resume`` reads its own partial output).
    mode : str
        h5py mode, ``"r"`` or ``"r+"``.

    Raises
    ------
    StageFileError
        The file is missing, not HDF5, truncated, foreign, of another stage, of an unsupported
        schema version, incomplete, or lacks a required dataset or attribute.
    """
    path = Path(path)
    if not path.exists():
        raise _fail(path, "no such file")
    if path.is_dir():
        raise _fail(path, f"is a folder, expected a {stage} HDF5 file")
    try:
        is_hdf5 = h5py.is_hdf5(path)
    except OSError:
        is_hdf5 = False
    if not is_hdf5:
        raise _fail(path, f"not an HDF5 file (expected a vidfluid {stage} file)")
    try:
        f = h5py.File(path, mode)
    except OSError as e:
        raise _fail(path, f"truncated or corrupt HDF5 file ({e})") from None
    try:
        _validate(path, f, stage, allow_incomplete)
    except StageFileError:
        f.close()
        raise
    except (OSError, KeyError, RuntimeError) as e:  # damaged objects inside an intact superblock
        f.close()
        raise _fail(path, f"truncated or corrupt HDF5 file ({e})") from None
    return StageReader(path, f, stage)


def _validate(path: Path, f: h5py.File, stage: str, allow_incomplete: bool) -> None:
    attrs = f.attrs
    if "vidfluid_stage" not in attrs:
        raise _fail(path, "not a vidfluid stage file (root attribute 'vidfluid_stage' missing)")
    found = _decode(attrs["vidfluid_stage"])
    if not isinstance(found, str):
        raise _fail(path, f"root attribute 'vidfluid_stage' is {_short(found)}, expected the "
                          f"string '{stage}'")
    if found != stage:
        raise _fail(path, f"is a '{found}' file (vidfluid_stage), expected '{stage}'")
    for a in ROOT_ATTRS:
        if a not in attrs and a not in OPTIONAL_ROOT_ATTRS:
            raise _fail(path, f"root attribute '{a}' missing")
    version = _decode(attrs["schema_version"])
    if not isinstance(version, (int, np.integer)) or int(version) not in SUPPORTED_SCHEMA_VERSIONS:
        raise _fail(path, f"schema_version {_short(version)} is not supported "
                          f"(this vidfluid reads {list(SUPPORTED_SCHEMA_VERSIONS)})")
    complete = _decode(attrs["complete"])
    if isinstance(complete, np.ndarray) and complete.size == 1:
        complete = complete.reshape(()).item()
    if not isinstance(complete, (bool, int, np.bool_, np.integer)):
        raise _fail(path, f"root attribute 'complete' is {_short(complete)}, expected true or "
                          f"false")
    if not allow_incomplete and not bool(complete):
        raise _fail(path, "incomplete (root attribute 'complete' is false): the stage that "
                          "wrote it did not finish; rerun it")
    for a in STAGE_ATTRS[stage]:
        if a not in attrs and a not in STAGE_OPTIONAL_ATTRS.get(stage, ()):
            raise _fail(path, f"{stage} attribute '{a}' missing")
    for a in STAGE_NUMBER_ATTRS[stage]:
        if a in attrs:
            _number_attr(path, attrs, a)
    for key in ("fps", "meters_per_pixel"):
        val = _number_attr(path, attrs, key)
        if not np.isfinite(val) or val <= 0:
            raise _fail(path, f"root attribute '{key}' is {val}, expected a positive number")
    for key in ("rows", "cols"):
        val = _number_attr(path, attrs, key)
        if not val.is_integer() or val < 1:
            raise _fail(path, f"root attribute '{key}' is {val:g}, expected a positive integer "
                              f"(px)")

    shapes: dict[str, tuple[int, ...]] = {}
    optional = STAGE_OPTIONAL_DATASETS.get(stage, ())
    for name, spec in STAGE_DATASETS[stage].items():
        obj = f.get(name)
        if obj is None and name in optional:
            continue
        if not isinstance(obj, h5py.Dataset):
            raise _fail(path, f"dataset '{name}' missing")
        if obj.ndim != spec.ndim:
            raise _fail(path, f"dataset '{name}' has {obj.ndim} dimensions, expected {spec.ndim}")
        if obj.dtype.kind != spec.kind and not (spec.kind == "i" and obj.dtype.kind == "u"):
            raise _fail(path, f"dataset '{name}' has dtype {obj.dtype}, expected kind "
                              f"'{spec.kind}'")
        shapes[name] = obj.shape

    _check_declared_sizes(path, f, stage, shapes)
    if stage in IMAGE_STAGES:
        ref = shapes["height"]
        rows, cols = int(_decode(attrs["rows"])), int(_decode(attrs["cols"]))
        if ref[1:] != (rows, cols):
            raise _fail(path, f"dataset 'height' is {ref[1]}x{ref[2]} but rows/cols say "
                              f"{rows}x{cols}")
        if ref[0] == 0:
            raise _fail(path, "dataset 'height' holds no frames")
        for name, s in shapes.items():
            if s[:3] != ref:
                raise _fail(path, f"dataset '{name}' has shape {s}, expected {ref} like 'height'")
    else:
        off = f["frame_offsets"][()]
        n = shapes["position"][0]
        if len(off) >= 2 and np.all(np.diff(off) >= 0):
            check_allocation(float(np.max(np.diff(off))), BYTES_PER_FRAME_PARTICLE,
                             what="its largest frame", where=f"{path}: dataset 'frame_offsets'",
                             fix="a frame this large cannot be held; use fewer particles",
                             error=StageFileError)
        if len(off) < 2 or off[0] != 0 or off[-1] != n or np.any(np.diff(off) < 0):
            raise _fail(path, f"dataset 'frame_offsets' must start at 0, never decrease and end "
                              f"at the particle count {n}")
        for name, s in shapes.items():
            if name in ("frame_offsets", "time"):
                continue
            if s[0] != n:
                raise _fail(path, f"dataset '{name}' has {s[0]} rows, 'position' has {n}")
            if len(s) == 2 and s[1] != 3:
                raise _fail(path, f"dataset '{name}' has shape {s}, expected (N, 3)")
        if stage == "simulate" and shapes["time"][0] != len(off) - 1:
            raise _fail(path, f"dataset 'time' has {shapes['time'][0]} entries for "
                              f"{len(off) - 1} frames")
        if stage == "volumize":
            for a in ("domain_min", "domain_max"):
                try:
                    v = np.asarray(attrs[a], dtype=float)
                except (TypeError, ValueError):
                    raise _fail(path, f"attribute '{a}' is {_short(_decode(attrs[a]))}, expected 3 "
                                      f"numbers (m)") from None
                if v.shape != (3,) or not np.all(np.isfinite(v)):
                    raise _fail(path, f"attribute '{a}' must be 3 finite numbers (m)")
            if np.any(np.asarray(attrs["domain_max"]) <= np.asarray(attrs["domain_min"])):
                raise _fail(path, "attribute 'domain_max' must exceed 'domain_min' on every axis")
            r = _number_attr(path, attrs, "particle_radius")
            if not np.isfinite(r) or r <= 0:
                raise _fail(path, f"attribute 'particle_radius' is {r}, expected > 0 (m)")


def _check_declared_sizes(path: Path, f: h5py.File, stage: str,
                          shapes: Mapping[str, tuple[int, ...]]) -> None:
    """Refuse declared dataset sizes that cannot be read into this machine's memory.

    HDF5 stores a chunked dataset's shape without its data, so a tiny file can declare
    terabytes; checking the declared shape here turns that into an exit-2 error before a stage
    allocates anything.
    """
    if stage in IMAGE_STAGES:
        # every stage holds at least one frame of every dataset; stages that hold the whole
        # clip (velocity, volumize) check that with check_clip_memory
        for name, shape in shapes.items():
            check_allocation(float(np.prod(np.asarray(shape[1:], dtype=np.float64))),
                             BYTES_PER_FRAME_PIXEL, what=f"one frame of shape {shape}",
                             where=f"{path}: dataset '{name}'",
                             fix="downscale the video", error=StageFileError)
    else:
        check_allocation(float(shapes["frame_offsets"][0]), 8,
                         what=f"{shapes['frame_offsets'][0]} frame offsets",
                         where=f"{path}: dataset 'frame_offsets'", fix="fewer frames",
                         error=StageFileError)


def _short(value: Any) -> str:
    """A value for an error message, cut short (an attribute may be a large array)."""
    import reprlib
    return reprlib.repr(value)


def check_clip_memory(reader: "StageReader", name: str, bytes_per_pixel: float) -> None:
    """Refuse (exit 2) loading every frame of image dataset ``name`` at ``bytes_per_pixel``.

    For the stages that hold the whole clip at once (velocity, volumize).
    """
    shape = reader[name].shape
    check_allocation(float(np.prod(np.asarray(shape, dtype=np.float64))), bytes_per_pixel,
                     what=f"the whole clip {shape}", where=f"{reader.path}: dataset '{name}'",
                     fix="split the clip (reconstruct --frames A:B) or downscale it",
                     error=StageFileError)


def _number_attr(path: Path, attrs: h5py.AttributeManager, key: str) -> float:
    """A root attribute as a float; a string or array where a number belongs is a StageFileError."""
    raw = _decode(attrs[key])
    if isinstance(raw, bool) or not isinstance(raw, (int, float, np.integer, np.floating)):
        if isinstance(raw, np.ndarray) and raw.size == 1 and raw.dtype.kind in "iuf":
            return float(raw.reshape(()))
        raise _fail(path, f"root attribute '{key}' is {_short(raw)}, expected a number")
    return float(raw)


def require_finite(array: np.ndarray, path: str | os.PathLike, name: str,
                   frame: int | None = None) -> None:
    """Raise :class:`StageFileError` when ``array`` (a frame of dataset ``name``) holds NaN/inf."""
    if not np.all(np.isfinite(array)):
        where = f" at frame {frame}" if frame is not None else ""
        raise StageFileError(f"{path}: dataset '{name}' holds NaN or inf{where}")


def read_water_mask(reader: Any, path: str | os.PathLike, rows: int, cols: int) -> np.ndarray:
    """Dataset ``water_mask`` of an open stage file as (rows, cols) bool (true: water).

    RECON.h5, VELOCITY.h5 and VOLUME.h5 carry it (docs/footage.md); a hand-written one must be
    (rows, cols) of numbers or booleans and mark some water, else :class:`StageFileError`
    (exit 2) naming the file and the dataset.
    """
    ds = reader["water_mask"]
    if not hasattr(ds, "shape") or tuple(ds.shape) != (rows, cols):
        raise StageFileError(f"{path}: water_mask: expected a ({rows}, {cols}) dataset, found "
                             f"{getattr(ds, 'shape', type(ds).__name__)}")
    if ds.dtype.kind not in "biuf":
        raise StageFileError(f"{path}: water_mask: expected booleans, found dtype {ds.dtype}")
    water = np.asarray(ds[()]) != 0
    if not water.any():
        raise StageFileError(f"{path}: water_mask: no pixel is water")
    return water


# --------------------------------------------------------------------------- provenance chain
def find_upstream(path: str | os.PathLike, stage: str, *, max_hops: int = 6) -> Path | None:
    """The ``stage`` file that ``path`` was made from, following the ``inputs`` attributes.

    Each hop must still exist and have the recorded content digest (a file that changed since
    is not what the output was made from). Returns None when the chain breaks.
    """
    frontier = [Path(path)]
    seen: set[Path] = set()
    for _ in range(max_hops):
        nxt = []
        for p in frontier:
            try:
                with h5py.File(p, "r") as f:
                    inputs = json.loads(f.attrs.get("inputs", "{}"))
            except (OSError, ValueError, TypeError):
                continue
            for role, rec in (inputs or {}).items():
                q = Path(str((rec or {}).get("path", "")))
                if q in seen or not q.is_file():
                    continue
                seen.add(q)
                if rec.get("digest") and file_digest(q) != rec["digest"]:
                    log.info("%s (%s of %s) changed since; not following it", q, role, p)
                    continue
                try:
                    with h5py.File(q, "r") as f:
                        found = _decode(f.attrs.get("vidfluid_stage"))
                except OSError:
                    continue
                if found == stage:
                    return q
                nxt.append(q)
        frontier = nxt
        if not frontier:
            break
    return None


def upstream_attr(path: str | os.PathLike, stage: str, name: str) -> Any:
    """Root attribute ``name`` of the ``stage`` file ``path`` was made from (None if unknown)."""
    up = find_upstream(path, stage)
    if up is None:
        return None
    with h5py.File(up, "r") as f:
        return _decode(f.attrs.get(name))


def summarize(path: str | os.PathLike) -> dict[str, Any]:
    """Stage, root attributes and dataset shapes of any HDF5 file, for ``vidfluid info``.

    Does not validate beyond "is HDF5"; raises :class:`StageFileError` otherwise.
    """
    path = Path(path)
    if not path.exists():
        raise _fail(path, "no such file")
    try:
        ok = h5py.is_hdf5(path)
    except OSError:
        ok = False
    if not ok:
        raise _fail(path, "not an HDF5 file")
    try:
        with h5py.File(path, "r") as f:
            attrs = {k: _decode(v) for k, v in f.attrs.items()}
            datasets: dict[str, tuple[tuple[int, ...], str]] = {}
            groups: dict[str, dict[str, Any]] = {}

            def visit(name: str, obj: Any) -> None:
                if isinstance(obj, h5py.Dataset):
                    datasets[name] = (obj.shape, str(obj.dtype))
                elif isinstance(obj, h5py.Group) and obj.attrs:
                    groups[name] = {k: _decode(v) for k, v in obj.attrs.items()}

            f.visititems(visit)
    except (OSError, KeyError, RuntimeError) as e:
        raise _fail(path, f"truncated or corrupt HDF5 file ({e})") from None
    return {"attrs": attrs, "datasets": datasets, "groups": groups}


def iter_frames(dataset: h5py.Dataset, frames: Iterable[int]) -> Iterable[np.ndarray]:
    """Read a (T, ...) dataset one frame at a time (bounded memory)."""
    for k in frames:
        yield dataset[k]
