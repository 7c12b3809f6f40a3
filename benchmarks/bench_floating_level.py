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
    from vidfluid_cli.scenarios.volumes import lattice_block, write_volume_frames
    pos = lattice_block([0, 0, 0], [width, width, depth], spacing)
    top = np.isclose(pos[:, 2], pos[:, 2].max())
    normal = np.zeros_like(pos)
    normal[top, 2] = 1.0
    frame = dict(position=pos, velocity=np.zeros_like(pos), surface=top, normal=normal)
    return write_volume_frames(path, [frame] * frames, particle_radius=spacing / 2,
                               domain_min=np.zeros(3),
                               domain_max=np.array([width, width, depth + headroom]), fps=fps,
                               bed_depth_m=depth,
                               params={"scene": "calm footage", "spacing": spacing,
                                       "frames": frames})


def near_zone(n_x: int, n_y: int, spacing: float, center_xy: np.ndarray, size_xy: np.ndarray
              ) -> np.ndarray:
    """(n_x, n_y) bool: columns within 3 body sizes of the body, its footprint (plus one
    spacing) excluded."""
    X, Y = np.meshgrid((np.arange(n_x) + 0.5) * spacing, (np.arange(n_y) + 0.5) * spacing,
                       indexing="ij")
    dx, dy = np.abs(X - center_xy[0]), np.abs(Y - center_xy[1])
    footprint = (dx < 0.5 * size_xy[0] + spacing) & (dy < 0.5 * size_xy[1] + spacing)
    return (np.hypot(dx, dy) <= 3 * float(np.max(size_xy))) & ~footprint


def column_levels(points: np.ndarray, spacing: float, lo: np.ndarray, n_x: int, n_y: int,
                  radius: float) -> np.ndarray:
    """(n_x, n_y) level per column of width ``spacing``: highest point + ``radius`` (NaN where
    a column is empty)."""
    ij = np.floor((points[:, :2] - lo[:2]) / spacing).astype(int)
    ij[:, 0] = np.clip(ij[:, 0], 0, n_x - 1)
    ij[:, 1] = np.clip(ij[:, 1], 0, n_y - 1)
    top = np.full(n_x * n_y, -np.inf)
    np.maximum.at(top, ij[:, 0] * n_y + ij[:, 1], points[:, 2])
    top[~np.isfinite(top)] = np.nan
    return (top + radius).reshape(n_x, n_y)


def measure(volume: Path, sim: Path, solid: str, mesh_dir: Path | None) -> dict:
    """Per frame: mean (SPH level - footage level) near the body, volume error; the same level
    gap on the last frame's fluid mesh."""
    import h5py
    with h5py.File(volume, "r") as f:
        R = float(f.attrs["particle_radius"])
        lo = np.asarray(f.attrs["domain_min"], float)
        hi = np.asarray(f.attrs["domain_max"], float)
        voff = f["frame_offsets"][()]
        vpos_all = f["position"]
        spacing = 2 * R
        n_x = int(round((hi[0] - lo[0]) / spacing))
        n_y = int(round((hi[1] - lo[1]) / spacing))
        with h5py.File(sim, "r") as g:
            off = g["frame_offsets"][()]
            times = g["time"][()]
            bpos = g[f"solids/{solid}/position"][()]
            size = np.asarray(g[f"solids/{solid}"].attrs["size"], float)
            rows = []
            for k in range(min(len(times), len(voff) - 1)):
                p = g["position"][off[k]:off[k + 1]].astype(np.float64)
                v = vpos_all[voff[k]:voff[k + 1]].astype(np.float64)
                near = near_zone(n_x, n_y, spacing, bpos[k, :2], size[:2])
                gap = (column_levels(p, spacing, lo, n_x, n_y, R)
                       - column_levels(v, spacing, lo, n_x, n_y, R))[near]
                # the body's submerged volume below the footage's mean level around it
                level = float(np.nanmean(column_levels(v, spacing, lo, n_x, n_y, R)[near]))
                bottom = bpos[k, 2] - size[2] / 2
                submerged = size[0] * size[1] * float(np.clip(level - bottom, 0.0, size[2]))
                expected = len(v) * spacing ** 3 - submerged
                rows.append((times[k], float(np.nanmean(gap)), len(p) * spacing ** 3 / expected
                             - 1.0))
    mesh_gap = float("nan")
    if mesh_dir is not None:
        import trimesh
        plys = sorted(mesh_dir.glob("fluid_*.ply"))
        k = len(plys) - 1
        m = trimesh.load(plys[-1], process=False)
        with h5py.File(volume, "r") as f:
            v = f["position"][voff[k]:voff[k + 1]].astype(np.float64)
        near = near_zone(n_x, n_y, spacing, bpos[k, :2], size[:2])
        mesh_gap = float(np.nanmean((column_levels(np.asarray(m.vertices), spacing, lo, n_x, n_y,
                                                   0.0)
                                     - column_levels(v, spacing, lo, n_x, n_y, R))[near]))
    return dict(rows=np.array(rows), R=R, mesh_gap=mesh_gap, size=size)


def run_calm(seconds: float, spacing: float, fill: bool, workdir: Path) -> dict:
    """Still footage, a box of density 500 dropped with its bottom at the surface."""
    from vidfluid_cli.config import load_config
    from vidfluid_cli.stages import mesh as mesh_stage
    from vidfluid_cli.stages import simulate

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
    mesh_stage.run(sim, workdir / "mesh", load_config(None), overwrite=True, render_frames=False)
    out = measure(vol, sim, "box", workdir / "mesh")
    out.update(wall=wall, summary=res.summary)
    return out


def run_demo(fill: bool, workdir: Path) -> dict:
    """The demo: the built-in waves clip with the crate dropped in (configs/demo.yaml)."""
    from vidfluid_cli.config import load_config
    from vidfluid_cli.stages import mesh as mesh_stage
    from vidfluid_cli.stages import simulate
    from vidfluid_cli.stages.pipeline import run_pipeline
    import subprocess
    import sys

    root = Path(__file__).resolve().parents[1]
    clip = workdir / "clip"
    if not (clip / "clip.mkv").exists():  # exactly what `make demo` makes
        subprocess.run([sys.executable, "-m", "vidfluid_cli.cli", "-q", "synth", str(clip),
                        "--kind", "waves", "--preset", "demo"], check=True)
    over = {"simulate.correct.fill_protected": fill}
    cfg = load_config(root / "configs" / "demo.yaml", over)
    work = workdir / "work"
    run_pipeline(cfg, workdir=work, input_path=clip / "clip.mkv", stop="volumize")
    sim = work / f"SIM_{fill}.h5"
    t0 = time.perf_counter()
    res = simulate.run(work / "VOLUME.h5", sim, cfg, overwrite=True, progress=False)
    wall = time.perf_counter() - t0
    mdir = work / f"mesh_{fill}"
    mesh_stage.run(sim, mdir, load_config(None), overwrite=True, render_frames=False)
    out = measure(work / "VOLUME.h5", sim, "crate", mdir)
    out.update(wall=wall, summary=res.summary)
    return out


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=2.0, help="length of the still scene")
    ap.add_argument("--spacing", type=float, default=0.01, help="2R of the still scene, m")
    ap.add_argument("--no-write", action="store_true", help="print only")
    args = ap.parse_args(argv)
    results = {}
    with tempfile.TemporaryDirectory() as d:
        for fill in (True, False):
            results["demo", fill] = run_demo(fill, Path(d))
    for fill in (True, False):
        with tempfile.TemporaryDirectory() as d:
            results["still", fill] = run_calm(args.seconds, args.spacing, fill, Path(d))
    for (scene, fill), r in results.items():
        last = r["rows"][-1]
        print(f"{scene} fill={fill}: wall {r['wall']:.1f} s; last frame: level SPH-video "
              f"{last[1] / r['R']:+.2f} R, volume {last[2]:+.2%}; mesh-video "
              f"{r['mesh_gap'] / r['R']:+.2f} R; {r['summary']}")
    if args.no_write:
        return
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6))
    for (scene, fill), r in results.items():
        style = "-" if fill else "--"
        lab = f"{scene}, {'refill (default)' if fill else 'no refill (before)'}"
        axes[0].plot(r["rows"][:, 0], r["rows"][:, 1] / r["R"], style, label=lab)
        axes[1].plot(r["rows"][:, 0], 100 * r["rows"][:, 2], style, label=lab)
    axes[0].axhspan(-0.5, 0.5, color="g", alpha=0.15, label="±0.5 R")
    axes[0].set(xlabel="t (s)", ylabel="SPH level − footage level (R)",
                title="mean level within 3 body sizes")
    axes[1].axhspan(-2, 2, color="g", alpha=0.15, label="±2 %")
    axes[1].set(xlabel="t (s)", ylabel="volume error (%)",
                title="fluid volume vs footage − submerged")
    for a in axes:
        a.legend(fontsize=7)
        a.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(DOCS / "rigid_floating_level.png", dpi=110)
    lines = ["| footage | correction | level gap, last frame | max \\|gap\\| over the last half "
             "| volume error, last frame | max \\|error\\| over the last half "
             "| fluid-mesh level gap, last frame | simulate wall s |",
             "| --- | --- | --- | --- | --- | --- | --- | --- |"]
    for (scene, fill), r in results.items():
        rows, R = r["rows"], r["R"]
        late = rows[rows[:, 0] >= rows[-1, 0] / 2]
        lines.append(
            f"| {scene} | {'refill (default)' if fill else 'no refill'} | {rows[-1, 1] / R:+.2f} R "
            f"| {np.abs(late[:, 1]).max() / R:.2f} R | {100 * rows[-1, 2]:+.2f} % | "
            f"{100 * np.abs(late[:, 2]).max():.2f} % | {r['mesh_gap'] / R:+.2f} R | "
            f"{r['wall']:.0f} |")
    text = (f"Measured by `python -m benchmarks.bench_floating_level --seconds {args.seconds} "
            f"--spacing {args.spacing}` ({machine()}). *demo*: `make demo`'s clip and "
            f"configs/demo.yaml (waves, the crate dropped 5 cm onto them, 1.6 s); *still*: still "
            f"footage, a box {6 * args.spacing:.2f} m of density {BODY_DENSITY:.0f} dropped with "
            f"its bottom at the surface, 2R = {args.spacing} m, {args.seconds} s. `simulate` "
            f"at its defaults, with and without `simulate.correct.fill_protected`. The gap is "
            f"the mean over the columns within 3 body sizes (footprint excluded) of the SPH "
            f"level minus the footage's level in the same columns; the volume error compares "
            f"N (2R)^3 with the footage's volume minus the body's submerged volume."
            "\n\n" + "\n".join(lines) + "\n\n![level and volume](rigid_floating_level.png)")
    write_section("floating-level", text, DOCS / "rigid.md")


if __name__ == "__main__":
    main()
