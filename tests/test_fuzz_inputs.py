"""Hostile and odd inputs, proven by a fuzzer (issue 18; docs/robustness.md "Hostile inputs").

Valid stage files of every stage are built once per session from a tiny synthetic clip; each
example mutates one copy (attribute types and values, dataset shapes and dtypes, NaN/inf in any
frame, truncation, missing objects, huge declared sizes), or writes a config or scene YAML
(types, ranges, unknown keys, deep nesting, alias bombs), or a video input (zero-byte and text
files named .mp4, one-frame clips, 1xN frames, mixed sizes), and runs the next stage's command
in a subprocess under a 2 GB address-space limit. :func:`_hostile.check_outcome` asserts the
contract: exit 0 with a valid result, or exit 2 with one line naming the file (and field), never
a traceback, an internal error or exit 1 for bad input, nothing left at the output path, and
bounded time and memory.

``make test`` runs a fixed-seed sample (derandomised, a few examples per input kind). The long
run is ``VIDFLUID_FUZZ_EXAMPLES=2000 .venv/bin/python -m pytest tests/test_fuzz_inputs.py``
(random seeds; ``VIDFLUID_FUZZ_REPORT=FILE`` writes the case counts per input kind as JSON).
"""
from __future__ import annotations

import collections
import json
import os
import shutil
import tempfile
from pathlib import Path

import cv2
import h5py
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from vidfluid_cli.config import describe_fields
from vidfluid_cli.store import STAGE_ATTRS, STAGE_DATASETS, ROOT_ATTRS
from vidfluid_cli.synthetic import make_clip

from _hostile import check_outcome, run_cli

LONG = int(os.environ.get("VIDFLUID_FUZZ_EXAMPLES", "0"))
COUNTS: collections.Counter = collections.Counter()


def fuzz_settings(sample: int):
    """``sample`` derandomised examples in ``make test``; VIDFLUID_FUZZ_EXAMPLES random ones."""
    return settings(max_examples=LONG or sample, derandomize=not LONG, deadline=None,
                    database=None, print_blob=True,
                    suppress_health_check=list(HealthCheck))


@pytest.fixture(scope="module", autouse=True)
def _report():
    yield
    if os.environ.get("VIDFLUID_FUZZ_REPORT"):
        Path(os.environ["VIDFLUID_FUZZ_REPORT"]).write_text(json.dumps(dict(COUNTS), indent=1,
                                                                       sort_keys=True))


@pytest.fixture(scope="module")
def files(stage_files):
    return stage_files


def _workdir() -> Path:
    return Path(tempfile.mkdtemp(prefix="vf_fuzz_"))


# --------------------------------------------------------------------------- stage files
#: stage of the file -> (command that reads it, what that command writes, its stage)
CONSUMER = {"reconstruct": ("velocity", "out.h5", "velocity"),
            "velocity": ("volumize", "out.h5", "volumize"),
            "volumize": ("simulate", "out.h5", "simulate"),
            "simulate": ("mesh", "outdir", "mesh")}
FILE_NAME = {"reconstruct": "RECON.h5", "velocity": "VELOCITY.h5", "volumize": "VOLUME.h5",
             "simulate": "SIM.h5"}

hostile_values = st.one_of(
    st.sampled_from([np.nan, np.inf, -np.inf, 0, -1, 0.0, 1e308, -1e308, True, False, 2 ** 62]),
    st.integers(-2 ** 40, 2 ** 40),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=6),
    st.sampled_from([b"\xff\xfe", np.zeros(0), np.array([1.0, 2.0]), np.array(["a", "b"], "S"),
                     np.zeros((2, 2)), np.array([np.nan] * 3)]),
)
dtypes = st.sampled_from(["S4", "i1", "u1", "f2", "f8", "c8", "bool", "i8"])


def _mutation(stage: str):
    attrs = list(ROOT_ATTRS) + list(STAGE_ATTRS[stage])
    dsets = list(STAGE_DATASETS[stage])
    return st.one_of(
        st.tuples(st.just("set_attr"), st.sampled_from(attrs), hostile_values),
        st.tuples(st.just("del_attr"), st.sampled_from(attrs)),
        st.tuples(st.just("del_dataset"), st.sampled_from(dsets)),
        st.tuples(st.just("as_group"), st.sampled_from(dsets)),
        st.tuples(st.just("nonfinite"), st.sampled_from(dsets), st.integers(0, 99),
                  st.sampled_from([np.nan, np.inf, -np.inf])),
        st.tuples(st.just("reshape"), st.sampled_from(dsets),
                  st.lists(st.integers(0, 5), min_size=0, max_size=5)),
        st.tuples(st.just("dtype"), st.sampled_from(dsets), dtypes),
        st.tuples(st.just("huge"), st.integers(4, 12)),
        st.tuples(st.just("truncate"), st.floats(0.0, 0.999)),
        st.tuples(st.just("offsets"), st.lists(st.integers(-3, 10 ** 6), min_size=0,
                                               max_size=6)),
        st.tuples(st.just("far_particle"), st.floats(1.0, 1e30), st.integers(0, 99)),
    )


#: the most elements a mutation may hold in the test process (the commands under test have
#: their own 2 GB limit; the harness must stay far below the machine's memory too)
HARNESS_ELEMENTS = 10 ** 7


def _replace(f: h5py.File, name: str, data=None, **kw) -> None:
    del f[name]
    if data is not None:
        f.create_dataset(name, data=data)
    else:
        f.create_dataset(name, **kw)


def _apply(path: Path, stage: str, op: tuple) -> tuple[str, ...]:
    """Apply one mutation to ``path``; returns the field names an error may name."""
    kind = op[0]
    if kind == "truncate":
        data = path.read_bytes()
        path.write_bytes(data[:int(len(data) * op[1])])
        return ()
    with h5py.File(path, "r+") as f:
        if kind == "set_attr":
            f.attrs[op[1]] = op[2]
            return (op[1],)
        if kind == "del_attr":
            if op[1] in f.attrs:
                del f.attrs[op[1]]
            return (op[1],)
        name = op[1] if len(op) > 1 and isinstance(op[1], str) else None
        if kind == "del_dataset":
            del f[name]
            return (name,)
        if kind == "as_group":
            del f[name]
            f.create_group(name)
            return (name,)
        if kind == "nonfinite":
            ds = f[name]
            if ds.dtype.kind != "f" or ds.size == 0:
                return (name,)
            if "frame_offsets" in f and name != "frame_offsets" and ds.shape[0] == \
                    f["frame_offsets"][-1]:
                off = f["frame_offsets"][()]
                k = op[2] % (len(off) - 1)
                if off[k + 1] == off[k]:
                    return (name,)
                row = int(off[k] + (op[2] * 7919) % (off[k + 1] - off[k]))
            else:
                row = op[2] % ds.shape[0]
            # one element, never the whole row: after a "huge" mutation a row of the declared
            # dataset may be gigabytes, which the test process must not read (the OOM killer
            # took the first 2,000-case run at 23 GB)
            rest = ds.shape[1:]
            cell = np.unravel_index(op[2] % max(int(np.prod(rest)), 1), rest) if rest else ()
            ds[(row,) + tuple(int(i) for i in cell)] = op[3]
            return (name,)
        if kind == "reshape":
            data = np.zeros(tuple(op[2]), f[name].dtype)
            _replace(f, name, data=data)
            return (name,)
        if kind == "dtype":
            shape = f[name].shape
            if np.prod(shape) > HARNESS_ELEMENTS:  # declared huge: the new dtype, still unwritten
                _replace(f, name, shape=shape, dtype=op[2], chunks=True)
            else:
                _replace(f, name, data=np.zeros(shape, op[2]))
            return (name,)
        if kind == "huge":  # a tiny file declaring 10^op[1]-sized data (chunked, never written)
            n = 10 ** op[1]
            if stage in ("reconstruct", "velocity"):
                t = f["height"].shape[0]
                side = int(np.sqrt(n))
                f.attrs["rows"] = side
                f.attrs["cols"] = side
                for dname, spec in STAGE_DATASETS[stage].items():
                    shape = (t, side, side) + ((3,) if spec.ndim == 4 else ())
                    _replace(f, dname, shape=shape, dtype=f[dname].dtype,
                             chunks=(1, 1, 64) + ((3,) if spec.ndim == 4 else ()))
                return tuple(STAGE_DATASETS[stage])
            frames = f["frame_offsets"].shape[0] - 1
            _replace(f, "frame_offsets", data=np.linspace(0, n, frames + 1).astype(np.int64))
            for dname, spec in STAGE_DATASETS[stage].items():
                if dname in ("frame_offsets", "time"):
                    continue
                shape = (n, 3) if spec.ndim == 2 else (n,)
                _replace(f, dname, shape=shape, dtype=f[dname].dtype,
                         chunks=(64, 3) if spec.ndim == 2 else (64,))
            return ("frame_offsets", "position")
        if kind == "offsets":
            if "frame_offsets" not in f:
                return ()
            _replace(f, "frame_offsets", data=np.asarray(op[1], dtype=np.int64))
            return ("frame_offsets",)
        if kind == "far_particle":
            if "position" not in f or f["position"].shape[0] == 0:
                return ()
            ds = f["position"]
            a = ds[op[2] % ds.shape[0]]
            a[0] = op[1]
            ds[op[2] % ds.shape[0]] = a
            return ("position", "domain_min", "domain_max")
    raise AssertionError(op)


@pytest.mark.parametrize("stage", list(CONSUMER))
def test_mutated_stage_files(files, stage):
    @fuzz_settings(5)
    @given(ops=st.lists(_mutation(stage), min_size=1, max_size=2))
    def case(ops):
        d = _workdir()
        try:
            src = d / FILE_NAME[stage]
            shutil.copy(files[stage], src)
            fields: tuple[str, ...] = ()
            for op in ops:
                try:
                    fields += _apply(src, stage, op)
                except (OSError, KeyError, ValueError, TypeError, AttributeError, IndexError):
                    pass  # a mutation that h5py cannot make on an already damaged file
            cmd, out_name, out_stage = CONSUMER[stage]
            out = d / out_name
            extra = ["--no-render"] if cmd == "mesh" else []
            res = run_cli([cmd, src.name, "-o", out_name, *extra], d)
            # the field must be named where one mutation touched one named field; several
            # mutations (or truncation) may be reported by whichever check meets them first
            named = fields if len(ops) == 1 and ops[0][0] in ("del_attr", "del_dataset",
                                                                "as_group") else ()
            verdict = check_outcome(res, out, names=(src.name,), stage=out_stage, fields=named)
            COUNTS[f"stage file {stage}: {verdict}"] += 1
            # `info` shows any HDF5 file: exit 0, or a one-line exit 2 (in a subprocess: a
            # damaged file must not be able to take the test process down)
            info = run_cli(["info", src.name], d)
            assert info.rc in (0, 2), (info.rc, info.stderr)
            assert "Traceback" not in info.stderr and "internal error" not in info.stderr, \
                info.stderr
        finally:
            shutil.rmtree(d, ignore_errors=True)

    case()


# --------------------------------------------------------------------------- configs
_FIELDS = [row[0] for row in describe_fields()]


def _bomb(depth: int, width: int) -> str:
    """A billion-laughs alias bomb inside a known key (width^depth leaves, a few lines)."""
    lines = ["input:", "  frames:", f"    - &l0 [{', '.join(['lol'] * width)}]"]
    for i in range(1, depth):
        lines.append(f"    - &l{i} [{', '.join([f'*l{i - 1}'] * width)}]")
    return "\n".join(lines) + "\n"


def _nested(depth: int, key: str) -> str:
    section, leaf = key.split(".", 1) if "." in key else ("input", key)
    return f"{section}:\n  {leaf.split('.')[-1]}: " + "[" * depth + "1" + "]" * depth + "\n"


config_texts = st.one_of(
    st.tuples(st.just("bad value"), st.sampled_from(_FIELDS), st.one_of(
        st.integers(-10 ** 12, 10 ** 12), st.floats(allow_nan=False, allow_infinity=False),
        st.text(max_size=8), st.booleans(), st.none(), st.lists(st.integers(), max_size=4),
        st.dictionaries(st.text(max_size=3), st.integers(), max_size=2),
        st.sampled_from([".nan", ".inf", "-.inf", "1e400", "~", "0x10", "!!binary aGk="]))),
    st.tuples(st.just("unknown key"), st.sampled_from(_FIELDS), st.text(
        alphabet="abcdefghijklmnopqrstuvwxyz_", min_size=1, max_size=8)),
    st.tuples(st.just("deep nesting"), st.integers(10, 3000), st.sampled_from(_FIELDS)),
    st.tuples(st.just("alias bomb"), st.integers(3, 9), st.integers(2, 9)),
    st.tuples(st.just("not yaml"), st.sampled_from(
        ["a: [1, 2", "\t- x", "{{{", "!!python/object/apply:os.system ['echo pwned']", "",
         "- 1\n- 2", "42", "scene: !!set {a, b}", "\xff\xfe garbage", "a: *undefined"])),
)


def _config_text(c) -> str:
    kind = c[0]
    if kind == "bad value":
        *sections, leaf = c[1].split(".")
        v = c[2]
        text = v if isinstance(v, str) and v.startswith((".", "1e", "~", "0x", "!!")) else \
            json.dumps(v)  # JSON is YAML
        indent = ""
        out = ""
        for s in sections:
            out += f"{indent}{s}:\n"
            indent += "  "
        return out + f"{indent}{leaf}: {text}\n"
    if kind == "unknown key":
        *sections, _ = c[1].split(".")
        indent, out = "", ""
        for s in sections:
            out += f"{indent}{s}:\n"
            indent += "  "
        return out + f"{indent}zz_{c[2]}: 1\n"
    if kind == "deep nesting":
        return _nested(c[1], c[2])
    if kind == "alias bomb":
        return _bomb(c[1], c[2])
    return c[1]


@fuzz_settings(10)
@given(c=config_texts)
def test_hostile_configs(files, c):
    d = _workdir()
    try:
        shutil.copy(files["velocity"], d / "VELOCITY.h5")
        (d / "cfg.yaml").write_text(_config_text(c), errors="surrogateescape")
        out = d / "out.h5"
        res = run_cli(["volumize", "VELOCITY.h5", "-o", "out.h5", "--config", "cfg.yaml"], d)
        # a bad config value is named by the config file (or, for a volumize value the file
        # passes, by the option it sets)
        verdict = check_outcome(res, out, names=("cfg.yaml", "volumize.", "--radius"),
                                stage="volumize")
        COUNTS[f"config {c[0]}: {verdict}"] += 1
    finally:
        shutil.rmtree(d, ignore_errors=True)


# --------------------------------------------------------------------------- scenes
numbers = st.one_of(st.floats(-1e6, 1e6, allow_nan=False), st.sampled_from(
    [0, -1, 1e-9, 1e9, 1e30, "x", None, [], True]))
vec3 = st.one_of(st.lists(numbers, min_size=3, max_size=3), st.lists(numbers, max_size=5),
                 numbers)
solid = st.fixed_dictionaries(
    {"name": st.one_of(st.sampled_from(["crate", "ball", "a b", "", "../x", "é"]),
                       st.text(max_size=4)),
     "shape": st.sampled_from(["box", "sphere", "mesh", "cone", 3])},
    optional={"size": vec3, "radius": numbers, "center": vec3, "density": numbers,
              "velocity": vec3, "angular_velocity": vec3, "orientation": st.lists(numbers,
                                                                                max_size=5),
              "fixed": st.sampled_from([True, False, "yes", 1]),
              "file": st.sampled_from(["missing.obj", "scene.yaml", "/dev/null"]),
              "motion": st.lists(st.fixed_dictionaries({"time": numbers, "position": vec3}),
                                 max_size=3),
              "zz_unknown": st.integers()})
scenes = st.one_of(
    st.fixed_dictionaries({"solids": st.lists(solid, max_size=3)}),
    st.just({"solids": "crate"}), st.just([1, 2]), st.just({"solid": []}),
    # a sane solid whose size dwarfs the particles (the solid-sample budget)
    st.builds(lambda s: {"solids": [{"name": "big", "shape": "box", "size": [s, s, s],
                                     "center": [0.08, 0.06, 0.05], "density": 500}]},
              st.sampled_from([0.02, 0.05, 3.0, 50.0, 1e4])),
    st.builds(lambda r: {"solids": [{"name": "ball", "shape": "sphere", "radius": r,
                                     "center": [0.08, 0.06, 0.12], "density": 700}]},
              st.sampled_from([0.01, 0.03, 20.0, 1e5])),
)


@pytest.fixture(scope="module")
def simulate_compiled(files):
    """One simulate with a sane solid, untimed, before the hostile scenes: the first process
    to step the SPH with a solid compiles its numba kernels (measured on a cold cache at load
    5 on 2 cores: 61 s for wcsph, 70 s for dfsph, of the 90 s an example may take), and
    whether an earlier test already cached them for the default solver depends on the order
    the suite runs in. Each hostile scene then runs on the cache under the usual timeout."""
    d = _workdir()
    try:
        shutil.copy(files["volumize"], d / "VOLUME.h5")
        (d / "scene.yaml").write_text(json.dumps({"solids": [
            {"name": "ball", "shape": "sphere", "radius": 0.03, "center": [0.08, 0.06, 0.12],
             "density": 700}]}))
        res = run_cli(["simulate", "VOLUME.h5", "-o", "out.h5", "--scene", "scene.yaml",
                       "--frames", "1"], d, timeout=900)
        assert res.rc == 0, res.stderr
    finally:
        shutil.rmtree(d, ignore_errors=True)


@fuzz_settings(8)
@given(scene=scenes)
def test_hostile_scenes(files, simulate_compiled, scene):
    d = _workdir()
    try:
        shutil.copy(files["volumize"], d / "VOLUME.h5")
        (d / "scene.yaml").write_text(json.dumps(scene))  # JSON is YAML
        out = d / "out.h5"
        res = run_cli(["simulate", "VOLUME.h5", "-o", "out.h5", "--scene", "scene.yaml",
                       "--frames", "1"], d)
        verdict = check_outcome(res, out, names=("scene.yaml", "scene"), stage="simulate")
        COUNTS[f"scene: {verdict}"] += 1
    finally:
        shutil.rmtree(d, ignore_errors=True)


# --------------------------------------------------------------------------- video inputs
def _write_frames(folder: Path, sizes, ext: str, channels: int, seed: int) -> None:
    folder.mkdir()
    g = np.random.default_rng(seed)
    for i, (h, w) in enumerate(sizes):
        shape = (h, w) if channels == 1 else (h, w, channels)
        img = g.integers(0, 255, shape, dtype=np.uint8)
        cv2.imwrite(str(folder / f"f{i}.{ext}"), img)


videos = st.one_of(
    st.tuples(st.just("zero-byte .mp4")),
    st.tuples(st.just("text named .mp4"), st.text(max_size=40)),
    st.tuples(st.just("random bytes .avi"), st.binary(max_size=200)),
    st.tuples(st.just("empty folder")),
    st.tuples(st.just("folder of non-images")),
    st.tuples(st.just("frames"), st.integers(1, 3), st.integers(1, 24), st.integers(1, 24),
              st.sampled_from(["png", "jpg", "tif"]), st.sampled_from([1, 3, 4])),
    st.tuples(st.just("mixed sizes"), st.integers(2, 4)),
    st.tuples(st.just("one-frame clip")),
)


@fuzz_settings(8)
@given(v=videos, seed=st.integers(0, 3))
def test_hostile_videos(v, seed):
    d = _workdir()
    try:
        kind = v[0]
        if kind == "zero-byte .mp4":
            src = d / "in.mp4"
            src.write_bytes(b"")
        elif kind == "text named .mp4":
            src = d / "in.mp4"
            src.write_text(v[1])
        elif kind == "random bytes .avi":
            src = d / "in.avi"
            src.write_bytes(v[1])
        elif kind == "empty folder":
            src = d / "frames"
            src.mkdir()
        elif kind == "folder of non-images":
            src = d / "frames"
            src.mkdir()
            (src / "a.png").write_text("not a png")
            (src / "b.txt").write_text("x")
        elif kind == "frames":
            src = d / "frames"
            _write_frames(src, [(v[2], v[3])] * v[1], v[4], v[5], seed)
        elif kind == "mixed sizes":
            src = d / "frames"
            _write_frames(src, [(8 + i, 10 + 2 * i) for i in range(v[1])], "png", 3, seed)
        else:
            src = make_clip(d / "clip", "waves", rows=8, cols=10, frames=1, container="mkv")
            src = next(src.glob("clip.*")) if src.is_dir() else src
        out = d / "out.h5"
        res = run_cli(["reconstruct", src.relative_to(d), "-o", "out.h5"], d)
        verdict = check_outcome(res, out, names=(src.name,), stage="reconstruct")
        COUNTS[f"video {kind}: {verdict}"] += 1
    finally:
        shutil.rmtree(d, ignore_errors=True)
