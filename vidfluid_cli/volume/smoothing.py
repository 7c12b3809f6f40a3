"""Kernel smoothing of the volume particles' velocities (paper §4.4).

    v_i <- sum_j W(|x_i - x_j|, h) v_j / sum_j W(|x_i - x_j|, h)

with the paper's kernel W(r, h) = 1 - 3 r / (2 h) + r^3 / (2 h^3) for r < h, else 0 (W(0) = 1,
so a particle counts itself). The neighbours come from the lattice itself (particles are stored
column by column, interior particles at Z = R + 2 R k, the surface particle last), so the search
is exact and needs no hash grid: only the columns within h and, inside each, the levels within h
are visited.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit, prange


@njit(cache=True, inline="always")
def paper_kernel(r, h):
    """W(r, h) = 1 - 3r/(2h) + r^3/(2h^3) for r < h, else 0 (dimensionless)."""
    if r >= h:
        return 0.0
    x = r / h
    return 1.0 - 1.5 * x + 0.5 * x * x * x


@njit(cache=True, parallel=True)
def _smooth(pos, vel, offsets, ny, nx, radius_m, h, out):
    step = 2.0 * radius_m
    h2 = h * h
    reach = int(math.ceil(h / step))
    # interior particles sit exactly on the lattice: their pair weights depend only on the
    # column and level offsets, so they come from a table (no square roots, no position loads)
    table = np.zeros((2 * reach + 1, 2 * reach + 1, 2 * reach + 1))
    for da in range(-reach, reach + 1):
        for db in range(-reach, reach + 1):
            for dk in range(-reach, reach + 1):
                r = step * math.sqrt(da * da + db * db + dk * dk)
                table[da + reach, db + reach, dk + reach] = paper_kernel(r, h)
    for a in prange(ny):
        for b in range(nx):
            c = a * nx + b
            n1 = offsets[c + 1] - offsets[c]
            for i in range(offsets[c], offsets[c + 1]):
                k1 = i - offsets[c]
                interior = k1 < n1 - 1
                xi, yi, zi = pos[i, 0], pos[i, 1], pos[i, 2]
                sw = 0.0
                s0 = 0.0
                s1 = 0.0
                s2 = 0.0
                for a2 in range(max(0, a - reach), min(ny, a + reach + 1)):
                    for b2 in range(max(0, b - reach), min(nx, b + reach + 1)):
                        # columns are exactly 2R apart: skip those beyond the support and
                        # visit only the levels within the remaining vertical reach
                        dxy2 = step * step * ((a2 - a) * (a2 - a) + (b2 - b) * (b2 - b))
                        if dxy2 >= h2:
                            continue
                        rz = math.sqrt(h2 - dxy2)
                        c2 = a2 * nx + b2
                        start = offsets[c2]
                        n2 = offsets[c2 + 1] - start
                        if n2 == 0:
                            continue
                        klo = max(0, int(math.ceil((zi - rz - radius_m) / step)))
                        khi = min(n2 - 2, int(math.floor((zi + rz - radius_m) / step)))
                        klo = min(klo, khi + 1)
                        for k in range(klo, khi + 2):
                            # interior levels within reach, then the column's surface particle
                            j = start + k if k <= khi else start + n2 - 1
                            if interior and k <= khi:
                                w = table[a2 - a + reach, b2 - b + reach, k - k1 + reach]
                            else:
                                dx = pos[j, 0] - xi
                                dy = pos[j, 1] - yi
                                dz = pos[j, 2] - zi
                                r2 = dx * dx + dy * dy + dz * dz
                                w = paper_kernel(math.sqrt(r2), h) if r2 < h2 else 0.0
                            if w > 0.0:
                                sw += w
                                s0 += w * vel[j, 0]
                                s1 += w * vel[j, 1]
                                s2 += w * vel[j, 2]
                out[i, 0] = s0 / sw
                out[i, 1] = s1 / sw
                out[i, 2] = s2 / sw


def smooth_velocities(position: np.ndarray, velocity: np.ndarray, offsets: np.ndarray,
                      columns: tuple[int, int], *, radius_m: float, support_m: float
                      ) -> np.ndarray:
    """Kernel-smoothed velocities of lattice particles.

    Parameters
    ----------
    position, velocity : (N, 3) float32
        Particles as :func:`~vidfluid_cli.volume.lattice.volume_particles` lays them out, m and
        m/s.
    offsets : (ny * nx + 1,) int64
        Column offsets.
    columns : (ny, nx)
        Lattice shape.
    radius_m : float
        Particle radius R, m.
    support_m : float
        Kernel support h, m.

    Returns
    -------
    (N, 3) float32, m/s.
    """
    out = np.empty_like(velocity)
    if len(position):
        _smooth(position, velocity, offsets, int(columns[0]), int(columns[1]), float(radius_m),
                float(support_m), out)
    return out
