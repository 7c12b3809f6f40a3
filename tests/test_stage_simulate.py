"""simulate stage and CLI: hand-written volumes, SIM.h5 layout, resume, errors, correction site."""
from __future__ import annotations

import types

import h5py
import numpy as np
import pytest

from tests._simfiles import assert_same_fluid
from tests.conftest import assert_one_line_error
from vidfluid_cli.config import load_config
from vidfluid_cli.scenarios.volumes import dam_break, write_volume, write_volume_frames
from vidfluid_cli.stages import simulate as stage
from vidfluid_cli.store import open_stage


@pytest.fixture(scope="module")
def column(tmp_path_factory):
    """A tiny dam-break column (6 x 12 x 2 particles) at 200 fps."""
    return dam_break(tmp_path_factory.mktemp("col") / "VOLUME.h5", a=0.03, resolution=6,
                     depth_layers=2, tank_length=3.0, tank_height=2.5, fps=200.0)


def _cfg(**kw):
    return load_config(None, {f"simulate.{k}": v for k, v in kw.items()})


def test_cli_simulates_hand_written_volume(column, tmp_path, invoke):
    out = tmp_path / "SIM.h5"
    r = invoke("simulate", column, "-o", out, "--frames", 3, "--no-correction")
    assert r.exit_code == 0, r.output
    assert r.stdout == ""
    with open_stage(out, "simulate") as s:
        assert s.attrs["frames_done"] == 4 and s.n_frames == 4
        np.testing.assert_allclose(s["time"][()], np.arange(4) / 200.0)
        # at most the step cap of the solver the defaults run (dt_max; dfsph: dfsph_dt_max)
        sc = _cfg().simulate
        cap = sc.dfsph_dt_max if sc.solver == "dfsph" else sc.dt_max
        assert s.attrs["substeps"] >= 3 and 0 < s.attrs["dt_min"] <= s.attrs["dt_max"] <= cap
        assert s.attrs["particle_radius"] == pytest.approx(0.0025)
        assert s.attrs["smoothing_length"] == pytest.approx(0.01)
        pos = s["position"][()]
        lo = np.array([0, 0, 0])
        hi = np.array([0.09, 0.01, 0.075])
        assert np.all(pos >= lo) and np.all(pos <= hi)
        # frame 0 is the initial state; the column falls and spreads afterwards
        z0 = pos[s.frame_slice(0), 2].mean()
        z3 = pos[s.frame_slice(3), 2].mean()
        assert z3 < z0
    # current output: skipped, not refused
    r = invoke("simulate", column, "-o", out, "--frames", 3, "--no-correction")
    assert r.exit_code == 0, r.output
    # other parameters: refused without --overwrite
    r = invoke("simulate", column, "-o", out, "--frames", 2, "--no-correction")
    assert_one_line_error(r, str(out), "--overwrite")
    # --resume extends a finished run to more frames
    r = invoke("simulate", column, "-o", out, "--frames", 5, "--no-correction", "--resume")
    assert r.exit_code == 0, r.output
    with open_stage(out, "simulate") as s:
        assert s.attrs["frames_done"] == 6 and s.n_frames == 6
    # --resume with other parameters is refused
    cfg = tmp_path / "c.yaml"
    cfg.write_text("simulate:\n  cfl: 0.3\n")
    r = invoke("simulate", column, "-o", out, "--frames", 6, "--no-correction", "--resume",
               "--config", cfg)
    assert_one_line_error(r, str(out), "params")


def test_resume_is_bit_identical(column, tmp_path):
    full = tmp_path / "full.h5"
    part = tmp_path / "part.h5"
    cfg = _cfg(correction=False)
    stage.run(column, full, cfg, frames=4, progress=False)
    stage.run(column, part, cfg, frames=2, progress=False)
    # simulate a kill in the middle of frame 3: its rows are written, frames_done not bumped
    with h5py.File(part, "r+") as f:
        f.attrs["complete"] = False
        n = f["position"].shape[0]
        f["position"].resize(n + 5, axis=0)
        f["position"][n:] = 123.0
    stage.run(column, part, cfg, frames=4, resume=True, progress=False)
    with h5py.File(full) as a, h5py.File(part) as b:
        assert b.attrs["complete"] and b.attrs["frames_done"] == 5
        assert_same_fluid(a, b)
        np.testing.assert_array_equal(a["resume/slot0/position"][()],
                                      b["resume/slot0/position"][()])
        assert a.attrs["substeps"] == b.attrs["substeps"]


def test_blow_up_is_exit_1_and_keeps_frames(column, tmp_path, invoke):
    # the paper's settings pushed further: h = spacing and a fixed 20 ms step
    cfg_file = tmp_path / "c.yaml"
    cfg_file.write_text("simulate:\n  smoothing_length: 1.0\n  adaptive_dt: false\n"
                        "  dt_max: 0.02\n  correction: false\n")
    out = tmp_path / "SIM.h5"
    vol = tmp_path / "v.h5"
    dam_break(vol, a=0.03, resolution=6, depth_layers=2, fps=20.0)
    r = invoke("simulate", vol, "-o", out, "--config", cfg_file, "--frames", 20)
    assert_one_line_error(r, str(out), "frame", "unstable", code=1)
    with h5py.File(out) as f:
        assert not f.attrs["complete"]
        done = int(f.attrs["frames_done"])
        assert done >= 1 and f["time"].shape == (done,)
        assert np.all(np.isfinite(f["position"][()]))


def test_bad_inputs_are_one_line_errors(column, tmp_path, invoke):
    out = tmp_path / "SIM.h5"
    junk = tmp_path / "junk.h5"
    junk.write_bytes(b"not hdf5")
    assert_one_line_error(invoke("simulate", junk, "-o", out), str(junk), "HDF5")
    assert_one_line_error(invoke("simulate", tmp_path / "none.h5", "-o", out), "no such file")
    # a volume with NaN positions
    bad = tmp_path / "nan.h5"
    p = np.array([[0.01, 0.01, 0.01], [np.nan, 0.01, 0.01]])
    write_volume(bad, p, np.zeros_like(p), particle_radius=0.005, domain_min=[0, 0, 0],
                 domain_max=[0.1, 0.1, 0.1], fps=25)
    assert_one_line_error(invoke("simulate", bad, "-o", out, "--frames", 1), "position", "NaN")
    # one frame and no --frames
    assert_one_line_error(invoke("simulate", column, "-o", out), "--frames")
    assert not out.exists()
    # the stage's own config bounds
    cfg = tmp_path / "bad.yaml"
    cfg.write_text("simulate:\n  cfl: 2.0\n")
    assert_one_line_error(invoke("simulate", column, "-o", out, "--config", cfg), "cfl")
    assert not out.exists()


def test_correction_call_site_with_injected_corrector(tmp_path):
    """The stage calls the corrector once per interval with the next volume frame and applies
    its result (particles added/dropped, origin, statistics in SIM.h5)."""
    rng = np.random.default_rng(0)
    n = 40
    base = np.column_stack([rng.uniform(0.01, 0.05, n), rng.uniform(0.01, 0.05, n),
                            rng.uniform(0.005, 0.02, n)])
    frames = [base, base + [0.001, 0, 0], base + [0.002, 0, 0]]
    vol = write_volume_frames(tmp_path / "VOLUME.h5",
                              [dict(position=p, velocity=np.zeros_like(p)) for p in frames],
                              particle_radius=0.0025, domain_min=[0, 0, 0],
                              domain_max=[0.06, 0.06, 0.04], fps=50)
    calls = []

    def fake(position, velocity, video_position, video_velocity, video_normal, video_surface,
             *, particle_radius, params, solid_positions=None, acceleration=None,
             video_acceleration=None, origin=None):
        calls.append(video_position.copy())
        keep = len(position) - 2
        pos = np.concatenate([position[:keep], video_position[:3]])
        vel = np.concatenate([velocity[:keep], video_velocity[:3]])
        origin = np.r_[np.zeros(keep, np.uint8), np.ones(3, np.uint8)]
        return types.SimpleNamespace(position=pos, velocity=vel, origin=origin,
                                     acceleration=None,
                                     stats=dict(iterations=4, residual=1e-7, converged=True,
                                                matched=keep, dropped=2, added=3, splash=0,
                                                skipped=False, reason=""))

    out = tmp_path / "SIM.h5"
    # the full mode's call site (no solids: the auto region copies the video, no correction)
    stage.run(vol, out, load_config(None, {"simulate.region": "full"}), corrector=fake,
              progress=False)
    assert len(calls) == 2
    np.testing.assert_allclose(calls[0], frames[1], atol=1e-6)
    with open_stage(out, "simulate") as s:
        off = s["frame_offsets"][()]
        np.testing.assert_array_equal(np.diff(off), [n, n + 1, n + 2])
        assert s["origin"][s.frame_slice(2)].sum() >= 3
        np.testing.assert_array_equal(s["correction/added"][()][1:], [3, 3])
        assert np.isnan(s["correction/added"][0])


def test_splash_in_flight_stays_splash_through_the_stage(tmp_path):
    """A clump thrown off a solid keeps flying after it leaves the solid's splash radius.

    Still water beside a tall heavy box (the scene), and above the water a 2 x 2 x 2 clump
    launched away from the box: at the first correction it is within ``splash_radius`` of the
    box and far from the video data, so it becomes splash (origin 2); by the second it has flown
    beyond the splash radius, and only its origin from the first correction says it is splash
    in flight and not an artefact to drop. The video frames are the still water alone.
    """
    import yaml

    from vidfluid_cli.scenarios.volumes import lattice_block

    s, fps = 0.01, 10.0
    lo, hi = np.zeros(3), np.array([0.40, 0.08, 0.25])
    box_lo, box_hi = np.array([0.30, 0.02, 0.0]), np.array([0.34, 0.06, 0.16])
    pool = lattice_block([0, 0, 0], [0.40, 0.08, 0.04], s)
    pool = pool[~np.all((pool > box_lo - s) & (pool < box_hi + s), axis=1)]
    top = np.isclose(pool[:, 2], pool[:, 2].max())
    normal = np.where(top[:, None], [0.0, 0.0, 1.0], 0.0)
    clump = lattice_block([0.25, 0.03, 0.075], [0.27, 0.05, 0.095], s)
    # away from the box at 0.45 m/s, up at g * (2 intervals) / 2: back at its height at 0.2 s
    launch = np.array([-0.45, 0.0, 9.81 / fps])
    video = dict(position=pool, velocity=np.zeros_like(pool), surface=top, normal=normal)
    frame0 = dict(position=np.concatenate([pool, clump]),
                  velocity=np.concatenate([np.zeros_like(pool), np.tile(launch, (8, 1))]))
    vol = write_volume_frames(tmp_path / "VOLUME.h5", [frame0, video, video],
                              particle_radius=s / 2, domain_min=lo, domain_max=hi, fps=fps,
                              bed_depth_m=0.04)
    scene = {"solids": [dict(name="post", shape="box", size=(box_hi - box_lo).tolist(),
                             center=((box_lo + box_hi) / 2).tolist(), density=3000)]}
    cfg_file = tmp_path / "config.yaml"
    cfg_file.write_text(yaml.safe_dump({"simulate": {"scene": scene}}))
    cfg = load_config(cfg_file)
    out = tmp_path / "SIM.h5"
    stage.run(vol, out, cfg, progress=False)

    splash_radius = cfg.simulate.correct.splash_radius * s / 2
    with open_stage(out, "simulate") as f:
        frames = [(f["position"][f.frame_slice(k)], f["origin"][f.frame_slice(k)])
                  for k in range(3)]
        post = f["solids/post/position"][()]
    assert np.linalg.norm(post[-1] - post[0]) < s          # the box stood still
    clump0 = frame0["position"][-8:].mean(axis=0)
    for k in (1, 2):
        pos, origin = frames[k]
        # the clump: above the water and (frame 2) beyond the splash radius; the water the box
        # pushed up stays within it
        gap = box_lo[0] - pos[:, 0]
        flying = (pos[:, 2] > 0.06) & (gap > (s if k == 1 else splash_radius))
        assert flying.sum() == 8, (k, flying.sum())         # all of it, still there
        assert np.all(origin[flying] == 2)
        # where a ballistic clump is (measured: 1 mm off at frame 2)
        t = k / fps
        expect = clump0 + launch * t + [0.0, 0.0, -0.5 * 9.81 * t * t]
        assert np.linalg.norm(pos[flying].mean(axis=0) - expect) < 0.5 * s, k
    # frame 1 within the splash radius, frame 2 beyond: only the origin flags keep it
    assert box_lo[0] - frames[1][0][frames[1][0][:, 2] > 0.1, 0].max() < splash_radius


def test_correction_params_carry_every_correction_setting():
    """Each ``simulate.correct`` key reaches correct/ through the stage's builder, unchanged."""
    import dataclasses

    from vidfluid_cli.config import CorrectionConfig
    from vidfluid_cli.correct import CorrectionParams

    names = [f.name for f in dataclasses.fields(CorrectionConfig)]
    assert sorted(names) == sorted(f.name for f in dataclasses.fields(CorrectionParams))
    # distinct non-default values, so a crossed wire shows
    cfg = load_config(None, {"simulate.correct.match_radius": 1.5,
                             "simulate.correct.drop_radius": 4.5,
                             "simulate.correct.protect_radius": 7.0,
                             "simulate.correct.splash_radius": 21.0,
                             "simulate.correct.icp_max_iterations": 12,
                             "simulate.correct.icp_tolerance": 2e-6,
                             "simulate.correct.icp_apply": "all",
                             "simulate.correct.merge_position": "average",
                             "simulate.correct.min_matched_fraction": 0.25})
    params = stage.correction_params(cfg.simulate)
    for name in names:
        assert getattr(params, name) == getattr(cfg.simulate.correct, name), name


def test_frames_read_from_the_checks_kept_rows_equal_the_files(tmp_path):
    """The check's row blocks kept for the frame reads (stages.simulate._KeptRows) give every
    frame exactly as the file does, whatever the block size and limit (blocks spanning frames,
    a limit that keeps only the first frames, rows beyond the run's last frame), and the blocks
    a read passes are dropped."""
    rng = np.random.default_rng(13)
    sizes = [23, 40, 17, 31, 9]
    frames = [dict(position=rng.uniform(0.01, 0.09, (n, 3)), velocity=rng.normal(0, 0.1, (n, 3)),
                   normal=rng.normal(0, 1, (n, 3)), surface=rng.random(n) < 0.3) for n in sizes]
    vol = write_volume_frames(tmp_path / "VOLUME.h5", frames, particle_radius=0.005,
                              domain_min=[0, 0, 0], domain_max=[0.1, 0.1, 0.1], fps=10.0)
    plain = stage._VolumeFrames(vol)
    want = [plain.read(k) for k in range(len(sizes))]
    plain.close()
    lo, hi = np.zeros(3), np.full(3, 0.1)
    for block, limit, last in [(7, 1 << 20, None), (64, 1 << 20, None), (16, 3 * 12 * 48, None),
                               (5, 1 << 20, 2)]:
        kept = stage._KeptRows(limit, frames=last)
        with open_stage(vol, "volumize") as f:
            stage._require_sound_frames(f, lo, hi, block=block, kept=kept)
        assert 0 < sum(kept.nbytes.values()) <= limit
        held = sum(kept.nbytes.values())
        reader = stage._VolumeFrames(vol, kept)
        for k in range(len(sizes)):
            got = reader.read(k)
            for name in ("position", "velocity", "normal", "surface"):
                assert got[name].dtype == want[k][name].dtype
                assert np.array_equal(got[name], want[k][name]), (block, limit, k, name)
        reader.close()
        assert sum(kept.nbytes.values()) < held  # the passed blocks are gone
