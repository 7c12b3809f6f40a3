"""The real clips of docs/footage.md, run as a user would, beside same-sized synthetic clips.

Run: ``.venv/bin/python -m benchmarks.bench_footage --river RIVER --pyorc PYORC [--out DIR]``
with local copies of the two public repositories the clips come from (nothing is downloaded):

- RIVER: a checkout of ``oruscam/RIVeR`` (AGPL-3.0): the Pisco frames
  ``examples/data/frames/pisco/*.jpg`` (every 2nd frame of a 25 fps video), the ground points of
  ``examples/02b_oblique_transformation.ipynb`` (copied below) and the bed profile
  ``examples/data/bathymetry/pisco_section.csv`` (deepest point 1.765 m below the water level).
- PYORC: a checkout of ``localdevices/pyorc`` (AGPL-3.0): ``examples/geul/dk_control.mp4`` and
  its camera ``examples/geul/dk_cam_config.json`` (camera matrix, lens distortion, six GCPs, the
  water level ``z_0`` and the processing box ``bbox``).

For each clip it writes a ``vidfluid run`` config (rectification, water mask), runs the pipeline
(first ``--frames`` frames), then makes a synthetic wave clip of the same grid, scale, depth,
frame rate and length and runs it with the same defaults, and prints the summary tables and the
simulate seconds of both. The Geul camera has strong barrel distortion, which vidfluid does not
model: its frames are undistorted (``cv2.undistort``) and halved to 960x540 first, and the four
image points are the processing box's corners projected at the water level with the camera pose
``cv2.solvePnP`` finds from the GCPs.
"""
from __future__ import annotations

import argparse
import json
import math
import re
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import yaml

#: RIVeR's ground points on the Pisco frames (px) and their six distances (m)
PISCO_IMAGE = [[200.24, 921.03], [1795.28, 706.98], [1065.19, 381.29], [409.99, 521.95]]
PISCO_DIST = {"d12": 19.97, "d23": 36.84, "d34": 29.3, "d41": 19.73, "d13": 44.36, "d24": 27.14}
#: the water of the Pisco frames, drawn by hand (px of the 1920x1080 frame)
PISCO_MASK = [[120, 350], [600, 270], [1080, 300], [1220, 480], [1600, 580], [1920, 670],
              [1920, 900], [760, 1080], [0, 1080], [0, 810], [200, 660], [250, 470]]
#: the water of the undistorted, halved Geul frames, drawn by hand (px of 960x540)
GEUL_MASK = [[0, 285], [300, 185], [470, 115], [700, 5], [900, 0], [925, 150], [850, 240],
             [800, 300], [720, 400], [670, 540], [0, 540]]


def pisco_water_points() -> list[list[float]]:
    """P1 = (0, 0), P2 = (d12, 0); P3 from d13, d23 and P4 from d41, d24 (trilateration, both on
    the far side, +Y): the water positions of the ground points, m."""
    d = PISCO_DIST
    d12 = d["d12"]

    def third(a, b):  # distances from P1 and P2
        x = (a * a - b * b + d12 * d12) / (2 * d12)
        return [x, math.sqrt(a * a - x * x)]

    p3, p4 = third(d["d13"], d["d23"]), third(d["d41"], d["d24"])
    check = math.dist(p3, p4)
    print(f"pisco: d34 from the trilateration {check:.2f} m (measured {d['d34']} m)")
    return [[0.0, 0.0], [d12, 0.0], [round(p3[0], 3), round(p3[1], 3)],
            [round(p4[0], 3), round(p4[1], 3)]]


def geul_prepare(pyorc: Path, out: Path) -> dict:
    """Undistorted, halved frames of the Geul clip and the rectification of pyorc's box."""
    cfg = json.loads((pyorc / "examples/geul/dk_cam_config.json").read_text())
    K = np.array(cfg["camera_matrix"], float)
    dist = np.array(cfg["dist_coeffs"], float).ravel()
    src = np.array(cfg["gcps"]["src"], float)
    dst = np.array(cfg["gcps"]["dst"], float)
    box = np.array([[float(v) for v in pair.split()] for pair in
                    re.findall(r"[-\d.]+ [-\d.]+", cfg["bbox"])][:4])
    origin = np.array([box[0, 0], box[0, 1], cfg["gcps"]["z_0"]])
    ok, rvec, tvec = cv2.solvePnP(dst - origin, src, K, dist)
    proj, _ = cv2.projectPoints(dst - origin, rvec, tvec, K, dist)
    print(f"geul: GCP reprojection error at most {np.abs(proj.reshape(-1, 2) - src).max():.1f} px")
    corners = np.column_stack([box - origin[:2], np.zeros(4)])
    img, _ = cv2.projectPoints(corners, rvec, tvec, K, np.zeros(4))
    img = img.reshape(-1, 2) / 2.0
    e1 = (box[3] - box[0]) / np.linalg.norm(box[3] - box[0])
    e2 = np.array([-e1[1], e1[0]])
    rel = box - box[0]
    water = np.column_stack([rel @ e1, rel @ e2])
    frames = out / "geul_frames"
    frames.mkdir(parents=True, exist_ok=True)
    cap = cv2.VideoCapture(str(pyorc / "examples/geul/dk_control.mp4"))
    k = 0
    while True:
        ok, f = cap.read()
        if not ok:
            break
        u = cv2.undistort(f, K, dist)
        cv2.imwrite(str(frames / f"{k:03d}.png"),
                    cv2.resize(u, (960, 540), interpolation=cv2.INTER_AREA))
        k += 1
    return {"path": str(frames), "image_points": np.round(img, 1).tolist(),
            "water_points": np.round(water, 3).tolist()}


def run(config: Path) -> str:
    r = subprocess.run([sys.executable, "-m", "vidfluid_cli.cli", "run", str(config)],
                       capture_output=True, text=True)
    if r.returncode != 0:
        raise SystemExit(f"{config}: vidfluid run failed:\n{r.stderr[-2000:]}")
    return r.stdout


def simulate_seconds(table: str) -> str:
    row = next(line for line in table.splitlines() if line.startswith("simulate"))
    return row.split()[2]


def synthetic_twin(out: Path, name: str, recon: Path, frames: int, fps: float, depth: float):
    import h5py
    with h5py.File(recon, "r") as f:
        rows, cols = int(f.attrs["rows"]), int(f.attrs["cols"])
        s = float(f.attrs["meters_per_pixel"])
    folder = out / f"{name}_synthetic"
    subprocess.run([sys.executable, "-m", "vidfluid_cli.cli", "synth", str(folder), "--kind",
                    "waves", "--rows", str(rows), "--cols", str(cols), "--frames", str(frames),
                    "--fps", str(fps), "--meters-per-pixel", str(s), "--bed-depth", str(depth)],
                   check=True, capture_output=True)
    return run(folder / "config.yaml")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--river", type=Path, required=True, help="checkout of oruscam/RIVeR")
    ap.add_argument("--pyorc", type=Path, required=True, help="checkout of localdevices/pyorc")
    ap.add_argument("--out", type=Path, default=Path("footage_runs"))
    ap.add_argument("--frames", type=int, default=12, help="Pisco frames to run (of 30)")
    a = ap.parse_args()
    a.out.mkdir(parents=True, exist_ok=True)
    clips = {
        "pisco": ({"path": str((a.river / "examples/data/frames/pisco").resolve()),
                   "frames": f"0:{a.frames}",
                   "rectify": {"image_points": PISCO_IMAGE, "water_points": pisco_water_points(),
                               "meters_per_pixel": 0.2},
                   "mask": PISCO_MASK}, 12.5, 1.765, a.frames),
    }
    g = geul_prepare(a.pyorc, a.out)
    clips["geul"] = ({"path": g["path"],
                      "rectify": {"image_points": g["image_points"],
                                  "water_points": g["water_points"], "meters_per_pixel": 0.05},
                      "mask": GEUL_MASK}, 10.0, 0.4, 10)  # the depth is assumed: none is given
    for name, (section, fps, depth, n) in clips.items():
        cfg = a.out / f"{name}.yaml"
        cfg.write_text(yaml.safe_dump({"input": section, "workdir": str(a.out / f"{name}_work"),
                                       "scene": {"fps": fps, "bed_depth_m": depth}}))
        real = run(cfg)
        twin = synthetic_twin(a.out, name, a.out / f"{name}_work" / "RECON.h5", n, fps, depth)
        print(f"## {name}\n{real}\n### same-sized synthetic clip\n{twin}")
        print(f"{name}: simulate {simulate_seconds(real)} s, synthetic twin "
              f"{simulate_seconds(twin)} s\n")


if __name__ == "__main__":
    main()
