"""SPHERIC benchmark test 2 (Kleefsman et al. 2005, the MARIN dam break onto a box), through
``vidfluid simulate`` at the stage defaults:
``NUMBA_NUM_THREADS=2 .venv/bin/python -m benchmarks.bench_spheric2 [--spacing 0.04545] [--seconds 6]``.

Tank 3.22 x 1.0 x 1.0 m, water column 1.228 x 1.0 x 0.55 m against the far wall (x = 1.992 to
3.22 m), a box 0.161 x 0.403 x 0.161 m at x = 0.6635-0.8245 m, centred in y, standing on the
floor: a scene solid with ``fixed: true``. Probes (SPHERIC test 2 document v1.1, fig. 6 and 7;
x from the wall the water runs towards): H2 at x = 0.992 m, H4 at x = 2.638 m (in the reservoir),
both at y = 0.5 m (the figure gives no y for them; the centre line); P1 on the box's face towards
the water, x = 0.8245 m, 0.021 m above the floor, 0.176 m from the box's side edge
(y = 0.5 - 0.2015 + 0.176 = 0.4745 m).

How the signals are taken from SIM.h5 (which holds positions and velocities only):

* water height H, two ways: (top) the highest fluid particle whose horizontal distance to the
  probe's (x, y) is below 2R (one particle spacing), plus R, 0 where none is, which counts any
  splash flying over the probe; (volume) the kernel-summed depth sum_j V0 W2(|x_j - probe|_xy)
  with V0 = (2R)^3 and W2 the 2D Wendland C2 kernel of support 3 spacings (its lattice sum is
  1 / spacing^2 within 0.5 %), the depth of unbroken water holding the fluid volume around the
  probe (a splash adds only its own volume);
* pressure P1: the density and pressure of every fluid particle are recomputed from the frame's
  positions with the simulate stage's own solver (``WCSPHSolver.compute_forces``, the same
  kernels, walls and fixed box as in the run), then Shepard-interpolated at the probe point:
  p(x) = sum_j p_j (m_j / rho_j) W(x - x_j) / sum_j (m_j / rho_j) W(x - x_j).

The experiment (benchmarks/data/spheric2/, 1 kHz) is averaged over each output frame's interval
(1 / fps) before the errors are taken at the frame times. Writes docs/rigid_spheric2.png and the
``spheric2`` section of docs/performance.md; SIM.h5 goes to a temporary folder (never committed).
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import h5py
import numpy as np
import yaml

from benchmarks._common import DOCS, ROOT, machine, write_section
from vidfluid_cli.scenarios.volumes import write_volume

DATA = ROOT / "benchmarks" / "data" / "spheric2" / "exp_h2_h4_p1.dat"
TANK = np.array([3.22, 1.0, 1.0])
COLUMN = (1.228, 1.0, 0.55)
BOX_SIZE = [0.161, 0.403, 0.161]
BOX_CENTER = [0.744, 0.5, 0.0805]
H2 = (0.992, 0.5)
H4 = (2.638, 0.5)
P1 = np.array([0.8245, 0.4745, 0.021])


def column_particles(spacing: float) -> np.ndarray:
    """The water column on the tank's lattice: nodes half a spacing inside its faces, counted
    from the far wall so the column touches it (N, 3) m."""
    n = np.maximum(np.round(np.array(COLUMN) / spacing).astype(int), 1)
    x = TANK[0] - (np.arange(n[0]) + 0.5) * spacing
    y = (np.arange(n[1]) + 0.5) * (COLUMN[1] / n[1])
    z = (np.arange(n[2]) + 0.5) * spacing
    g = np.meshgrid(x, y, z, indexing="ij")
    return np.stack([a.ravel() for a in g], axis=1)


def build(folder: Path, spacing: float, fps: float) -> tuple[Path, Path]:
    """VOLUME.h5 (the water column) and scene.yaml (the fixed box) in ``folder``."""
    pos = column_particles(spacing)
    vol = write_volume(folder / "VOLUME.h5", pos, np.zeros_like(pos),
                       particle_radius=spacing / 2, domain_min=np.zeros(3), domain_max=TANK,
                       fps=fps, bed_depth_m=COLUMN[2],
                       params={"scene": "spheric_test2", "spacing": spacing})
    scene = {"solids": [dict(name="box", shape="box", size=BOX_SIZE, center=BOX_CENTER,
                             fixed=True)]}
    path = folder / "scene.yaml"
    path.write_text(yaml.safe_dump(scene, sort_keys=False))
    return vol, path


def water_height(pos: np.ndarray, probe, radius: float) -> float:
    """Highest fluid particle within 2R (horizontally) of ``probe`` (x, y), plus R; m."""
    d2 = (pos[:, 0] - probe[0]) ** 2 + (pos[:, 1] - probe[1]) ** 2
    near = d2 < (2 * radius) ** 2
    return float(pos[near, 2].max() + radius) if near.any() else 0.0


def water_depth(pos: np.ndarray, probe, spacing: float) -> float:
    """Kernel-summed water depth at ``probe`` (x, y): sum_j V0 W2(r_j), m (2D Wendland C2,
    support 3 spacings, V0 = spacing^3)."""
    h = 3.0 * spacing
    q = np.sqrt((pos[:, 0] - probe[0]) ** 2 + (pos[:, 1] - probe[1]) ** 2) / h
    q = q[q < 1.0]
    w = 7.0 / (np.pi * h * h) * (1.0 - q) ** 4 * (1.0 + 4.0 * q)
    return float(w.sum() * spacing ** 3)


def probe_pressures(sim: Path, scene: Path, probe: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(time (F,), pressure at ``probe`` (F,) Pa) recomputed with the stage's solver."""
    from vidfluid_cli.config import SimulateConfig
    from vidfluid_cli.config_scene import load_scene_file
    from vidfluid_cli.rigid import load_scene
    from vidfluid_cli.sph.kernels import density_kernel
    from vidfluid_cli.sph.solver import RHO0, WCSPHSolver
    from vidfluid_cli.sph.state import FluidState
    from vidfluid_cli.stages.simulate import solver_params

    with h5py.File(sim, "r") as f:
        a = f.attrs
        radius = float(a["particle_radius"])
        c = float(a["sound_speed"])
        off = f["frame_offsets"][()]
        times = f["time"][()]
        positions = [f["position"][off[k]:off[k + 1]].astype(np.float64)
                     for k in range(len(times))]
    sc = SimulateConfig()
    solver = WCSPHSolver(np.zeros(3), TANK, solver_params(sc, spacing=2 * radius,
                                                          sound_speed=c))
    hook = load_scene(load_scene_file(scene), particle_radius=radius, smoothing_length=solver.h,
                      domain_min=np.zeros(3), domain_max=TANK, rho0=RHO0, beta=sc.beta,
                      kernel=sc.kernel)
    h = solver.h
    out = np.zeros(len(times))
    for k, pos in enumerate(positions):
        state = FluidState(pos, np.zeros_like(pos), solver.mass)
        solver.compute_forces(state, hook)
        d = state.position - probe
        near = np.flatnonzero((d ** 2).sum(axis=1) < h * h)
        if len(near) == 0:
            continue
        w = np.array([density_kernel(float(d[j] @ d[j]), h, solver.kernel) for j in near])
        vol = state.mass[near] / state.density[near]
        out[k] = float((state.pressure[near] * vol * w).sum() / (vol * w).sum())
    return times, out


def frame_average(t_exp, y_exp, times, width):
    """Mean of the experiment over [t - width/2, t + width/2) at each of ``times``."""
    out = np.full(len(times), np.nan)
    for i, t in enumerate(times):
        m = (t_exp >= t - width / 2) & (t_exp < t + width / 2)
        if m.any():
            out[i] = y_exp[m].mean()
    return out


def arrival(times, h, threshold=0.02):
    """First time (s) the water height exceeds ``threshold`` m, or NaN."""
    idx = np.flatnonzero(np.asarray(h) > threshold)
    return float(times[idx[0]]) if len(idx) else float("nan")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--spacing", type=float, default=1.0 / 22.0, help="2R, m")
    ap.add_argument("--seconds", type=float, default=6.0)
    ap.add_argument("--fps", type=float, default=50.0)
    ap.add_argument("--keep", type=Path, default=None, help="folder to keep the files in")
    ap.add_argument("--analyse-only", action="store_true",
                    help="analyse the SIM.h5 already in --keep (wall time from its run.json)")
    args = ap.parse_args()
    frames = int(round(args.seconds * args.fps))
    folder = args.keep or Path(tempfile.mkdtemp(prefix="spheric2_"))
    folder.mkdir(parents=True, exist_ok=True)
    sim = folder / "SIM.h5"
    if args.analyse_only:
        scene = folder / "scene.yaml"
        wall = float(json.loads((folder / "run.json").read_text())["wall_s"])
    else:
        vol, scene = build(folder, args.spacing, args.fps)
        cmd = [sys.executable, "-m", "vidfluid_cli.cli", "simulate", str(vol), "-o", str(sim),
               "--scene", str(scene), "--no-correction", "--frames", str(frames),
               "--overwrite"]
        t0 = time.perf_counter()
        subprocess.run(cmd, check=True, cwd=ROOT)
        wall = time.perf_counter() - t0
        (folder / "run.json").write_text(json.dumps({"wall_s": wall, "command": cmd}))
    with h5py.File(sim, "r") as f:
        radius = float(f.attrs["particle_radius"])
        off = f["frame_offsets"][()]
        times = f["time"][()]
        substeps = int(f.attrs["substeps"])
        box_pos = f["solids/box/position"][()]
        box_force = f["solids/box/force"][()]
        h2 = np.array([water_height(f["position"][off[k]:off[k + 1]], H2, radius)
                       for k in range(len(times))])
        h4 = np.array([water_height(f["position"][off[k]:off[k + 1]], H4, radius)
                       for k in range(len(times))])
        h2v = np.array([water_depth(f["position"][off[k]:off[k + 1]], H2, 2 * radius)
                        for k in range(len(times))])
        h4v = np.array([water_depth(f["position"][off[k]:off[k + 1]], H4, 2 * radius)
                        for k in range(len(times))])
        n_fluid = int(off[1] - off[0])
    _, p1 = probe_pressures(sim, scene, P1)

    exp = np.loadtxt(DATA)
    te, p1e, h2e, h4e = exp[:, 0], exp[:, 1], exp[:, 2], exp[:, 3]
    width = 1.0 / args.fps
    ref = {name: frame_average(te, y, times, width) for name, y in
           (("H2", h2e), ("H4", h4e), ("P1", p1e))}
    sim_sig = {"H2": h2, "H4": h4, "P1": p1, "H2 volume": h2v, "H4 volume": h4v}
    ref["H2 volume"], ref["H4 volume"] = ref["H2"], ref["H4"]
    units = {"H2": "m", "H4": "m", "P1": "Pa", "H2 volume": "m", "H4 volume": "m"}
    rms = {}
    for name in sim_sig:
        m = np.isfinite(ref[name])
        err = sim_sig[name][m] - ref[name][m]
        rms[name] = (float(np.sqrt(np.mean(err ** 2))), float(np.sqrt(np.mean(ref[name][m] ** 2))))
    t_arr_sim, t_arr_exp = arrival(times, h2), arrival(te, h2e)
    t_arr_vol = arrival(times, h2v)
    # the impact on the box: P1 above 1 kPa (the experiment at 1 kHz)
    p1_arr_sim, p1_arr_exp = arrival(times, p1, 1000.0), arrival(te, p1e, 1000.0)
    peak_sim, peak_exp = float(np.nanmax(p1)), float(np.nanmax(ref["P1"]))
    box_drift = float(np.abs(box_pos - box_pos[0]).max())

    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(3, 1, figsize=(7.5, 8.5), sharex=True)
    for ax, name, ylabel in zip(axes, ("H2", "H4", "P1"), ("H2 (m)", "H4 (m)", "P1 (Pa)")):
        raw = {"H2": h2e, "H4": h4e, "P1": p1e}[name]
        ax.plot(te, raw, color="0.7", lw=0.6, label="experiment (1 kHz)")
        ax.plot(times, ref[name], "k-", lw=1.2, label=f"experiment, {1000 * width:.0f} ms mean")
        ax.plot(times, sim_sig[name], "C0-", lw=1.4,
                label="vidfluid" + (": top particle" if name != "P1" else ""))
        title = f"{name}: RMS error {rms[name][0]:.3g} {units[name]}"
        if name != "P1":
            ax.plot(times, sim_sig[name + " volume"], "C1-", lw=1.4,
                    label="vidfluid: kernel-summed depth")
            title += f" (top), {rms[name + ' volume'][0]:.3g} m (kernel depth)"
        ax.set_ylabel(ylabel)
        ax.set_title(title + f"; experiment RMS {rms[name][1]:.3g} {units[name]}", fontsize=9)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8, loc="upper right")
    axes[-1].set_xlabel("t (s)")
    axes[-1].set_xlim(0, args.seconds)
    fig.suptitle(f"SPHERIC test 2 (Kleefsman 2005): 2R = {args.spacing:.4f} m, {n_fluid} fluid "
                 f"particles, box fixed", fontsize=10)
    fig.tight_layout()
    fig.savefig(DOCS / "rigid_spheric2.png", dpi=110)

    result = dict(spacing=args.spacing, particles=n_fluid, frames=frames, fps=args.fps,
                  wall_s=wall, substeps=substeps, rms=rms, h2_arrival_sim=t_arr_sim,
                  h2_arrival_exp=t_arr_exp, h2_arrival_volume=t_arr_vol,
                  p1_arrival_sim=p1_arr_sim, p1_arrival_exp=p1_arr_exp, p1_peak_sim=peak_sim, p1_peak_exp_frame_mean=peak_exp,
                  box_drift_m=box_drift, box_force_peak_N=float(np.abs(box_force).max()))
    print(json.dumps(result, indent=1))
    lines = [f"Measured on: {machine()}, NUMBA_NUM_THREADS={os.environ.get('NUMBA_NUM_THREADS', 'all')}.",
             f"Command: `.venv/bin/python -m benchmarks.bench_spheric2 --spacing "
             f"{args.spacing:.5g} --seconds {args.seconds:g}` (chart docs/rigid_spheric2.png).",
             "",
             f"SPHERIC test 2 through `vidfluid simulate --no-correction --frames {frames}` at "
             f"the stage defaults, {args.fps:g} fps frames, 2R = {args.spacing:.4f} m, "
             f"{n_fluid} fluid particles, box `fixed: true`: {wall:.0f} s wall "
             f"({substeps} sub-steps).", "",
             "| signal | RMS error | experiment RMS | note |", "| --- | --- | --- | --- |",
             f"| H2 (top particle) | {rms['H2'][0]:.3f} m | {rms['H2'][1]:.3f} m | front "
             f"arrives {t_arr_sim:.2f} s (experiment {t_arr_exp:.2f} s), height > 2 cm |",
             f"| H2 (kernel-summed depth) | {rms['H2 volume'][0]:.3f} m | {rms['H2'][1]:.3f} m | "
             f"front arrives {t_arr_vol:.2f} s |",
             f"| H4 (top particle) | {rms['H4'][0]:.3f} m | {rms['H4'][1]:.3f} m | |",
             f"| H4 (kernel-summed depth) | {rms['H4 volume'][0]:.3f} m | {rms['H4'][1]:.3f} m | |",
             f"| P1 | {rms['P1'][0]:.0f} Pa | {rms['P1'][1]:.0f} Pa | peak {peak_sim:.0f} Pa "
             f"(experiment, frame mean, {peak_exp:.0f} Pa); > 1 kPa from {p1_arr_sim:.2f} s "
             f"(experiment {p1_arr_exp:.2f} s) |",
             "", f"The fixed box moved by {box_drift:.1e} m (exactly zero expected)."]
    write_section("spheric2", "\n".join(lines))
    print("\n".join(lines))


if __name__ == "__main__":
    main()
