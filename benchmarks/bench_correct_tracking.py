"""Tracking with and without correction, and the correction's cost beside the SPH's.

    .venv/bin/python -m benchmarks.bench_correct_tracking [--frames 15]

Runs :func:`vidfluid_cli.scenarios.tracking.run_tracking` (SPH solver of the sph branch, exact
linear-wave frames as the video) three times: correction on, off, and on with a kinematic ball
lowered into the water; writes the ``correct-tracking`` section of docs/performance.md and
docs/correct_tracking.png (surface error per frame).
"""
from __future__ import annotations

import argparse

import numpy as np

from benchmarks._common import DOCS, machine, write_section
from vidfluid_cli.config import SimulateConfig
from vidfluid_cli.scenarios.tracking import TrackingScene, run_tracking


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--frames", type=int, default=15)
    args = ap.parse_args(argv)
    scene = TrackingScene(rows=30, cols=80)
    d = scene.bed_depth_m
    r_ball = 4 * scene.radius
    lo, hi = scene.domain()
    ball = dict(centre=[lo[0] + 0.06, (lo[1] + hi[1]) / 2, d + r_ball + 0.01], radius=r_ball,
                velocity=[0.0, 0.0, -0.3], stop_z=d)
    runs = {
        "correction": run_tracking(scene, args.frames, correction=True),
        "no correction": run_tracking(scene, args.frames, correction=False),
        "correction, ball": run_tracking(scene, args.frames, correction=True, ball=ball),
    }
    dia = 2 * scene.radius
    t = np.arange(1, args.frames + 1) / scene.fps

    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(6.4, 3.4))
    ax.plot(t, runs["correction"].error_before / dia, "o-", label="with correction")
    ax.plot(t, runs["no correction"].error_before / dia, "s-", label="without correction")
    ax.plot(t, runs["correction, ball"].error_far / dia, "^-",
            label="with correction and a ball (far from it)")
    ax.axhline(1.0, color="k", lw=0.8, ls="--", label="one particle diameter")
    ax.set_xlabel("time, s")
    ax.set_ylabel("RMS surface error / particle diameter")
    ax.set_title("SPH free surface vs the video, before each correction", fontsize=9)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(DOCS / "correct_tracking.png", dpi=120)

    n = int(np.median(runs["correction"].count))
    lines = [
        "### Correction: tracking the video, and its cost beside the SPH",
        "",
        f"Machine: {machine()}. Command: `.venv/bin/python -m benchmarks.bench_correct_tracking "
        f"--frames {args.frames}`. Scene: exact linear waves, {scene.cols}x{scene.rows} px, "
        f"s = {scene.meters_per_pixel} m/px, depth {d} m, R = {scene.radius * 1e3:.0f} mm "
        f"(~{n:,} particles), {scene.fps:g} fps; SPH = `vidfluid_cli.sph` WCSPH with "
        "the simulate stage's default settings; "
        "surface error = highest particle per video lattice column vs the video's "
        "surface, RMS, after each SPH interval and before correcting. Chart: "
        "`docs/correct_tracking.png`.",
        "",
        "| run | error frame 1 (D) | max (D) | last frame (D) | particles, last - video | "
        "SPH s/frame (median) | correction ms/frame (median) |",
        "| --- | --- | --- | --- | --- | --- | --- |",
    ]
    for name, r in runs.items():
        e = r.error_far if "ball" in name else r.error_before
        label = name + (" (far from the ball)" if "ball" in name else "")
        lines.append(f"| {label} | {e[0] / dia:.2f} | {e.max() / dia:.2f} | {e[-1] / dia:.2f} | "
                     f"{int(r.count[-1] - r.video_count[-1])} | {np.median(r.sph_seconds):.2f} | "
                     f"{np.median(r.correct_seconds) * 1e3:.1f} |")
    rb = runs["correction, ball"]
    lines += [
        "",
        f"With the ball: {int(rb.splash_near_solid[-1])} particles flagged splash/protected "
        f"(origin 2) within 3 ball radii after impact; far = beyond ball radius + splash_radius "
        f"({SimulateConfig().correct.splash_radius:g} R) horizontally.",
        "",
        "With correction the surface is reset to the video every frame, so the error left is "
        "what one interval of SPH moves it away again (waves that the SPH propagates slightly "
        "differently from the footage); without correction those differences accumulate.",
    ]
    write_section("correct-tracking", "\n".join(lines))
    print("\n".join(lines))


if __name__ == "__main__":
    main()
