"""One frame of the demo rendered by Cycles beside the preview's drawing of the same frame
(docs/demo_cycles_vs_preview.png, README and docs/export.md).

The frame is the one the demo's ``mesh`` stage wrote (``demo/work/mesh``, made by ``make demo``
or by ``benchmarks.bench_export_usd``): its PLY files are rendered by the same Blender job the
stage builds for ``--renderer blender`` (:func:`vidfluid_cli.stages.mesh._blender_job`, run by
:func:`vidfluid_cli.io.blender.render_frames`: camera, colours and sun of the stage's manifest
and the demo's config), in a scratch folder so the demo's own ``frames/`` keep the preview; the
preview's PNG of the same frame goes on the left. Blender's seconds for the frame (its own
clock: import, render, write), the wall time with Blender's start-up and the load average are
printed.

Run: ``.venv/bin/python -m benchmarks.render_cycles_frame [--frame 30] [--samples 64]``
"""
from __future__ import annotations

import argparse
import json
import os
import shutil
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

from vidfluid_cli.config import load_config, to_dict
from vidfluid_cli.io import blender as blender_io
from vidfluid_cli.stages.mesh import _blender_job
from vidfluid_cli.surface.render import Camera, Shading

from ._common import ROOT


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--mesh", type=Path, default=ROOT / "demo" / "work" / "mesh")
    ap.add_argument("--frame", type=int, default=30)
    ap.add_argument("--samples", type=int, default=None, help="default: mesh.samples")
    ap.add_argument("--out", type=Path, default=ROOT / "docs" / "demo_cycles_vs_preview.png")
    args = ap.parse_args(argv)
    cfg = load_config(ROOT / "configs" / "demo.yaml")
    mcfg = cfg.mesh
    if args.samples is not None:
        mcfg = type(mcfg)(**{**to_dict(mcfg), "samples": args.samples})
    manifest = json.loads((args.mesh / "manifest.json").read_text())
    cam = manifest["camera"]
    camera = Camera(position=tuple(cam["position"]), target=tuple(cam["target"]),
                    fov_deg=cam["fov_deg"], width=mcfg.width, height=mcfg.height)
    shading = Shading(water=tuple(mcfg.water_color), solid=tuple(mcfg.solid_color))
    k = args.frame
    job = _blender_job(mcfg, camera, shading, manifest["frames"], manifest["solids"])
    job["frames"] = [f for f in job["frames"] if f["index"] == k]
    exe = blender_io.find_blender(mcfg.blender)
    with tempfile.TemporaryDirectory(prefix="cycles_frame_") as tmp:
        tmp = Path(tmp)
        (tmp / "frames").mkdir()
        for m in job["frames"][0]["meshes"]:
            shutil.copy(args.mesh / m["file"], tmp / m["file"])
        load0 = os.getloadavg()[0]
        t0 = time.perf_counter()
        seconds = blender_io.render_frames(exe, tmp, job)
        wall = time.perf_counter() - t0
        load1 = os.getloadavg()[0]
        cycles = cv2.imread(str(tmp / "frames" / f"{k:05d}.png"), cv2.IMREAD_COLOR)
    preview = cv2.imread(str(args.mesh / "frames" / f"{k:05d}.png"), cv2.IMREAD_COLOR)
    if preview.shape != cycles.shape:
        preview = cv2.resize(preview, (cycles.shape[1], cycles.shape[0]))
    cv2.imwrite(str(args.out), np.hstack([preview, cycles]))
    print(json.dumps(dict(frame=k, width=mcfg.width, height=mcfg.height, samples=mcfg.samples,
                          blender_seconds=round(seconds[k], 2), wall_seconds=round(wall, 2),
                          load=[round(load0, 1), round(load1, 1)], blender=exe,
                          out=str(args.out))))


if __name__ == "__main__":
    main()
