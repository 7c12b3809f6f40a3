"""Height outliers and codecs of ``vidfluid reconstruct`` (issue 15, items 4 and 3).

Run: ``.venv/bin/python -m benchmarks.bench_reconstruct_sfs [--quick] [--part outliers|bitrate]``

``outliers``: on the accuracy clips of :mod:`benchmarks.bench_reconstruct` (352x288, light
given), the stage at its defaults with ``reconstruct.outlier_method`` local (the default), the
same with ``outlier_stride`` 1 (neighbours 1 px apart) and knn (method.md's (x, y, h)
statistical removal, the old default): median per-frame
height correlation and RMSE / std against the truth, the fraction of pixels in
``outlier_mask`` (and on the two-pixel frame border), and the outlier step's and the whole
frame's compute time (one worker). Then spikes and 3x3 pits planted into the SFS heights of
those clips, through the stage's ``clean_height``: fraction found, clean pixels flagged.

``bitrate``: one clip rendered once to lossless PNGs, then encoded by the ffmpeg program with
H.264 (libx264) and MPEG-4 Part 2 at several target bitrates (and FFV1 through OpenCV);
reconstruct's median correlation against the bitrate the file really has. Writes
docs/reconstruct_bitrate.png and the tables between ``<!-- BEGIN outliers -->`` and
``<!-- BEGIN bitrate -->`` markers in docs/reconstruct.md.
"""
from __future__ import annotations

import argparse
import os
import statistics
import tempfile
from pathlib import Path

import cv2
import h5py
import numpy as np

from benchmarks._common import DOCS, machine
from benchmarks.bench_reconstruct import replace_block, scores
from vidfluid_cli.config import load_config
from vidfluid_cli.stages.reconstruct import clean_height, run
from vidfluid_cli.synthetic import make_clip, read_truth
from vidfluid_cli.synthetic.encode import ffmpeg_available, ffmpeg_encode
from vidfluid_cli.vision.outliers import local_scale, median_residual
from vidfluid_cli.io.video import write_video

H, W = 288, 352
CASES = [(30, 45, 0.0, 0.0), (0, 30, 0.0, 0.0), (120, 60, 0.0, 0.0), (60, 20, 0.0, 0.0),
         (30, 45, 0.02, 0.02), (0, 30, 0.02, 0.02)]
KBPS = [25, 50, 100, 200, 400, 800, 1600, 3200]
# the default; the same with neighbours 1 px apart (what the stride buys); method.md's
# (x, y, h) statistical removal
METHODS = [("local", {}),
           ("local, outlier_stride 1", {"reconstruct.outlier_stride": 1}),
           ("knn", {"reconstruct.outlier_method": "knn"})]


def _edge(shape) -> np.ndarray:
    e = np.zeros(shape, bool)
    e[:2], e[-2:], e[:, :2], e[:, -2:] = True, True, True, True
    return e


def _plant(h: np.ndarray, rng) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """300 one-pixel spikes of 0.3-1 std(h), either sign, >= 4 px apart, and eight 3x3 pits
    one std deep (positions drawn, the border included)."""
    s = float(h.std())
    spikes = np.zeros(h.shape, bool)
    holes = np.zeros(h.shape, bool)
    for _ in range(8):
        i, j = rng.integers(1, h.shape[0] - 1), rng.integers(1, h.shape[1] - 1)
        holes[i - 1:i + 2, j - 1:j + 2] = True
    taken = np.zeros(h.shape, bool)
    taken[np.nonzero(holes)] = True
    n = 0
    for idx in rng.permutation(h.size):
        i, j = divmod(int(idx), h.shape[1])
        if taken[max(i - 3, 0):i + 4, max(j - 3, 0):j + 4].any():
            continue
        spikes[i, j] = taken[i, j] = True
        n += 1
        if n == 300:
            break
    out = h.copy()
    out[spikes] += s * rng.uniform(0.3, 1.0, n) * rng.choice([-1.0, 1.0], n)
    out[holes] -= s
    return out, spikes, holes


def outliers(tmp: Path, frames: int, quick: bool) -> str:
    cases = CASES[:2] + CASES[4:5] if quick else CASES
    lines = ["| tilt | slant | noise | glints | outliers | correlation | RMSE / std | "
             "outlier_mask % | on the border % | outlier ms / frame | frame ms |",
             "| ---: | ---: | ---: | ---: | --- | ---: | ---: | ---: | ---: | ---: | ---: |"]
    planted: dict[tuple, list] = {}
    rng = np.random.default_rng(0)
    for n, (tilt, slant, noise, glints) in enumerate(cases):
        clip = make_clip(tmp / f"o{n}", "waves", rows=H, cols=W, frames=frames, tilt_deg=tilt,
                         slant_deg=slant, noise=noise, glint_fraction=glints)
        truth = read_truth(clip)
        for method, extra in METHODS:
            cfg = load_config(clip / "config.yaml", {"scene.albedo": 0.7,
                                                     "reconstruct.workers": 1, **extra})
            out = tmp / f"o{n}{len(extra)}.h5"
            # one warm-up run (compiles the numba kernels), then the timed one
            run(clip / "clip.mkv", out, cfg, overwrite=True, progress=False)
            res = run(clip / "clip.mkv", out, cfg, overwrite=True, progress=False)
            tm = res.extra["timings"]
            c, e = scores(out, truth)
            with h5py.File(out) as f:
                m = f["outlier_mask"][()]
                h_raw = f["height_raw"][()].astype(np.float64)
            edge = _edge(m.shape[1:])
            frame_ms = sum(v for k, v in tm.items() if k != "compress") * 1e3
            lines.append(f"| {tilt} | {slant} | {noise} | {glints} | {method} | {c:.3f} | "
                         f"{e:.3f} | {100 * m.mean():.2f} | {100 * m[:, edge].mean():.2f} | "
                         f"{tm['outliers'] * 1e3:.1f} | {frame_ms:.1f} |")
            for k in range(len(h_raw)):
                dirty, spikes, holes = _plant(h_raw[k], rng)
                mask, _ = clean_height(dirty, cfg.reconstruct)
                clean = ~(spikes | holes)
                # each spike measured against the local residual noise of the frame without it
                # (the local test's sigma): those below the threshold are found only by luck
                rc = cfg.reconstruct
                _, ok, r = median_residual(h_raw[k], window=rc.outlier_window,
                                           stride=rc.outlier_stride)
                sig = local_scale(r, ok)
                big = spikes & (np.abs(dirty - h_raw[k]) > rc.outlier_sigma * sig)
                planted.setdefault((tilt, slant, noise, glints, method), []).append(
                    (mask[spikes].mean(), mask[holes].mean(), mask[clean].mean(),
                     mask[big].mean() if big.any() else np.nan, big.sum() / spikes.sum()))
            print(lines[-1], flush=True)
    lines += ["", "Planted into the SFS heights of every frame above (300 spikes of 0.3-1 std, "
              "eight 3x3 pits of 1 std), stage clean-up at its defaults but the outlier method; "
              "median over frames (worst frame in brackets); sigma = the local test's scale "
              "(two-pass clipped RMS over 15x15 px of the residual against the median of the 5x5 "
              "neighbours 2 px apart) on the frame before planting, t = outlier_sigma:", "",
              "| tilt | slant | noise | glints | outliers | spikes found | spikes > t sigma "
              "found (share of spikes) | pit pixels found | clean pixels flagged |",
              "| ---: | ---: | ---: | ---: | --- | ---: | ---: | ---: | ---: |"]
    for (tilt, slant, noise, glints, method), rows in planted.items():
        a = np.array(rows)
        lines.append(f"| {tilt} | {slant} | {noise} | {glints} | {method} | "
                     f"{np.median(a[:, 0]):.3f} ({a[:, 0].min():.3f}) | "
                     f"{np.nanmedian(a[:, 3]):.3f} ({np.median(a[:, 4]):.1%}) | "
                     f"{np.median(a[:, 1]):.3f} ({a[:, 1].min():.3f}) | "
                     f"{100 * np.median(a[:, 2]):.3f} % ({100 * a[:, 2].max():.3f} %) |")
    return "\n".join(lines)


def bitrate(tmp: Path, frames: int) -> tuple[str, list]:
    fps = 25.0
    clip = make_clip(tmp / "b", "waves", rows=H, cols=W, frames=frames, fps=fps,
                     noise=0.01, container="folder")
    truth = read_truth(clip)
    pngs = clip / "frames"
    videos = [("PNG (lossless)", None, pngs)]
    frames_bgr = [cv2.imread(str(p)) for p in sorted(pngs.glob("*.png"))]
    videos.append(("FFV1 (lossless, OpenCV)", None,
                   write_video(tmp / "b_ffv1.mkv", frames_bgr, fps)))
    for codec in ("h264", "mpeg4"):
        for kbps in KBPS:
            videos.append((codec, kbps, ffmpeg_encode(pngs, tmp / f"b_{codec}_{kbps}.mp4", fps,
                                                      codec, kbps)))
    cfg = load_config(clip / "config.yaml", {"scene.albedo": 0.7})
    rows = []
    for label, kbps, video in videos:
        out = tmp / "b.h5"
        run(video, out, cfg, overwrite=True, progress=False)
        c, e = scores(out, truth)
        size = (sum(p.stat().st_size for p in video.glob("*.png")) if video.is_dir()
                else video.stat().st_size)
        real = size * 8 / (frames / fps) / 1e3
        rows.append(dict(codec=label, target=kbps, kbps=real, corr=c, err=e))
        print(rows[-1], flush=True)
    lines = ["| codec | target kbit/s | file kbit/s | bits per pixel | correlation | "
             "RMSE / std |", "| --- | ---: | ---: | ---: | ---: | ---: |"]
    for r in rows:
        bpp = r["kbps"] * 1e3 / (fps * H * W)
        lines.append(f"| {r['codec']} | {r['target'] or '-'} | {r['kbps']:.0f} | {bpp:.3f} | "
                     f"{r['corr']:.3f} | {r['err']:.3f} |")
    return "\n".join(lines), rows


def chart(rows: list, path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(7, 4.5))
    for codec, marker in (("h264", "o"), ("mpeg4", "s")):
        pts = [r for r in rows if r["codec"] == codec]
        ax.plot([r["kbps"] for r in pts], [r["corr"] for r in pts], marker=marker,
                label=f"{codec} (target {pts[0]['target']}-{pts[-1]['target']} kbit/s)")
    for r, ls in zip([r for r in rows if r["target"] is None], ("--", ":")):
        ax.axhline(r["corr"], color="grey", ls=ls, lw=1,
                   label=f"{r['codec']}, {r['kbps']:.0f} kbit/s")
    ax.set_xscale("log")
    ax.set_xlabel("bitrate of the file, kbit/s (352x288, 25 fps)")
    ax.set_ylabel("median per-frame height correlation")
    ax.set_title("reconstruct accuracy against bitrate (waves, tilt 30, slant 45, noise 0.01)")
    ax.legend(fontsize=8, loc="lower right")
    fig.tight_layout()
    tmp = path.with_name(f".{path.stem}.tmp.png")
    fig.savefig(tmp, dpi=120)
    plt.close(fig)
    os.replace(tmp, path)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="fewer clips and frames")
    ap.add_argument("--part", choices=("outliers", "bitrate", "all"), default="all")
    args = ap.parse_args()
    cmd = "`.venv/bin/python -m benchmarks.bench_reconstruct_sfs" + \
        (" --quick" if args.quick else "") + \
        (f" --part {args.part}" if args.part != "all" else "") + "`"
    load = os.getloadavg()[0]
    head = (f"Command: {cmd}. Machine: {machine()}; load average {load:.1f} at the start "
            f"(shared: compare times with each other).")
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        if args.part in ("outliers", "all"):
            table = outliers(tmp, 3 if args.quick else 5, args.quick)
            replace_block(DOCS / "reconstruct.md", "outliers", f"{head}\n\n{table}")
        if args.part in ("bitrate", "all"):
            if not ffmpeg_available():
                raise SystemExit("bench_reconstruct_sfs: the bitrate part needs the ffmpeg "
                                 "program (apt-get install ffmpeg)")
            table, rows = bitrate(tmp, 25 if args.quick else 50)
            chart(rows, DOCS / "reconstruct_bitrate.png")
            replace_block(DOCS / "reconstruct.md", "bitrate", f"{head}\n\n{table}")


if __name__ == "__main__":
    main()
