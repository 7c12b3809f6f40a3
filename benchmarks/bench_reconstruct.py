"""Speed and accuracy of ``vidfluid reconstruct`` (issue 3).

Run: ``.venv/bin/python -m benchmarks.bench_reconstruct [--quick] [--no-memory]``

Writes the ``reconstruct`` section of docs/performance.md, the accuracy tables of
docs/reconstruct.md (between ``<!-- BEGIN accuracy -->`` markers) and the chart
docs/reconstruct_tradeoff.png. Every clip is made by ``make_clip`` (rendered with method.md's R,
encoded, decoded again) and scored against its truth: median over frames of the Pearson
correlation of ``height`` with the true eta, and of the RMSE divided by eta's standard deviation.
"""
from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import h5py
import numpy as np

from benchmarks._common import DOCS, machine, median_time, write_section
from vidfluid_cli.config import load_config
from vidfluid_cli.stages.reconstruct import Light, reconstruct_frame, run
from vidfluid_cli.synthetic import make_clip, read_truth
from vidfluid_cli.synthetic.render import ShadingParams, render_frame
from vidfluid_cli.synthetic.scenes import _truth_waves, default_waves
from vidfluid_cli.vision.cleanup import box_smooth, fill_holes
from vidfluid_cli.vision.methods import SFS_METHODS
from vidfluid_cli.vision.outliers import (highlight_mask, local_outliers, statistical_outliers,
                                          statistical_outliers_kdtree)
from vidfluid_cli.vision.reflectance import light_gradient
from vidfluid_cli.vision.remap import colour_remap
from vidfluid_cli.vision.sfs_fourier import FourierSFS
from vidfluid_cli.vision.sfs_tsai_shah import tsai_shah, tsai_shah_numpy

H, W = 288, 352


def scores(recon: Path, truth: dict) -> tuple[float, float]:
    with h5py.File(recon, "r") as f:
        h = f["height"][()]
    eta = truth["height"] - truth["height"].mean(axis=(1, 2), keepdims=True)
    c = [np.corrcoef(h[k].ravel(), eta[k].ravel())[0, 1] for k in range(len(h))]
    e = [np.sqrt(np.mean((h[k] - eta[k]) ** 2)) / eta[k].std() for k in range(len(h))]
    return float(np.median(c)), float(np.median(e))


# --------------------------------------------------------------------------- speed
def speed(repeats: int) -> tuple[str, dict]:
    eta, p, q, *_ = next(_truth_waves(H, W, [0.0], 10.0, 981.0, default_waves(H, W)))
    intensity, bgr = render_frame(eta, p, q, ShadingParams(glint_fraction=0.01),
                                  np.random.default_rng(0))
    grey = intensity.astype(np.float32)
    ps, qs = light_gradient(30, 45)
    E = (grey - 0.1) / 0.7
    cfg = load_config(None, {"scene.albedo": 0.7})
    sfs = FourierSFS((H, W), ps, qs)
    sfs_ref = FourierSFS((H, W), ps, qs, refine=2)
    z = sfs(E)
    mask = local_outliers(z)
    filled = fill_holes(z, mask)
    light = Light(30.0, 45.0, 0.7, False)
    rows = []

    def t(name, fn, reps=repeats):
        ms = median_time(fn, repeats=reps, warmup=1) * 1e3
        rows.append((name, ms))
        return ms

    t("normalise + highlight mask and fill", lambda: fill_holes(E, highlight_mask(E)))
    t_f = t("SFS fourier (lambda 0.1, pad 8)", lambda: sfs(E))
    t("SFS fourier + 2 non-linear refinements", lambda: sfs_ref(E))
    t_ts = t("SFS tsai-shah, 5 iterations (numba)", lambda: tsai_shah(E, ps, qs, iterations=5))
    t_ts1 = t("tsai-shah, per iteration (numba, 50 iterations / 50)",
              lambda: tsai_shah(E, ps, qs, iterations=50)) / 50
    rows[-1] = (rows[-1][0], t_ts1)
    t_np1 = median_time(lambda: tsai_shah_numpy(E, ps, qs, iterations=10),
                        repeats=max(3, repeats // 2)) * 1e3 / 10
    rows.append(("tsai-shah, per iteration (vectorised numpy)", t_np1))
    t("outlier removal, local: median of 5x5 neighbours 2 px apart, local scale (the default)",
      lambda: local_outliers(z))
    t_o = t("outlier removal, grid k-NN (k 30; outlier_method knn)",
            lambda: statistical_outliers(z))
    t_kd = median_time(lambda: statistical_outliers_kdtree(z), repeats=3, warmup=0) * 1e3
    rows.append(("outlier removal, scipy cKDTree (k 30), same points", t_kd))
    t("hole filling (3x3, until none left)", lambda: fill_holes(z, mask))
    t("box smoothing 3x3", lambda: box_smooth(filled))
    t("colour remap", lambda: colour_remap(filled, bgr, grey))
    solver = SFS_METHODS["fourier"]((H, W), ps, qs, cfg.reconstruct)
    t_tot = t("whole frame, fourier (reconstruct_frame, 1 thread)",
              lambda: reconstruct_frame(grey, bgr, solver, light, cfg))
    solver_ts = SFS_METHODS["tsai-shah"]((H, W), ps, qs, cfg.reconstruct)
    t("whole frame, tsai-shah 5 it. (reconstruct_frame, 1 thread)",
      lambda: reconstruct_frame(grey, bgr, solver_ts, light, cfg))
    same = (statistical_outliers(z) == statistical_outliers_kdtree(z)).mean()
    facts = dict(t_fourier=t_f, t_ts=t_ts, t_total=t_tot, kd_ratio=t_kd / t_o,
                 np_ratio=t_np1 / t_ts1, outlier_agreement=same)
    table = "| step (352x288 frame) | ms |\n| --- | ---: |\n" + "\n".join(
        f"| {n} | {ms:.2f} |" for n, ms in rows)
    return table, facts


def end_to_end(tmp: Path, frames: int) -> tuple[str, dict]:
    clip = make_clip(tmp / "e2e", "waves", rows=H, cols=W, frames=frames)
    lines = ["| workers | method | ms per frame (probe + decode + reconstruct + gzip HDF5 "
             "write), median of 3 runs |", "| ---: | --- | ---: |"]
    out = {}
    for method in ("fourier", "tsai-shah"):
        for workers in (1, 2):
            cfg = load_config(clip / "config.yaml", {"scene.albedo": 0.7,
                                                     "reconstruct.workers": workers,
                                                     "reconstruct.method": method})
            ts = []
            for _ in range(3):
                (tmp / "e2e.h5").unlink(missing_ok=True)
                t0 = time.perf_counter()
                run(clip / "clip.mkv", tmp / "e2e.h5", cfg, overwrite=True, progress=False)
                ts.append((time.perf_counter() - t0) / frames * 1e3)
            ms = statistics.median(ts)
            out[(method, workers)] = ms
            lines.append(f"| {workers} | {method} | {ms:.1f} |")
    return "\n".join(lines), out


MEMORY_SCRIPT = r"""
import resource, sys, time
from pathlib import Path
from vidfluid_cli.config import load_config
from vidfluid_cli.stages.reconstruct import run
clip = Path(sys.argv[1])
cfg = load_config(clip / "config.yaml", {"scene.albedo": 0.7})
t0 = time.perf_counter()
res = run(clip / "clip.mkv", Path(sys.argv[2]), cfg, overwrite=True, progress=False)
dt = time.perf_counter() - t0
print(res.extra["frames"], dt, resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)
"""


def memory(tmp: Path, frames: int) -> str:
    t0 = time.perf_counter()
    clip = make_clip(tmp / "long", "waves", rows=H, cols=W, frames=frames)
    t_make = time.perf_counter() - t0
    (tmp / "long.h5").unlink(missing_ok=True)
    res = subprocess.run([sys.executable, "-c", MEMORY_SCRIPT, str(clip), str(tmp / "long.h5")],
                         capture_output=True, text=True, check=True)
    n, dt, rss_kb = res.stdout.split()
    (tmp / "long.h5").unlink()
    return (f"{n} frames of 352x288 (clip made in {t_make:.0f} s): reconstructed in "
            f"{float(dt):.0f} s ({float(dt) / int(n) * 1e3:.1f} ms per frame end to end), peak "
            f"resident memory **{int(rss_kb) / 1024:.0f} MiB** (ru_maxrss of the process, "
            f"Python, numba and the libraries included).")


# --------------------------------------------------------------------------- accuracy
LIGHTS = [(30, 45), (0, 30), (120, 60), (60, 20), (45, 10)]


def accuracy(tmp: Path, frames: int, quick: bool) -> tuple[str, list]:
    rows = []
    lines = ["| method | tilt | slant | noise | glints | light | correlation | RMSE / std |",
             "| --- | ---: | ---: | ---: | ---: | --- | ---: | ---: |"]
    cases = [(tl, sl, 0.0, 0.0) for tl, sl in LIGHTS]
    cases += [(30, 45, 0.02, 0.0), (30, 45, 0.0, 0.02), (30, 45, 0.02, 0.02),
              (0, 30, 0.02, 0.02)]
    if quick:
        cases = cases[:3] + cases[5:7]
    for n, (tilt, slant, noise, glints) in enumerate(cases):
        clip = make_clip(tmp / f"acc{n}", "waves", rows=H, cols=W, frames=frames,
                         tilt_deg=tilt, slant_deg=slant, noise=noise, glint_fraction=glints)
        truth = read_truth(clip)
        variants = [("fourier", "given", {}), ("tsai-shah", "given", {})]
        if (noise, glints) == (0.0, 0.0) and tilt in (30, 120):
            variants.append(("fourier", "estimated", {"scene.light_tilt_deg": None}))
        if glints > 0:
            variants.append(("fourier, no clean-up", "given", {"reconstruct.cleanup": False}))
            variants.append(("fourier, paper clean-up only (no highlight mask)", "given",
                             {"reconstruct.highlight_sigma": 0.0}))
        for label, light, extra in variants:
            over = {"scene.albedo": 0.7, "reconstruct.method": label.split(",")[0]}
            over.update(extra)
            cfg = load_config(clip / "config.yaml", over)
            if light == "estimated":
                cfg.scene.light_tilt_deg = None
                cfg.scene.light_slant_deg = None
            run(clip / "clip.mkv", tmp / "acc.h5", cfg, overwrite=True, progress=False)
            with h5py.File(tmp / "acc.h5") as f:
                est = (f"estimated: tilt {f.attrs['light_tilt_deg']:.0f}, slant "
                       f"{f.attrs['light_slant_deg']:.0f}" if light == "estimated" else "given")
            c, e = scores(tmp / "acc.h5", truth)
            rows.append(dict(method=label, tilt=tilt, slant=slant, noise=noise, glints=glints,
                             light=light, corr=c, err=e))
            lines.append(f"| {label} | {tilt} | {slant} | {noise} | {glints} | {est} | "
                         f"{c:.3f} | {e:.3f} |")
    return "\n".join(lines), rows


def tradeoff(tmp: Path, frames: int, repeats: int) -> tuple[str, list]:
    """Error against compute time per frame for each method and main setting (1 thread)."""
    clip = make_clip(tmp / "trade", "waves", rows=H, cols=W, frames=frames, noise=0.01,
                     glint_fraction=0.005)
    truth = read_truth(clip)
    grid = [("fourier", f"lambda {lam}, pad {pad}, refine {ref}",
             {"reconstruct.fourier_lambda": lam, "reconstruct.fourier_pad": pad,
              "reconstruct.fourier_refine": ref})
            for lam, pad, ref in [(0.01, 8, 0), (0.1, 8, 0), (1.0, 8, 0), (0.1, 0, 0),
                                  (0.1, 32, 0), (0.1, 8, 2)]]
    grid.append(("fourier", "lambda 0.1, pad 8, no clean-up", {"reconstruct.cleanup": False}))
    grid += [("tsai-shah", f"{it} iterations", {"reconstruct.iterations": it})
             for it in (1, 5, 25, 100)]
    out = []
    for method, label, extra in grid:
        over = {"scene.albedo": 0.7, "reconstruct.method": method, "reconstruct.workers": 1}
        over.update(extra)
        cfg = load_config(clip / "config.yaml", over)
        ms = []
        for _ in range(max(1, repeats // 2)):
            (tmp / "t.h5").unlink(missing_ok=True)
            res = run(clip / "clip.mkv", tmp / "t.h5", cfg, overwrite=True, progress=False)
            timings = res.extra["timings"]
            ms.append(sum(v for key, v in timings.items() if key != "compress") * 1e3)
        c, e = scores(tmp / "t.h5", truth)
        out.append(dict(method=method, label=label, ms=statistics.median(ms), corr=c, err=e))
    lines = ["| method | setting | compute ms per frame (1 thread) | correlation | RMSE / std |",
             "| --- | --- | ---: | ---: | ---: |"]
    lines += [f"| {r['method']} | {r['label']} | {r['ms']:.1f} | {r['corr']:.3f} | "
              f"{r['err']:.3f} |" for r in out]
    return "\n".join(lines), out


def chart(points: list, path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(7, 4.5))
    for method, marker in (("fourier", "o"), ("tsai-shah", "s")):
        pts = [p for p in points if p["method"] == method]
        ax.scatter([p["ms"] for p in pts], [p["err"] for p in pts], marker=marker, label=method)
        for n, p in enumerate(sorted(pts, key=lambda p: p["ms"])):
            # stagger the labels: points of one method often sit at the same height
            ax.annotate(p["label"], (p["ms"], p["err"]), fontsize=7,
                        xytext=(4, 2 - 11 * (n % 3) if method == "tsai-shah" else 2),
                        textcoords="offset points")
    ax.set_xscale("log")
    ax.set_xlabel("compute ms per 352x288 frame (1 thread)")
    ax.set_ylabel("height RMSE / std(true height)  (lower is better)")
    ax.set_title("reconstruct: speed-accuracy trade-off (waves, tilt 30, slant 45, noise 0.01)")
    ax.axhline(1.0, color="grey", lw=0.5, ls="--")
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def replace_block(path: Path, name: str, text: str) -> None:
    import re
    s = path.read_text()
    b, e = f"<!-- BEGIN {name} -->", f"<!-- END {name} -->"
    if b not in s:
        s += f"\n{b}\n{e}\n"
    s = re.sub(re.escape(b) + ".*?" + re.escape(e), lambda _: f"{b}\n{text.strip()}\n{e}", s,
               flags=re.S)
    path.write_text(s)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="fewer cases and repeats")
    ap.add_argument("--no-memory", action="store_true", help="skip the 2,000-frame memory run")
    ap.add_argument("--chart-only", action="store_true",
                    help="redraw the chart from the trade-off table in docs/reconstruct.md")
    args = ap.parse_args()
    if args.chart_only:
        import re
        text = (DOCS / "reconstruct.md").read_text()
        block = re.search(r"<!-- BEGIN tradeoff -->(.*?)<!-- END tradeoff -->", text, re.S)
        points = []
        for line in block.group(1).strip().splitlines()[2:]:
            method, label, ms, corr, err = [c.strip() for c in line.strip("|").split("|")]
            points.append(dict(method=method, label=label, ms=float(ms), corr=float(corr),
                               err=float(err)))
        chart(points, DOCS / "reconstruct_tradeoff.png")
        return
    repeats = 3 if args.quick else 7
    frames = 3 if args.quick else 5
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        speed_table, facts = speed(repeats)
        print(speed_table, flush=True)
        e2e_table, e2e = end_to_end(tmp, 10 if args.quick else 40)
        print(e2e_table, flush=True)
        acc_table, _ = accuracy(tmp, frames, args.quick)
        print(acc_table, flush=True)
        trade_table, points = tradeoff(tmp, frames, repeats)
        print(trade_table, flush=True)
        mem = "not run (--no-memory)" if args.no_memory else memory(tmp, 2000)
        print(mem, flush=True)
    chart(points, DOCS / "reconstruct_tradeoff.png")
    cmd = "`.venv/bin/python -m benchmarks.bench_reconstruct" + (" --quick" if args.quick else "") \
        + (" --no-memory" if args.no_memory else "") + "`"
    md = f"""### reconstruct (issue 3)

Command: {cmd}. Machine: {machine()}; load average at the start
{os.getloadavg()[0]:.1f} (a shared machine: read the ratios, not the absolute times).
Medians of {repeats} repeats after a warm-up; one 352x288 frame of the default waves.

{speed_table}

- Grid k-NN outlier removal vs scipy cKDTree on the same 101,376 points: **{facts['kd_ratio']:.0f}x
  faster**, same outliers on {facts['outlier_agreement']:.4%} of the pixels.
- Tsai-Shah per iteration, numba vs vectorised numpy: **{facts['np_ratio']:.1f}x faster**.
- Whole reconstruct per frame, fourier, one thread: **{facts['t_total']:.1f} ms** (target 25 ms on
  2 cores; the paper reports 23.9 ms on a GPU).

End to end through the stage (FFV1 decode, frames on a thread pool, gzip HDF5 write):

{e2e_table}

Memory (streaming): {mem}
"""
    write_section("reconstruct", md)
    replace_block(DOCS / "reconstruct.md", "accuracy", f"Command: {cmd}; machine as in "
                  f"docs/performance.md.\n\n{acc_table}")
    replace_block(DOCS / "reconstruct.md", "tradeoff", trade_table)


if __name__ == "__main__":
    main()
