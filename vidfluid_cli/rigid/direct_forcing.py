"""Fluid–solid contact impulses by direct forcing (method.md §6, the seed paper's §5.2).

A fluid particle A and a solid particle B touch when |x_A − x_B| < 2R. With n = (x_A − x_B)/|·|,
the contact point x_c = x_B + R n on body o, and the relative velocity v_r = v_A − v_c,
v_c = v_o + ω × (x_c − x_o), the target change of v_r is

    v_t = β [v_r − (v_r·n) n] − v_r          (cancel the normal part, keep β of the tangential)

and the impulse J = K⁻¹ v_t with the contact's inverse effective mass

    K = (1/m_A + 1/M) E − [r]× I⁻¹ [r]×,     r = x_c − x_o,  I⁻¹ the world inverse inertia TENSOR

(the paper writes a scalar I = m_s Σ qᵀq: half the trace, 1.5x the moment even of a sphere).
+J goes to the fluid particle, −J to the body (force −J/Δt, torque r × (−J)/Δt), so linear
momentum balances exactly.

Two choices that the paper leaves open, made here and tested:

* Only approaching contacts (v_r·n < 0) are corrected. Cancelling the normal velocity of a fluid
  particle that is already leaving would glue it to the body ("sticking").
* All contacts of one step are solved at once against the body's velocity at the start of the
  pass (a Jacobi sweep, which parallelises). A body with n_o simultaneous contacts would then take
  n_o full impulses computed each as if it were alone and overshoot when it is light; each contact
  therefore sees the body's mass and inertia split n_o ways (K with n_o/M and n_o I⁻¹, "mass
  splitting", Tonge et al. 2012). With one contact this is exactly the formula above.

And one departure, the stage's default (``dt`` and ``min_gap``, ``simulate.forcing_gap``): a
speculative contact. Only an approach that would bring the pair closer than ``min_gap`` within
the sub-step is corrected, and only down to that bound, v_t = β [v_r − (v_r·n) n] − a n − v_r
with a = (d − min_gap)/Δt ≥ 0. The paper's rule (a = 0 for every approaching pair within 2R)
makes every fluid particle beside a body, at rest included, a perfectly inelastic contact:
measured, it damped a dropped ball's plunge and pushed floating bodies up (docs/rigid.md).
"""
from __future__ import annotations

import numba
import numpy as np
from numba import njit, prange

from ..grid import CellGrid, bin_points, cell_of, in_reach, offset, row_run

#: Cells per solid particle allowed in the contact grid (a dense grid over the solids' bounding
#: box; past it the cell grows, which stays exact but scans more particles).
_CELLS_PER_SOLID = 64


@njit(cache=True, inline="always")
def _solve3(k, b):
    """Solve the 3×3 system k x = b (k symmetric positive definite) by Cramer's rule."""
    a00, a01, a02 = k[0, 0], k[0, 1], k[0, 2]
    a10, a11, a12 = k[1, 0], k[1, 1], k[1, 2]
    a20, a21, a22 = k[2, 0], k[2, 1], k[2, 2]
    c00 = a11 * a22 - a12 * a21
    c01 = a12 * a20 - a10 * a22
    c02 = a10 * a21 - a11 * a20
    det = a00 * c00 + a01 * c01 + a02 * c02
    inv = 1.0 / det
    x0 = (b[0] * c00 + b[1] * (a02 * a21 - a01 * a22) + b[2] * (a01 * a12 - a02 * a11)) * inv
    x1 = (b[0] * c01 + b[1] * (a00 * a22 - a02 * a20) + b[2] * (a02 * a10 - a00 * a12)) * inv
    x2 = (b[0] * c02 + b[1] * (a01 * a20 - a00 * a21) + b[2] * (a00 * a11 - a01 * a10)) * inv
    return x0, x1, x2


@njit(cache=True)
def _contacts(fpos, fvel, fmass, spos, sbody, bpos, bvel, bomega, bmass, biinv, radius, beta,
              min_gap, inv_dt, origin, inv_cell, dims, cs, split, a0, a1, out_imp, out_ang,
              out_cnt, apply):
    """Contacts of fluid particles a0..a1 (one chunk). With ``apply`` False only counts them.

    ``spos``, ``sbody`` are the solid particles sorted by cell of the grid (origin, inv_cell,
    dims) with cell starts ``cs``; the cell is >= 2R. A contact at distance d is corrected when
    its normal relative velocity vn < -max(d - min_gap, 0) inv_dt, to exactly that bound
    (``inv_dt`` = 0: every approaching contact, to vn = 0).
    """
    two_r = 2.0 * radius
    two_r2 = two_r * two_r
    k = np.empty((3, 3))
    tmp = np.empty((3, 3))
    sk = np.zeros((3, 3))
    vt = np.empty(3)
    for a in range(a0, a1):
        xa = fpos[a, 0]
        ya = fpos[a, 1]
        za = fpos[a, 2]
        # a fluid particle beyond the solids' box grown by one cell touches none of them
        if not in_reach(xa, ya, za, origin, inv_cell, dims):
            continue
        ma = fmass[a] if fmass.shape[0] > 1 else fmass[0]
        cx, cy, cz = cell_of(xa, ya, za, origin, inv_cell, dims)
        for row in range(9):
            lo, hi = row_run(cs, cx, cy, cz, dims, row)
            for b in range(lo, hi):
                dx, dy, dz, d2 = offset(xa, ya, za, spos, b)
                if d2 >= two_r2 or d2 < 1e-30:
                    continue
                d = np.sqrt(d2)
                nx = dx / d
                ny = dy / d
                nz = dz / d
                o = sbody[b]
                # r = x_c - x_o with x_c = x_B + R n
                rx = spos[b, 0] + radius * nx - bpos[o, 0]
                ry = spos[b, 1] + radius * ny - bpos[o, 1]
                rz = spos[b, 2] + radius * nz - bpos[o, 2]
                wx, wy, wz = bomega[o, 0], bomega[o, 1], bomega[o, 2]
                vcx = bvel[o, 0] + wy * rz - wz * ry
                vcy = bvel[o, 1] + wz * rx - wx * rz
                vcz = bvel[o, 2] + wx * ry - wy * rx
                vrx = fvel[a, 0] - vcx
                vry = fvel[a, 1] - vcy
                vrz = fvel[a, 2] - vcz
                vn = vrx * nx + vry * ny + vrz * nz
                # the approach the gap down to min_gap allows in this sub-step (0: none)
                allowed = max(d - min_gap, 0.0) * inv_dt
                if vn >= -allowed:
                    continue
                if not apply:
                    out_cnt[o] += 1
                    continue
                ns = split[o]
                # v_t = beta (v_r - vn n) - allowed n - v_r
                vt[0] = beta * (vrx - vn * nx) - allowed * nx - vrx
                vt[1] = beta * (vry - vn * ny) - allowed * ny - vry
                vt[2] = beta * (vrz - vn * nz) - allowed * nz - vrz
                # K = (1/mA + ns/M) E - ns [r]x Iinv [r]x
                inv_m = 1.0 / ma + ns / bmass[o]
                sk[0, 1] = -rz
                sk[0, 2] = ry
                sk[1, 0] = rz
                sk[1, 2] = -rx
                sk[2, 0] = -ry
                sk[2, 1] = rx
                for p in range(3):
                    for q in range(3):
                        acc = 0.0
                        for m in range(3):
                            acc += sk[p, m] * biinv[o, m, q]
                        tmp[p, q] = acc
                for p in range(3):
                    for q in range(3):
                        acc = 0.0
                        for m in range(3):
                            acc += tmp[p, m] * sk[m, q]
                        k[p, q] = -ns * acc
                    k[p, p] += inv_m
                jx, jy, jz = _solve3(k, vt)
                fvel[a, 0] += jx / ma
                fvel[a, 1] += jy / ma
                fvel[a, 2] += jz / ma
                out_imp[o, 0] -= jx
                out_imp[o, 1] -= jy
                out_imp[o, 2] -= jz
                # r x (-J)
                out_ang[o, 0] -= ry * jz - rz * jy
                out_ang[o, 1] -= rz * jx - rx * jz
                out_ang[o, 2] -= rx * jy - ry * jx
                out_cnt[o] += 1


@njit(cache=True, parallel=True)
def _direct_forcing(fpos, fvel, fmass, spos, sbody, bpos, bvel, bomega, bmass, biinv, radius,
                    beta, min_gap, inv_dt, origin, inv_cell, dims, cs, nchunk):
    nb = bpos.shape[0]
    n = fpos.shape[0]
    imp = np.zeros((nchunk, nb, 3))
    ang = np.zeros((nchunk, nb, 3))
    cnt = np.zeros((nchunk, nb), np.int64)
    size = (n + nchunk - 1) // nchunk
    ones = np.ones(nb)
    # pass 1: count the contacts to correct per body (for the mass splitting)
    for t in prange(nchunk):
        _contacts(fpos, fvel, fmass, spos, sbody, bpos, bvel, bomega, bmass, biinv, radius, beta,
                  min_gap, inv_dt, origin, inv_cell, dims, cs, ones, t * size,
                  min(n, (t + 1) * size), imp[t], ang[t], cnt[t], False)
    split = np.maximum(cnt.sum(axis=0), 1).astype(np.float64)
    cnt[:] = 0
    for t in prange(nchunk):
        _contacts(fpos, fvel, fmass, spos, sbody, bpos, bvel, bomega, bmass, biinv, radius, beta,
                  min_gap, inv_dt, origin, inv_cell, dims, cs, split, t * size,
                  min(n, (t + 1) * size), imp[t], ang[t], cnt[t], True)
    return imp.sum(axis=0), ang.sum(axis=0), cnt.sum(axis=0)


def direct_forcing(fluid_position, fluid_velocity, fluid_mass, solid_position, solid_body,
                   body_position, body_velocity, body_omega, body_mass, body_inertia_inv, *,
                   radius: float, beta: float, dt: float | None = None,
                   min_gap: float | None = None):
    """Apply the contact impulses of method.md §6 to the fluid, return the bodies' reaction.

    Parameters
    ----------
    fluid_position : (N, 3) float64
        Fluid particle positions, m.
    fluid_velocity : (N, 3) float64
        Fluid velocities, m/s; changed in place by +J/m_A per contact.
    fluid_mass : (N,) or (1,) float64
        Fluid particle masses, kg (one value for all when of length 1).
    solid_position : (K, 3) float64
        Solid particle positions, m.
    solid_body : (K,) int64
        Body index of each solid particle.
    body_position, body_velocity, body_omega : (B, 3) float64
        Centre of mass (m), velocity (m/s), angular velocity (rad/s, world).
    body_mass : (B,) float64
        kg.
    body_inertia_inv : (B, 3, 3) float64
        World inverse inertia tensors, 1/(kg m²).
    radius : float
        Particle radius R, m (contact distance 2R).
    beta : float
        Share of the tangential relative velocity kept, in [0, 1] (paper 0.5).
    dt, min_gap : float, optional
        The sub-step (s) and the closest centre distance (m) a fluid particle may come to a
        solid particle: a contact at distance d is corrected only when its normal approach would
        take it below ``min_gap`` within ``dt``, and then to exactly that bound (a speculative
        contact). Both None (default): the paper's rule, every approaching contact within 2R is
        brought to zero normal relative velocity.

    Returns
    -------
    impulse : (B, 3) float64
        Σ −J on each body, N s (divide by Δt for the force).
    angular_impulse : (B, 3) float64
        Σ r × (−J) about each centre of mass, N m s.
    contacts : (B,) int64
        Number of corrected contacts per body.
    """
    if radius <= 0:
        raise ValueError(f"radius = {radius} must be > 0")
    if (dt is None) != (min_gap is None):
        raise ValueError("direct_forcing: give both dt and min_gap, or neither")
    inv_dt = 0.0 if dt is None else 1.0 / float(dt)
    gap = 0.0 if min_gap is None else float(min_gap)
    fm = np.atleast_1d(np.asarray(fluid_mass, dtype=np.float64))
    nb = len(body_mass)
    if len(solid_position) == 0 or len(fluid_position) == 0:
        return np.zeros((nb, 3)), np.zeros((nb, 3)), np.zeros(nb, np.int64)
    nchunk = max(1, min(4 * numba.get_num_threads(), len(fluid_position) // 256 + 1))
    spos = np.ascontiguousarray(solid_position, dtype=np.float64).reshape(-1, 3)
    # the solids are few next to the fluid: a grid over their bounding box, cells of 2R
    grid = CellGrid.around(spos, 2.0 * radius, grow=True, max_cells_per_point=_CELLS_PER_SOLID)
    order, cs = bin_points(spos, grid)
    return _direct_forcing(np.ascontiguousarray(fluid_position, dtype=np.float64),
                           fluid_velocity, fm, np.ascontiguousarray(spos[order]),
                           np.ascontiguousarray(np.asarray(solid_body, np.int64)[order]),
                           np.ascontiguousarray(body_position, dtype=np.float64),
                           np.ascontiguousarray(body_velocity, dtype=np.float64),
                           np.ascontiguousarray(body_omega, dtype=np.float64),
                           np.ascontiguousarray(body_mass, dtype=np.float64),
                           np.ascontiguousarray(body_inertia_inv, dtype=np.float64),
                           float(radius), float(beta), gap, inv_dt, grid.origin,
                           grid.inv_cell, grid.dims, cs, nchunk)
