"""The active region through the simulate stage at its shipped defaults (issue 13).

Footage: exact linear waves (tests/_region_scenes.py), 40 x 40 px at R = 1 px (20 x 20 columns,
about 1.6k particles per frame). Every run is ``stages.simulate.run`` with the default config
plus the scene, as a user's ``vidfluid simulate --scene`` would be.
"""
from __future__ import annotations

import h5py
import numpy as np
import pytest

from tests._simfiles import assert_same_fluid
from tests._region_scenes import (FPS, DEPTH, R, S, column_counts, column_tops, frames_of,
                                  wave_footage)
from vidfluid_cli.config import from_dict, load_config
from vidfluid_cli.stages import simulate as stage
from vidfluid_cli.store import open_stage, simpartial

GRID = (20, 20)
LO = np.array([-R, 0.0, 0.0])  # half a spacing below the first lattice column in x and y


@pytest.fixture(scope="module")
def footage(tmp_path_factory):
    """2 s of waves (51 frames)."""
    return wave_footage(tmp_path_factory.mktemp("region") / "VOLUME.h5", frames=51)


def _cfg(solids=None, **simulate):
    sim = dict(simulate)
    if solids is not None:
        sim["scene"] = {"solids": solids}
    return from_dict({"simulate": sim} if sim else {})


#: a tiny fixed ball high above the water, farther than the correction's protect_radius (6 R)
#: from the highest wave crest: it never touches the water and protects none of it, so the
#: region around it has no solid effect and must reproduce the footage
TINY = [dict(name="probe", shape="sphere", radius=1.5 * R, center=[0.2, 0.2, DEPTH + 0.09],
             density=1000, fixed=True)]
#: a floating box (density 500, 6 x 6 x 4 R) placed at its floating level, riding the waves
BOX = [dict(name="box", shape="box", size=[0.06, 0.06, 0.04], center=[0.2, 0.2, DEPTH],
            density=500)]


def test_defaults_are_auto():
    assert load_config(None).simulate.region == "auto"


def test_no_solids_copies_the_video(footage, tmp_path):
    out = tmp_path / "SIM.h5"
    res = stage.run(footage, out, _cfg(), frames=10, progress=False)
    assert "no solids: the video's particles copied, no SPH" in res.summary
    assert res.extra["substeps"] == 0 and res.extra["particle_steps"] == 0
    video = frames_of(footage)
    sim = frames_of(out)
    origin = frames_of(out, "origin")
    assert len(sim) == 11
    for k in range(11):
        np.testing.assert_array_equal(sim[k], video[k])
        assert np.all(origin[k] == 1)
    with open_stage(out, "simulate") as f:
        assert f.attrs["complete"] and f.attrs["region"] == "auto"
    # resume: 4 intervals, then extended to 10, equals the uninterrupted file
    part = tmp_path / "part.h5"
    stage.run(footage, part, _cfg(), frames=4, progress=False)
    stage.run(footage, part, _cfg(), frames=10, resume=True, progress=False)
    with h5py.File(out) as a, h5py.File(part) as b:
        assert_same_fluid(a, b)


def test_no_solids_copy_caps_a_runaway_frame_and_refers_to_the_rest(footage, tmp_path,
                                                                     monkeypatch):
    """The copy refers to VOLUME.h5's rows (docs/region.md) only where the velocity cap leaves
    a frame as it is stored: a frame with one runaway velocity is written whole, capped, and
    the file assembled from both kinds equals the footage elsewhere; resumed from the capped
    frame it is the same file."""
    with h5py.File(footage) as f:
        off = f["frame_offsets"][()]
    wild = tmp_path / "VOLUME.h5"
    with h5py.File(footage) as src, h5py.File(wild, "w") as dst:
        for key, value in src.attrs.items():
            dst.attrs[key] = value
        for name in src:
            src.copy(src[name], dst, name=name)
        v = dst["velocity"][off[3]:off[4]]
        v[7] = [40.0, 0.0, 0.0]  # far above 2 sqrt(g H)
        dst["velocity"][off[3]:off[4]] = v
    info, _, _ = stage._read_volume(wild)
    with h5py.File(wild) as f:
        vel = f["velocity"][()].astype(np.float64)
    speed = np.sqrt((vel ** 2).sum(axis=1))
    np.testing.assert_allclose(info["fastest"], [speed[a:b].max() for a, b in
                                                 zip(off[:-1], off[1:])])
    out = tmp_path / "SIM.h5"
    written = {"video": [], "whole": []}
    for method, kind in (("write_video_frame", "video"), ("write_frame", "whole")):
        real = getattr(simpartial.SimWriter, method)

        def spy(self, k, *a, _real=real, _kind=kind, **kw):
            written[_kind].append(k)
            return _real(self, k, *a, **kw)
        monkeypatch.setattr(simpartial.SimWriter, method, spy)
    res = stage.run(wild, out, _cfg(), frames=6, progress=False)
    monkeypatch.undo()
    assert written == {"video": [0, 1, 2, 4, 5, 6], "whole": [3]}, written
    assert "no solids: the video's particles copied" in res.summary
    video, sim = frames_of(wild, "velocity"), frames_of(out, "velocity")
    for k in range(7):
        if k != 3:
            np.testing.assert_array_equal(sim[k], video[k])
    assert np.linalg.norm(sim[3][7]) < 5.0 and np.linalg.norm(sim[3][0] - video[3][0]) == 0
    for a, b in zip(frames_of(out), frames_of(wild)[:7], strict=False):
        np.testing.assert_array_equal(a, b)
    part = tmp_path / "part.h5"
    stage.run(wild, part, _cfg(), frames=3, progress=False)
    stage.run(wild, part, _cfg(), frames=6, resume=True, progress=False)
    with h5py.File(out) as a, h5py.File(part) as b:
        assert_same_fluid(a, b)


def test_no_correction_simulates_the_whole_box(footage, tmp_path):
    """--no-correction: nothing to take from the video, so auto is the full mode."""
    a, b = tmp_path / "a.h5", tmp_path / "b.h5"
    ra = stage.run(footage, a, _cfg(), frames=2, correction=False, progress=False)
    rb = stage.run(footage, b, _cfg(region="full"), frames=2, correction=False, progress=False)
    assert ra.extra["region"] == "full" and ra.extra["substeps"] > 0
    with h5py.File(a) as fa, h5py.File(b) as fb:
        np.testing.assert_array_equal(fa["position"][()], fb["position"][()])
        assert fa.attrs["region"] == "full"


@pytest.fixture(scope="module")
def probe_run(footage, tmp_path_factory):
    out = tmp_path_factory.mktemp("probe") / "SIM.h5"
    res = stage.run(footage, out, _cfg(TINY), progress=False)
    return out, res


def test_region_without_solid_effect_reproduces_the_video(footage, probe_run):
    """Over 2 s the region's surface (top particle per column) follows the footage within
    0.5 R RMS, and every frame holds the whole scene's water."""
    out, res = probe_run
    assert res.extra["region"] == "auto" and res.extra["substeps"] > 0
    video = frames_of(footage)
    sim = frames_of(out)
    origin = frames_of(out, "origin")
    assert len(sim) == len(video) == 51
    errs, region_cols = [], []
    for k in range(1, 51):
        sph_cols = column_counts(sim[k][origin[k] != 1], LO, GRID) > 0
        region_cols.append(sph_cols.sum())
        d = column_tops(sim[k], LO, GRID) - column_tops(video[k], LO, GRID)
        errs.append(d[sph_cols])
        # outside the region the frame is the video's, particle for particle
        vc, sc = column_counts(video[k], LO, GRID), column_counts(sim[k], LO, GRID)
        outside = column_counts(sim[k][origin[k] != 1], LO, GRID) == 0
        np.testing.assert_array_equal(sc[outside], vc[outside])
        # the whole scene's water inside the region too: the footage's volume within 2 %, no
        # column of the footage left empty
        assert abs(sc[~outside].sum() - vc[~outside].sum()) <= 0.02 * vc[~outside].sum(), k
        assert np.all(sc[vc > 0] > 0), k
    rms = float(np.sqrt(np.mean(np.concatenate(errs) ** 2)))
    # the region around the probe: a disc of margin 12 R = 6 columns (113 column centres)
    assert 90 <= np.median(region_cols) <= 130, region_cols
    assert rms <= 0.5 * R, rms / R


def test_sim_file_contract_in_auto(probe_run):
    out, _ = probe_run
    with open_stage(out, "simulate") as f:
        assert f.attrs["complete"] and f.attrs["frames_done"] == 51
        assert f.attrs["region"] == "auto" and f.attrs["region_margin"] == 12.0
        off = f["frame_offsets"][()]
        assert off[0] == 0 and np.all(np.diff(off) > 0) and off[-1] == f["position"].shape[0]
        pos = f["position"][()]
        lo, hi = f.attrs["domain_min"], f.attrs["domain_max"]
        assert np.all(np.isfinite(pos)) and np.all(np.isfinite(f["velocity"][()]))
        assert np.all(pos >= lo - 1e-6) and np.all(pos <= hi + 1e-6)
        assert set(np.unique(f["origin"][()])) <= {0, 1, 2}
        assert f["time"].shape == (51,) and f["solids/probe/position"].shape == (51, 3)


def test_resume_in_auto_is_bit_identical(footage, tmp_path):
    cfg = _cfg(BOX)
    whole, part = tmp_path / "whole.h5", tmp_path / "part.h5"
    stage.run(footage, whole, cfg, frames=6, progress=False)
    stage.run(footage, part, cfg, frames=3, progress=False)
    stage.run(footage, part, cfg, frames=6, resume=True, progress=False)
    with h5py.File(whole) as a, h5py.File(part) as b:
        assert b.attrs["complete"] and b.attrs["frames_done"] == 7
        for name in ("frame_offsets", "position", "velocity", "origin", "time",
                     "solids/box/position", "solids/box/orientation"):
            np.testing.assert_array_equal(a[name][()], b[name][()])
        assert a.attrs["substeps"] == b.attrs["substeps"]


def test_killed_auto_run_resumes_from_its_sidecar_bit_identical(footage, tmp_path,
                                                                monkeypatch):
    """The sidecar of an auto run refers to the video's rows outside the region instead of
    holding them (store/simpartial.py, ``video_tail``); a run stopped before SIM.h5 was
    assembled resumes from those frames to the uninterrupted result, resume slots included."""
    cfg = _cfg(BOX)
    whole, part = tmp_path / "whole.h5", tmp_path / "part.h5"
    stage.run(footage, whole, cfg, frames=4, progress=False)
    with monkeypatch.context() as m:
        m.setattr(simpartial.SimWriter, "finish",
                  lambda self: (_ for _ in ()).throw(KeyboardInterrupt))
        with pytest.raises(KeyboardInterrupt):
            stage.run(footage, part, cfg, frames=2, progress=False)
    folder = simpartial.partial_path(part)
    with h5py.File(folder / "frame_000002.h5") as fr, h5py.File(footage) as v:
        start, stop, count = fr.attrs["video_tail"]
        off = v["frame_offsets"][()]
        assert (start, stop) == (off[2], off[3]) and 0 < count <= stop - start
        # only the region's rows are held; the rest are the video's, by reference
        assert len(fr["position"]) + count == len(fr["origin"]) + count > count
        assert len(fr["position"]) < (stop - start) // 2
    stage.run(footage, part, cfg, frames=4, resume=True, progress=False)
    with h5py.File(whole) as a, h5py.File(part) as b:
        assert_same_fluid(a, b)
        for name in ("solids/box/position", "solids/box/orientation"):
            np.testing.assert_array_equal(a[name][()], b[name][()])
        for slot in ("resume/slot0", "resume/slot1"):
            assert a[slot].attrs["frame"] == b[slot].attrs["frame"]
            for field in ("position", "velocity", "mass", "density", "pressure",
                          "acceleration", "origin", "active", "hook/solids/box/position",
                          "hook/solids/box/angular_momentum", "hook/time"):
                np.testing.assert_array_equal(a[f"{slot}/{field}"][()], b[f"{slot}/{field}"][()],
                                              err_msg=f"{slot}/{field}")


@pytest.fixture(scope="module")
def floating_pair(footage, tmp_path_factory):
    """A floating box in the waves for 1 s: auto (the default), full, and full again with a
    1 % smaller time step (how far two equally valid full runs drift apart)."""
    d = tmp_path_factory.mktemp("float")
    auto, full, full2 = d / "auto.h5", d / "full.h5", d / "full2.h5"
    ra = stage.run(footage, auto, _cfg(BOX), frames=25, progress=False)
    rf = stage.run(footage, full, _cfg(BOX, region="full"), frames=25, progress=False)
    # the step cap of the solver the defaults run (dfsph ignores dt_max, wcsph dfsph_dt_max)
    sc = _cfg().simulate
    key = "dfsph_dt_max" if sc.solver == "dfsph" else "dt_max"
    stage.run(footage, full2, _cfg(BOX, region="full", **{key: 0.99 * getattr(sc, key)}),
              frames=25, progress=False)
    return auto, full, ra, rf, full2


def _angles(qa, qb):
    """(F,) degrees between two series of unit quaternions."""
    return np.degrees(2 * np.arccos(np.clip(np.abs(np.sum(qa * qb, axis=1)), 0, 1)))


def test_floating_body_in_auto_follows_full(floating_pair):
    """The box's trajectory with SPH only in the region is the full simulation's within 1 R RMS
    (positions) over 1 s, for a fraction of the particle-steps.

    Orientation: the box yaws and tilts by up to 20 degrees in the waves, and two full runs
    whose time steps differ by 1 % already part by up to 18 degrees after 0.5 s (measured):
    the issue's 5 degrees is below what the full mode reproduces itself. The test holds auto
    to 5 degrees over the first 0.4 s (before the runs part) and to twice the full mode's own
    spread over the whole second."""
    auto, full, ra, rf, full2 = floating_pair
    with h5py.File(auto) as a, h5py.File(full) as b, h5py.File(full2) as c:
        pa, pb = a["solids/box/position"][()], b["solids/box/position"][()]
        qa, qb, qc = (g["solids/box/orientation"][()] for g in (a, b, c))
    rms = float(np.sqrt(np.mean(np.sum((pa - pb) ** 2, axis=1))))
    assert rms <= 1.0 * R, rms / R
    angle, spread = _angles(qa, qb), _angles(qc, qb)
    assert angle[:11].max() <= 5.0, angle
    assert angle.max() <= max(5.0, 2.0 * spread.max()), (angle.max(), spread.max())
    # the body moved (it rides the waves): the comparison is not idle
    assert np.ptp(pb, axis=0).max() > 1.0 * R
    # on this 20 x 20 column clip the region is about half of it (measured 43 % of the
    # particle-steps); benchmarks/bench_region.py measures the paper-sized clip
    assert ra.extra["particle_steps"] < 0.6 * rf.extra["particle_steps"]


def test_no_seam_at_the_region_edge(floating_pair, footage, tmp_path):
    """The fluid mesh (the mesh stage at its defaults) has no step larger than 0.5 R where the
    region meets the video: across every edge between a region column and a video column, the
    mesh's height difference is the footage's within 0.5 R.

    The water's surface is the mesh's largest connected piece: a splash drop in flight over the
    region's edge (frame 15 holds one 5 R above the water since the speculative direct forcing)
    is its own small piece of mesh, not a step in the surface."""
    from vidfluid_cli.region import ColumnGrid, mark, region_mask
    from vidfluid_cli.stages import mesh as mesh_stage
    import trimesh
    auto = floating_pair[0]
    out = tmp_path / "mesh"
    mesh_stage.run(auto, out, load_config(None), overwrite=True, render_frames=False)
    video = frames_of(footage)
    steps = []
    with h5py.File(auto) as f:
        box = f["solids/box/position"][()]
        sim_origin = frames_of(auto, "origin")
    for k in (5, 15, 25):
        mesh = trimesh.load(out / f"fluid_{k:05d}.ply", process=False)
        pieces = mesh.split(only_watertight=False)
        verts = np.asarray(max(pieces, key=lambda p: len(p.vertices)).vertices)
        m = column_tops(verts, LO, GRID)
        v = column_tops(video[k], LO, GRID)
        region = column_counts(frames_of(auto)[k][sim_origin[k] != 1], LO, GRID) > 0
        edges = []
        for ax in (0, 1):
            a, b = region, np.roll(region, -1, axis=ax)
            cut = (a != b)
            if ax == 0:
                cut[-1, :] = False
            else:
                cut[:, -1] = False
            dm = np.roll(m, -1, axis=ax) - m
            dv = np.roll(v, -1, axis=ax) - v
            edges.append((dm - dv)[cut])
        e = np.concatenate(edges)
        assert len(e) > 20, k  # a region with an edge inside the clip
        steps.append(e[np.isfinite(e)])
        assert box[k][2] > 0  # noqa: the box exists in that frame
    steps = np.abs(np.concatenate(steps))
    assert steps.max() <= 0.5 * R, (steps.max() / R, np.percentile(steps, 95) / R)


@pytest.mark.parametrize("key, value, needle", [("region", "half", "simulate.region"),
                                                ("region_margin", -1.0,
                                                 "simulate.region_margin")])
def test_bad_region_config_is_a_one_line_error(key, value, needle):
    from vidfluid_cli.errors import ConfigError
    with pytest.raises(ConfigError, match=needle) as e:
        from_dict({"simulate": {key: value}})
    assert "\n" not in str(e.value)


def test_auto_with_dfsph(footage, tmp_path):
    """The region's shell and handover work with the other pressure solver too."""
    out = tmp_path / "SIM.h5"
    res = stage.run(footage, out, _cfg(BOX, solver="dfsph"), frames=3, progress=False)
    assert res.extra["region"] == "auto" and 0 < res.extra["region_sph_mean"] < 1500
    sim, video = frames_of(out), frames_of(footage)
    for k in range(4):
        # the whole scene's water, within the box's displaced volume (36 lattice particles)
        assert abs(len(sim[k]) - len(video[k])) <= 0.05 * len(video[k])


def test_auto_past_the_footage_simulates_the_whole_box(tmp_path):
    """--frames beyond the volume's frames: after the last video frame there is nothing to
    take from the video, so the whole box is simulated (and the run does not fail)."""
    short = wave_footage(tmp_path / "VOLUME.h5", frames=3)
    out = tmp_path / "SIM.h5"
    # the two footage intervals, then the two past it (resumed, so that the second call's
    # particle_steps and sub-steps are those of intervals 3 and 4 alone)
    first = stage.run(short, out, _cfg(BOX), frames=2, progress=False)
    res = stage.run(short, out, _cfg(BOX), frames=4, resume=True, progress=False)
    sim, origin = frames_of(out), frames_of(out, "origin")
    steps = res.extra["substeps"] - first.extra["substeps"]
    assert len(sim) == 5 and res.extra["intervals_simulated"] == 2 and steps >= 2
    # frames 1, 2 are auto (the video outside the region); every sub-step of intervals 3, 4
    # simulates every particle (the whole box: 0.9 for the particles the correction of
    # interval 2 may have dropped), whatever the solver's step
    assert np.any(origin[2] == 1)
    assert res.extra["particle_steps"] >= 0.9 * len(sim[4]) * steps
    assert first.extra["particle_steps"] < 0.9 * len(sim[2]) * first.extra["substeps"]
    with h5py.File(out) as f:
        assert np.all(np.isnan(f["correction/matched"][()][3:]))


def test_no_solids_past_the_footage_simulates_from_the_last_copy(tmp_path):
    """No solid, --frames beyond the footage: frames 0-2 are the video's copied by reference,
    then the whole box is simulated from the last copy (rebuilt from VOLUME.h5's rows), and a
    run resumed from a copied frame is the same file."""
    short = wave_footage(tmp_path / "VOLUME.h5", frames=3)
    out = tmp_path / "SIM.h5"
    res = stage.run(short, out, _cfg(), frames=4, progress=False)
    video, sim = frames_of(short), frames_of(out)
    # the two intervals past the footage are simulated, every sub-step on the whole box, and
    # their sub-steps (at most the run's largest step each) cover both: whatever the solver
    steps = res.extra["substeps"]
    assert len(sim) == 5 and steps >= 2
    assert res.extra["particle_steps"] == len(video[2]) * steps
    assert steps * res.extra["dt_max"] >= 2.0 / FPS * (1 - 1e-9)
    for k in range(3):
        np.testing.assert_array_equal(sim[k], video[k])
    assert len(sim[3]) == len(video[2]) and not np.array_equal(sim[3], video[2])
    part = tmp_path / "part.h5"
    stage.run(short, part, _cfg(), frames=2, progress=False)
    again = stage.run(short, part, _cfg(), frames=4, resume=True, progress=False)
    assert again.extra["resumed_from"] == 3
    with h5py.File(out) as a, h5py.File(part) as b:
        assert_same_fluid(a, b)
        for slot in ("slot0", "slot1"):
            names = []  # every dataset of the slot, its solver/ group (dfsph) included
            a["resume"][slot].visititems(
                lambda n, o: names.append(n) if isinstance(o, h5py.Dataset) else None)
            for name in names:
                np.testing.assert_array_equal(a["resume"][slot][name][()],
                                              b["resume"][slot][name][()], err_msg=name)
