"""No crater, no lost water: a body floating in calm footage, through ``simulate`` at its defaults.

``.venv/bin/python -m benchmarks.bench_floating_level [--seconds 2] [--spacing 0.01] [--no-fill]``

The footage is still water (every VOLUME.h5 frame the same lattice, top layer flagged as surface
with an upward normal). A box of density 500 is dropped with its bottom at the water surface and
floats; the stage corrects the fluid toward the footage every frame. Per frame it measures, from
SIM.h5:

* the mean water level (top fluid particle + R per column of width 2R) within 3 body sizes of the
  body (body footprint excluded) against the level far from it (the footage's level);
* the fluid volume N (2R)^3 against the footage's volume minus the body's submerged volume;

and from the last frame's fluid mesh (the ``mesh`` stage at its defaults) the same near/far level.
The issue's acceptance: |near - far| <= 0.5 R after 2 s, volume within 2 %.
Writes the ``floating-level`` section of docs/rigid.md and docs/rigid_floating_level.png.
"""
from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from benchmarks._common import DOCS, machine, write_section

BODY_DENSITY = 500.0


def calm_footage(path: Path, *, width: float, depth: float, spacing: float, frames: int,
                 fps: float, headroom: float = 0.15) -> Path:
    """VOLUME.h5 of still water: ``frames`` identical lattice frames (what volumize writes for a
    flat surface), the top layer flagged as surface with normal +z."""
    from vidfluid_cli.store import StageWriter
    n_xy = int(round(width / spacing))
    n_z = int(round(depth / spacing))
    axes = [(np.arange(n) + 0.5) * spacing for n in (n_xy, n_xy, n_z)]
    g = np.meshgrid(*axes, indexing="ij")
    pos = np.stack([a.ravel() for a in g], axis=1).astype(np.float32)
    n = len(pos)
    top = np.isclose(pos[:, 2], axes[2][-1])
    normal = np.zeros((n, 3), np.float32)
    normal[top, 2] = 1.0
    lo = np.zeros(3)
    hi = np.array([width, width, depth + headroom])
    with StageWriter(path, "volumize", params={"scene": "calm footage", "spacing": spacing,
                                               "frames": frames},
                     inputs={}, fps=fps, meters_per_pixel=spacing, rows=n_xy, cols=n_xy) as w:
        w.create_dataset("frame_offsets", (frames + 1,), "i8")[:] = np.arange(frames + 1) * n
        for name, data in (("position", pos), ("velocity", np.zeros_like(pos)),
                           ("normal", normal)):
            ds = w.create_dataset(name, (frames * n, 3), "f4")
            for k in range(frames):
                ds[k * n:(k + 1) * n] = data
        s = w.create_dataset("surface", (frames * n,), "bool")
        for k in range(frames):
            s[k * n:(k + 1) * n] = top
        w.attrs["particle_radius"] = spacing / 2
        w.attrs["domain_min"] = lo
        w.attrs["domain_max"] = hi
        w.attrs["bed_depth_m"] = depth
    return path


def column_levels(points: np.ndarray, spacing: float, width: float, radius: float) -> np.ndarray:
    """(n, n) level per column of width ``spacing``: highest point + ``radius`` (NaN if empty)."""
    n = int(round(width / spacing))
    ij = np.clip((points[:, :2] / spacing).astype(int), 0, n - 1)
    flat = ij[:, 0] * n + ij[:, 1]
    top = np.full(n * n, -np.inf)
    np.maximum.at(top, flat, points[:, 2])
    top[~np.isfinite(top)] = np.nan
    return (top + radius).reshape(n, n)


def near_far(levels: np.ndarray, spacing: float, center_xy: np.ndarray, size: float
             ) -> tuple[float, float]:
    """Mean level of the columns within 3 body sizes of the body (outside its footprint) and of
    the columns beyond."""
    n = levels.shape[0]
    c = (np.arange(n) + 0.5) * spacing
    X, Y = np.meshgrid(c, c, indexing="ij")
    dx, dy = np.abs(X - center_xy[0]), np.abs(Y - center_xy[1])
    footprint = (dx < 0.5 * size + spacing) & (dy < 0.5 * size + spacing)
    dist = np.hypot(X - center_xy[0], Y - center_xy[1])
    near = (dist <= 3 * size) & ~footprint
    far = dist > 3 * size
    return float(np.nanmean(levels[near])), float(np.nanmean(levels[far]))


def run(seconds: float, spacing: float, fill: bool, workdir: Path) -> dict:
    from vidfluid_cli.config import load_config
    from vidfluid_cli.stages import simulate
    import h5py

    fps = 25.0
    size = 6 * spacing
    depth = 6 * spacing
    width = 2 * 3 * size + 6 * spacing  # the near zone plus a far ring of 3 spacings
    frames = int(round(seconds * fps)) + 1
    vol = calm_footage(workdir / "VOLUME.h5", width=width, depth=depth, spacing=spacing,
                       frames=frames, fps=fps)
    center = np.array([width / 2, width / 2, depth + size / 2])  # bottom at the surface
    cfg_path = workdir / "config.yaml"
    cfg_path.write_text(
        "simulate:\n"
        f"  correct:\n    fill_protected: {'true' if fill else 'false'}\n"
        "  scene:\n    solids:\n"
        f"      - {{name: box, shape: box, size: [{size}, {size}, {size}], "
        f"center: [{center[0]}, {center[1]}, {center[2]}], density: {BODY_DENSITY}}}\n")
    cfg = load_config(cfg_path)
    sim = workdir / "SIM.h5"
    t0 = time.perf_counter()
    res = simulate.run(vol, sim, cfg, overwrite=True, progress=False)
    wall = time.perf_counter() - t0
    R = spacing / 2
    cell_volume = spacing ** 3
    with h5py.File(vol, "r") as f:
        n_video = int(f["frame_offsets"][1])
    rows = []
    with h5py.File(sim, "r") as f:
        off = f["frame_offsets"][()]
        times = f["time"][()]
        bpos = f["solids/box/position"][()]
        for k in range(len(times)):
            p = f["position"][off[k]:off[k + 1]].astype(np.float64)
            lv = column_levels(p, spacing, width, R)
            near, far = near_far(lv, spacing, bpos[k, :2], size)
            bottom = bpos[k, 2] - size / 2
            submerged = size * size * float(np.clip(far - bottom, 0.0, size))
            volume = len(p) * cell_volume
            expected = n_video * cell_volume - submerged
            rows.append((times[k], near - far, volume / expected - 1.0,
                         (far - bottom) / size))
    rows = np.array(rows)
    mesh_gap = float("nan")
    try:
        from vidfluid_cli.stages import mesh as mesh_stage
        import trimesh
        mcfg = load_config(None)
        out = workdir / "mesh"
        mesh_stage.run(sim, out, mcfg, overwrite=True, render_frames=False)
        plys = sorted(out.glob("fluid_*.ply"))
        m = trimesh.load(plys[-1], process=False)
        v = np.asarray(m.vertices)
        lv = column_levels(v, spacing, width, 0.0)
        near, far = near_far(lv, spacing, bpos[-1, :2], size)
        mesh_gap = near - far
    except Exception as e:  # noqa: BLE001 - the mesh figure is a bonus; report why it is missing
        print(f"mesh level not measured: {e}")
    return dict(rows=rows, wall=wall, R=R, spacing=spacing, size=size, summary=res.summary,
                mesh_gap=mesh_gap, n_video=n_video, fill=fill)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=2.0)
    ap.add_argument("--spacing", type=float, default=0.01)
    ap.add_argument("--no-write", action="store_true", help="print only")
    args = ap.parse_args(argv)
    results = {}
    for fill in (True, False):
        with tempfile.TemporaryDirectory() as d:
            results[fill] = run(args.seconds, args.spacing, fill, Path(d))
        r = results[fill]
        last = r["rows"][-1]
        print(f"fill={fill}: wall {r['wall']:.1f} s; last frame: level near-far "
              f"{last[1] / r['R']:+.2f} R, volume {last[2]:+.2%}, immersed {last[3]:.3f}; "
              f"mesh near-far {r['mesh_gap'] / r['R']:+.2f} R; {r['summary']}")
    if args.no_write:
        return
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6))
    for fill, style in ((True, "-"), (False, "--")):
        r = results[fill]
        lab = "refill (default)" if fill else "no refill (before)"
        axes[0].plot(r["rows"][:, 0], r["rows"][:, 1] / r["R"], style, label=lab)
        axes[1].plot(r["rows"][:, 0], 100 * r["rows"][:, 2], style, label=lab)
    axes[0].axhspan(-0.5, 0.5, color="g", alpha=0.15, label="±0.5 R")
    axes[0].set(xlabel="t (s)", ylabel="level near − far (R)",
                title="water level within 3 body sizes")
    axes[1].axhspan(-2, 2, color="g", alpha=0.15, label="±2 %")
    axes[1].set(xlabel="t (s)", ylabel="volume error (%)",
                title="fluid volume vs footage − submerged")
    for a in axes:
        a.legend(fontsize=8)
        a.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(DOCS / "rigid_floating_level.png", dpi=110)
    lines = ["| correction | level near − far, last frame | max over t ≥ 1 s | volume error, "
             "last frame | max over t ≥ 1 s | fluid-mesh level near − far | wall s |",
             "| --- | --- | --- | --- | --- | --- | --- |"]
    for fill in (True, False):
        r = results[fill]
        rows, R = r["rows"], r["R"]
        late = rows[rows[:, 0] >= 1.0]
        lines.append(
            f"| {'refill (default)' if fill else 'no refill'} | {rows[-1, 1] / R:+.2f} R | "
            f"{np.abs(late[:, 1]).max() / R:.2f} R | {100 * rows[-1, 2]:+.2f} % | "
            f"{100 * np.abs(late[:, 2]).max():.2f} % | {r['mesh_gap'] / R:+.2f} R | "
            f"{r['wall']:.0f} |")
    r = results[True]
    text = (f"Measured by `python -m benchmarks.bench_floating_level --seconds {args.seconds} "
            f"--spacing {args.spacing}` ({machine()}): still footage, box {r['size']:.2f} m "
            f"of density {BODY_DENSITY:.0f} dropped with its bottom at the surface, spacing "
            f"2R = {args.spacing} m, {r['n_video']} video particles, `simulate` at its defaults."
            "\n\n" + "\n".join(lines) + "\n\n![level and volume](rigid_floating_level.png)")
    write_section("floating-level", text, DOCS / "rigid.md")


if __name__ == "__main__":
    main()
