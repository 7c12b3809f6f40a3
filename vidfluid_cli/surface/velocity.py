"""The particles' velocity carried onto the vertices of the surface meshed from them.

Why: a renderer blurs a moving mesh along per-vertex velocities (USD's ``velocities``), and a
marching-cubes surface has a new topology every frame, so the blur cannot come from matching
vertices across frames; it has to come from the particles the surface was built from.

The vertex velocity is the particles' velocity averaged with the same kernel as the surface field
(:mod:`vidfluid_cli.surface.field`, Zhu & Bridson 2005),

    v(x) = sum_i w_i v_i / sum_i w_i,    w_i = k(|x - x_i| / h),    k(s) = max(0, 1 - s^2)^3,

over the particles within h of x (found through a cell list of cell size h); a vertex with none
of them inside h (it cannot happen for a surface meshed with the same h, but a caller may pass
another) takes its nearest particle's velocity. World metres and m/s throughout (method.md §0).
"""
from __future__ import annotations

import numpy as np
from numba import njit, prange
from scipy.spatial import cKDTree


@njit(cache=True, parallel=True)
def _kernel_average(verts, pos, vel, cell_start, dims, origin, h, out, found):
    """out[v] = sum w v / sum w over the particles within h of vertex v (found[v] = any).

    ``pos``/``vel`` are sorted by cell of a grid of cell size h from ``origin`` with ``dims``
    cells (x slowest); cell c holds rows ``cell_start[c]:cell_start[c + 1]``.
    """
    h2 = h * h
    for v in prange(verts.shape[0]):
        cx = min(max(int(np.floor((verts[v, 0] - origin[0]) / h)), 0), dims[0] - 1)
        cy = min(max(int(np.floor((verts[v, 1] - origin[1]) / h)), 0), dims[1] - 1)
        cz = min(max(int(np.floor((verts[v, 2] - origin[2]) / h)), 0), dims[2] - 1)
        wsum = 0.0
        ax = 0.0
        ay = 0.0
        az = 0.0
        for i in range(max(cx - 1, 0), min(cx + 2, dims[0])):
            for j in range(max(cy - 1, 0), min(cy + 2, dims[1])):
                for k in range(max(cz - 1, 0), min(cz + 2, dims[2])):
                    cell = (i * dims[1] + j) * dims[2] + k
                    for p in range(cell_start[cell], cell_start[cell + 1]):
                        dx = verts[v, 0] - pos[p, 0]
                        dy = verts[v, 1] - pos[p, 1]
                        dz = verts[v, 2] - pos[p, 2]
                        d2 = dx * dx + dy * dy + dz * dz
                        if d2 < h2:
                            s = 1.0 - d2 / h2
                            w = s * s * s
                            wsum += w
                            ax += w * vel[p, 0]
                            ay += w * vel[p, 1]
                            az += w * vel[p, 2]
        if wsum > 0.0:
            out[v, 0] = ax / wsum
            out[v, 1] = ay / wsum
            out[v, 2] = az / wsum
            found[v] = True


def vertex_velocity(vertices: np.ndarray, positions: np.ndarray, velocities: np.ndarray, *,
                    kernel_radius: float) -> np.ndarray:
    """Kernel-weighted particle velocity at each vertex.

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
    # a cell list of cell size h: a vertex's particles within h lie in its 27 cells
    origin = positions.min(axis=0)
    dims = (np.floor((positions.max(axis=0) - origin) / h).astype(np.int64) + 1)
    idx = np.minimum(((positions - origin) / h).astype(np.int64), dims - 1)
    cell = (idx[:, 0] * dims[1] + idx[:, 1]) * dims[2] + idx[:, 2]
    order = np.argsort(cell, kind="stable")
    cell_start = np.searchsorted(cell[order], np.arange(int(np.prod(dims)) + 1))
    found = np.zeros(len(vertices), np.bool_)
    _kernel_average(vertices, positions[order], velocities[order], cell_start, dims, origin, h,
                    out, found)
    if not found.all():
        _, nearest = cKDTree(positions).query(vertices[~found], k=1)
        out[~found] = velocities[nearest]
    return out.astype(np.float32)
