"""Dam break vs Martin & Moyce and the stability chart:
``.venv/bin/python -m benchmarks.bench_sph_validation``.

Writes docs/sph_dam_break.png, docs/sph_stability.png and the ``simulate-validation`` section
of docs/performance.md.
"""
from __future__ import annotations

import dataclasses

import numpy as np

from benchmarks._common import DOCS, machine, write_section
from tests.test_sph_physics import front_error, martin_moyce_n2_2
from vidfluid_cli.config import SimulateConfig
from vidfluid_cli.scenarios.volumes import lattice_block
from vidfluid_cli.sph.constants import G, RHO0
from vidfluid_cli.sph.solver import BlowUp, WCSPHSolver, expected_speed
from vidfluid_cli.sph.state import FluidState
from vidfluid_cli.stages.simulate import solver_params

A = 0.05715


def effective_viscosity(viscosity: float, alpha: float, sound_speed: float, h: float,
                        rho0: float = RHO0) -> float:
    """Dynamic viscosity (Pa s) for the Müller term: physical mu plus a Laplacian stand-in for
    Monaghan's artificial viscosity (the first SPH core's scheme, which this benchmark keeps;
    the simulate stage uses the pairwise Monaghan term, ``SolverParams.artificial_viscosity``).

    Monaghan's (1992) artificial viscosity alpha acts like a kinematic viscosity
    nu = alpha c h_s / 10 in 3D (h_s = h/2, Monaghan's smoothing length for support h), so
    mu_art = alpha rho0 c (h/2) / 10. Without it WCSPH at these resolutions keeps the acoustic
    waves of its start-up and of every impact, and they grow until the run blows up (measured:
    a still tank reached 6 m/s within 0.2 s at mu = 0.01 Pa s, alpha = 0).
    """
    return viscosity + alpha * rho0 * sound_speed * 0.5 * h / 10.0


def dam_break(resolution, *, smoothing=2.0, adaptive=True, dt_max=1e-3, t_end_T=3.1,
              depth_layers=4, step_T=0.05):
    """(T, Z, blew_up_at_T or None, substeps)."""
    dx = A / resolution
    pos = lattice_block([0, 0, 0], [A, depth_layers * dx, 2 * A], dx)
    c = 10 * expected_speed(pos, np.zeros_like(pos), 0.0)
    # deliberately the first SPH core's scheme (Laplacian stand-in for the artificial
    # viscosity, Akinci's published wall pressure, no gradient correction), whose stability
    # chart this benchmark draws; the stage's own scheme is bench_sph's dam break
    params = dataclasses.replace(
        solver_params(SimulateConfig(), spacing=dx, sound_speed=c), smoothing=smoothing,
        adaptive=adaptive, dt_max=dt_max, artificial_viscosity=0.0, wall_pressure="akinci2012",
        gradient_correction=False, viscosity=effective_viscosity(1e-3, 0.1, c, smoothing * dx))
    solver = WCSPHSolver([0, 0, 0], [6 * A, depth_layers * dx, 2.5 * A], params)
    state = FluidState(pos, np.zeros_like(pos), solver.mass)
    tscale = np.sqrt(2 * G / A)
    T, Z, steps = [0.0], [1.0], 0
    while T[-1] < t_end_T:
        try:
            steps += solver.advance(state, step_T / tscale).substeps
        except BlowUp:
            return np.array(T), np.array(Z), T[-1], steps
        T.append(T[-1] + step_T)
        Z.append((state.position[:, 0].max() + dx / 2) / A)
    return np.array(T), np.array(Z), None, steps


def main() -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ref = martin_moyce_n2_2()
    lines = [f"Measured on: {machine()}.",
             "Command: `.venv/bin/python -m benchmarks.bench_sph_validation`", "",
             "Dam break (Martin & Moyce n^2 = 2, a = 0.05715 m, slab 4 layers thick, "
             "frictionless walls), mean relative error of the front Z(T) over 0.8 <= T <= 3.0:",
             "", "| run | particles across a | h / spacing | step | error | note |",
             "| --- | --- | --- | --- | --- | --- |"]
    fig, ax = plt.subplots(figsize=(6.5, 4.2))
    ax.plot(ref[:, 0], ref[:, 1], "ko", label="Martin & Moyce 1952 (n²=2)")
    for res, sm, adaptive, label in ((20, 2.0, True, "vidfluid: h = 2 spacings, CFL step"),
                                     (30, 2.0, True, "vidfluid: finer (30 across a)"),
                                     (20, 1.0, False, "paper: h = spacing, fixed 1 ms")):
        T, Z, blew, steps = dam_break(res, smoothing=sm, adaptive=adaptive)
        err = front_error(T, Z, ref) if T[-1] >= 3.0 else float("nan")
        note = f"blew up at T = {blew:.2f}" if blew is not None else f"{steps} sub-steps"
        lines.append(f"| {label} | {res} | {sm:g} | {'CFL' if adaptive else '1 ms'} | "
                     f"{err * 100:.1f} % | {note} |")
        ax.plot(T, Z, "-" if adaptive else "--", label=label + (" (blew up)" if blew else ""))
        print(lines[-1], flush=True)
    ax.set_xlabel("T = t sqrt(2g/a)")
    ax.set_ylabel("Z = front / a")
    ax.set_xlim(0, 3.2)
    ax.set_ylim(0.9, 5)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(DOCS / "sph_dam_break.png", dpi=110)

    # largest stable fixed step against particle size (dam break to T = 1.5)
    lines += ["", "Largest stable fixed step (dam break to T = 1.5, h = 2 spacings) against the "
                  "spacing; the adaptive step's CFL bound beside it:", "",
              "| spacing (mm) | largest stable fixed dt (ms) | CFL dt at rest (ms) |",
              "| --- | --- | --- |"]
    dts = [2e-3, 1e-3, 5e-4, 2.5e-4, 1.25e-4, 6.25e-5]
    spacing, stable, cfl_dt = [], [], []
    for res in (5, 10, 20):
        best = None
        for dt in dts:
            _, _, blew, _ = dam_break(res, adaptive=False, dt_max=dt, t_end_T=1.5,
                                      depth_layers=2, step_T=0.25)
            if blew is None:
                best = dt
                break
        dx = A / res
        c = 10 * np.sqrt(2 * G * 2 * A)
        spacing.append(dx * 1e3)
        stable.append(best * 1e3 if best else np.nan)
        cfl_dt.append(0.4 * 2 * dx / c * 1e3)
        lines.append(f"| {dx * 1e3:.2f} | {stable[-1]:.3g} | {cfl_dt[-1]:.3g} |")
        print(lines[-1], flush=True)
    fig, ax = plt.subplots(figsize=(6, 4))
    ax.loglog(spacing, stable, "o-", label="largest stable fixed step (measured)")
    ax.loglog(spacing, cfl_dt, "s--", label="adaptive: 0.4 h / (c + |v|), at rest")
    ax.axhline(1.0, color="red", ls=":", label="paper: fixed 1 ms")
    ax.set_xlabel("particle spacing (mm)")
    ax.set_ylabel("time step (ms)")
    ax.legend(fontsize=8)
    ax.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    fig.savefig(DOCS / "sph_stability.png", dpi=110)
    lines += ["", "![dam break](sph_dam_break.png) ![stability](sph_stability.png)"]
    write_section("simulate-validation", "\n".join(lines))


if __name__ == "__main__":
    main()
