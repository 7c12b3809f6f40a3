"""Pixels that are not water in ``fourier-st``: no data weight against flat data (issue 15,
item 3).

Run: ``NUMBA_NUM_THREADS=1 .venv/bin/python -m benchmarks.bench_reconstruct_mask``

Held-out wave fields (:func:`~vidfluid_cli.synthetic.scenes.spread_waves`, tilt 35, slant 45,
rendered with method.md's R, no codec) with a round island in the middle of the frame. Before,
the stage set the island's E to the water's mean and the space-time solve took that as data
(zero slope: the shore acted as a flat plate); now the solve gets the water mask and the island
carries no data weight (``SpaceTimeSFS(water=...)``). Both are run on the same window of 16
frames; scores are median per-frame correlations with the truth over the water, and over the
water within 10 px of the shore. Writes the ``st_mask`` block of docs/reconstruct.md.
"""
from __future__ import annotations

import math

import numpy as np

from benchmarks._common import DOCS, machine
from benchmarks.bench_reconstruct import replace_block
from vidfluid_cli.synthetic.render import ShadingParams, lambertian
from vidfluid_cli.synthetic.scenes import spread_waves
from vidfluid_cli.synthetic.waves import G, LinearWaves
from vidfluid_cli.vision.sfs_fourier import SpaceTimeSFS

FRAMES = 16
#: (rows, cols, island radius px)
SIZES = [(96, 128, 15), (288, 352, 40)]
SEEDS = (1, 2, 3)


def _median_corr(z, eta, sel) -> float:
    return float(np.median([np.corrcoef(a[sel], b[sel])[0, 1] for a, b in zip(z, eta)]))


def main() -> None:
    ps, qs = ShadingParams(tilt_deg=35.0, slant_deg=45.0).ps_qs
    rows_md = []
    for H, W, R in SIZES:
        y, x = np.mgrid[0:H, 0:W].astype(np.float64)
        r = np.hypot(x - 0.5 * W, y - 0.45 * H)
        land = r < R
        water, ring = ~land, ~land & (r < R + 10)
        for seed in SEEDS:
            m = LinearWaves(waves=spread_waves(H, W, seed=seed), depth_px=10.0, g_px=G / 0.01)
            E, eta = [], []
            for k in range(FRAMES):
                p, q = m.slopes(k / 25.0, x, y)
                e = lambertian(p, q, ps, qs)
                e[land] = e[water].mean()  # what the stage does to what is not water
                E.append(e)
                eta.append(m.height(k / 25.0, x, y))
            E = np.stack(E)
            out = []
            for wm in (None, water):
                st = SpaceTimeSFS((H, W), ps, qs, wave_speed=math.sqrt(981.0 * 10.0) / 25.0,
                                  water=wm)
                z, _ = st.solve_window(E)
                out += [_median_corr(z, eta, water), _median_corr(z, eta, ring)]
            rows_md.append((f"{W}x{H}", R, seed, *out))
            print(rows_md[-1], flush=True)
    md = (f"Command: `NUMBA_NUM_THREADS=1 .venv/bin/python -m benchmarks.bench_reconstruct_mask`. "
          f"Machine: {machine()}. One window of {FRAMES} frames, the solver at the stage's "
          "defaults (window 16, 15 CG iterations, pad 24), tilt 35, slant 45.\n\n"
          "| frame | island radius px | seed | flat data: water | flat data: shore (10 px) | "
          "no weight: water | no weight: shore (10 px) |\n"
          "| --- | ---: | ---: | ---: | ---: | ---: | ---: |\n"
          + "".join(f"| {a} | {b} | {c} | {d:.3f} | {e:.3f} | {f:.3f} | {g:.3f} |\n"
                    for a, b, c, d, e, f, g in rows_md))
    replace_block(DOCS / "reconstruct.md", "st_mask", md)


if __name__ == "__main__":
    main()
