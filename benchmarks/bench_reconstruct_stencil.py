"""The smoothness term's stencil (``reconstruct.smooth_stencil``: forward, the default since
issue 15, against central, the solver before) on the clips of :mod:`benchmarks.bench_reconstruct_st`.

Run: ``NUMBA_NUM_THREADS=1 .venv/bin/python -m benchmarks.bench_reconstruct_stencil [--workdir DIR]``

Each clip (every case of bench_reconstruct_st, 48 frames, FFV1 and H.264 if the ffmpeg program is
there, light given) runs the ``reconstruct`` stage (one worker) with ``fourier-st`` and with
``fourier`` under each stencil, and then, for ``fourier-st``, the ``velocity`` stage at its
defaults. Scores: median per-frame height correlation and RMSE / std against the truth; the
relative RMS velocity error; the height error's power at periods under 4 px (max(|kx|, |ky|) >
pi / 2, where the truth has none: its shortest wave is 44 px) over the truth's variance; the
lag-1 and lag-2 autocorrelation along x of the residual of ``height`` against its 5x5 median
(every 8th frame): the pixel-to-pixel alternating noise the central stencil lets through shows as
a low or negative lag 1 below a high lag 2. CPU ms per frame by time.process_time. Writes the
``stencil`` block of docs/reconstruct.md. With ``--workdir`` the rendered clips stay there and a
rerun reuses them.
"""
from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

import h5py
import numpy as np
from scipy.ndimage import median_filter

from benchmarks._common import DOCS, machine
from benchmarks.bench_reconstruct import replace_block, scores
from benchmarks.bench_reconstruct_st import CASES, _clip
from benchmarks.bench_velocity_budget import rel_rms
from vidfluid_cli.config import load_config
from vidfluid_cli.stages import reconstruct, velocity
from vidfluid_cli.synthetic import read_truth
from vidfluid_cli.synthetic.encode import ffmpeg_available

FRAMES = 48
STENCILS = ("central", "forward")


def high_k_share(h: np.ndarray, eta: np.ndarray) -> float:
    """Power of the error h - eta (T, H, W) at max(|kx|, |ky|) > pi / 2 over eta's variance."""
    e = h - eta
    e = e - e.mean(axis=(1, 2), keepdims=True)
    P = np.abs(np.fft.fft2(e)) ** 2
    T, H, W = e.shape
    ky = np.abs(2 * np.pi * np.fft.fftfreq(H))[:, None]
    kx = np.abs(2 * np.pi * np.fft.fftfreq(W))[None, :]
    return float(P[:, np.maximum(kx, ky) > np.pi / 2].sum() / (H * W) ** 2 / T / eta.var())


def residual_lags(h: np.ndarray) -> tuple[float, float]:
    """Mean over every 8th frame of the lag-1 and lag-2 autocorrelation along x of h minus
    its 5x5 median."""
    r = [f - median_filter(f, 5) for f in h[::8]]
    ac = [float(np.mean([np.corrcoef(x[:, :-lag].ravel(), x[:, lag:].ravel())[0, 1]
                         for x in r])) for lag in (1, 2)]
    return ac[0], ac[1]


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--workdir", type=Path, help="keep (and reuse) the rendered clips")
    args = ap.parse_args()
    root = args.workdir or Path(tempfile.mkdtemp(prefix="bench_stencil_"))
    root.mkdir(parents=True, exist_ok=True)
    load = os.getloadavg()[0]
    codecs = [None] + (["h264"] if ffmpeg_available() else [])
    rows = []
    for case in CASES:
        for codec in codecs:
            folder, video, ceil = _clip(root, case, FRAMES, codec, reuse=args.workdir is not None)
            truth = read_truth(folder)
            eta = truth["height"]
            for method in ("fourier-st", "fourier"):
                for st in STENCILS:  # interleaved: the two stencils run side by side
                    cfg = load_config(folder / "config.yaml", {
                        "scene.albedo": 0.7, "reconstruct.workers": 1,
                        "reconstruct.method": method, "reconstruct.smooth_stencil": st})
                    out = root / "R.h5"
                    t0 = time.process_time()
                    reconstruct.run(video, out, cfg, overwrite=True, progress=False)
                    cpu = 1000 * (time.process_time() - t0) / FRAMES
                    c, e = scores(out, truth)
                    with h5py.File(out, "r") as f:
                        h = f["height"][()].astype(np.float64)
                    ve = float("nan")
                    if method == "fourier-st":
                        velocity.run(out, root / "V.h5", load_config(folder / "config.yaml"),
                                     overwrite=True)
                        with h5py.File(root / "V.h5", "r") as f:
                            ve = rel_rms(f["u"][()], f["v"][()], truth["u"], truth["v"])
                    rows.append((case, codec or "FFV1", method, st, c, e, ve,
                                 high_k_share(h, eta), *residual_lags(h), cpu))
                    print(rows[-1], flush=True)
    md = (f"Command: `NUMBA_NUM_THREADS=1 .venv/bin/python -m benchmarks.bench_reconstruct_stencil`."
          f" Machine: {machine()}; load average {load:.1f} at the start (shared). Every clip of "
          f"`bench_reconstruct_st` ({FRAMES} frames, light given), `reconstruct` (one worker) at "
          "its defaults but the method and `smooth_stencil`, then (fourier-st) `velocity` at its "
          "defaults. *High-k error*: the height error's power at periods under 4 px over the "
          "truth's variance. *Residual lag 1 / 2*: autocorrelation along x of `height` minus its "
          "5x5 median.\n\n"
          "| tilt | slant | noise | glints | codec | method | stencil | correlation | RMSE / std "
          "| velocity error | high-k error | residual lag 1 / 2 | CPU ms / frame |\n"
          "| ---: | ---: | ---: | ---: | --- | --- | --- | ---: | ---: | ---: | ---: | ---: "
          "| ---: |\n")
    for (t, s, n, g, _), codec, method, st, c, e, ve, hk, a1, a2, cpu in rows:
        vs = "" if np.isnan(ve) else f"{ve:.4f}"
        md += (f"| {t} | {s} | {n:.3f} | {g} | {codec} | {method} | {st} | {c:.4f} | {e:.4f} | "
               f"{vs} | {hk:.2e} | {a1:.2f} / {a2:.2f} | {cpu:.0f} |\n")
    for method in ("fourier-st", "fourier"):
        for st in STENCILS:
            sel = [r for r in rows if r[2] == method and r[3] == st]
            med = lambda i: float(np.median([r[i] for r in sel]))  # noqa: E731
            vs = "" if method != "fourier-st" else f"**{med(6):.4f}**"
            md += (f"| **median** | | | | | {method} | {st} | {med(4):.4f} | {med(5):.4f} | "
                   f"{vs} | {med(7):.2e} | {med(8):.2f} / {med(9):.2f} | {med(10):.0f} |\n")
    replace_block(DOCS / "reconstruct.md", "stencil", md)
    print(md)


if __name__ == "__main__":
    main()
