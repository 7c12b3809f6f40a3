"""The particles' velocity carried onto the vertices of the surface meshed from them.

Why: a renderer blurs a moving mesh along per-vertex velocities (USD's ``velocities``), and a
marching-cubes surface has a new topology every frame, so the blur cannot come from matching
vertices across frames; it has to come from the particles the surface was built from.

The velocity is the particles' velocity averaged with the same kernel as the surface field
(:mod:`vidfluid_cli.surface.field`, Zhu & Bridson 2005) at the nodes of a grid of spacing h/2,

    u(n) = sum_i w_i v_i / sum_i w_i,    w_i = k(|x_n - x_i| / h),    k(s) = max(0, 1 - s^2)^3,

and interpolated trilinearly to each vertex from the nodes of its grid cell that have a particle
within h (their trilinear weights renormalised). A uniform flow is carried exactly, and a linear
one wherever the particles sit symmetrically about the nodes (a lattice's interior).

Why nodes and not the average at each vertex itself: a marching-cubes surface has about three
vertices per particle, and gathering the ~90 candidates of each vertex's 27 cells was 12 ms of
the demo's 16 ms per frame of USD export; splatting each particle onto the ~34 nodes within h and
interpolating costs a third of that (2.8x less, one thread). The node average differs from the
per-vertex one by 7 % RMS of the speed on the demo (h = 3R) -- a motion-blur vector, not a
measurement.

A vertex with no such node (it cannot happen for a surface meshed with the same h, but a caller
may pass another) takes its nearest particle's velocity. World metres and m/s throughout
(method.md §0).
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

#: grid nodes per kernel radius h (node spacing h / NODES_PER_H); 3 halves the difference from
#: the per-vertex average and doubles the cost
NODES_PER_H = 2


@njit(cache=True)
def _splat_velocity(pos, vel, origin, cell, h, acc):
    """acc[n] += (w, w vx, w vy, w vz) of every particle within h of node n.

    Serial: ~34 nodes per particle, about 1.5 ms for the demo's 8.6k particles, less than a
    parallel loop's start-up on a busy machine.
    """
    nx, ny, nz = acc.shape[0], acc.shape[1], acc.shape[2]
    h2 = h * h
    reach = int(math.ceil(h / cell))
    for p in range(pos.shape[0]):
        qx = pos[p, 0] - origin[0]
        qy = pos[p, 1] - origin[1]
        qz = pos[p, 2] - origin[2]
        ci = int(math.floor(qx / cell + 0.5))
        cj = int(math.floor(qy / cell + 0.5))
        ck = int(math.floor(qz / cell + 0.5))
        for i in range(max(ci - reach, 0), min(ci + reach + 1, nx)):
            dx = i * cell - qx
            for j in range(max(cj - reach, 0), min(cj + reach + 1, ny)):
                dy = j * cell - qy
                dxy = dx * dx + dy * dy
                if dxy >= h2:
                    continue
                for k in range(max(ck - reach, 0), min(ck + reach + 1, nz)):
                    dz = k * cell - qz
                    d2 = dxy + dz * dz
                    if d2 < h2:
                        s = 1.0 - d2 / h2
                        w = s * s * s
                        acc[i, j, k, 0] += w
                        acc[i, j, k, 1] += w * vel[p, 0]
                        acc[i, j, k, 2] += w * vel[p, 1]
                        acc[i, j, k, 3] += w * vel[p, 2]


@njit(cache=True)
def _interpolate(verts, origin, cell, acc, out, found):
    """out[v] = trilinear interpolation of the node averages acc[..., 1:] / acc[..., 0] over the
    nodes of v's cell with acc[..., 0] > 0 (weights renormalised); found[v] = any such node."""
    nx, ny, nz = acc.shape[0], acc.shape[1], acc.shape[2]
    for v in range(verts.shape[0]):
        fx = (verts[v, 0] - origin[0]) / cell
        fy = (verts[v, 1] - origin[1]) / cell
        fz = (verts[v, 2] - origin[2]) / cell
        i0 = int(math.floor(fx))
        j0 = int(math.floor(fy))
        k0 = int(math.floor(fz))
        tx = fx - i0
        ty = fy - j0
        tz = fz - k0
        wsum = 0.0
        ax = 0.0
        ay = 0.0
        az = 0.0
        for a in range(2):
            i = i0 + a
            if i < 0 or i >= nx:
                continue
            wa = tx if a == 1 else 1.0 - tx
            for b in range(2):
                j = j0 + b
                if j < 0 or j >= ny:
                    continue
                wb = wa * (ty if b == 1 else 1.0 - ty)
                for c in range(2):
                    k = k0 + c
                    if k < 0 or k >= nz or acc[i, j, k, 0] <= 0.0:
                        continue
                    wt = wb * (tz if c == 1 else 1.0 - tz)
                    share = wt / acc[i, j, k, 0]
                    wsum += wt
                    ax += share * acc[i, j, k, 1]
                    ay += share * acc[i, j, k, 2]
                    az += share * acc[i, j, k, 3]
        if wsum > 1e-12:
            out[v, 0] = ax / wsum
            out[v, 1] = ay / wsum
            out[v, 2] = az / wsum
            found[v] = True


def vertex_velocity(vertices: np.ndarray, positions: np.ndarray, velocities: np.ndarray, *,
                    kernel_radius: float) -> np.ndarray:
    """Kernel-weighted particle velocity at each vertex (through the nodes of a grid of h/2).

    Parameters
    ----------
    vertices : (V, 3) float array
        Mesh vertices, world m.
    positions : (N, 3) float array
        Particle positions, world m.
    velocities : (N, 3) float array
        Particle velocities, m/s.
    kernel_radius : float
        Support h of the averaging kernel, m (the surface field's ``kernel_radius``).

    Returns
    -------
    (V, 3) float32 array
        m/s; zeros when there are no particles.

    Notes
    -----
    The grid's node (0, 0, 0) sits at the particles' lowest corner minus h, its spacing is
    ``h / NODES_PER_H``, and it reaches h beyond their highest corner.
    """
    vertices = np.ascontiguousarray(vertices, dtype=np.float64).reshape(-1, 3)
    positions = np.ascontiguousarray(positions, dtype=np.float64).reshape(-1, 3)
    velocities = np.ascontiguousarray(velocities, dtype=np.float64).reshape(-1, 3)
    if len(positions) != len(velocities):
        raise ValueError(f"{len(positions)} positions but {len(velocities)} velocities")
    h = float(kernel_radius)
    if not (np.isfinite(h) and h > 0):
        raise ValueError(f"kernel_radius = {kernel_radius} must be a positive number")
    out = np.zeros((len(vertices), 3), np.float64)
    if len(vertices) == 0 or len(positions) == 0:
        return out.astype(np.float32)
    cell = h / NODES_PER_H
    by_axis = np.ascontiguousarray(positions.T)  # min/max along a contiguous axis: 10x faster
    origin = by_axis.min(axis=1) - h
    dims = np.floor((by_axis.max(axis=1) + h - origin) / cell).astype(np.int64) + 2
    acc = np.zeros((int(dims[0]), int(dims[1]), int(dims[2]), 4), np.float64)
    _splat_velocity(positions, velocities, origin, cell, h, acc)
    found = np.zeros(len(vertices), np.bool_)
    _interpolate(vertices, origin, cell, acc, out, found)
    if not found.all():
        # imported here: scipy.spatial is 0.2 s of the USD writer process's start, and a
        # surface meshed with the same h never gets here
        from scipy.spatial import cKDTree
        _, nearest = cKDTree(positions).query(vertices[~found], k=1)
        out[~found] = velocities[nearest]
    return out.astype(np.float32)
