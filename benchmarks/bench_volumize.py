"""Volumize speed and particle counts at the paper's size and the demo's.

Run: ``.venv/bin/python -m benchmarks.bench_volumize`` (writes the ``volumize`` section of
docs/performance.md). Input: exact linear-wave heights and velocities (``synthetic.waves``).
"""
from __future__ import annotations

import os
import sys

from benchmarks._common import machine, median_time, write_section
from vidfluid_cli.stages.volumize import default_radius
from vidfluid_cli.synthetic.scenes import default_waves
from vidfluid_cli.synthetic.waves import G, LinearWaves
from vidfluid_cli.volume.lattice import volume_particles
from vidfluid_cli.volume.smoothing import smooth_velocities


def frame(rows, cols, s, d):
    m = LinearWaves(default_waves(rows, cols), depth_px=d / s, g_px=G / s)
    x, y = m.grid(rows, cols)
    u, v = m.velocity(0.1, x, y)
    return m.height(0.1, x, y), m.height_t(0.1, x, y), u, v


def _env() -> str:
    """The thread setting the numbers were measured with, as a command prefix."""
    n = os.environ.get("NUMBA_NUM_THREADS")
    return f"NUMBA_NUM_THREADS={n} " if n else ""


def main() -> None:
    import numba
    rows_md = []
    for label, rows, cols, s, d, radius in [("paper", 288, 352, 0.01, 0.1, 1.5),
                                            ("paper", 288, 352, 0.01, 0.1, 1.0),
                                            ("paper, 1 m deep", 288, 352, 0.01, 1.0, None),
                                            ("demo", 72, 96, 0.01, 0.1, None)]:
        eta, eta_t, u, v = frame(rows, cols, s, d)
        r = radius if radius is not None else default_radius(
            eta[None], meters_per_pixel=s, bed_depth_m=d, max_particles=250000)
        kw = dict(radius_px=r, meters_per_pixel=s, bed_depth_m=d)
        volume_particles(eta, eta_t, u, v, **kw)  # compile
        out = {}

        def build():
            out["p"] = volume_particles(eta, eta_t, u, v, **kw)
        t_build = median_time(build, repeats=7, warmup=1)
        p = out["p"]

        def smooth():
            smooth_velocities(p["position"], p["velocity"], p["offsets"], p["columns"],
                              radius_m=r * s, support_m=4 * r * s)
        t_smooth = median_time(smooth, repeats=7, warmup=1)
        n = len(p["position"])
        rows_md.append((f"{label}", f"{cols}x{rows}", d, r, n, int(p["surface"].sum()),
                        1000 * t_build, 1000 * t_smooth))
        print(rows_md[-1], file=sys.stderr)
    lines = [f"Command: `{_env()}.venv/bin/python -m benchmarks.bench_volumize`; "
             f"machine: {machine()}, "
             f"numba threads {numba.get_num_threads()}; medians of 7 runs (shared machine: "
             f"noisy). One frame of exact linear waves; smoothing support 4R (the default).", "",
             "| scene | size | bed depth m | R px | particles | surface | build ms | "
             "smoothing ms | total ms/frame |", "|" + " --- |" * 9]
    lines += [f"| {a} | {b} | {d:g} | {r:.3g} | {n} | {ns} | {tb:.1f} | {ts:.1f} | "
              f"{tb + ts:.1f} |"
              for a, b, d, r, n, ns, tb, ts in rows_md]
    write_section("volumize", "\n".join(lines))
    print("\n".join(lines))


if __name__ == "__main__":
    main()
