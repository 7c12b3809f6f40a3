"""Space-time shape from shading (``reconstruct.method: fourier-st``, issue 15 item 1).

The acceptance test drives the ``reconstruct`` stage at the shipped defaults on a held-out clip
(:func:`~vidfluid_cli.synthetic.scenes.spread_waves`: waves at random directions, some nearly
along the light, not the three-wave clip the defaults were tuned on) and checks the correlation
it reaches against the truth, with the single-frame method run beside it on the same clip.
"""
from __future__ import annotations

import math

import h5py
import numpy as np
import pytest

from vidfluid_cli.config import load_config
from vidfluid_cli.stages.reconstruct import run
from vidfluid_cli.store import open_stage
from vidfluid_cli.synthetic import make_clip, read_truth
from vidfluid_cli.synthetic.scenes import linear_ceiling, spread_waves
from vidfluid_cli.synthetic.waves import G, LinearWaves
from vidfluid_cli.synthetic.render import ShadingParams, lambertian
from vidfluid_cli.vision.sfs_fourier import FourierSFS, SpaceTimeSFS

ROWS, COLS, FRAMES = 96, 128, 24


@pytest.fixture(scope="module")
def held_out(tmp_path_factory):
    """A 128x96, 24-frame FFV1 clip of 24 waves at random directions, tilt 120, slant 30,
    sensor noise 3/255 (one of issue 15's held-out cases)."""
    waves = spread_waves(ROWS, COLS, seed=2)
    folder = make_clip(tmp_path_factory.mktemp("held_out"), rows=ROWS, cols=COLS, frames=FRAMES,
                       tilt_deg=120.0, slant_deg=30.0, noise=3 / 255, waves=waves, seed=2)
    return folder, waves


def _median_corr(recon, truth) -> float:
    with h5py.File(recon, "r") as f:
        h = f["height"][()]
    return float(np.median([np.corrcoef(a.ravel(), b.ravel())[0, 1]
                            for a, b in zip(h, truth["height"])]))


def test_defaults_reach_the_held_out_bound_the_single_frame_method_misses(held_out, tmp_path):
    """The stage at its shipped defaults (light given) reaches a median per-frame correlation
    of 0.9 on the held-out clip; ``method: fourier`` (the previous default) stays below it."""
    folder, waves = held_out
    truth = read_truth(folder)
    cfg = load_config(folder / "config.yaml", {"scene.albedo": 0.7})
    run(folder / "clip.mkv", tmp_path / "st.h5", cfg)
    with open_stage(tmp_path / "st.h5", "reconstruct") as r:
        assert r.attrs["method"] == cfg.reconstruct.method
    got = _median_corr(tmp_path / "st.h5", truth)
    cfg1 = load_config(folder / "config.yaml", {"scene.albedo": 0.7,
                                                "reconstruct.method": "fourier"})
    run(folder / "clip.mkv", tmp_path / "f.h5", cfg1)
    old = _median_corr(tmp_path / "f.h5", truth)
    ceil = linear_ceiling(waves, 120.0, ROWS, COLS, times=np.arange(0, FRAMES, 6) / 25.0,
                          depth_px=10.0, g_px=G / 0.01)
    print(f"held-out: fourier-st {got:.3f}, fourier {old:.3f}, linear ceiling {ceil:.3f}")
    assert got >= 0.9, (got, old, ceil)
    assert old < 0.9 and got > old + 0.03, (got, old, ceil)


def _wave_frames(n, tilt=35.0, slant=45.0, rows=64, cols=80, seed=4):
    waves = spread_waves(rows, cols, seed=seed)
    m = LinearWaves(waves=waves, depth_px=10.0, g_px=G / 0.01)
    x, y = m.grid(rows, cols)
    ps, qs = ShadingParams(tilt_deg=tilt, slant_deg=slant).ps_qs
    for k in range(n):
        p, q = m.slopes(k / 25.0, x, y)
        yield lambertian(p, q, ps, qs), m.height(k / 25.0, x, y)


def test_stream_holds_at_most_one_window_and_keeps_the_order():
    """However long the clip, the solver has read at most ``window`` frames beyond those it
    has handed back (the stage holds exactly those), and every frame comes back once, in order:
    each height is the one of its own frame (correlation with its truth above that with the
    neighbours')."""
    ps, qs = ShadingParams(tilt_deg=35.0, slant_deg=45.0).ps_qs
    st = SpaceTimeSFS((64, 80), ps, qs, wave_speed=math.sqrt(981.0 * 10.0) / 25.0, window=8,
                      pad=24, iterations=5)
    truth = []
    read = [0]

    def frames():
        for E, eta in _wave_frames(37):
            truth.append(eta)
            read[0] += 1
            yield E

    out = []
    for z in st.stream(frames()):
        assert read[0] - len(out) <= st.window
        out.append(z)
    assert len(out) == 37 and all(z.shape == (64, 80) and np.isfinite(z).all() for z in out)
    # no drift from window to window (a warm start between windows grew without bound)
    assert max(z.std() for z in out) < 2.0 * max(eta.std() for eta in truth)
    for k in (0, 10, 20, 36):
        own = np.corrcoef(out[k].ravel(), truth[k].ravel())[0, 1]
        other = np.corrcoef(out[k].ravel(), truth[k - 3].ravel())[0, 1]
        assert own > 0.8 and own > other, (k, own, other)


def test_one_frame_window_is_a_masked_single_frame_solve():
    """window 1 (and a clip shorter than three frames) leaves out the wave term: the solve is
    the frame's own, masked least squares, finite, mean zero and close to the Fourier filter's."""
    (E, eta), = list(_wave_frames(1))
    ps, qs = ShadingParams(tilt_deg=35.0, slant_deg=45.0).ps_qs
    st = SpaceTimeSFS(E.shape, ps, qs, wave_speed=4.0, window=1, pad=24, iterations=20)
    z = next(st.stream([E]))
    assert abs(z.mean()) < 1e-9 and np.isfinite(z).all()
    zf = FourierSFS(E.shape, ps, qs)(E)
    assert np.corrcoef(z.ravel(), eta.ravel())[0, 1] > 0.8
    assert np.corrcoef(z.ravel(), zf.ravel())[0, 1] > 0.8


def test_depth_is_a_parameter_of_the_space_time_file_only(held_out, tmp_path):
    """The wave prior's speed comes from scene.bed_depth_m: a fourier-st file records it (a
    different depth makes it stale), a fourier file does not (so existing files stay current)."""
    from vidfluid_cli.stages.reconstruct import Light, stage_params
    folder, _ = held_out
    light = Light(120.0, 30.0, 0.7, False)
    st = load_config(folder / "config.yaml", {"reconstruct.method": "fourier-st"})
    f1 = load_config(folder / "config.yaml", {"reconstruct.method": "fourier"})
    assert stage_params(st, light, 0, 4)["scene"]["bed_depth_m"] == st.scene.bed_depth_m
    assert "bed_depth_m" not in stage_params(f1, light, 0, 4)["scene"]



def test_linear_waves_render_the_same_lit_from_either_side():
    """Why the estimated tilt has a 180 deg ambiguity no image cue resolves: the frames of linear
    waves eta lit from tau and of -eta lit from tau + 180 deg are the same (glints included),
    and -eta solves the same wave equation."""
    rows, cols = 48, 64
    m = LinearWaves(waves=spread_waves(rows, cols, seed=3), depth_px=10.0, g_px=G / 0.01)
    x, y = m.grid(rows, cols)
    eta, (p, q) = m.height(0.2, x, y), m.slopes(0.2, x, y)
    from vidfluid_cli.synthetic.render import render_frame
    for tilt, glints in ((250.0, 0.02), (120.0, 0.0)):
        a, _ = render_frame(eta, p, q, ShadingParams(tilt_deg=tilt, slant_deg=30.0,
                                                     glint_fraction=glints),
                            np.random.default_rng(0))
        b, _ = render_frame(-eta, -p, -q, ShadingParams(tilt_deg=tilt - 180.0, slant_deg=30.0,
                                                        glint_fraction=glints),
                            np.random.default_rng(0))
        assert np.abs(a - b).max() < 1e-12
    # the Stokes harmonic breaks the symmetry: crests sharper than troughs (one wavelength
    # across the frame: the linear wave's own skewness is 0)
    from vidfluid_cli.synthetic.waves import Wave
    from vidfluid_cli.vision.light import height_skewness
    wave = [Wave(amplitude=1.0, wavelength=64.0, direction_deg=0.0)]
    lin = LinearWaves(waves=wave, depth_px=10.0, g_px=G / 0.01).height(0.0, x, y)
    nonlin = LinearWaves(waves=wave, depth_px=10.0, g_px=G / 0.01, stokes=True).height(0.0, x, y)
    assert abs(height_skewness([lin])) < 1e-9
    assert height_skewness([nonlin]) > 0.2 and height_skewness([-nonlin]) < -0.2


@pytest.fixture(scope="module")
def hump_250(tmp_path_factory):
    """A released hump (the nonlinear shallow-water scene) lit from tilt 250 deg, outside the
    half-plane (-90, 90], with a config that does not give the light."""
    import yaml
    folder = make_clip(tmp_path_factory.mktemp("hump_250"), "hump", rows=72, cols=96,
                       frames=12, tilt_deg=250.0, slant_deg=35.0, seed=1)
    conf = yaml.safe_load((folder / "config.yaml").read_text())
    conf["scene"].pop("light_tilt_deg"), conf["scene"].pop("light_slant_deg")
    (folder / "no_light.yaml").write_text(yaml.safe_dump(conf))
    return folder


def _tilt_off(a: float, b: float) -> float:
    return abs((a - b + 180.0) % 360.0 - 180.0)


@pytest.mark.parametrize("side", ["half-plane", "crests"])
def test_estimated_light_outside_the_half_plane(hump_250, tmp_path, side):
    """Light estimated on a clip lit from tilt 250 deg. At the defaults (``light_side:
    half-plane``) the stage takes the tilt 70 deg and the height comes out mirrored (the
    documented ambiguity); ``light_side: crests`` finds the side from the crests of the
    nonlinear water and the height correlates with the truth."""
    cfg = load_config(hump_250 / "no_light.yaml", {"reconstruct.light_side": side})
    run(hump_250 / "clip.mkv", tmp_path / "r.h5", cfg)
    truth = read_truth(hump_250)
    with open_stage(tmp_path / "r.h5", "reconstruct") as r:
        tilt = float(r.attrs["light_tilt_deg"])
        assert r.attrs["light_estimated"]
    corr = _median_corr(tmp_path / "r.h5", truth)
    if side == "half-plane":
        assert -90.0 < tilt <= 90.0 and _tilt_off(tilt, 70.0) < 15.0, tilt
        assert corr < -0.8, corr
    else:
        assert _tilt_off(tilt, 250.0) < 15.0, tilt
        assert corr >= 0.85, corr


def test_pixels_that_are_not_water_carry_no_data():
    """With a water mask the solve does not see the data of the other pixels at all (any E
    there gives the same heights); without it the same data do change them."""
    frames = list(_wave_frames(8))
    E = np.stack([e for e, _ in frames])
    rows, cols = E.shape[1:]
    y, x = np.mgrid[0:rows, 0:cols]
    land = (x - 40) ** 2 + (y - 30) ** 2 < 12 ** 2
    ps, qs = ShadingParams(tilt_deg=35.0, slant_deg=45.0).ps_qs
    noisy = E.copy()
    noisy[:, land] = np.random.default_rng(0).uniform(0.0, 1.0, (E.shape[0], int(land.sum())))
    kw = dict(wave_speed=math.sqrt(981.0 * 10.0) / 25.0, window=8, iterations=10)
    st = SpaceTimeSFS((rows, cols), ps, qs, water=~land, **kw)
    z1, z2 = st.solve_window(E)[0], st.solve_window(noisy)[0]
    assert np.abs(z1 - z2).max() < 1e-6 * np.abs(z1).max()
    plain = SpaceTimeSFS((rows, cols), ps, qs, **kw)
    assert np.abs(plain.solve_window(E)[0] - plain.solve_window(noisy)[0]).max() \
        > 0.1 * np.abs(z1).max()
    # the prior fills the hole: finite, and the water's heights still follow the truth
    eta = np.stack([h for _, h in frames])
    assert np.isfinite(z1).all()
    assert np.median([np.corrcoef(a[~land], b[~land])[0, 1] for a, b in zip(z1, eta)]) > 0.85


def test_island_masked_out_at_the_defaults(tmp_path):
    """A held-out wave clip with an island of rocks in the middle (a bright random texture),
    masked out by ``input.mask``: at the defaults the stage's heights on the water follow the
    truth, right up to the shore."""
    import cv2
    import yaml
    from vidfluid_cli.io.video import iter_frames, write_video
    waves = spread_waves(ROWS, COLS, seed=1)
    top = make_clip(tmp_path / "waves", rows=ROWS, cols=COLS, frames=16, tilt_deg=35.0,
                    slant_deg=45.0, waves=waves, seed=1)
    y, x = np.mgrid[0:ROWS, 0:COLS]
    r = np.hypot(x - COLS / 2, y - 0.45 * ROWS)
    land = r < 15
    ring = ~land & (r < 25)
    rocks = np.random.default_rng(5).integers(0, 255, (ROWS, COLS, 3), dtype=np.uint8)
    frames = [np.where(land[..., None], rocks, f.bgr) for f in iter_frames(top / "clip.mkv")]
    video = write_video(tmp_path / "island.mkv", frames, 25.0)
    cv2.imwrite(str(tmp_path / "water.png"), np.where(land, 0, 255).astype(np.uint8))
    conf = yaml.safe_load((top / "config.yaml").read_text())
    conf["input"] = {"mask": "water.png"}
    (tmp_path / "island.yaml").write_text(yaml.safe_dump(conf))
    cfg = load_config(tmp_path / "island.yaml", {"scene.albedo": 0.7})
    run(video, tmp_path / "r.h5", cfg)
    eta = read_truth(top)["height"]
    with h5py.File(tmp_path / "r.h5", "r") as f:
        h, water = f["height"][()], f["water_mask"][()]
    np.testing.assert_array_equal(water, ~land)
    assert np.all(h[:, land] == 0)
    c_water = np.median([np.corrcoef(a[water], b[water])[0, 1] for a, b in zip(h, eta)])
    c_ring = np.median([np.corrcoef(a[ring], b[ring])[0, 1] for a, b in zip(h, eta)])
    print(f"island: water {c_water:.3f}, within 10 px of the shore {c_ring:.3f}")
    assert c_water > 0.85 and c_ring > 0.8, (c_water, c_ring)


def _high_k_power(h: np.ndarray) -> float:
    """Power of heights (T, H, W), each frame's mean removed, at max(|kx|, |ky|) > 3 pi / 4."""
    P = np.abs(np.fft.fft2(h - h.mean(axis=(1, 2), keepdims=True))) ** 2
    ky = np.abs(2 * np.pi * np.fft.fftfreq(h.shape[1]))[:, None]
    kx = np.abs(2 * np.pi * np.fft.fftfreq(h.shape[2]))[None, :]
    return float(P[:, np.maximum(kx, ky) > 0.75 * np.pi].sum())


def test_defaults_damp_the_nyquist_noise_of_a_noisy_clip(held_out, tmp_path):
    """The smoothness term's forward differences (``smooth_stencil: forward``, the default;
    issue 15): on the held-out clip with sensor noise the stage's height error has less power
    at periods under 2.7 px (the truth has none there) than with the central differences the
    solver had before, and the correlation is not lower."""
    folder, _ = held_out
    truth = read_truth(folder)
    err, corr = {}, {}
    for stencil in (None, "central"):
        ov = {"scene.albedo": 0.7}
        if stencil:
            ov["reconstruct.smooth_stencil"] = stencil
        run(folder / "clip.mkv", tmp_path / "r.h5", load_config(folder / "config.yaml", ov),
            overwrite=True)
        with h5py.File(tmp_path / "r.h5", "r") as f:
            h = f["height"][()].astype(np.float64)
        err[stencil] = _high_k_power(h - truth["height"])
        corr[stencil] = _median_corr(tmp_path / "r.h5", truth)
    print(f"high-k error power forward / central {err[None] / err['central']:.3f}, "
          f"correlation {corr[None]:.4f} / {corr['central']:.4f}")
    # measured: 0.50 of the central stencil's power, correlation 0.9264 against 0.9256
    assert err[None] < 0.8 * err["central"], err
    assert corr[None] >= corr["central"] - 0.002, corr
