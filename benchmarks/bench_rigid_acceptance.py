"""Issue 12's rigid acceptance, through ``vidfluid simulate`` at the shipped defaults.

Run: ``NUMBA_NUM_THREADS=1 .venv/bin/python -m benchmarks.bench_rigid_acceptance [--quick]
[--solver wcsph|dfsph]``. Writes the ``acceptance`` section of docs/rigid.md and
docs/rigid_acceptance.png; with ``--solver`` other than the shipped ``simulate.solver``, the
section ``acceptance-SOLVER`` and docs/rigid_acceptance_SOLVER.png instead (every scene run
with ``simulate.solver: SOLVER``, the rest at the defaults).

Every scene is a still tank VOLUME.h5 plus a scene YAML run by the stage
(:func:`vidfluid_cli.scenarios.tank.simulate_tank`, ``--no-correction``, spacing 1 cm) and read
back from SIM.h5, the way tests/test_rigid_coupling.py runs its subset:

* Archimedes: boxes 12 x 12 x 8 cm of density 300, 500, 700, 900 placed half-immersed in a
  20 x 20 cm tank with 10 cm of water; immersed fraction of the volume against rho / rho0,
  mean over the last 0.3 s, below three water lines away from the box: the top fluid
  particles + R, the far field's mass per floor area, and the hydrostatic 0-pressure line;
* drop: a sphere of density 400 (r = 3 cm) whose bottom is 0.3 m above 8 cm of water;
* sink: a sphere of density 2500 placed half-immersed in 8 cm of water;
* pair: a sphere at 1.5 m/s hitting a resting one off-centre just above the water.
"""
from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

import numpy as np

from benchmarks._common import DOCS, machine, write_section
from vidfluid_cli.config import SimulateConfig
from vidfluid_cli.scenarios.tank import simulate_tank
from vidfluid_cli.sph.solvers import SOLVERS

#: a flat box (12 x 12 x 8 cm, 8 particles tall) in a 20 x 20 cm tank with 10 cm of water:
#: wide enough to float upright at every density (metacentric height > 0 for B / H > 1.2 at
#: any density ratio; the first, 6 x 6 x 10 cm box tipped over by 20-26 degrees)
BOX = dict(size=[0.12, 0.12, 0.08], width=0.20, depth=0.10)


def archimedes(work: Path, densities, duration: float, simulate=None) -> list[dict]:
    """One run per density; the immersed-fraction series and its late mean."""
    out = []
    w, d = BOX["width"], BOX["depth"]
    for rho in densities:
        solid = dict(name="box", shape="box", size=BOX["size"], density=float(rho),
                     center=[w / 2, w / 2, d])
        t0 = time.perf_counter()
        run = simulate_tank(work / f"box{rho}", solid, width=w, depth=d, height=d + 0.1,
                            duration=duration, fps=50, simulate=simulate)
        frac = np.array([run.fraction(k, "box") for k in range(len(run.time))])
        frames = np.flatnonzero(run.time >= run.time[-1] - 0.3)
        late = frac[frames]
        # the two sound water lines, at every frame of the last 0.3 s: the far field's mass
        # per floor area, and the hydrostatic line of the pressure recomputed per frame
        mass = np.array([run.mass_line(k, "box") for k in frames])
        hydro = np.array([run.hydrostatic_line(k, "box") for k in frames])
        top = np.array([run.surface(k, "box") for k in frames])
        f_mass = np.array([run.fraction_below(k, "box", v) for k, v in zip(frames, mass)])
        f_hydro = np.array([run.fraction_below(k, "box", v) for k, v in zip(frames, hydro)])
        frac_mass = np.array([run.fraction_below(k, "box", run.mass_line(k, "box"))
                              for k in range(len(run.time))])
        out.append(dict(rho=rho, time=run.time, fraction=frac, fraction_mass=frac_mass,
                        late=float(late.mean()),
                        ptp=float(np.ptp(late)), n=run.result.extra["particles"],
                        tilt=max(run.tilt(k, "box") for k in range(len(run.time))),
                        mass=float(f_mass.mean()), mass_ptp=float(np.ptp(f_mass)),
                        hydro=float(f_hydro.mean()),
                        hydro_sem=float(f_hydro.std() / np.sqrt(len(f_hydro))),
                        sag=float(np.mean(mass - top)), sag_h=float(np.mean(hydro - top)),
                        seconds=time.perf_counter() - t0))
        print(out[-1]["rho"], out[-1]["late"], flush=True)
    return out


def sphere(work: Path, name: str, density: float, drop: float, width: float,
           duration: float, simulate=None) -> dict:
    """A sphere r = 3 cm in 8 cm of water: its bottom ``drop`` m above the water, or placed
    half-immersed when ``drop`` is 0."""
    r, d = 0.03, 0.08
    z0 = d + drop + r if drop > 0 else d
    solid = dict(name="ball", shape="sphere", radius=r, density=density,
                 center=[width / 2, width / 2, z0])
    t0 = time.perf_counter()
    run = simulate_tank(work / name, solid, width=width, depth=d, height=d + 0.05,
                        duration=duration, fps=50, simulate=simulate)
    z = run.solids["ball"]["position"][:, 2]
    vz = run.solids["ball"]["velocity"][:, 2]
    level = np.array([run.surface(k, "ball") for k in range(len(z))])
    lowest = float(run.solids["ball"]["body_particles"][:, 2].min())
    return dict(time=run.time, z=z, vz=vz, level=level, r=r, lowest=lowest,
                top=float(run.domain_max[2]), n=run.result.extra["particles"],
                seconds=time.perf_counter() - t0)


def pair(work: Path, simulate=None) -> dict:
    r, d = 0.03, 0.04
    z = d + r + 0.02
    solids = [dict(name="a", shape="sphere", radius=r, density=500, center=[0.05, 0.08, z],
                   velocity=[1.5, 0, 0]),
              dict(name="b", shape="sphere", radius=r, density=500, center=[0.12, 0.11, z])]
    t0 = time.perf_counter()
    run = simulate_tank(work / "pair", solids, width=(0.30, 0.16), depth=d, height=0.12,
                        duration=0.12, fps=100, simulate=simulate)
    pa, pb = run.solids["a"]["position"], run.solids["b"]["position"]
    dist = np.linalg.norm(pa - pb, axis=1)
    k = int(np.argmin(dist))
    return dict(time=run.time, dist=dist, k=k, vb=run.solids["b"]["velocity"][k + 1],
                va=run.solids["a"]["velocity"][k + 1], seconds=time.perf_counter() - t0)


def plot(arch, drop, sink, path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8))
    ax = axes[0]
    for a in arch:
        line, = ax.plot(a["time"], a["fraction"], label=f"{a['rho']} kg/m³")
        ax.plot(a["time"], a["fraction_mass"], color=line.get_color(), ls="--", lw=1)
        ax.axhline(a["rho"] / 1000, color=line.get_color(), ls=":", lw=1)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("immersed fraction of the box volume")
    ax.set_title("boxes placed half-immersed\n(solid: top line, dashed: mass line, dotted: ρ/ρ0)",
                 fontsize=10)
    ax.legend(fontsize=8)
    ax = axes[1]
    for s, label in ((drop, "ρ 400, dropped 0.3 m"), (sink, "ρ 2500, placed half-immersed")):
        if s is None:
            continue
        line, = ax.plot(s["time"], s["z"], label=f"{label}: centre")
        ax.plot(s["time"], s["level"], color=line.get_color(), ls=":", lw=1)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("height (m)")
    ax.set_ylim(0, 0.2)
    ax.set_title("spheres r = 3 cm in 8 cm of water (dotted: water line)")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="shorter runs (0.8 s boxes)")
    ap.add_argument("--no-docs", action="store_true")
    ap.add_argument("--solver", choices=tuple(SOLVERS), default=SimulateConfig().solver,
                    help="simulate.solver of every scene (default: the shipped one)")
    a = ap.parse_args(argv)
    shipped = a.solver == SimulateConfig().solver
    sim = None if shipped else {"solver": a.solver}
    t_all = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        arch = archimedes(work, (300, 500, 700, 900), 0.8 if a.quick else 1.5, sim)
        drop = sphere(work, "drop", 400, 0.3, 0.16, 1.0, sim)
        sink = sphere(work, "sink", 2500, 0.0, 0.12, 1.0, sim)
        pr = pair(work, sim)
    total = time.perf_counter() - t_all
    env = (f"NUMBA_NUM_THREADS={os.environ['NUMBA_NUM_THREADS']} "
           if "NUMBA_NUM_THREADS" in os.environ else "")
    md = [f"Command: `{env}.venv/bin/python -m benchmarks.bench_rigid_acceptance"
          + (" --quick" if a.quick else "") + ("" if shipped else f" --solver {a.solver}")
          + f"` (simulate.solver: {a.solver}; {total / 60:.1f} min on {machine()}, "
          "shared). Each scene: a still-tank VOLUME.h5 + scene YAML through `vidfluid simulate "
          "--no-correction` at the defaults, spacing 1 cm, read back from SIM.h5.", "",
          "Boxes: immersed share of the volume (`StageTankRun.fraction_below`) against "
          "three water lines far from the box (2 spacings beyond its footprint), each the mean "
          "over the frames of the last 0.3 s: **top**, the top fluid particles + R (what the "
          "test uses; biased low: the free surface's top layer sags into the one below); "
          "**mass**, bed + the far field's particle volume per floor area (`mass_level`: the "
          "bed carries the water's weight, so it is where the far field's pressure "
          "extrapolates to 0 in the time mean); **hydrostatic**, that 0-pressure line itself "
          "(`hydrostatic_level`) of the pressure recomputed from each frame's positions with "
          "the stage's solver (one frame of WCSPH scatters it by c dv / g, centimetres, with "
          "the acoustic noise; ± is the standard error of the mean). \"sag\" is the mass line "
          "minus the top line. \"holds\" judges each line.", "",
          "| scene | asked | measured | holds |", "| --- | --- | --- | --- |"]
    for r in arch:
        yes = {key: ("yes" if abs(r[key] - r["rho"] / 1000) <= 0.05 else "**no**")
               for key in ("late", "mass", "hydro")}
        md.append(f"| box {r['rho']} kg/m³, placed half-immersed ({r['n']} fluid particles, "
                  f"{r['time'][-1]:.1f} s) | immersed fraction {r['rho'] / 1000:.2f} ± 0.05 | "
                  f"top {r['late']:.3f} (spread {r['ptp']:.3f}), mass {r['mass']:.3f} "
                  f"(spread {r['mass_ptp']:.3f}), hydrostatic {r['hydro']:.3f} ± "
                  f"{r['hydro_sem']:.3f}; sag {1000 * r['sag']:.1f} mm; tilt <= "
                  f"{r['tilt']:.1f} deg | top {yes['late']}, mass {yes['mass']}, hydrostatic "
                  f"{yes['hydro']} |")
    k = int(np.argmax(drop["z"] < 0.08 + drop["r"] + 0.02))
    dip = float(drop["z"][k:].min())
    lv = float(drop["level"][-1])
    md.append(f"| sphere 400 kg/m³ dropped from 0.3 m above the water | lands, rises back, "
              f"floats | box top grown to {drop['top']:.2f} m; impact {drop['vz'].min():.2f} "
              f"m/s; lowest centre {dip:.3f} m vs water line {lv:.3f} m "
              f"({(lv - dip) / drop['r']:.2f} r under); floats at "
              f"{drop['z'][-1]:.3f} m | "
              + ("yes" if dip < lv - 0.4 * drop["r"] and drop["z"][-1] > dip + 0.4 * drop["r"]
                 else "**no** (no plunge)") + " |")
    rest = 0.005 - sink["lowest"]
    ok = abs(sink["z"][-1] - rest) < 0.005 and abs(sink["vz"][-1]) < 0.02
    md.append(f"| sphere 2500 kg/m³ placed half-immersed | sinks, rests on the bed | centre "
              f"{sink['z'][0]:.3f} → {sink['z'][-1]:.3f} m (resting height R − lowest particle "
              f"= {rest:.3f} m), final speed {abs(sink['vz'][-1]):.3f} m/s | "
              f"{'yes' if ok else '**no**'} |")
    ok = pr["dist"][-1] > pr["dist"][pr["k"]] + 0.01 and pr["vb"][0] > 0.3
    md.append(f"| two spheres (500 kg/m³, r 3 cm), one at 1.5 m/s, off-centre | collide and "
              f"separate | closest centres {pr['dist'][pr['k']]:.4f} m (2r = 0.06), struck one "
              f"leaves at {pr['vb'][0]:.2f} m/s, {pr['dist'][-1]:.4f} m apart at "
              f"{pr['time'][-1]:.2f} s | {'yes' if ok else '**no**'} |")
    png = "rigid_acceptance.png" if shipped else f"rigid_acceptance_{a.solver}.png"
    if not shipped:
        md += ["", "The hydrostatic line recomputes WCSPH's Tait pressure from each frame's "
               "positions (`StageTankRun.pressure`); a DFSPH run holds the density within "
               "0.05 %, so that pressure is not its hydrostatic one and the column does not "
               "judge it: the top and mass lines do."]
    md += ["", f"![acceptance runs]({png})"]
    text = "\n".join(md)
    print(text)
    if not a.no_docs:
        plot(arch, drop, sink, DOCS / png)
        write_section("acceptance" if shipped else f"acceptance-{a.solver}", text,
                      DOCS / "rigid.md")


if __name__ == "__main__":
    main()
