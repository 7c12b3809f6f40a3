"""The particles' velocity carried onto the vertices of the surface meshed from them.

Why: a renderer blurs a moving mesh along per-vertex velocities (USD's ``velocities``), and a
marching-cubes surface has a new topology every frame, so the blur cannot come from matching
vertices across frames; it has to come from the particles the surface was built from.

The vertex velocity is the particles' velocity averaged with the same kernel as the surface field
(:mod:`vidfluid_cli.surface.field`, Zhu & Bridson 2005),

    v(x) = sum_i w_i v_i / sum_i w_i,    w_i = k(|x - x_i| / h),    k(s) = max(0, 1 - s^2)^3,

over the ``neighbours`` particles nearest to x; a vertex with none of them inside h (it cannot
happen for a surface meshed with the same h, but a caller may pass another) takes its nearest
particle's velocity. World metres and m/s throughout (method.md §0).
"""
from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree


def vertex_velocity(vertices: np.ndarray, positions: np.ndarray, velocities: np.ndarray, *,
                    kernel_radius: float, neighbours: int = 16) -> np.ndarray:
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
    neighbours : int
        Particles considered per vertex (the nearest ones).

    Returns
    -------
    (V, 3) float32 array
        m/s; zeros when there are no particles.
    """
    vertices = np.asarray(vertices, dtype=np.float64).reshape(-1, 3)
    positions = np.asarray(positions, dtype=np.float64).reshape(-1, 3)
    velocities = np.asarray(velocities, dtype=np.float64).reshape(-1, 3)
    if len(positions) != len(velocities):
        raise ValueError(f"{len(positions)} positions but {len(velocities)} velocities")
    if not kernel_radius > 0:
        raise ValueError(f"kernel_radius = {kernel_radius} must be positive")
    out = np.zeros((len(vertices), 3), np.float32)
    if len(vertices) == 0 or len(positions) == 0:
        return out
    k = int(min(max(neighbours, 1), len(positions)))
    dist, idx = cKDTree(positions).query(vertices, k=k)
    dist, idx = dist.reshape(len(vertices), k), idx.reshape(len(vertices), k)
    w = np.clip(1.0 - (dist / kernel_radius) ** 2, 0.0, None) ** 3
    wsum = w.sum(axis=1)
    has = wsum > 0
    out[has] = (np.einsum("vk,vkc->vc", w[has], velocities[idx[has]])
                / wsum[has, None]).astype(np.float32)
    out[~has] = velocities[idx[~has, 0]]
    return out
