"""Divergence-free SPH, Bender & Koschier 2017 ("Divergence-free SPH for incompressible and
viscous fluids", IEEE TVCG 23; first in SCA 2015), the kernels of
:class:`~.solver_dfsph.DFSPHSolver` (``simulate.solver: dfsph``).

Written in the density-ratio form of SPlisHSPlasH's ``TimeStepDFSPH``: rho^_i = rho_i / rho0,
V_j = m_j / rho0 and, for Akinci 2012 boundary particles (:mod:`.boundary_akinci2012`), the
volume psi_b in place of V_j:

* :func:`density_factor` -- rho_i = sum_j m_j W_ij + sum_b rho0 psi_b W_ib (as WCSPH) and the
  DFSPH factor  f_i = -1 / (|sum_j V_j grad W_ij + sum_b psi_b grad W_ib|^2
  + sum_j |V_j grad W_ij|^2)  (0 where the sum vanishes), with the neighbour count;
* :func:`source` -- the residual s_i of one solve: the density-invariant solve's predicted
  compression s_i = max(rho^_i + dt D_i, 1) - 1, or the divergence-free solve's
  s_i = max(D_i, 0) (0 with fewer than :data:`MIN_NEIGHBOURS` neighbours: a free-surface
  particle may expand), with D_i = sum_j V_j v_ij . grad W_ij + sum_b psi_b v_ib . grad W_ib;
* :func:`pressure_kick` -- one Jacobi sweep of either solve: k_i = s_i f_i / dt^q
  (q = 2 density, 1 divergence) and
  v_i += dt [sum_j V_j (k_i + k_j) grad W_ij + k_i sum_b psi_b grad W_ib],
  the symmetric pair form (momentum is conserved between fluid particles); the solver adds k_i
  into kappa_i, the stiffness of the step (m^2/s^2);
* :func:`kappa_kick` -- the same update with a given kappa (the warm start);
* :func:`boundary_reaction` -- the force those pressure kicks put on each moving boundary
  particle, F_b = -sum_i m_i kappa_i psi_b grad W(x_i - x_b), minus the fluid's change of
  momentum from b over the step (the kick from b is dt kappa_i psi_b grad W_ib).

A fluid particle's pressure is p_i = -kappa_i rho_i^2 / rho0 (Pa): the kick above is then
Monaghan's symmetric -sum_j m_j (p_i / rho_i^2 + p_j / rho_j^2) grad W_ij. kappa <= 0 (the
residuals are clamped at 0), so p >= 0 as WCSPH's clamped Tait pressure.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from .kernels import density_kernel, gradient_factor
from .neighbours import cell_of, offset, row_run

#: particles with fewer fluid + boundary neighbours take no part in the divergence solve
#: (SPlisHSPlasH's 3-D value): their neighbourhood is deficient (free surface), and forcing
#: div v = 0 there glues them to the bulk
MIN_NEIGHBOURS = 20

#: :func:`source` modes
DENSITY, DIVERGENCE = 0, 1


@njit(cache=True, parallel=True)
def density_factor(fluid, boundary, grid, phys, factor_out, count_out):
    """Density (kg/m^3) into ``fluid.rho``, the DFSPH factor f_i (dimensionless, <= 0) into
    ``factor_out`` and the fluid + boundary neighbour count into ``count_out`` (N,) int64.

    Bundles as :func:`.wcsph.density_pressure` (``phys``: ``h``, ``kernel``, ``rho0``).
    """
    pos = fluid.pos
    mass = fluid.mass
    rho_out = fluid.rho
    cs = grid.cell_start
    bcs = boundary.cell_start
    bpos = boundary.pos
    bpsi = boundary.psi
    h = phys.h
    kernel = phys.kernel
    rho0 = phys.rho0
    h2 = h * h
    for i in prange(pos.shape[0]):
        xi, yi, zi = pos[i, 0], pos[i, 1], pos[i, 2]
        cx, cy, cz = cell_of(xi, yi, zi, grid.origin, grid.inv_cell, grid.dims)
        rho = 0.0
        gx = 0.0
        gy = 0.0
        gz = 0.0
        g2 = 0.0
        count = 0
        for run in range(9):
            lo, hi = row_run(cs, cx, cy, cz, grid.dims, run)
            for j in range(lo, hi):
                dx, dy, dz, r2 = offset(xi, yi, zi, pos, j)
                if r2 < h2:
                    rho += mass[j] * density_kernel(r2, h, kernel)
                    if j != i:
                        count += 1
                        g = mass[j] / rho0 * gradient_factor(math.sqrt(r2), h, kernel)
                        gx += g * dx
                        gy += g * dy
                        gz += g * dz
                        g2 += g * g * r2
            lo, hi = row_run(bcs, cx, cy, cz, grid.dims, run)
            for b in range(lo, hi):
                dx, dy, dz, r2 = offset(xi, yi, zi, bpos, b)
                if r2 < h2:
                    rho += rho0 * bpsi[b] * density_kernel(r2, h, kernel)
                    count += 1
                    g = bpsi[b] * gradient_factor(math.sqrt(r2), h, kernel)
                    gx += g * dx
                    gy += g * dy
                    gz += g * dz
        rho_out[i] = rho
        s = gx * gx + gy * gy + gz * gz + g2
        factor_out[i] = -1.0 / s if s > 1e-9 else 0.0
        count_out[i] = count


@njit(cache=True, parallel=True)
def source(fluid, boundary, grid, phys, count, dt, mode, out):
    """Residual s_i (dimensionless for ``DENSITY``, 1/s for ``DIVERGENCE``) into ``out``; returns
    its mean over the particles.

    ``fluid.vel`` and ``boundary.vel`` (m/s) give v_ij, ``fluid.rho`` the density, ``count`` the
    neighbour counts of :func:`density_factor`, ``dt`` s the step, ``mode`` :data:`DENSITY` or
    :data:`DIVERGENCE`.
    """
    pos = fluid.pos
    vel = fluid.vel
    mass = fluid.mass
    rho = fluid.rho
    cs = grid.cell_start
    bcs = boundary.cell_start
    bpos = boundary.pos
    bvel = boundary.vel
    bpsi = boundary.psi
    h = phys.h
    kernel = phys.kernel
    rho0 = phys.rho0
    h2 = h * h
    n = pos.shape[0]
    total = 0.0
    for i in prange(n):
        if mode == DIVERGENCE and count[i] < MIN_NEIGHBOURS:
            out[i] = 0.0
            continue
        xi, yi, zi = pos[i, 0], pos[i, 1], pos[i, 2]
        vxi, vyi, vzi = vel[i, 0], vel[i, 1], vel[i, 2]
        cx, cy, cz = cell_of(xi, yi, zi, grid.origin, grid.inv_cell, grid.dims)
        d = 0.0
        for run in range(9):
            lo, hi = row_run(cs, cx, cy, cz, grid.dims, run)
            for j in range(lo, hi):
                dx, dy, dz, r2 = offset(xi, yi, zi, pos, j)
                if r2 < h2 and j != i:
                    g = mass[j] / rho0 * gradient_factor(math.sqrt(r2), h, kernel)
                    d += g * ((vxi - vel[j, 0]) * dx + (vyi - vel[j, 1]) * dy
                              + (vzi - vel[j, 2]) * dz)
            lo, hi = row_run(bcs, cx, cy, cz, grid.dims, run)
            for b in range(lo, hi):
                dx, dy, dz, r2 = offset(xi, yi, zi, bpos, b)
                if r2 < h2:
                    g = bpsi[b] * gradient_factor(math.sqrt(r2), h, kernel)
                    d += g * ((vxi - bvel[b, 0]) * dx + (vyi - bvel[b, 1]) * dy
                              + (vzi - bvel[b, 2]) * dz)
        if mode == DENSITY:
            s = rho[i] / rho0 + dt * d - 1.0
        else:
            s = d
        s = s if s > 0.0 else 0.0
        out[i] = s
        total += s
    return total / max(n, 1)


@njit(cache=True, parallel=True)
def pressure_kick(fluid, boundary, grid, phys, src, factor, dt, inv_dtq, kappa):
    """One Jacobi sweep: k_i = src_i factor_i inv_dtq (m^2/s^2), v_i += dt [sum_j V_j (k_i + k_j)
    grad W_ij + k_i sum_b psi_b grad W_ib] into ``fluid.vel`` and kappa_i += k_i.

    ``inv_dtq`` is 1/dt^2 for the density solve and 1/dt for the divergence solve. Every particle
    reads only the residuals of the sweep before (``src``), never a velocity, so the in-place
    update is the same in any order.
    """
    pos = fluid.pos
    vel = fluid.vel
    mass = fluid.mass
    cs = grid.cell_start
    bcs = boundary.cell_start
    bpos = boundary.pos
    bpsi = boundary.psi
    h = phys.h
    kernel = phys.kernel
    rho0 = phys.rho0
    h2 = h * h
    for i in prange(pos.shape[0]):
        ki = src[i] * factor[i] * inv_dtq
        xi, yi, zi = pos[i, 0], pos[i, 1], pos[i, 2]
        cx, cy, cz = cell_of(xi, yi, zi, grid.origin, grid.inv_cell, grid.dims)
        ax = 0.0
        ay = 0.0
        az = 0.0
        for run in range(9):
            lo, hi = row_run(cs, cx, cy, cz, grid.dims, run)
            for j in range(lo, hi):
                dx, dy, dz, r2 = offset(xi, yi, zi, pos, j)
                if r2 < h2 and j != i:
                    ksum = ki + src[j] * factor[j] * inv_dtq
                    if ksum != 0.0:
                        g = ksum * mass[j] / rho0 * gradient_factor(math.sqrt(r2), h, kernel)
                        ax += g * dx
                        ay += g * dy
                        az += g * dz
            if ki != 0.0:
                lo, hi = row_run(bcs, cx, cy, cz, grid.dims, run)
                for b in range(lo, hi):
                    dx, dy, dz, r2 = offset(xi, yi, zi, bpos, b)
                    if r2 < h2:
                        g = ki * bpsi[b] * gradient_factor(math.sqrt(r2), h, kernel)
                        ax += g * dx
                        ay += g * dy
                        az += g * dz
        vel[i, 0] += dt * ax
        vel[i, 1] += dt * ay
        vel[i, 2] += dt * az
        kappa[i] += ki


def kappa_kick(fluid, boundary, grid, phys, kappa, dt):
    """v_i += dt [sum_j V_j (kappa_i + kappa_j) grad W_ij + kappa_i sum_b psi_b grad W_ib] into
    ``fluid.vel`` (the warm start: last step's stiffness kappa (N,) m^2/s^2 applied at once).

    The sweep of :func:`pressure_kick` with k_i = kappa_i (its ``src`` = kappa, ``factor`` = 1,
    ``inv_dtq`` = 1: x * 1.0 is exact, so the result is the same to the bit); its kappa
    accumulator is a scratch array, since kappa is applied, not updated.
    """
    kappa = np.ascontiguousarray(kappa, dtype=np.float64)
    pressure_kick(fluid, boundary, grid, phys, kappa, np.ones_like(kappa), dt, 1.0,
                  np.zeros_like(kappa))


@njit(cache=True, parallel=True)
def boundary_reaction(moving, fluid, grid, phys, kappa, force_out):
    """Force (K, 3) N of the step's pressure kicks on each moving boundary particle, into
    ``force_out``: F_b = -sum_i m_i kappa_i psi_b grad W(x_i - x_b), kappa (N,) m^2/s^2 the
    stiffness the fluid particles applied this step (both solves together).

    ``moving`` need not be sorted; ``fluid`` and ``grid`` are the cell-sorted fluid.
    """
    pos = fluid.pos
    mass = fluid.mass
    bpos = moving.pos
    bpsi = moving.psi
    cs = grid.cell_start
    h = phys.h
    kernel = phys.kernel
    h2 = h * h
    for b in prange(bpos.shape[0]):
        xb, yb, zb = bpos[b, 0], bpos[b, 1], bpos[b, 2]
        fx = 0.0
        fy = 0.0
        fz = 0.0
        cx, cy, cz = cell_of(xb, yb, zb, grid.origin, grid.inv_cell, grid.dims)
        for run in range(9):
            lo, hi = row_run(cs, cx, cy, cz, grid.dims, run)
            for i in range(lo, hi):
                dx, dy, dz, r2 = offset(pos[i, 0], pos[i, 1], pos[i, 2], bpos, b)
                if r2 < h2:
                    g = mass[i] * kappa[i] * bpsi[b] * gradient_factor(math.sqrt(r2), h, kernel)
                    fx -= g * dx
                    fy -= g * dy
                    fz -= g * dz
        force_out[b, 0] = fx
        force_out[b, 1] = fy
        force_out[b, 2] = fz
