"""The quality figure without ground truth: the reconstructed surface re-rendered with the light
against the input, per frame in RECON.h5, in ``vidfluid info`` and the run summary (issue 14
item 4)."""
from __future__ import annotations

import h5py
import numpy as np
import yaml

from vidfluid_cli.synthetic import read_truth
from vidfluid_cli.synthetic.render import ShadingParams, lambertian
from vidfluid_cli.vision.quality import rerender, shading_agreement


def test_rerender_is_the_lambertian_map_of_the_surface(small_waves):
    truth = read_truth(small_waves)
    eta = truth["height"][0].astype(np.float64)
    ps, qs = ShadingParams(tilt_deg=30.0, slant_deg=45.0).ps_qs
    q, p = np.gradient(eta)  # the same central (one-sided at the edges) differences
    np.testing.assert_allclose(rerender(eta, ps, qs), lambertian(p, q, ps, qs), atol=1e-12)
    E = lambertian(p, q, ps, qs)
    r, rms, contrast = shading_agreement(E, eta, ps, qs)
    assert r > 1 - 1e-9 and rms < 1e-12 and contrast > 0
    # a surface that has nothing to do with the frame explains none of it
    shuffled = np.random.default_rng(0).permutation(eta.ravel()).reshape(eta.shape)
    r0, rms0, _ = shading_agreement(E, shuffled, ps, qs)
    assert abs(r0) < 0.1 and rms0 > contrast
    # too few valid pixels: no figure rather than a made-up one
    few = np.zeros(eta.shape, bool)
    few[0, :2] = True
    assert np.isnan(shading_agreement(E, eta, ps, qs, valid=few)[0])


def test_recon_records_the_figure_and_info_and_run_show_it(small_waves, invoke, tmp_path):
    cfg = tmp_path / "c.yaml"
    cfg.write_text(yaml.safe_dump({
        "input": {"path": str(small_waves / "clip.mkv")}, "workdir": str(tmp_path / "work"),
        "scene": {"meters_per_pixel": 0.01, "bed_depth_m": 0.1, "light_tilt_deg": 30.0,
                  "light_slant_deg": 45.0}}))
    r = invoke("run", cfg, "--to", "velocity")
    assert r.exit_code == 0, r.output
    assert "shading explained r = " in r.stdout  # the run summary's reconstruct line
    assert "Froude" in r.stdout  # and the velocity line's plausibility
    recon = tmp_path / "work" / "RECON.h5"
    with h5py.File(recon, "r") as f:
        T = f["height"].shape[0]
        corr, rms = f["quality_correlation"][()], f["quality_rms"][()]
        contrast = f["quality_contrast"][()]
        assert corr.shape == rms.shape == contrast.shape == (T,)
        # a clean Lambertian clip with its true light: measured r = 0.99 per frame
        assert np.all(corr > 0.95) and np.all(rms < 0.5 * contrast)
        assert np.isclose(f.attrs["quality_correlation_mean"], corr.mean(), rtol=1e-6)
    out = invoke("info", recon).output
    assert "quality            shading explained r = " in out
    j = invoke("info", recon, "--json").output
    assert "quality_correlation_mean" in j
