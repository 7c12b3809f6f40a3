"""Height outliers (issue 15, item 4): planted spikes and holes through the stage's clean-up.

The field is the synthetic waves' true height plus a little noise; spikes and 3x3 pits ("holes")
are planted at known positions, the border included, and the stage's own ``clean_height`` runs at
the shipped defaults.
"""
from __future__ import annotations

import h5py
import numpy as np
import pytest
from scipy.ndimage import binary_dilation

from vidfluid_cli.config import load_config
from vidfluid_cli.stages.reconstruct import clean_height
from vidfluid_cli.synthetic.scenes import _truth_waves, default_waves
from vidfluid_cli.vision.outliers import local_outliers

H, W = 144, 176


def _waves(seed: int, noise: float = 0.01) -> np.ndarray:
    eta = next(_truth_waves(H, W, [0.37 * seed], 10.0, 981.0, default_waves(H, W)))[0]
    eta = np.asarray(eta, np.float64)
    rng = np.random.default_rng(seed)
    return eta + noise * eta.std() * rng.normal(size=eta.shape)


def _plant(h: np.ndarray, seed: int, n_border: int = 40):
    """300 one-pixel spikes (0.3-1 std of the field, either sign; ``n_border`` of them on the
    frame's outer two rows/columns) and eight 3x3 pits one std deep. Returns field, spikes,
    holes."""
    rng = np.random.default_rng(100 + seed)
    s = float(h.std())
    W = h.shape[1]
    spikes = np.zeros(h.shape, bool)
    border = np.zeros(h.shape, bool)
    border[:2], border[-2:], border[:, :2], border[:, -2:] = True, True, True, True
    # spikes at least 3 px apart, so that each one's window holds no other
    cand = rng.permutation(np.flatnonzero(~border))
    cand_b = rng.permutation(np.flatnonzero(border))
    taken = np.zeros(h.shape, bool)
    for pool, want in ((cand_b, n_border), (cand, 300 - n_border)):
        n = 0
        for idx in pool:
            i, j = divmod(int(idx), W)
            if taken[max(i - 3, 0):i + 4, max(j - 3, 0):j + 4].any():
                continue
            spikes[i, j] = taken[i, j] = True
            n += 1
            if n == want:
                break
    holes = np.zeros(h.shape, bool)
    for i, j in [(20, 30), (50, 100), (80, 40), (100, 150), (120, 70), (30, 160), (70, 10),
                 (130, 120)]:
        holes[i - 1:i + 2, j - 1:j + 2] = True
    # no spike inside a pit's window: a pit and a spike together are a different test
    spikes &= ~binary_dilation(holes, iterations=3)
    out = h.copy()
    k = int(spikes.sum())
    out[spikes] += s * rng.uniform(0.3, 1.0, k) * rng.choice([-1.0, 1.0], k)
    out[holes] -= s
    return out, spikes, holes


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_planted_spikes_and_holes_are_found_and_filled(seed):
    rc = load_config(None).reconstruct  # the shipped defaults
    clean = _waves(seed)
    dirty, spikes, holes = _plant(clean, seed)
    mask, height = clean_height(dirty, rc)
    planted = spikes | holes
    assert mask[spikes].mean() >= 0.90
    assert mask[holes].mean() >= 0.90
    assert mask[~planted].mean() <= 0.01
    # the border is neither discarded nor blind
    edge = np.zeros(mask.shape, bool)
    edge[:2], edge[-2:], edge[:, :2], edge[:, -2:] = True, True, True, True
    assert mask[edge & ~planted].mean() <= 0.01
    assert mask[edge & spikes].mean() >= 0.90
    # filling and smoothing work on the new mask: the result is close to the clean field's
    _, ref = clean_height(clean, rc)
    amp = np.sqrt(np.mean((dirty - clean)[planted] ** 2))
    assert np.sqrt(np.mean((height - ref)[planted] ** 2)) < 0.1 * amp
    assert np.sqrt(np.mean((height - ref) ** 2)) < 0.02 * float(clean.std())


def test_clean_field_flags_almost_nothing():
    rc = load_config(None).reconstruct
    for seed in range(3):
        for noise in (0.0, 0.01, 0.05):
            mask, _ = clean_height(_waves(seed, noise), rc)
            assert mask.mean() <= 0.005, (seed, noise, mask.mean())


def test_a_tilted_plane_has_no_outliers_even_at_the_corners():
    y, x = np.mgrid[0:40, 0:50].astype(float)
    plane = 0.15 * x - 0.1 * y + 3.0
    rng = np.random.default_rng(0)
    noisy = plane + 1e-3 * rng.normal(size=plane.shape)
    assert local_outliers(noisy).mean() <= 0.002
    assert not local_outliers(plane).any()
    noisy[0, 0] += 0.1
    noisy[39, 25] -= 0.1
    m = local_outliers(noisy)
    assert m[0, 0] and m[39, 25]


def test_known_holes_are_kept_out_of_the_test_and_returned():
    rc = load_config(None).reconstruct
    h = _waves(0)
    known = np.zeros(h.shape, bool)
    known[60:70, 60:70] = True
    h[known] = 1e6  # garbage inside a known hole must not make its rim look like outliers
    mask, height = clean_height(h, rc, holes=known)
    assert mask[known].all()
    assert mask[~known].mean() <= 0.005
    assert np.abs(height).max() < 10 * float(_waves(0).std())


def test_bad_outlier_window_is_refused():
    with pytest.raises(ValueError, match="odd"):
        local_outliers(np.zeros((8, 8)), window=4)


def test_outlier_mask_of_clean_waves_is_near_empty_and_not_the_border(small_waves, tmp_path):
    """Through the stage at its defaults on a clean clip: the old (x, y, h) k-NN removal flagged
    ~5 % of the pixels, all of them on the border, on every frame."""
    from vidfluid_cli.stages.reconstruct import run
    cfg = load_config(small_waves / "config.yaml", {"scene.albedo": 0.7})
    run(small_waves / "clip.mkv", tmp_path / "r.h5", cfg)
    with h5py.File(tmp_path / "r.h5") as f:
        m = f["outlier_mask"][()]
    edge = np.zeros(m.shape[1:], bool)
    edge[:2], edge[-2:], edge[:, :2], edge[:, -2:] = True, True, True, True
    assert m.mean() <= 0.005
    assert m[:, edge].mean() <= 0.01


def _reference_residual(h, valid, half):
    """Brute force: h minus the median of the valid point-symmetric neighbour pairs (interior)."""
    H, W = h.shape
    out = np.zeros_like(h)
    for i in range(half, H - half):
        for j in range(half, W - half):
            vals = []
            for di in range(0, half + 1):
                for dj in range(-half, half + 1):
                    if di == 0 and dj <= 0:
                        continue
                    if valid[i + di, j + dj] and valid[i - di, j - dj]:
                        vals += [h[i + di, j + dj], h[i - di, j - dj]]
            if vals and valid[i, j]:
                out[i, j] = h[i, j] - np.median(vals)
    return out


@pytest.mark.parametrize("window,holes", [(5, 0.0), (5, 0.1), (3, 0.0), (7, 0.05)])
def test_median_network_is_the_exact_median(window, holes):
    from vidfluid_cli.vision import outliers
    rng = np.random.default_rng(window)
    h = rng.normal(size=(23, 31))
    h[rng.random(h.shape) < 0.2] = 0.5  # ties
    valid = rng.random(h.shape) >= holes
    half = window // 2
    P, pa, pb = outliers._median_network(window * window - 1)
    r = np.zeros_like(h)
    outliers._median_residual_interior(h, valid, bool(valid.all()), half, P, pa, pb, r)
    ref = _reference_residual(h, valid, half)
    np.testing.assert_allclose(r[half:-half, half:-half], ref[half:-half, half:-half],
                               rtol=0, atol=1e-12)


@pytest.fixture(scope="module")
def noisy_sfs_heights(tmp_path_factory):
    """SFS heights of a noisy clip with glints (sensor noise 0.02, 2 % glints, tilt 0, slant 30,
    352x288: the benchmark's hardest clip), through the stage at its defaults, light given:
    {smooth_stencil: heights}, at the default stencil (None) and with ``central``, the SFS before
    issue 15's forward-difference smoothness, whose pixel-to-pixel alternating noise makes the
    harder input."""
    from vidfluid_cli.stages.reconstruct import run
    from vidfluid_cli.synthetic import make_clip
    d = tmp_path_factory.mktemp("noisy_sfs")
    clip = make_clip(d / "clip", "waves", rows=288, cols=352, frames=3, tilt_deg=0, slant_deg=30,
                     noise=0.02, glint_fraction=0.02)
    out = {}
    for stencil in (None, "central"):
        ov = {"scene.albedo": 0.7}
        if stencil:
            ov["reconstruct.smooth_stencil"] = stencil
        run(clip / "clip.mkv", d / "r.h5", load_config(clip / "config.yaml", ov), progress=False,
            overwrite=True)
        with h5py.File(d / "r.h5") as f:
            out[stencil] = f["height_raw"][()].astype(np.float64)
    return out


def _planted_scores(heights):
    """(spikes found, pit pixels found, clean pixels flagged) per frame, outlier test at the
    defaults."""
    rc = load_config(None).reconstruct
    found, pits, flagged = [], [], []
    for k, h in enumerate(heights):
        dirty, spikes, holes = _plant(h, k, n_border=8)
        mask, _ = clean_height(dirty, rc)
        found.append(mask[spikes].mean())
        pits.append(mask[holes].mean())
        flagged.append(mask[~(spikes | holes)].mean())
    return found, pits, flagged


def test_planted_spikes_are_found_at_the_default_sfs(noisy_sfs_heights):
    """At the shipped defaults (forward-difference smoothness in the SFS) the same planted
    outliers are found more often than in the central-difference SFS's heights (its alternating
    noise widens the residual; measured: 97.4 % against 91.9 % of the spikes, local noise scale
    0.083 against 0.110 of std h), within issue 15's bound."""
    found, pits, flagged = _planted_scores(noisy_sfs_heights[None])
    found_c, _, _ = _planted_scores(noisy_sfs_heights["central"])
    assert np.mean(found) >= 0.95 and np.mean(found) > np.mean(found_c) + 0.02, (found, found_c)
    assert min(pits) >= 0.90, pits
    assert max(flagged) <= 0.01, flagged


def test_planted_spikes_are_found_in_noisy_sfs_heights(noisy_sfs_heights):
    """Issue 15's bound on SFS heights whose residual noise is ~1/3 of the smallest spike:
    >= 90 % of the spikes, <= 1 % of the clean pixels, on the harder of the fixture's inputs
    (``smooth_stencil: central``; at the defaults above fewer than 5 % of the spikes are within
    4 local sigmas). The spikes lie where a uniform draw puts
    them (8 of 300 on the two-pixel border, its share of the frame; the border's own bound is
    tested on the quieter field above: here its SFS noise is 1.1-1.5x the interior's). The old
    test (5x5 neighbours 1 px apart, global 6 sigma; main at 033ce15) found 26-41 % of the
    spikes and 67-86 % of the pit pixels here (measured): the Fourier SFS's pixel-to-pixel
    alternating noise widens the residual of a plain window, and a fixed 6 sigma left the
    false-alarm budget unused."""
    from vidfluid_cli.vision.outliers import local_scale, median_residual
    rc = load_config(None).reconstruct
    found, flagged, pits = [], [], []
    for k, h in enumerate(noisy_sfs_heights["central"]):
        dirty, spikes, holes = _plant(h, k, n_border=8)
        mask, _ = clean_height(dirty, rc)
        found.append(mask[spikes].mean())
        pits.append(mask[holes].mean())
        flagged.append(mask[~(spikes | holes)].mean())
        # the input is as hard as meant: the smallest spikes are near the noise
        _, ok, r = median_residual(h, window=rc.outlier_window, stride=rc.outlier_stride)
        size = np.abs(dirty - h)[spikes]
        assert np.mean(size < 4 * local_scale(r, ok)[spikes]) > 0.05
    assert np.mean(found) >= 0.90, found  # each frame holds the same number of spikes
    assert min(pits) >= 0.90, pits
    assert max(flagged) <= 0.01, flagged
