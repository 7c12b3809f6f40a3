"""simulate's sidecar SIM.h5.partial/ (store/simpartial.py) under the one rule for existing outputs.

Kills at every step are in tests/test_interrupted.py; here the sidecar's other states: stale
(other parameters), held by a running process, beside an older SIM.h5, and a run that fails.
"""
from __future__ import annotations

import h5py
import pytest

from _hostile import leftovers, same_datasets
from vidfluid_cli.config import load_config
from vidfluid_cli.errors import InputError, OutputExistsError, RunFailure
from vidfluid_cli.correct import correct_toward_video
from vidfluid_cli.scenarios.volumes import dam_break, lattice_block, write_volume_frames
from vidfluid_cli.stages import simulate as stage
from vidfluid_cli.store import simpartial
from vidfluid_cli.store.simpartial import SimWriter, partial_path, progress

FRAMES = 3


@pytest.fixture(scope="module")
def column(tmp_path_factory):
    """A tiny dam-break column (6 x 12 x 2 particles) at 200 fps."""
    return dam_break(tmp_path_factory.mktemp("col") / "VOLUME.h5", a=0.03, resolution=6,
                     depth_layers=2, tank_length=3.0, tank_height=2.5, fps=200.0)


@pytest.fixture(scope="module")
def reference(column, tmp_path_factory):
    """An uninterrupted SIM.h5 of the column at the test's settings."""
    out = tmp_path_factory.mktemp("ref") / "SIM.h5"
    stage.run(column, out, _cfg(), frames=FRAMES, progress=False)
    return out


def _cfg(**kw):
    return load_config(None, {"simulate.correction": False,
                              **{f"simulate.{k}": v for k, v in kw.items()}})


def _interrupted(column, out, monkeypatch, cfg=None, **kw):
    """A run stopped (Ctrl-C) after its last frame was written, before SIM.h5 was assembled:
    every frame is in the sidecar."""
    with monkeypatch.context() as m:
        m.setattr(SimWriter, "finish", lambda self: (_ for _ in ()).throw(KeyboardInterrupt))
        with pytest.raises(KeyboardInterrupt):
            stage.run(column, out, cfg or _cfg(), frames=FRAMES, progress=False, **kw)
    assert progress(out) == FRAMES + 1


def test_stale_sidecar_is_refused_by_simulate_and_replaced_by_run(column, reference, tmp_path,
                                                                  monkeypatch):
    out = tmp_path / "SIM.h5"
    _interrupted(column, out, monkeypatch, cfg=_cfg(cfl=0.3))
    assert not out.exists()
    # a plain rerun refuses to start again over kept frames; --resume refuses other parameters
    with pytest.raises(OutputExistsError, match="SIM.h5.partial.*--resume"):
        stage.run(column, out, _cfg(), frames=FRAMES, progress=False)
    with pytest.raises(OutputExistsError, match="cannot resume: params"):
        stage.run(column, out, _cfg(), frames=FRAMES, progress=False, resume=True)
    assert progress(out) == FRAMES + 1  # untouched
    # `vidfluid run` (resume + replace_stale) starts again from frame 0
    r = stage.run(column, out, _cfg(), frames=FRAMES, progress=False, resume=True,
                  replace_stale=True)
    assert r.extra["resumed_from"] == 0
    same_datasets(out, reference)
    assert leftovers(out) == []


def test_sidecar_of_a_running_process_is_left_alone(column, reference, tmp_path, monkeypatch):
    out = tmp_path / "SIM.h5"
    _interrupted(column, out, monkeypatch)
    held = simpartial._Lock(partial_path(out))  # as another live writer holds it
    try:
        for kw in ({"resume": True}, {"overwrite": True}):
            with pytest.raises(OutputExistsError, match="being written by another running"):
                stage.run(column, out, _cfg(), frames=FRAMES, progress=False, **kw)
        assert progress(out) == FRAMES + 1
    finally:
        held.release()
    # its writer gone, the next run continues it: nothing left to simulate, only assembly
    r = stage.run(column, out, _cfg(), frames=FRAMES, progress=False, resume=True)
    assert r.extra["resumed_from"] == FRAMES + 1 and r.extra["intervals_simulated"] == 0
    same_datasets(out, reference)
    assert leftovers(out) == []


def test_older_sim_h5_stays_until_the_new_one_replaces_it(column, reference, tmp_path,
                                                         monkeypatch):
    out = tmp_path / "SIM.h5"
    stage.run(column, out, _cfg(cfl=0.3), frames=FRAMES, progress=False)
    old = out.read_bytes()
    _interrupted(column, out, monkeypatch, overwrite=True)
    assert out.read_bytes() == old  # the previous result, whole, while the new run is partial
    r = stage.run(column, out, _cfg(), frames=FRAMES, progress=False, resume=True)
    assert r.extra["resumed_from"] == FRAMES + 1
    same_datasets(out, reference)
    assert leftovers(out) == []


def test_extending_a_finished_run_links_it_as_the_base(column, reference, tmp_path, monkeypatch):
    out = tmp_path / "SIM.h5"
    stage.run(column, out, _cfg(), frames=1, progress=False)
    with monkeypatch.context() as m:
        m.setattr(SimWriter, "finish", lambda self: (_ for _ in ()).throw(KeyboardInterrupt))
        with pytest.raises(KeyboardInterrupt):
            stage.run(column, out, _cfg(), frames=FRAMES, progress=False, resume=True)
    base = partial_path(out) / "base.h5"
    assert base.stat().st_ino == out.stat().st_ino  # a hard link, not a copy
    assert progress(out) == FRAMES + 1
    stage.run(column, out, _cfg(), frames=FRAMES, progress=False, resume=True)
    same_datasets(out, reference)
    assert leftovers(out) == []


def test_bad_input_found_mid_run_leaves_nothing(tmp_path):
    """An input error raised after frames were written (here by the corrector) on a run that
    started from frame 0: exit 2 and no sidecar, as any failed command."""
    pos = lattice_block([0, 0, 0], [0.05, 0.05, 0.02], 0.01)
    vol = write_volume_frames(tmp_path / "VOLUME.h5", [dict(position=pos, velocity=0 * pos)] * 3,
                              particle_radius=0.005, domain_min=[0, 0, 0],
                              domain_max=[0.05, 0.05, 0.06], fps=50.0)
    calls = []

    def corrector(*args, **kwargs):
        calls.append(1)
        if len(calls) == 2:
            raise InputError(f"{vol}: position: bad frame 2")
        return correct_toward_video(*args, **kwargs)

    out = tmp_path / "SIM.h5"
    # the full region: with no solid the auto region copies the footage and never corrects
    cfg = load_config(None, {"simulate.region": "full"})
    with pytest.raises(InputError, match="bad frame 2"):
        stage.run(vol, out, cfg, frames=2, corrector=corrector, progress=False)
    assert len(calls) == 2 and not out.exists() and leftovers(out) == []


def test_unstable_run_keeps_its_frames_in_an_incomplete_sim_h5(tmp_path):
    """RunFailure (exit 1): the frames before it are assembled into SIM.h5, complete false."""
    cfg = load_config(None, {"simulate.smoothing_length": 1.0, "simulate.adaptive_dt": False,
                             "simulate.dt_max": 0.02, "simulate.correction": False})
    vol = dam_break(tmp_path / "v.h5", a=0.03, resolution=6, depth_layers=2, fps=20.0)
    out = tmp_path / "SIM.h5"
    with pytest.raises(RunFailure, match="unstable"):
        stage.run(vol, out, cfg, frames=20, progress=False)
    with h5py.File(out) as f:
        done = int(f.attrs["frames_done"])
        assert not f.attrs["complete"] and done >= 1
        assert f["time"].shape == (done,) and f["frame_offsets"].shape == (done + 1,)
        assert int(f["resume/slot%d" % ((done - 1) % 2)].attrs["frame"]) == done - 1
    assert leftovers(out) == []


def test_damaged_sidecar_file_is_a_one_line_error(column, reference, tmp_path, monkeypatch,
                                                  invoke):
    """Never left by a kill (each file is renamed in whole), but a disk or a user can: exit 2
    naming the file, and --overwrite starts again."""
    out = tmp_path / "SIM.h5"
    _interrupted(column, out, monkeypatch)
    frame = partial_path(out) / "frame_000001.h5"
    frame.write_bytes(frame.read_bytes()[:100])
    args = ("simulate", column, "-o", out, "--frames", FRAMES, "--no-correction")
    r = invoke(*args, "--resume")
    assert r.exit_code == 2 and "frame_000001.h5: unreadable" in r.stderr, r.output
    errors = [line for line in r.stderr.splitlines() if line.startswith("vidfluid: error:")]
    assert len(errors) == 1 and "Traceback" not in r.stderr, r.stderr
    assert invoke(*args, "--overwrite").exit_code == 0
    same_datasets(out, reference)
    assert leftovers(out) == []


def test_copied_rows_are_the_volume_chunks_as_stored_or_nothing(tmp_path):
    """simfile.copy_video_rows, which assembles a no-solid run: chunks wholly below the end are
    the volume's stored bytes, the tail is rewritten, origin is all 1; a volume laid out
    otherwise (float64 rows, as a hand-written VOLUME.h5 may be) gets False and no rows."""
    import numpy as np
    from vidfluid_cli.store import simfile
    rng = np.random.default_rng(0)
    frames = [dict(position=rng.random((70000, 3)), velocity=rng.random((70000, 3)))
              for _ in range(2)]
    vol = write_volume_frames(tmp_path / "VOLUME.h5", frames, particle_radius=0.01,
                              domain_min=[0, 0, 0], domain_max=[1, 1, 1], fps=25.0)
    stop = 70000 + 1234
    root = dict(params={}, inputs={}, fps=25.0, meters_per_pixel=0.01, rows=1, cols=1)
    with h5py.File(vol) as v:
        f = simfile.create(tmp_path / "SIM.h5", root, {})
        assert simfile.copy_video_rows(f, v, stop, 1)
        for name in ("position", "velocity"):
            np.testing.assert_array_equal(f[name][()], v[name][:stop])
            assert f[name].id.read_direct_chunk((0, 0)) == v[name].id.read_direct_chunk((0, 0))
        assert f["origin"].shape == (stop,) and np.all(f["origin"][()] == 1)
        f.close()
        g = simfile.create(tmp_path / "other.h5", root, {})
        with h5py.File(tmp_path / "f8.h5", "w") as h:
            for name in ("position", "velocity"):
                h.create_dataset(name, data=v[name][()].astype(np.float64), chunks=(65536, 3),
                                 compression="gzip", compression_opts=1, shuffle=True)
            assert not simfile.copy_video_rows(g, h, stop, 1)
        assert g["position"].shape[0] == 0 and g["origin"].shape[0] == 0
        g.close()
