"""Weakly compressible SPH (Becker & Teschner 2007) with the Müller et al. 2003 terms (method.md §5).

Pure numba kernels over cell-sorted particle arrays (see :mod:`.neighbours`):

* :func:`density_pressure` -- rho_i = sum_j m_j W(x_ij) + sum_b rho0 psi_b W(x_ib) (Akinci 2012
  boundary contribution), then Tait: p = B ((rho/rho0)^7 - 1), B = rho0 c^2 / 7, clamped at 0;
* :func:`accelerations` -- a_i = g - sum_j m_j (P_ij / gamma + Pi_ij) grad W_ij
  + mu sum_j m_j (v_j - v_i) / (rho_i rho_j) lap W_ij, plus the boundary terms of
  :mod:`.boundary_akinci2012`, with P_ij Müller's (p_i + p_j) / (2 rho_i rho_j) or Monaghan's
  p_i / rho_i^2 + p_j / rho_j^2 (the default), gamma the rest lattice's gradient normalisation
  (:func:`.kernels.gradient_normalisation`, 1 when the correction is off) and Pi_ij Monaghan's
  artificial viscosity (:func:`artificial_viscosity`). Why not Müller's: since
  sum_j (m_j / rho_j) grad W_ij ~ 0 in the bulk, his average gives -grad p / (2 rho), half the
  pressure gradient, so a still tank settles at twice the hydrostatic pressure (measured: 2.0 to
  2.3 x rho g d) and the scheme does not conserve energy; Monaghan's form is the
  energy-consistent one for summation density;
* :func:`boundary_reaction` -- the force the fluid exerts on each moving boundary particle;
* :func:`integrate` -- symplectic Euler with the box walls enforced.

Why the pressure clamp: the density sum is deficient at a free surface; negative pressure there
would pull surface particles into clumps (tensile instability). Clamping is the usual WCSPH choice
for free-surface flows (SPlisHSPlasH's WCSPH does the same).
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from .boundary_akinci2012 import boundary_density, boundary_pair_acceleration
from .kernels import density_kernel, gradient_factor, viscosity_laplacian
from .neighbours import cell_of


#: pressure-force forms: Müller 2003's average (method.md §5) and Monaghan's (1992) sum
PRESSURE_FORMS = {"muller2003": 0, "monaghan": 1}


@njit(cache=True, inline="always")
def tait_pressure(rho: float, rho0: float, stiffness: float) -> float:
    """Tait equation of state, p = B ((rho/rho0)^7 - 1) clamped at 0 (Pa)."""
    r = rho / rho0
    r2 = r * r
    p = stiffness * (r2 * r2 * r2 * r - 1.0)
    return p if p > 0.0 else 0.0


@njit(cache=True, inline="always")
def artificial_viscosity(vr, r2, av, eps, rho_i, rho_j):
    """Monaghan's (1992) Pi_ij (m^5 / (kg s^2)), the term added to the pressure coefficient.

    Pi_ij = -av mu_ij / rho_bar with mu_ij = v_ij . r_ij / (r^2 + eps), av = alpha c h_s, only
    for approaching pairs (v_ij . r_ij < 0), 0 otherwise. It acts along r_ij like the pressure,
    so it conserves linear and angular momentum, and it damps compression (the acoustic waves
    WCSPH keeps) without a shear viscosity on receding pairs or on rigid motions.
    """
    if vr >= 0.0:
        return 0.0
    return -2.0 * av * vr / ((r2 + eps) * (rho_i + rho_j))


@njit(cache=True, parallel=True)
def density_pressure(pos, mass, cs, bpos, bpsi, bcs, origin, inv_cell, dims, h, kernel, rho0,
                     stiffness, rho_out, p_out):
    """Density (kg/m^3) and pressure (Pa) of every fluid particle.

    Parameters
    ----------
    pos : (N, 3) float64, m, sorted by cell; ``cs`` its (n_cells+1,) cell starts.
    mass : (N,) float64, kg.
    bpos : (K, 3) float64, m, boundary particles sorted by cell; ``bcs`` their cell starts.
    bpsi : (K,) float64, m^3, boundary volumes.
    origin, inv_cell, dims : the grid (m, 1/m, cells).
    h : support radius, m.  kernel : id from ``kernels.KERNEL_IDS``.
    rho0 : rest density kg/m^3.  stiffness : Tait B, Pa.
    rho_out, p_out : (N,) float64 outputs.
    """
    n = pos.shape[0]
    nx, ny, nz = dims[0], dims[1], dims[2]
    h2 = h * h
    for i in prange(n):
        xi, yi, zi = pos[i, 0], pos[i, 1], pos[i, 2]
        cx, cy, cz = cell_of(xi, yi, zi, origin, inv_cell, dims)
        rho = 0.0
        x0 = max(cx - 1, 0)
        x1 = min(cx + 1, nx - 1)
        for zz in range(max(cz - 1, 0), min(cz + 2, nz)):
            for yy in range(max(cy - 1, 0), min(cy + 2, ny)):
                row = nx * (yy + ny * zz)
                for j in range(cs[row + x0], cs[row + x1 + 1]):
                    dx = xi - pos[j, 0]
                    dy = yi - pos[j, 1]
                    dz = zi - pos[j, 2]
                    r2 = dx * dx + dy * dy + dz * dz
                    if r2 < h2:
                        rho += mass[j] * density_kernel(r2, h, kernel)
                for b in range(bcs[row + x0], bcs[row + x1 + 1]):
                    dx = xi - bpos[b, 0]
                    dy = yi - bpos[b, 1]
                    dz = zi - bpos[b, 2]
                    r2 = dx * dx + dy * dy + dz * dz
                    if r2 < h2:
                        rho += boundary_density(r2, bpsi[b], h, kernel, rho0)
        rho_out[i] = rho
        p_out[i] = tait_pressure(rho, rho0, stiffness)


@njit(cache=True, parallel=True)
def accelerations(pos, vel, mass, rho, p, cs, bpos, bvel, bpsi, bnrm, bcs, origin, inv_cell, dims, h,
                  kernel, rho0, mu, mu_wall, gravity, pressure_form, av, av_wall, wall_mode, gscale, acc_out):
    """Accelerations (N, 3) m/s^2: gravity, pressure (Spiky), viscosity, boundary terms.

    Arguments as :func:`density_pressure`, plus ``vel`` (N, 3) m/s, ``rho``/``p`` from it,
    ``bvel`` (K, 3) m/s boundary velocities, ``mu`` fluid and ``mu_wall`` boundary dynamic
    viscosity (Pa s), ``gravity`` (3,) m/s^2, ``pressure_form`` 0 for Müller's
    (p_i + p_j) / (2 rho_i rho_j), 1 for Monaghan's p_i / rho_i^2 + p_j / rho_j^2 (see
    :data:`PRESSURE_FORMS`), ``av`` = alpha c h_s (m^2/s) of Monaghan's artificial viscosity
    (:func:`artificial_viscosity`; 0 turns it off).
    """
    n = pos.shape[0]
    nx, ny, nz = dims[0], dims[1], dims[2]
    h2 = h * h
    eps_av = 0.01 * (0.5 * h) ** 2
    for i in prange(n):
        xi, yi, zi = pos[i, 0], pos[i, 1], pos[i, 2]
        vxi, vyi, vzi = vel[i, 0], vel[i, 1], vel[i, 2]
        rhoi = rho[i]
        inv_rhoi = 1.0 / rhoi
        gx, gy, gz = gravity[0], gravity[1], gravity[2]
        ax = 0.0
        ay = 0.0
        az = 0.0
        cx, cy, cz = cell_of(xi, yi, zi, origin, inv_cell, dims)
        x0 = max(cx - 1, 0)
        x1 = min(cx + 1, nx - 1)
        for zz in range(max(cz - 1, 0), min(cz + 2, nz)):
            for yy in range(max(cy - 1, 0), min(cy + 2, ny)):
                row = nx * (yy + ny * zz)
                for j in range(cs[row + x0], cs[row + x1 + 1]):
                    dx = xi - pos[j, 0]
                    dy = yi - pos[j, 1]
                    dz = zi - pos[j, 2]
                    r2 = dx * dx + dy * dy + dz * dz
                    if r2 < h2 and j != i:
                        r = math.sqrt(r2)
                        if r <= 0.0:
                            continue
                        inv_rhoj = 1.0 / rho[j]
                        # both forms are symmetric in i, j, so F_ij = -F_ji (momentum)
                        if pressure_form == 1:
                            coef = p[i] * inv_rhoi * inv_rhoi + p[j] * inv_rhoj * inv_rhoj
                        else:
                            coef = 0.5 * (p[i] + p[j]) * inv_rhoi * inv_rhoj
                        coef *= gscale
                        dvx = vxi - vel[j, 0]
                        dvy = vyi - vel[j, 1]
                        dvz = vzi - vel[j, 2]
                        if av > 0.0:
                            coef += artificial_viscosity(dvx * dx + dvy * dy + dvz * dz, r2,
                                                         av, eps_av, rhoi, rho[j])
                        fp = -mass[j] * coef * gradient_factor(r, h, kernel)
                        fv = mu * mass[j] * inv_rhoi * inv_rhoj * viscosity_laplacian(r, h, kernel)
                        ax += fp * dx - fv * dvx
                        ay += fp * dy - fv * dvy
                        az += fp * dz - fv * dvz
                for b in range(bcs[row + x0], bcs[row + x1 + 1]):
                    dx = xi - bpos[b, 0]
                    dy = yi - bpos[b, 1]
                    dz = zi - bpos[b, 2]
                    r2 = dx * dx + dy * dy + dz * dz
                    if r2 < h2:
                        bx, by, bz = boundary_pair_acceleration(
                            dx, dy, dz, r2, vxi - bvel[b, 0], vyi - bvel[b, 1], vzi - bvel[b, 2],
                            bpsi[b], p[i], rhoi, h, kernel, rho0, mu_wall, av_wall,
                            bnrm[b, 0], bnrm[b, 1], bnrm[b, 2], wall_mode, gx, gy, gz, gscale)
                        ax += bx
                        ay += by
                        az += bz
        acc_out[i, 0] = ax + gravity[0]
        acc_out[i, 1] = ay + gravity[1]
        acc_out[i, 2] = az + gravity[2]


@njit(cache=True, parallel=True)
def boundary_reaction(bpos, bvel, bpsi, bnrm, pos, vel, mass, rho, p, cs, origin, inv_cell, dims, h,
                      kernel, rho0, mu_wall, pressure_form, av_wall, wall_mode, gravity, gscale,
                      force_out):
    """Force (K, 3) N the fluid exerts on each (moving) boundary particle.

    Minus the sum over fluid neighbours i of m_i times the pair acceleration of
    :func:`.boundary_akinci2012.boundary_pair_acceleration` -- the very terms
    :func:`accelerations` adds to the fluid, so fluid + boundary momentum balances.
    ``bpos``/``bvel``/``bpsi`` need not be sorted; ``pos`` etc. are the cell-sorted fluid.
    """
    k = bpos.shape[0]
    nx, ny, nz = dims[0], dims[1], dims[2]
    h2 = h * h
    for b in prange(k):
        xb, yb, zb = bpos[b, 0], bpos[b, 1], bpos[b, 2]
        fx = 0.0
        fy = 0.0
        fz = 0.0
        cx, cy, cz = cell_of(xb, yb, zb, origin, inv_cell, dims)
        x0 = max(cx - 1, 0)
        x1 = min(cx + 1, nx - 1)
        for zz in range(max(cz - 1, 0), min(cz + 2, nz)):
            for yy in range(max(cy - 1, 0), min(cy + 2, ny)):
                row = nx * (yy + ny * zz)
                for i in range(cs[row + x0], cs[row + x1 + 1]):
                    dx = pos[i, 0] - xb
                    dy = pos[i, 1] - yb
                    dz = pos[i, 2] - zb
                    r2 = dx * dx + dy * dy + dz * dz
                    if r2 < h2:
                        rhoi = rho[i]
                        bx, by, bz = boundary_pair_acceleration(
                            dx, dy, dz, r2, vel[i, 0] - bvel[b, 0], vel[i, 1] - bvel[b, 1],
                            vel[i, 2] - bvel[b, 2], bpsi[b],
                            p[i], rhoi, h, kernel, rho0, mu_wall, av_wall, bnrm[b, 0], bnrm[b, 1],
                            bnrm[b, 2], wall_mode, gravity[0], gravity[1], gravity[2], gscale)
                        fx -= mass[i] * bx
                        fy -= mass[i] * by
                        fz -= mass[i] * bz
        force_out[b, 0] = fx
        force_out[b, 1] = fy
        force_out[b, 2] = fz


@njit(cache=True, parallel=True)
def kick(vel, acc, active, dt):
    """v += a dt for active particles (symplectic Euler, first half)."""
    for i in prange(vel.shape[0]):
        if active[i]:
            for d in range(3):
                vel[i, d] += acc[i, d] * dt


@njit(cache=True, parallel=True)
def drift(pos, vel, active, dt, lo, hi):
    """x += v dt for active particles, then keep them inside the box [lo, hi] (m).

    The wall model (boundary particles or penalty) should stop particles before the walls; this is
    a safety net that only catches outliers: a particle that would cross a wall is put on it and
    loses its velocity component into the wall (inelastic, never a bounce). Returns the count.
    """
    n = pos.shape[0]
    hits = np.zeros(n, dtype=np.int64)
    for i in prange(n):
        if not active[i]:
            continue
        for d in range(3):
            x = pos[i, d] + vel[i, d] * dt
            if x < lo[d]:
                x = lo[d]
                if vel[i, d] < 0.0:
                    vel[i, d] = 0.0
                hits[i] = 1
            elif x > hi[d]:
                x = hi[d]
                if vel[i, d] > 0.0:
                    vel[i, d] = 0.0
                hits[i] = 1
            pos[i, d] = x
    return hits.sum()


@njit(cache=True)
def extremes(vel, acc, rho):
    """(max |v| m/s, max |a| m/s^2, max rho kg/m^3, any non-finite) over the particles."""
    vmax2 = 0.0
    amax2 = 0.0
    rmax = 0.0
    bad = False
    for i in range(vel.shape[0]):
        v2 = vel[i, 0] ** 2 + vel[i, 1] ** 2 + vel[i, 2] ** 2
        a2 = acc[i, 0] ** 2 + acc[i, 1] ** 2 + acc[i, 2] ** 2
        if not (math.isfinite(v2) and math.isfinite(a2) and math.isfinite(rho[i])):
            bad = True
            continue
        vmax2 = max(vmax2, v2)
        amax2 = max(amax2, a2)
        rmax = max(rmax, rho[i])
    return math.sqrt(vmax2), math.sqrt(amax2), rmax, bad
