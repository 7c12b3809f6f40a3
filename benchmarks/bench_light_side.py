"""How often the crest cue (``reconstruct.light_side: crests``) finds the light's side (issue 15,
item 1).

Run: ``NUMBA_NUM_THREADS=1 .venv/bin/python -m benchmarks.bench_light_side``

Per tilt outside (-90, 90] and per seed: 10 frames (0.4 s at 25 fps) of a held-out wave field
(:func:`~vidfluid_cli.synthetic.scenes.spread_waves`, 352x288, RMS slope 0.06, depth 10 px),
rendered with method.md's R at slant 35 (no noise, no codec), linear and with the waves' Stokes
harmonics (``LinearWaves(stokes=True)``); the tilt from
:func:`~vidfluid_cli.vision.light.estimate_light`, the side from
:func:`~vidfluid_cli.vision.light.resolve_tilt_sign` (what the stage runs on its
``light_frames``). Counts the seeds whose side comes out right (within 30 deg of the truth).
Writes the ``light_side`` block of docs/reconstruct.md.
"""
from __future__ import annotations

import numpy as np

from benchmarks._common import DOCS, machine
from benchmarks.bench_reconstruct import replace_block
from vidfluid_cli.synthetic.render import ShadingParams, render_frame
from vidfluid_cli.synthetic.scenes import spread_waves
from vidfluid_cli.synthetic.waves import G, LinearWaves
from vidfluid_cli.vision.light import estimate_light, resolve_tilt_sign

H, W = 288, 352
SEEDS = range(1, 11)
TILTS = (120.0, 250.0, 300.0)


def main() -> None:
    rows = []
    for tilt in TILTS:
        for stokes in (False, True):
            right, skews = 0, []
            for seed in SEEDS:
                m = LinearWaves(waves=spread_waves(H, W, seed=seed), depth_px=10.0,
                                g_px=G / 0.01, stokes=stokes)
                x, y = m.grid(H, W)
                sh = ShadingParams(tilt_deg=tilt, slant_deg=35.0)
                frames = [render_frame(m.height(t, x, y), *m.slopes(t, x, y), sh,
                                       np.random.default_rng(0))[0]
                          for t in np.arange(10) / 25.0]
                est = estimate_light(frames, ambient=0.1, albedo=0.7)
                side, skew = resolve_tilt_sign(frames, est.tilt_deg, est.slant_deg)
                right += abs((side - tilt + 180.0) % 360.0 - 180.0) < 30.0
                skews.append(skew)
            rows.append((tilt, "Stokes" if stokes else "linear", right, len(SEEDS),
                         float(np.median(skews))))
            print(rows[-1], flush=True)
    md = (f"Command: `NUMBA_NUM_THREADS=1 .venv/bin/python -m benchmarks.bench_light_side`. "
          f"Machine: {machine()}.\n\n"
          "| tilt | waves | side right (seeds) | median skewness of the chosen side |\n"
          "| ---: | --- | ---: | ---: |\n"
          + "".join(f"| {t:.0f} | {w} | {r} of {n} | {s:.2f} |\n" for t, w, r, n, s in rows))
    replace_block(DOCS / "reconstruct.md", "light_side", md)


if __name__ == "__main__":
    main()
