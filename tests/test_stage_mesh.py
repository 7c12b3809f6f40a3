"""``vidfluid mesh``: outputs, provenance chain, skip-or-refuse, atomic output, bad input."""
from __future__ import annotations

import json

import cv2
import h5py
import numpy as np
import pytest
import trimesh

from vidfluid_cli.config import load_config
from vidfluid_cli.stages import mesh as mesh_stage

from _simfiles import lattice, write_recon, write_sim, write_volume
from conftest import assert_one_line_error

R = 0.01
ROWS, COLS, S = 16, 20, 0.01


def _frames(n=3):
    base = lattice((0, 0, 0), ((COLS - 1) * S, (ROWS - 1) * S, 0.06), 2 * R)
    out = []
    for k in range(n):
        p = base.copy()
        p[:, 2] += 0.004 * np.sin(25 * p[:, 0] + k) * p[:, 2] / 0.06
        out.append(p)
    return out


def _solids(n=3):
    ang = np.linspace(0, 0.6, n)
    q = np.stack([np.cos(ang / 2), 0 * ang, 0 * ang, np.sin(ang / 2)], 1)
    return {
        "crate": dict(position=np.tile([0.08, 0.07, 0.08], (n, 1)), orientation=q,
                      body_particles=lattice((-0.02,) * 3, (0.02,) * 3, 2 * R),
                      attrs=dict(shape="box", size=[0.06, 0.06, 0.06])),
        "blob": dict(position=np.tile([0.15, 0.08, 0.08], (n, 1)), orientation=q,
                     body_particles=lattice((-0.05,) * 3, (0.05,) * 3, 2 * R),
                     attrs=dict(shape="sphere")),  # no radius: meshed from its particles
    }


@pytest.fixture(scope="module")
def chain(tmp_path_factory):
    """RECON.h5 -> VOLUME.h5 -> SIM.h5, linked by their ``inputs`` provenance."""
    d = tmp_path_factory.mktemp("chain")
    recon = write_recon(d / "RECON.h5", frames=2, rows=ROWS, cols=COLS)
    frames = _frames()
    vol = write_volume(d / "VOLUME.h5", frames[0], R, upstream=recon, rows=ROWS, cols=COLS,
                       bed_depth=0.06)
    sim = write_sim(d / "SIM.h5", frames, solids=_solids(), upstream=vol, rows=ROWS, cols=COLS)
    cfg = d / "config.yaml"
    cfg.write_text("mesh:\n  width: 96\n  height: 64\n  cell_radii: 1.0\n")
    return d, sim, cfg


@pytest.fixture(scope="module")
def meshed(chain, tmp_path_factory):
    d, sim, cfg = chain
    out = tmp_path_factory.mktemp("meshed") / "out"
    result = mesh_stage.run(sim, out, load_config(cfg))
    return out, result


def test_outputs_per_frame(meshed, chain):
    out, result = meshed
    assert not result.skipped
    for k in range(3):
        fluid = trimesh.load(out / f"fluid_{k:05d}.ply", process=False)
        assert len(fluid.faces) > 100 and fluid.is_watertight
        crate = trimesh.load(out / f"crate_{k:05d}.ply", process=False)
        assert crate.volume == pytest.approx(0.06 ** 3, rel=1e-5)
        blob = trimesh.load(out / f"blob_{k:05d}.ply", process=False)
        assert abs(blob.volume / 0.12 ** 3 - 1) < 0.05  # 6x6x6 particles = a 0.12 m cube
        img = cv2.imread(str(out / "frames" / f"{k:05d}.png"))
        assert img.shape == (64, 96, 3)
    # the crate turns with its quaternion: 0.3 rad about Z at frame 1
    v0 = trimesh.load(out / "crate_00000.ply", process=False).vertices
    v1 = trimesh.load(out / "crate_00001.ply", process=False).vertices
    c = np.array([0.08, 0.07, 0.08])
    ang = np.arctan2(*(v1 - c)[:, 1::-1].T) - np.arctan2(*(v0 - c)[:, 1::-1].T)
    np.testing.assert_allclose(np.angle(np.exp(1j * ang)), 0.3, atol=1e-5)
    for video in ("render.mp4", "side_by_side.mp4"):
        cap = cv2.VideoCapture(str(out / video))
        assert int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) == 3
        cap.release()
    # side by side: RECON's intensity | RECON's remap | the render, scaled to 64 rows
    cap = cv2.VideoCapture(str(out / "side_by_side.mp4"))
    ok, first = cap.read()
    cap.release()
    assert ok and first.shape[0] == 64
    panel_w = int(round(64 * COLS / ROWS))
    with h5py.File(chain[0] / "RECON.h5") as f:
        intensity = f["intensity"][0]
    grey = cv2.resize(first[:, :panel_w, 1].astype(np.float32), (COLS, ROWS),
                      interpolation=cv2.INTER_AREA)
    assert np.corrcoef(grey.ravel(), intensity.ravel())[0, 1] > 0.5
    assert abs(float(first[:, panel_w + 4: 2 * panel_w - 4].mean()) - 128) < 10
    render0 = cv2.imread(str(out / "frames" / "00000.png"))
    assert np.abs(first[:, -96:].astype(int) - render0[:, -96:]).mean() < 20
    m = json.loads((out / "manifest.json").read_text())
    assert m["complete"] and m["frames"] == 3 and m["side_by_side"]
    assert m["particle_radius"] == pytest.approx(R)
    assert m["particle_radius_source"] == "VOLUME.h5 particle_radius"
    assert {s["name"]: s["source"] for s in m["solids"]} == {"crate": "box", "blob": "particles"}
    assert not list(out.parent.glob(".*tmp"))


def test_rerun_skips_and_changed_params_refuse(meshed, chain, invoke):
    out, _ = meshed
    d, sim, cfg = chain
    before = (out / "manifest.json").stat().st_mtime_ns
    r = invoke("mesh", sim, "-o", out, "--config", cfg)
    assert r.exit_code == 0, r.output
    assert "skipping" in r.stderr
    assert (out / "manifest.json").stat().st_mtime_ns == before
    r = invoke("mesh", sim, "-o", out, "--config", cfg, "--no-render")
    assert_one_line_error(r, str(out), "other parameters", "--overwrite")
    assert (out / "manifest.json").stat().st_mtime_ns == before


def test_no_render_overwrite_and_no_side_by_side_without_recon(tmp_path, invoke, caplog):
    frames = _frames(2)
    sim = write_sim(tmp_path / "SIM.h5", frames, radius=None, rows=ROWS, cols=COLS)
    cfg = tmp_path / "c.yaml"
    cfg.write_text("mesh:\n  width: 48\n  height: 32\n  cell_radii: 1.0\n")
    out = tmp_path / "out"
    r = invoke("mesh", sim, "-o", out, "--config", cfg, "--no-render")
    assert r.exit_code == 0, r.output
    assert sorted(p.name for p in out.iterdir()) == ["fluid_00000.ply", "fluid_00001.ply",
                                                     "manifest.json"]
    m = json.loads((out / "manifest.json").read_text())
    # no particle_radius anywhere: half the lattice spacing
    assert m["particle_radius"] == pytest.approx(R, rel=1e-4)
    r = invoke("mesh", sim, "-o", out, "--config", cfg, "--overwrite")
    assert r.exit_code == 0, r.output
    assert "side-by-side video skipped" in r.stderr
    assert (out / "render.mp4").exists() and not (out / "side_by_side.mp4").exists()
    assert not (out / "fluid_00002.ply").exists()


def test_bad_inputs_leave_nothing(tmp_path, chain, invoke):
    d, sim, cfg = chain
    out = tmp_path / "out"
    junk = tmp_path / "junk.h5"
    junk.write_bytes(b"not hdf5 at all")
    assert_one_line_error(invoke("mesh", junk, "-o", out), "junk.h5", "not an HDF5 file")
    assert_one_line_error(invoke("mesh", d / "VOLUME.h5", "-o", out), "VOLUME.h5",
                          "expected 'simulate'")
    bad = tmp_path / "nan.h5"
    frames = _frames(1)
    frames[0][5] = np.nan
    write_sim(bad, frames, radius=R, rows=ROWS, cols=COLS)
    assert_one_line_error(invoke("mesh", bad, "-o", out), "nan.h5", "position", "NaN")
    quat = tmp_path / "quat.h5"
    solids = _solids(1)
    solids["crate"]["orientation"] = np.zeros((1, 4))
    write_sim(quat, _frames(1), radius=R, solids=solids, rows=ROWS, cols=COLS)
    assert_one_line_error(invoke("mesh", quat, "-o", out), "quat.h5",
                          "solids/crate/orientation")
    c = tmp_path / "bad.yaml"
    c.write_text("mesh:\n  water_color: [0.1, 2.0, 0.1]\n")
    assert_one_line_error(invoke("mesh", sim, "-o", out, "--config", c), "mesh.water_color")
    assert not out.exists()
    assert not list(tmp_path.glob(".*tmp"))


def test_existing_foreign_folder_is_refused(tmp_path, chain, invoke):
    d, sim, cfg = chain
    out = tmp_path / "out"
    out.mkdir()
    (out / "precious.txt").write_text("keep me")
    assert_one_line_error(invoke("mesh", sim, "-o", out, "--config", cfg, "--no-render"),
                          "already exists", "no readable manifest.json")
    assert (out / "precious.txt").read_text() == "keep me"


def test_failure_midway_leaves_no_output(tmp_path, chain, monkeypatch):
    d, sim, cfg = chain
    calls = {"n": 0}
    real = mesh_stage.render

    def failing(*a, **k):
        calls["n"] += 1
        if calls["n"] == 2:
            raise RuntimeError("boom")
        return real(*a, **k)

    monkeypatch.setattr(mesh_stage, "render", failing)
    out = tmp_path / "out"
    with pytest.raises(RuntimeError):
        mesh_stage.run(sim, out, load_config(cfg))
    assert not out.exists()
    assert not list(tmp_path.glob(".*"))


def test_solid_file_layout_is_validated(tmp_path, invoke):
    path = write_sim(tmp_path / "SIM.h5", _frames(2), radius=R, solids=_solids(2), rows=ROWS,
                     cols=COLS)
    with h5py.File(path, "r+") as f:
        del f["solids/crate/orientation"]
        f["solids/crate/orientation"] = np.tile([1.0, 0, 0, 0], (5, 1))
    assert_one_line_error(invoke("mesh", path, "-o", tmp_path / "o", "--no-render"),
                          "solids/crate", "(2, 4)")


def test_a_frame_without_particles_gets_an_empty_mesh(tmp_path):
    frames = [_frames(1)[0], np.zeros((0, 3))]
    sim = write_sim(tmp_path / "SIM.h5", frames, radius=R, rows=ROWS, cols=COLS)
    cfg = tmp_path / "c.yaml"
    cfg.write_text("mesh:\n  width: 48\n  height: 32\n  cell_radii: 1.0\n")
    out = tmp_path / "out"
    result = mesh_stage.run(sim, out, load_config(cfg))
    assert result.extra["per_frame"][1] == dict(particles=0, vertices=0, triangles=0)
    assert (out / "fluid_00001.ply").stat().st_size > 0
    assert (out / "frames" / "00001.png").exists()
