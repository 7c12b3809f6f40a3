"""Stage store: round trip, atomic writes, validation errors, skip-or-refuse."""
from __future__ import annotations

import json

import h5py
import numpy as np
import pytest

from vidfluid_cli.errors import OutputExistsError, StageFileError
from vidfluid_cli.store import (StageWriter, describe_inputs, open_stage, should_write,
                                summarize)

T, H, W = 3, 8, 10


def write_recon(path, *, params=None, inputs=None, fail=False):
    params = params if params is not None else {"method": "fourier"}
    with StageWriter(path, "reconstruct", params=params, inputs=inputs or {}, fps=25.0,
                     meters_per_pixel=0.01, rows=H, cols=W) as w:
        for name in ("intensity", "height_raw", "height"):
            w.create_dataset(name, (T, H, W), "f4")[...] = np.arange(T * H * W).reshape(T, H, W)
        w.create_dataset("outlier_mask", (T, H, W), bool)
        w.create_dataset("remap", (T, H, W, 3), "u1")
        w.attrs.update(method="fourier", light_tilt_deg=30.0, light_slant_deg=45.0,
                       light_estimated=False, albedo=0.7)
        if fail:
            raise RuntimeError("boom")
    return path


def test_round_trip(tmp_path):
    p = write_recon(tmp_path / "r.h5", params={"method": "fourier", "k": 30})
    with open_stage(p, "reconstruct") as r:
        assert r.attrs["complete"] is True
        assert r.params == {"method": "fourier", "k": 30}
        assert (r.rows, r.cols, r.n_frames, r.fps) == (H, W, T, 25.0)
        np.testing.assert_array_equal(r["height"][1], np.arange(T * H * W).reshape(T, H, W)[1])
        assert r["height"].chunks == (1, H, W) and r["height"].compression == "gzip"
    assert [p.name for p in tmp_path.iterdir()] == ["r.h5"]  # no temporary file left


def test_failed_write_leaves_nothing(tmp_path):
    with pytest.raises(RuntimeError):
        write_recon(tmp_path / "r.h5", fail=True)
    assert list(tmp_path.iterdir()) == []


def test_failed_rewrite_keeps_old_file(tmp_path):
    p = write_recon(tmp_path / "r.h5", params={"a": 1})
    with pytest.raises(RuntimeError):
        write_recon(p, params={"a": 2}, fail=True)
    with open_stage(p, "reconstruct") as r:
        assert r.params == {"a": 1}
    assert [q.name for q in tmp_path.iterdir()] == ["r.h5"]


@pytest.mark.parametrize("damage, needle", [
    ("missing", "no such file"),
    ("text", "not an HDF5 file"),
    ("truncated", "truncated or corrupt"),
    ("foreign", "not a vidfluid stage file"),
    ("wrong_stage", "is a 'velocity' file"),
    ("incomplete", "incomplete"),
    ("schema", "schema_version 7 is not supported"),
    ("no_dataset", "dataset 'height' missing"),
    ("bad_shape", "dataset 'remap' has shape"),
    ("no_attr", "attribute 'albedo' missing"),
])
def test_validation_errors(tmp_path, damage, needle):
    p = tmp_path / "r.h5"
    if damage != "missing":
        write_recon(p)
    if damage == "text":
        p.write_text("hello")
    elif damage == "truncated":
        data = p.read_bytes()
        p.write_bytes(data[: len(data) // 3])
    elif damage == "foreign":
        with h5py.File(p, "w") as f:
            f["x"] = 1
    elif damage != "missing":
        with h5py.File(p, "r+") as f:
            if damage == "wrong_stage":
                f.attrs["vidfluid_stage"] = "velocity"
            elif damage == "incomplete":
                f.attrs["complete"] = False
            elif damage == "schema":
                f.attrs["schema_version"] = 7
            elif damage == "no_dataset":
                del f["height"]
            elif damage == "bad_shape":
                del f["remap"]
                f.create_dataset("remap", (T, H, W + 1, 3), "u1")
            elif damage == "no_attr":
                del f.attrs["albedo"]
    with pytest.raises(StageFileError) as e:
        open_stage(p, "reconstruct").close()
    assert needle in str(e.value) and str(p) in str(e.value)


def test_skip_refuse_overwrite(tmp_path):
    src = tmp_path / "in.txt"
    src.write_text("frame data")
    inputs = describe_inputs({"video": src})
    out = tmp_path / "r.h5"
    assert should_write(out, "reconstruct", params={"a": 1}, inputs=inputs, overwrite=False)
    write_recon(out, params={"a": 1}, inputs=inputs)
    # same inputs and params: skip
    assert not should_write(out, "reconstruct", params={"a": 1}, inputs=inputs, overwrite=False)
    # other params: refuse, unless --overwrite
    with pytest.raises(OutputExistsError, match="other parameters.*--overwrite"):
        should_write(out, "reconstruct", params={"a": 2}, inputs=inputs, overwrite=False)
    assert should_write(out, "reconstruct", params={"a": 2}, inputs=inputs, overwrite=True)
    # other input content: refuse
    src.write_text("other frame data")
    with pytest.raises(OutputExistsError, match="other inputs"):
        should_write(out, "reconstruct", params={"a": 1}, inputs=describe_inputs({"video": src}),
                     overwrite=False)
    # an incomplete file is never current
    with h5py.File(out, "r+") as f:
        f.attrs["complete"] = False
    with pytest.raises(OutputExistsError, match="incomplete"):
        should_write(out, "reconstruct", params={"a": 1}, inputs=inputs, overwrite=False)


def test_hand_written_volume_is_accepted(tmp_path):
    """A VOLUME.h5 written with plain h5py and only the required fields opens."""
    p = tmp_path / "v.h5"
    with h5py.File(p, "w") as f:
        f.attrs.update(vidfluid_stage="volumize", schema_version=1, fps=25.0,
                       meters_per_pixel=0.01, rows=1, cols=1, complete=True,
                       particle_radius=0.01, domain_min=[0, 0, 0], domain_max=[1, 1, 1])
        f["frame_offsets"] = np.array([0, 5])
        f["position"] = np.zeros((5, 3), "f4")
        f["velocity"] = np.zeros((5, 3), "f4")
    with open_stage(p, "volumize") as r:
        assert r.n_frames == 1 and r.frame_slice(0) == slice(0, 5)


def test_summarize_lists_datasets(tmp_path):
    p = write_recon(tmp_path / "r.h5")
    s = summarize(p)
    assert s["attrs"]["vidfluid_stage"] == "reconstruct"
    assert s["datasets"]["remap"] == ((T, H, W, 3), "uint8")
    assert json.loads(s["attrs"]["params"]) == {"method": "fourier"}


@pytest.mark.parametrize("filters", ["pipeline", "fletcher32", "prefilled"])
def test_row_appender_reads_back_as_appended(tmp_path, filters):
    """Rows appended in uneven pieces across chunk edges read back exactly: chunks compressed on
    the pool and written whole (an edge chunk padded), or through h5py where the dataset's filters
    or existing rows rule that out."""
    from vidfluid_cli.store.stagefile import RowAppender, create_dataset
    rng = np.random.default_rng(1)
    pieces = [rng.normal(size=(n, 3)).astype(np.float32) for n in (5, 31, 64, 1, 70, 13)]
    codes = [rng.integers(0, 3, len(p)).astype(np.uint8) for p in pieces]
    with h5py.File(tmp_path / "r.h5", "w") as f:
        if filters == "fletcher32":
            pos = f.create_dataset("position", (0, 3), "f4", maxshape=(None, 3), chunks=(32, 3),
                                   compression="gzip", compression_opts=1, shuffle=True,
                                   fletcher32=True)
        else:
            pos = create_dataset(f, "position", (0, 3), "f4", maxshape=(None, 3), chunks=(32, 3))
        org = create_dataset(f, "origin", (0,), "u1", maxshape=(None,), chunks=(32,))
        first = []
        if filters == "prefilled":
            first = [rng.normal(size=(7, 3)).astype(np.float32)]
            pos.resize(7, axis=0)
            pos[:] = first[0]
        with RowAppender({"position": pos, "origin": org}, workers=2) as rows:
            assert rows.direct == {"position": filters == "pipeline", "origin": True}
            for p, c in zip(pieces, codes):
                rows.append("position", p)
                rows.append("origin", c)
    with h5py.File(tmp_path / "r.h5") as f:
        np.testing.assert_array_equal(f["position"][()], np.concatenate(first + pieces))
        np.testing.assert_array_equal(f["origin"][()], np.concatenate(codes))
        assert f["position"].compression == "gzip" and f["position"].shuffle
