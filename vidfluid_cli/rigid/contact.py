"""Solid–wall contact with the domain box and solid–solid contact between bodies.

Both are impulse based (projected Gauss–Seidel over the contact points, Coulomb friction,
restitution e) followed by a position projection that removes the penetration, so that a body can
neither tunnel through a wall or another body nor stay stuck in it. Contacts are detected on the
bodies' particles: a particle of radius R touches a wall when its centre is closer than R to it,
and two particles of different bodies touch when their centres are closer than 2R.

The impulses act only on the bodies (walls are immovable; solid–solid impulses are equal and
opposite, so two colliding bodies conserve their total linear momentum). A fixed or scripted
solid (:mod:`.kinematic`) enters a pair with zero inverse mass and inertia: the other body takes
the whole impulse and the whole position correction.
"""
from __future__ import annotations

import numpy as np
from numba import njit

from ..grid import CellGrid, bin_points, cell_of, in_reach, row_run

#: Cells per particle allowed in the contact grid over body b's particles (see direct_forcing).
_CELLS_PER_SOLID = 64


@njit(cache=True)
def _pgs(n_iter, r_a, r_b, normal, inv_ma, iinv_a, inv_mb, iinv_b, va, wa, vb, wb, friction,
         restitution):
    """Projected Gauss–Seidel over contacts between body a and body b (or a wall: inv_mb = 0).

    r_a, r_b : (C, 3) contact points relative to the centres of mass; normal (C, 3) points from b
    into a. va, wa, vb, wb : (3,) velocities, updated in place. Returns the total impulse on a.
    """
    c = normal.shape[0]
    jn = np.zeros(c)
    jt = np.zeros((c, 3))
    vn0 = np.empty(c)
    total = np.zeros(3)
    for i in range(c):
        rel = np.empty(3)
        for k in range(3):
            rel[k] = va[k] - vb[k]
        rel += np.cross(wa, r_a[i]) - np.cross(wb, r_b[i])
        vn0[i] = rel @ normal[i]
    for _ in range(n_iter):
        for i in range(c):
            n = normal[i]
            rel = va + np.cross(wa, r_a[i]) - vb - np.cross(wb, r_b[i])
            vn = rel @ n
            # inverse effective masses along a unit direction u: 1/ma + 1/mb + ((I⁻¹ (r×u)) × r)·u
            ran = np.cross(r_a[i], n)
            rbn = np.cross(r_b[i], n)
            kn = inv_ma + inv_mb + (np.cross(iinv_a @ ran, r_a[i]) @ n) + (
                np.cross(iinv_b @ rbn, r_b[i]) @ n)
            target = -restitution * vn0[i] if vn0[i] < 0.0 else 0.0
            dj = (target - vn) / kn
            new = max(jn[i] + dj, 0.0)
            dj = new - jn[i]
            jn[i] = new
            imp = dj * n
            # tangential: cancel the sliding velocity within the friction cone
            vt = rel - vn * n
            speed = np.sqrt(vt @ vt)
            if speed > 1e-12 and friction > 0.0:
                t = vt / speed
                rat = np.cross(r_a[i], t)
                rbt = np.cross(r_b[i], t)
                kt = inv_ma + inv_mb + (np.cross(iinv_a @ rat, r_a[i]) @ t) + (
                    np.cross(iinv_b @ rbt, r_b[i]) @ t)
                want = jt[i] - (speed / kt) * t
                lim = friction * jn[i]
                mag = np.sqrt(want @ want)
                if mag > lim:
                    want = want * (lim / mag)
                imp = imp + (want - jt[i])
                jt[i] = want
            va += imp * inv_ma
            wa += iinv_a @ np.cross(r_a[i], imp)
            vb -= imp * inv_mb
            wb -= iinv_b @ np.cross(r_b[i], imp)
            total += imp
    return total


def wall_contacts(positions: np.ndarray, com: np.ndarray, domain_min: np.ndarray,
                  domain_max: np.ndarray, radius: float, *, open_top: bool = True):
    """Contacts of a body's particles with the walls of the domain box.

    Parameters
    ----------
    positions : (K, 3) array
        World positions of the body's (shell) particles, m.
    com : (3,) array
        Centre of mass, m.
    domain_min, domain_max : (3,) arrays
        The box, m.
    radius : float
        Particle radius R, m.
    open_top : bool
        The top face (Z = domain_max[2]) is not a wall (the box is a tank open to the air).

    Returns
    -------
    r : (C, 3) contact points relative to ``com``, m
    normal : (C, 3) wall normals pointing into the domain
    shift : (3,) translation that removes the deepest penetration of every wall, m
    """
    rs, ns = [], []
    shift = np.zeros(3)
    for axis in range(3):
        for sign, plane in ((1.0, domain_min[axis]), (-1.0, domain_max[axis])):
            if sign < 0 and axis == 2 and open_top:
                continue
            depth = sign * (plane - positions[:, axis]) + radius
            hit = depth > 0
            if not hit.any():
                continue
            shift[axis] += sign * float(depth[hit].max())
            p = positions[hit].copy()
            p[:, axis] = plane  # the touching point lies on the wall
            n = np.zeros((len(p), 3))
            n[:, axis] = sign
            rs.append(p - com)
            ns.append(n)
    if not rs:
        return np.zeros((0, 3)), np.zeros((0, 3)), shift
    return np.concatenate(rs), np.concatenate(ns), shift


@njit(cache=True)
def _pair_contacts(pa, pb, radius, origin, inv_cell, dims, cs):
    """Particle pairs (i in pa, j in pb) closer than 2R: midpoints, normals b→a, depths.

    ``pb`` is sorted by cell of the grid (origin, inv_cell, dims; cell >= 2R), ``cs`` its cell
    starts.
    """
    two_r = 2.0 * radius
    cap = 64
    mid = np.empty((cap, 3))
    nrm = np.empty((cap, 3))
    dep = np.empty(cap)
    c = 0
    for i in range(pa.shape[0]):
        if not in_reach(pa[i, 0], pa[i, 1], pa[i, 2], origin, inv_cell, dims):
            continue
        cx, cy, cz = cell_of(pa[i, 0], pa[i, 1], pa[i, 2], origin, inv_cell, dims)
        for r in range(9):
            lo, hi = row_run(cs, cx, cy, cz, dims, r)
            for j in range(lo, hi):
                d = pa[i] - pb[j]
                dist = np.sqrt(d @ d)
                if dist >= two_r or dist < 1e-12:
                    continue
                if c == cap:
                    cap *= 2
                    mid2 = np.empty((cap, 3))
                    nrm2 = np.empty((cap, 3))
                    dep2 = np.empty(cap)
                    mid2[:c] = mid[:c]
                    nrm2[:c] = nrm[:c]
                    dep2[:c] = dep[:c]
                    mid, nrm, dep = mid2, nrm2, dep2
                mid[c] = 0.5 * (pa[i] + pb[j])
                nrm[c] = d / dist
                dep[c] = two_r - dist
                c += 1
    return mid[:c], nrm[:c], dep[:c]


def solid_contacts(pa: np.ndarray, pb: np.ndarray, radius: float):
    """Contacts between the particles of two bodies (world, m): midpoints, normals b→a, depths.

    Returns
    -------
    points : (C, 3) m
    normal : (C, 3) unit, from body b into body a
    depth : (C,) overlap 2R − |x_a − x_b|, m
    """
    if len(pa) == 0 or len(pb) == 0:
        return np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0)
    pb = np.ascontiguousarray(pb, dtype=np.float64).reshape(-1, 3)
    grid = CellGrid.around(pb, 2.0 * radius, grow=True, max_cells_per_point=_CELLS_PER_SOLID)
    order, cs = bin_points(pb, grid)
    return _pair_contacts(np.ascontiguousarray(pa, dtype=np.float64),
                          np.ascontiguousarray(pb[order]), float(radius), grid.origin,
                          grid.inv_cell, grid.dims, cs)


def resolve_wall(body, positions, domain_min, domain_max, radius, *, friction=0.4,
                 restitution=0.0, iterations=8, open_top=True) -> np.ndarray:
    """Stop ``body`` from entering the walls of the domain box; returns the impulse, N s.

    ``positions`` are the body's shell particles (world, m). The body is moved out of the wall
    (position projection) and its velocity changed by a PGS contact solve.
    """
    r, n, shift = wall_contacts(positions, body.position, domain_min, domain_max, radius,
                                open_top=open_top)
    if len(r) == 0:
        return np.zeros(3)
    body.position += shift
    v = body.velocity.copy()
    w = body.angular_velocity.copy()
    iinv = body.inertia_world_inv()
    zero3 = np.zeros(3)
    imp = _pgs(iterations, np.ascontiguousarray(r), np.zeros_like(r), np.ascontiguousarray(n),
               1.0 / body.mass, iinv, 0.0, np.zeros((3, 3)), v, w, zero3.copy(), zero3.copy(),
               float(friction), float(restitution))
    body.velocity = v
    body.set_angular_velocity(w)
    return imp


def resolve_pair(a, b, pa, pb, radius, *, friction=0.4, restitution=0.0,
                 iterations=8) -> np.ndarray:
    """Solid–solid contact of bodies ``a`` and ``b`` (shell particles ``pa``, ``pb``, world m).

    Equal and opposite impulses (total linear momentum of the pair is unchanged) and a position
    projection that separates them along the mean contact normal, split by inverse mass.
    Returns the impulse on ``a``, N s.
    """
    inv_a, inv_b = a.inverse_mass, b.inverse_mass
    if inv_a + inv_b == 0.0:
        return np.zeros(3)  # two fixed or scripted solids: neither gives way
    pts, n, depth = solid_contacts(pa, pb, radius)
    if len(pts) == 0:
        return np.zeros(3)
    # Position projection: move the bodies apart along the mean contact normal until every
    # pair just touches (the shift a pair of normal n needs is depth / (n . mean_n)); a few
    # passes, since the contact set changes as they separate.
    ca, cb = a.position.copy(), b.position.copy()
    d_n, d_depth = n, depth
    for _ in range(4):
        mean_n = d_n.sum(axis=0)
        norm = np.linalg.norm(mean_n)
        if norm < 1e-12:
            break
        mean_n /= norm
        sep = float(np.max(d_depth / np.maximum(d_n @ mean_n, 0.2)))
        a.position += mean_n * sep * inv_a / (inv_a + inv_b)
        b.position -= mean_n * sep * inv_b / (inv_a + inv_b)
        p_a, p_b = pa + (a.position - ca), pb + (b.position - cb)
        _, d_n, d_depth = solid_contacts(p_a, p_b, radius)
        keep = d_depth > 1e-3 * 2.0 * radius
        d_n, d_depth = d_n[keep], d_depth[keep]
        if len(d_depth) == 0:
            break
    va, wa = a.velocity.copy(), a.angular_velocity.copy()
    vb, wb = b.velocity.copy(), b.angular_velocity.copy()
    imp = _pgs(iterations, np.ascontiguousarray(pts - a.position),
               np.ascontiguousarray(pts - b.position), np.ascontiguousarray(n), inv_a,
               a.contact_inertia_inv(), inv_b, b.contact_inertia_inv(), va, wa, vb, wb,
               float(friction), float(restitution))
    # a kinematic body (inverse mass and inertia zero) keeps its prescribed velocity
    for body, v, w in ((a, va, wa), (b, vb, wb)):
        if not body.kinematic:
            body.velocity = v
            body.set_angular_velocity(w)
    return imp
