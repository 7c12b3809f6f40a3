"""``vidfluid reconstruct``: contract file, accuracy against truth, clean-up, bad input."""
from __future__ import annotations

import h5py
import numpy as np
import pytest

from conftest import assert_one_line_error
from vidfluid_cli.config import load_config
from vidfluid_cli.io.video import write_video
from vidfluid_cli.stages.reconstruct import run
from vidfluid_cli.store import open_stage
from vidfluid_cli.synthetic import make_clip, read_truth


def _scores(recon_path, truth):
    with h5py.File(recon_path, "r") as f:
        h = f["height"][()]
    eta = truth["height"] - truth["height"].mean(axis=(1, 2), keepdims=True)
    corr = [np.corrcoef(h[k].ravel(), eta[k].ravel())[0, 1] for k in range(len(h))]
    err = [np.sqrt(np.mean((h[k] - eta[k]) ** 2)) / eta[k].std() for k in range(len(h))]
    return float(np.median(corr)), float(np.median(err))


@pytest.fixture(scope="module")
def recon_default(small_waves, tmp_path_factory):
    out = tmp_path_factory.mktemp("recon") / "recon.h5"
    cfg = load_config(small_waves / "config.yaml", {"scene.albedo": 0.7})
    res = run(small_waves / "clip.mkv", out, cfg)
    return out, res


def test_file_follows_the_contract(recon_default, small_waves):
    out, res = recon_default
    truth = read_truth(small_waves)
    T, H, W = truth["height"].shape
    with open_stage(out, "reconstruct") as r:
        assert r.n_frames == T and (r.rows, r.cols) == (H, W)
        for name, dt in (("intensity", "f4"), ("height_raw", "f4"), ("outlier_mask", "bool"),
                         ("height", "f4")):
            assert r[name].shape == (T, H, W) and r[name].dtype == np.dtype(dt)
        assert r["remap"].shape == (T, H, W, 3) and r["remap"].dtype == np.uint8
        assert r.attrs["method"] == "fourier-st"  # the default
        assert r.attrs["light_tilt_deg"] == 30.0 and r.attrs["light_slant_deg"] == 45.0
        assert not r.attrs["light_estimated"] and r.attrs["albedo"] == 0.7
        h = r["height"][()]
        assert np.all(np.isfinite(h)) and np.all(np.isfinite(r["height_raw"][()]))
        assert np.abs(h.mean(axis=(1, 2))).max() < 1e-4
        assert r.fps == pytest.approx(25.0)
    assert res.extra["frames"] == T and not res.skipped


def test_default_method_is_accurate_on_clean_waves(recon_default, small_waves):
    corr, err = _scores(recon_default[0], read_truth(small_waves))
    assert corr >= 0.85
    assert err <= 0.6


def test_rerun_skips_and_refuses(recon_default, small_waves, invoke):
    out, _ = recon_default
    cfg = load_config(small_waves / "config.yaml", {"scene.albedo": 0.7})
    assert run(small_waves / "clip.mkv", out, cfg).skipped
    r = invoke("reconstruct", small_waves / "clip.mkv", "-o", out, "--config",
               small_waves / "config.yaml", "--method", "tsai-shah")
    assert_one_line_error(r, str(out), "--overwrite")


def test_cli_tsai_shah_frames_and_estimated_light(tiny_waves, tmp_path, invoke):
    out = tmp_path / "r.h5"
    r = invoke("reconstruct", tiny_waves / "clip.mkv", "-o", out, "--method", "tsai-shah",
               "--frames", "2:5")
    assert r.exit_code == 0, r.output
    assert r.stdout == ""
    with open_stage(out, "reconstruct") as f:
        assert f.n_frames == 3 and f.attrs["method"] == "tsai-shah"
        assert f.attrs["light_estimated"]
        assert np.all(np.isfinite(f["height"][()]))
    assert "modulo 180" in r.stderr


def test_low_slant_warns_and_workers_do_not_change_the_result(tiny_waves, tmp_path, invoke):
    args = (tiny_waves / "clip.mkv", "--light-tilt", "30", "--light-slant", "8")
    r = invoke("reconstruct", *args, "-o", tmp_path / "a.h5")
    assert r.exit_code == 0 and "close to the viewing axis" in r.stderr
    cfg = load_config(None, {"scene.light_tilt_deg": 30.0, "scene.light_slant_deg": 8.0,
                             "reconstruct.workers": 1})
    res = run(tiny_waves / "clip.mkv", tmp_path / "a.h5", cfg)
    assert res.skipped  # same parameters: the thread count is not one of them
    cfg.reconstruct.workers = 3
    run(tiny_waves / "clip.mkv", tmp_path / "b.h5", cfg)
    with h5py.File(tmp_path / "a.h5") as a, h5py.File(tmp_path / "b.h5") as b:
        np.testing.assert_array_equal(a["height"][()], b["height"][()])


def test_outlier_removal_lowers_the_error_on_glints(tmp_path):
    clip = make_clip(tmp_path / "glint", "waves", rows=80, cols=96, frames=3,
                     glint_fraction=0.02)
    truth = read_truth(clip)
    errs = {}
    for cleanup in (True, False):
        cfg = load_config(clip / "config.yaml", {"scene.albedo": 0.7,
                                                 "reconstruct.cleanup": cleanup})
        run(clip / "clip.mkv", tmp_path / f"r{cleanup}.h5", cfg)
        errs[cleanup] = _scores(tmp_path / f"r{cleanup}.h5", truth)
        with h5py.File(tmp_path / f"r{cleanup}.h5") as f:
            m = f["outlier_mask"][()]
        if cleanup:
            # the 2 % glints are masked (not the frame border, and not the whole frame)
            edge = np.zeros(m.shape[1:], bool)
            edge[:2], edge[-2:], edge[:, :2], edge[:, -2:] = True, True, True, True
            assert 0.01 <= m.mean() <= 0.04, m.mean()
            assert m[:, edge].mean() <= 2 * m[:, ~edge].mean()
        else:
            assert not m.any()
    assert errs[True][1] < 0.7 * errs[False][1]
    assert errs[True][0] > errs[False][0]


@pytest.mark.parametrize("kind", ["black", "noise", "checker"])
def test_non_water_input_gives_a_finite_result(kind, tmp_path, invoke):
    rng = np.random.default_rng(0)
    if kind == "black":
        frames = [np.zeros((32, 40, 3), np.uint8)] * 3
    elif kind == "noise":
        frames = [rng.integers(0, 256, (32, 40, 3), dtype=np.uint8) for _ in range(3)]
    else:
        y, x = np.mgrid[0:32, 0:40]
        frames = [np.repeat((((x // 8 + y // 8) % 2) * 255).astype(np.uint8)[..., None], 3, 2)] * 3
    video = write_video(tmp_path / "v.mkv", frames, 25.0)
    r = invoke("reconstruct", video, "-o", tmp_path / "r.h5")
    assert r.exit_code == 0, r.output
    with open_stage(tmp_path / "r.h5", "reconstruct") as f:
        for name in ("intensity", "height_raw", "height"):
            assert np.all(np.isfinite(f[name][()])), name


def test_bad_input_is_one_line_and_writes_nothing(tmp_path, invoke, tiny_waves):
    out = tmp_path / "r.h5"
    assert_one_line_error(invoke("reconstruct", tmp_path / "none.mkv", "-o", out), "none.mkv")
    (tmp_path / "junk.mkv").write_bytes(b"not a video at all" * 10)
    assert_one_line_error(invoke("reconstruct", tmp_path / "junk.mkv", "-o", out), "junk.mkv")
    assert_one_line_error(invoke("reconstruct", tiny_waves / "clip.mkv", "-o", out,
                                 "--light-slant", "95"), "light_slant_deg")
    assert_one_line_error(invoke("reconstruct", tiny_waves / "clip.mkv", "-o", out,
                                 "--frames", "9:3"), "frames")
    assert not out.exists() and list(tmp_path.glob(".*tmp*")) == []


def test_precompressed_chunks_read_back_as_written(tmp_path):
    """The stage hands HDF5 finished gzip+shuffle chunks; any reader must see the arrays."""
    from vidfluid_cli.store.stagefile import gzip_shuffle_chunk
    from vidfluid_cli.store import create_dataset
    rng = np.random.default_rng(0)
    arrays = {"f": rng.normal(size=(3, 5, 7)).astype(np.float32),
              "b": rng.random((3, 5, 7)) < 0.5,
              "u": rng.integers(0, 256, (3, 5, 7, 3), dtype=np.uint8)}
    with h5py.File(tmp_path / "c.h5", "w") as f:
        for name, a in arrays.items():
            d = create_dataset(f, name, a.shape, a.dtype)
            for k in range(3):
                d.id.write_direct_chunk((k,) + (0,) * (a.ndim - 1), gzip_shuffle_chunk(a[k]))
    with h5py.File(tmp_path / "c.h5") as f:
        for name, a in arrays.items():
            np.testing.assert_array_equal(f[name][()], a)
            assert f[name].compression == "gzip" and f[name].shuffle


def test_nonfinite_sfs_heights_are_repaired_counted_and_reported(small_waves, tmp_path,
                                                                 monkeypatch):
    """A diverging method (NaN on a patch of every frame) is repaired, counted per frame in
    RECON.h5 and named in the summary — not zeroed behind the user's back."""
    from vidfluid_cli.stages import reconstruct as stage

    real = stage.SFS_METHODS["fourier"]

    def diverging(shape, ps, qs, cfg, **kw):
        solve = real(shape, ps, qs, cfg, **kw)

        def run_frame(E):
            Z = np.array(solve(E), dtype=np.float64)
            Z[:3, :4] = np.nan
            Z[5, 5] = np.inf
            return Z
        return run_frame

    monkeypatch.setitem(stage.SFS_METHODS, "fourier", diverging)
    cfg = load_config(small_waves / "config.yaml", {"scene.albedo": 0.7,
                                                    "reconstruct.method": "fourier"})
    out = tmp_path / "recon.h5"
    res = run(small_waves / "clip.mkv", out, cfg)
    with open_stage(out, "reconstruct") as r:
        counts = r["nonfinite_pixels"][()]
        assert np.all(np.isfinite(r["height"][()]))
        T = r.n_frames
        # the repaired pixels are holes: filled, and marked as outliers
        assert r["outlier_mask"][:, :3, :4].all() and r["outlier_mask"][:, 5, 5].all()
    assert counts.tolist() == [13] * T
    assert res.extra["nonfinite_pixels"] == 13 * T
    assert f"{13 * T} non-finite SFS heights repaired" in res.summary
