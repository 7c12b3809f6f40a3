"""Mesh and render speed: ms per frame for field, marching cubes and render; vidfluid's marching
cubes against scikit-image's own on the same grid; the whole ``mesh`` stage on a demo-sized run.

Run: ``.venv/bin/python -m benchmarks.bench_mesh`` (writes the ``mesh`` section of
docs/performance.md, docs/mesh_timing.png and docs/mesh_render.png).
"""
from __future__ import annotations

import argparse
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numba
import numpy as np
from skimage.measure import marching_cubes as skimage_marching_cubes

from vidfluid_cli.config import load_config
from vidfluid_cli.surface.field import zhu_bridson_field
from vidfluid_cli.surface.marching import marching_cubes
from vidfluid_cli.surface.render import SOLID, WATER, SceneMesh, Shading, paper_camera, render
from vidfluid_cli.surface.solids import box_mesh, posed_vertices

from ._common import DOCS, ROOT, machine, median_time, write_section


def wave_particles(rows: int, cols: int, s: float, depth: float, radius: float, phase=0.0):
    """Particles like volumize's (method.md §4): a lattice of spacing 2R from the bed, and each
    column's top particle on the wavy surface Z = d + eta (world m)."""
    xs = np.arange(0, (cols - 1) * s + 1e-9, 2 * radius)
    ys = np.arange(0, (rows - 1) * s + 1e-9, 2 * radius)
    X, Y = np.meshgrid(xs, ys, indexing="ij")
    eta = 0.25 * depth * (np.sin(2 * np.pi * X / (0.4 * cols * s) + phase) *
                          np.cos(2 * np.pi * Y / (0.5 * rows * s)))
    top = depth + eta
    layers = int(np.ceil(top.max() / (2 * radius))) + 1
    Z = np.arange(layers) * 2 * radius
    # lattice layers up to R below the surface, then one particle on the surface itself
    keep = Z[None, None, :] < top[..., None] - radius
    pts = np.stack(np.broadcast_arrays(X[..., None], Y[..., None], Z[None, None, :]), -1)[keep]
    surface = np.stack([X.ravel(), Y.ravel(), top.ravel()], -1)
    return np.concatenate([pts, surface])


def time_scene(name, rows, cols, s, depth, radius, cell_radii, kernel_radii, repeats):
    pos = wave_particles(rows, cols, s, depth, radius)
    cell, kernel = cell_radii * radius, kernel_radii * radius
    phi, grid = zhu_bridson_field(pos, radius, cell=cell, kernel_radius=kernel)  # warm-up/compile
    t_field = median_time(lambda: zhu_bridson_field(pos, radius, cell=cell, kernel_radius=kernel),
                          repeats=repeats, warmup=0)
    verts, faces, normals = marching_cubes(phi, grid)  # also compiles the numba mesher
    # interleave vidfluid's (all threads, and one thread) and scikit-image's marching cubes on
    # the very same grid, rotating which goes first every repeat
    phi32 = np.ascontiguousarray(phi, dtype=np.float32)
    threads = numba.get_num_threads()

    def ours():
        marching_cubes(phi32, grid)

    def ours_serial():
        numba.set_num_threads(1)
        try:
            marching_cubes(phi32, grid)
        finally:
            numba.set_num_threads(threads)

    def theirs():
        skimage_marching_cubes(phi32, 0.0, spacing=(grid.cell,) * 3)

    runs: dict = {ours: [], ours_serial: [], theirs: []}
    order = [ours, ours_serial, theirs]
    for rep in range(repeats):
        for fn in order[rep % 3:] + order[:rep % 3]:
            t0 = time.perf_counter()
            fn()
            runs[fn].append(time.perf_counter() - t0)
    t_ours, t_serial, t_sk = (np.array(runs[f]) for f in order)
    box = box_mesh([0.15 * cols * s, 0.15 * cols * s, 0.6 * depth])
    bv, bn = posed_vertices(box, np.array([0.5 * cols * s, 0.45 * rows * s, depth]),
                            np.array([0.96, 0.1, 0.05, 0.25]))
    scene = [SceneMesh(verts, faces, normals, WATER),
             SceneMesh(bv, np.asarray(box.faces), bn, SOLID, flat=True)]
    cam = paper_camera(rows, cols, s, depth, width=640, height=360)
    img = render(scene, cam, Shading())
    t_render = median_time(lambda: render(scene, cam, Shading()), repeats=repeats, warmup=0)
    return dict(name=name, cell_radii=cell_radii, particles=len(pos), radius_px=radius / s, grid=grid.shape,
                cells=int(np.prod(grid.shape)), triangles=len(faces), field=t_field,
                mc=float(np.median(t_ours)), mc_skimage=float(np.median(t_sk)),
                mc_ratio=float(np.median(t_ours / t_sk)), mc_serial=float(np.median(t_serial)),
                mc_serial_ratio=float(np.median(t_serial / t_sk)), render=t_render,
                image=img)


def time_stage(frames: int, repeats: int) -> tuple[float, int]:
    """Wall time of the whole mesh stage (PLYs, PNGs, MP4) on a demo-sized SIM.h5."""
    sys.path.insert(0, str(ROOT / "tests"))
    from _simfiles import write_sim  # the tests' hand-made SIM.h5 writer

    from vidfluid_cli.stages import mesh as mesh_stage
    rows, cols, s, depth, radius = 72, 96, 0.01, 0.1, 0.007
    tmp = Path(tempfile.mkdtemp(prefix="bench_mesh_"))
    try:
        frames_pos = [wave_particles(rows, cols, s, depth, radius, phase=0.3 * k)
                      for k in range(frames)]
        n = len(frames_pos[0])
        q = np.tile([1.0, 0, 0, 0], (frames, 1))
        solids = {"crate": dict(position=np.tile([0.48, 0.36, 0.1], (frames, 1)),
                                orientation=q, attrs=dict(shape="box", size=[0.2, 0.2, 0.1]))}
        sim = write_sim(tmp / "SIM.h5", frames_pos, radius=radius, solids=solids, rows=rows,
                        cols=cols, s=s)
        cfg = load_config(None)
        times = []
        for r in range(repeats + 1):
            out = tmp / f"out{r}"
            t0 = time.perf_counter()
            mesh_stage.run(sim, out, cfg)
            times.append(time.perf_counter() - t0)
            shutil.rmtree(out)
        return float(np.median(times[1:])), n  # the first run compiles/loads the kernels
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--frames", type=int, default=16)
    args = ap.parse_args(argv)
    cfg = load_config(None).mesh
    load_before = os.getloadavg()[0]
    scenes = [
        # the paper's 352x288 scene, R = 1.5 px, deep enough for ~200k particles
        ("paper 352x288, R 1.5 px", 288, 352, 0.01, 0.51, 0.015, cfg.cell_radii),
        ("paper 352x288, R 1.5 px (1 px cells)", 288, 352, 0.01, 0.51, 0.015, 2 / 3),
        ("demo 96x72, R 0.7 px", 72, 96, 0.01, 0.1, 0.007, cfg.cell_radii),
    ]
    rows = [time_scene(n, r, c, s, d, R, cr, cfg.kernel_radii, args.repeats)
            for n, r, c, s, d, R, cr in scenes]
    stage_s, stage_n = time_stage(args.frames, max(1, args.repeats // 2))

    lines = [f"Command: `.venv/bin/python -m benchmarks.bench_mesh --repeats {args.repeats} "
             f"--frames {args.frames}`  ",
             f"Machine: {machine()}; load average during the run {load_before:.1f} -> "
             f"{os.getloadavg()[0]:.1f} (other jobs share the 2 cores: absolute times are "
             f"inflated accordingly, the side-by-side ratio is the figure to read)", "",
             "Per frame, medians over the repeats. Field: Zhu-Bridson splat (numba, parallel). "
             "Marching cubes: vidfluid's parallel numba mesher (`mesh.mesher: numba`, the "
             "default) with numba's threads and with one thread, and scikit-image's own "
             "`marching_cubes` (Lewiner, single-threaded) on the very same field, interleaved "
             "(rotating which runs first); ratio = median of the per-repeat ratios vidfluid / "
             "scikit-image (below 1: vidfluid faster). On a loaded machine the parallel "
             "kernels wait for descheduled threads, so the one-thread column is the fair "
             "algorithm-to-algorithm comparison. Render: "
             f"640x360, fluid + one box solid. Kernel h = {cfg.kernel_radii:g} R.", "",
             "| scene | particles | grid (cells) | triangles | field ms | vidfluid MC ms | "
             "ratio | vidfluid MC, 1 thread, ms | ratio | scikit-image MC ms | render ms |",
             "| --- | ---: | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"]
    for r in rows:
        g = "x".join(map(str, r["grid"]))
        lines.append(f"| {r['name']}, cell {r['cell_radii']:.2g} R | {r['particles']:,} | {g} ({r['cells'] / 1e6:.1f} M) | "
                     f"{r['triangles']:,} | {1e3 * r['field']:.0f} | {1e3 * r['mc']:.0f} | "
                     f"{r['mc_ratio']:.2f} | {1e3 * r['mc_serial']:.0f} | "
                     f"{r['mc_serial_ratio']:.2f} | {1e3 * r['mc_skimage']:.0f} | "
                     f"{1e3 * r['render']:.0f} |")
    lines += ["", f"Whole `mesh` stage with rendering (PLYs, PNGs, render.mp4; no side-by-side) "
                  f"on a demo-sized SIM.h5: {args.frames} frames of {stage_n:,} particles and "
                  f"one box, median {stage_s:.1f} s ({1e3 * stage_s / args.frames:.0f} ms per "
                  f"frame), after a first run that loads the compiled kernels.", "",
              "![mesh timing](mesh_timing.png)"]
    write_section("mesh", "\n".join(lines))

    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(7, 3.2))
    labels = [r["name"] for r in rows]
    parts = [("field", "field"), ("mc", "vidfluid MC"), ("mc_skimage", "scikit-image MC"),
             ("render", "render")]
    width = 0.2
    for i, (key, lab) in enumerate(parts):
        ax.barh(np.arange(len(rows)) + (i - 1.5) * width, [1e3 * r[key] for r in rows], width,
                label=lab)
    ax.set_yticks(np.arange(len(rows)), labels, fontsize=7)
    ax.set_xlabel("ms per frame (median)")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(DOCS / "mesh_timing.png", dpi=110)
    cv2.imwrite(str(DOCS / "mesh_render.png"), rows[0]["image"])
    print("\n".join(lines))


if __name__ == "__main__":
    main()
