"""Shape from shading against ground truth: exact renders of the project's linear waves."""
from __future__ import annotations

import numpy as np
import pytest

from vidfluid_cli.synthetic.render import ShadingParams, lambertian, render_frame
from vidfluid_cli.synthetic.scenes import _truth_waves, default_waves
from vidfluid_cli.vision.reflectance import light_gradient, reflectance, reflectance_dz
from vidfluid_cli.vision.sfs_fourier import FourierSFS
from vidfluid_cli.vision.sfs_tsai_shah import tsai_shah, tsai_shah_numpy

H, W = 80, 96


def _frames(tilt, slant, n=3, glints=0.0, noise=0.0):
    """(E, eta) pairs: E normalised exactly (ambient 0.1, albedo 0.7 removed)."""
    sh = ShadingParams(tilt_deg=tilt, slant_deg=slant, noise=noise, glint_fraction=glints)
    rng = np.random.default_rng(0)
    out = []
    for eta, p, q, *_ in _truth_waves(H, W, np.arange(n) / 25, 10.0, 981.0,
                                      default_waves(H, W, 0.15)):
        intensity, _ = render_frame(eta, p, q, sh, rng)
        out.append(((intensity - 0.1) / 0.7, eta - eta.mean()))
    return out


def _scores(z, eta):
    return np.corrcoef(z.ravel(), eta.ravel())[0, 1], np.sqrt(np.mean((z - eta) ** 2)) / eta.std()


def test_reflectance_matches_renderer_and_its_derivative():
    rng = np.random.default_rng(3)
    ps, qs = light_gradient(30, 45)
    inv = 1 / np.sqrt(1 + ps * ps + qs * qs)
    for p, q in rng.normal(0, 0.3, (20, 2)):
        assert reflectance(p, q, ps, qs, inv) == pytest.approx(float(lambertian(p, q, ps, qs)))
        eps = 1e-6
        fd = (reflectance(p + eps, q + eps, ps, qs, inv)
              - reflectance(p - eps, q - eps, ps, qs, inv)) / (2 * eps)
        assert reflectance_dz(p, q, ps, qs, inv) == pytest.approx(fd, rel=1e-5, abs=1e-8)


def test_tsai_shah_numba_equals_numpy_reference():
    E, _ = _frames(30, 45, n=1)[0]
    ps, qs = light_gradient(30, 45)
    for it in (1, 7):
        np.testing.assert_allclose(tsai_shah(E, ps, qs, iterations=it, wn=1e-4),
                                   tsai_shah_numpy(E, ps, qs, iterations=it, wn=1e-4),
                                   rtol=1e-10, atol=1e-12)


def test_tsai_shah_first_step_is_the_papers_newton_step():
    """From Z = 0 every pixel has p = q = 0: Z1 = -K f, K = S df / (Wn + S df^2) (method.md §1)."""
    ps, qs = light_gradient(30, 45)
    E = np.random.default_rng(0).uniform(0.5, 0.9, (6, 7))
    r0 = 1 / np.sqrt(1 + ps * ps + qs * qs)
    df = -(ps + qs) * r0
    K = 0.01 * df / (1e-4 + 0.01 * df * df)
    np.testing.assert_allclose(tsai_shah(E, ps, qs, iterations=1, wn=1e-4), -K * (E - r0),
                               rtol=1e-12)


@pytest.mark.parametrize("tilt,slant", [(30, 45), (0, 30), (60, 60)])
def test_fourier_recovers_the_true_height(tilt, slant):
    ps, qs = light_gradient(tilt, slant)
    sfs = FourierSFS((H, W), ps, qs, lam=0.1, pad=8)
    scores = [_scores(sfs(E), eta) for E, eta in _frames(tilt, slant)]
    corr, nrmse = np.median(scores, axis=0)
    assert corr >= 0.85, (tilt, slant, corr)
    assert nrmse <= 0.6, (tilt, slant, nrmse)


def test_fourier_beats_tsai_shah_by_far():
    """method.md §1: the paper's method recovers nearly nothing of the true height on waves."""
    ps, qs = light_gradient(30, 45)
    sfs = FourierSFS((H, W), ps, qs)
    c_f = np.median([_scores(sfs(E), eta)[0] for E, eta in _frames(30, 45)])
    c_ts = np.median([_scores(tsai_shah(E, ps, qs, iterations=5), eta)[0]
                      for E, eta in _frames(30, 45)])
    assert c_f >= 0.85
    assert abs(c_ts) < 0.3
    assert c_f - c_ts > 0.5


def test_fourier_output_is_mean_zero_and_finite_on_flat_and_black_frames():
    ps, qs = light_gradient(30, 45)
    sfs = FourierSFS((H, W), ps, qs)
    for E in (np.zeros((H, W)), np.full((H, W), 0.7)):
        z = sfs(E)
        assert np.all(np.isfinite(z)) and np.allclose(z, 0.0)


def _nyquist_power(z: np.ndarray) -> float:
    """Power of z (H, W) in the band max(|kx|, |ky|) > 3 pi / 4 (periods under 2.7 px)."""
    P = np.abs(np.fft.fft2(z - z.mean())) ** 2
    ky = np.abs(2 * np.pi * np.fft.fftfreq(z.shape[0]))[:, None]
    kx = np.abs(2 * np.pi * np.fft.fftfreq(z.shape[1]))[None, :]
    return float(P[np.maximum(kx, ky) > 0.75 * np.pi].sum())


def test_fourier_smoothness_damps_the_nyquist_frequency():
    """Why the smoothness term uses forward differences (issue 15): with central differences
    in both terms the filter near the Nyquist frequency behaves as near k = 0 and turns white
    sensor noise into a pixel-to-pixel alternating height; the forward stencil (the default)
    damps it, and leaves the long waves as they were."""
    ps, qs = light_gradient(0, 30)  # light along x
    rng = np.random.default_rng(7)
    noise = rng.normal(0.0, 0.02, (H, W))
    new, old = FourierSFS((H, W), ps, qs), FourierSFS((H, W), ps, qs, stencil="central")
    z_new, z_old = new(0.5 + noise), old(0.5 + noise)
    # measured: the forward stencil leaves 0.061 of the central one's power in that band
    assert _nyquist_power(z_new) < 0.2 * _nyquist_power(z_old)
    for E, eta in _frames(0, 30):
        c_new, c_old = _scores(new(E), eta)[0], _scores(old(E), eta)[0]
        assert c_new >= 0.85 and abs(c_new - c_old) < 0.01, (c_new, c_old)
    with pytest.raises(ValueError):
        FourierSFS((H, W), ps, qs, stencil="upwind")
