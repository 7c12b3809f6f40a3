"""Particles to a signed scalar field on a regular grid (Zhu & Bridson 2005).

Why Zhu & Bridson and not a plain density (metaball) field or anisotropic kernels: the field

    phi(x) = |x - xbar(x)| - r,    xbar(x) = sum_i w_i x_i / sum_i w_i,
    w_i = k(|x - x_i| / h),        k(s) = max(0, 1 - s^2)^3

is a distance-like function of the position, so its zero level is flat where the particles form a
flat layer (a density field's iso-level ripples with the lattice: the "blobby" look), it needs no
iso-value tuned to the particle count, and it is one splat of four running sums per particle (the
anisotropic kernels of Yu & Turk 2013 need a covariance and an eigen-decomposition per particle, a
second neighbour pass, and mainly help thin sheets and spray, which the video-corrected fluid of
vidfluid rarely has). An isolated particle gives exactly a sphere of radius r.

Units: world metres throughout (method.md §0). The grid is indexed ``phi[i, j, k]`` along X, Y, Z
so that marching cubes returns vertices already in (X, Y, Z) order.

References
----------
Zhu, Y., Bridson, R. (2005). Animating sand as a fluid. ACM TOG 24(3), 965-972, §3.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit, prange


@dataclass(frozen=True)
class Grid:
    """A regular grid: node ``(i, j, k)`` sits at ``origin + cell * (i, j, k)``.

    Attributes
    ----------
    origin : (3,) float64 array
        World position of node (0, 0, 0), m.
    cell : float
        Node spacing, m.
    shape : tuple of 3 int
        Node count along X, Y, Z.
    """

    origin: np.ndarray
    cell: float
    shape: tuple[int, int, int]


def grid_around(positions: np.ndarray, cell: float, margin: float) -> Grid:
    """The smallest grid of spacing ``cell`` holding every particle plus ``margin`` on all sides.

    Parameters
    ----------
    positions : (N, 3) float array
        Particle centres, m.
    cell : float
        Node spacing, m.
    margin : float
        Extra space around the particles' bounding box, m; pass at least the kernel radius plus
        one cell so that the field is positive (outside) on the grid's boundary and every
        surface is closed.
    """
    lo = positions.min(axis=0).astype(np.float64) - margin
    hi = positions.max(axis=0).astype(np.float64) + margin
    shape = tuple(int(n) for n in np.ceil((hi - lo) / cell).astype(np.int64) + 1)
    return Grid(origin=lo, cell=float(cell), shape=shape)  # type: ignore[arg-type]


@njit(cache=True, parallel=True)
def _splat_sums(pos, order, slab_bounds, origin, cell, h, acc):
    """Add w, w*x, w*y, w*z of every particle to the nodes within h (slab-coloured, race-free).

    Particles are sorted into slabs along X at least 2h+2 cells thick: two slabs of the same
    parity never touch the same node, so the slabs of one parity run in parallel.
    """
    nx, ny, nz = acc.shape[0], acc.shape[1], acc.shape[2]
    reach = int(math.ceil(h / cell))
    inv_h2 = 1.0 / (h * h)
    n_slabs = slab_bounds.shape[0] - 1
    for parity in range(2):
        n_this = (n_slabs - parity + 1) // 2
        for t in prange(n_this):
            s = 2 * t + parity
            for idx in range(slab_bounds[s], slab_bounds[s + 1]):
                p = order[idx]
                px = pos[p, 0]
                py = pos[p, 1]
                pz = pos[p, 2]
                ci = int(math.floor((px - origin[0]) / cell + 0.5))
                cj = int(math.floor((py - origin[1]) / cell + 0.5))
                ck = int(math.floor((pz - origin[2]) / cell + 0.5))
                # sums of positions relative to the grid origin keep float32 accumulators exact
                # to ~1e-7 of the grid size instead of the world coordinates'
                qx = px - origin[0]
                qy = py - origin[1]
                qz = pz - origin[2]
                for i in range(max(ci - reach, 0), min(ci + reach + 1, nx)):
                    dx = i * cell - qx
                    for j in range(max(cj - reach, 0), min(cj + reach + 1, ny)):
                        dy = j * cell - qy
                        rest = h * h - dx * dx - dy * dy
                        if rest <= 0.0:
                            continue
                        # only the nodes of this column inside the kernel's sphere
                        half = math.sqrt(rest)
                        k0 = max(int(math.ceil((qz - half) / cell)), 0)
                        k1 = min(int(math.floor((qz + half) / cell)), nz - 1)
                        dxy = dx * dx + dy * dy
                        for k in range(k0, k1 + 1):
                            dz = k * cell - qz
                            s2 = (dxy + dz * dz) * inv_h2
                            # at the rim of the support w underflows float32 to subnormals,
                            # where w*x / w is noise: a node that only the rim reaches has
                            # phi ~ h - r > 0 anyway, so such weights are dropped
                            if s2 < 1.0 - 1e-4:
                                t = 1.0 - s2
                                w = t * t * t
                                acc[i, j, k, 0] += w
                                acc[i, j, k, 1] += w * qx
                                acc[i, j, k, 2] += w * qy
                                acc[i, j, k, 3] += w * qz


@njit(cache=True, parallel=True)
def _distance_from_sums(acc, cell, radius, outside, phi):
    """phi = |x - xbar| - r where some particle is within h, else ``outside`` (positive).

    ``acc`` holds sums relative to the grid origin, so node (i, j, k) sits at cell * (i, j, k).
    """
    nx, ny, nz = phi.shape
    for i in prange(nx):
        x = i * cell
        for j in range(ny):
            y = j * cell
            for k in range(nz):
                w = acc[i, j, k, 0]
                if w > 0.0:
                    z = k * cell
                    ex = x - acc[i, j, k, 1] / w
                    ey = y - acc[i, j, k, 2] / w
                    ez = z - acc[i, j, k, 3] / w
                    phi[i, j, k] = math.sqrt(ex * ex + ey * ey + ez * ez) - radius
                else:
                    phi[i, j, k] = outside


def zhu_bridson_field(positions: np.ndarray, radius: float, *, cell: float,
                      kernel_radius: float, surface_radius: float | None = None,
                      grid: Grid | None = None) -> tuple[np.ndarray, Grid]:
    """Signed field of Zhu & Bridson (2005) on a grid around the particles.

    Parameters
    ----------
    positions : (N, 3) float array
        Particle centres, m.
    radius : float
        Particle radius R, m (the lattice spacing is 2R).
    cell : float
        Grid node spacing, m.
    kernel_radius : float
        Support h of the averaging kernel, m (e.g. 4R: twice the particle spacing).
    surface_radius : float, optional
        r in phi = |x - xbar| - r, m; default ``radius``.
    grid : Grid, optional
        Grid to sample on; default :func:`grid_around` the particles with a margin of
        ``kernel_radius + 2 cell``.

    Returns
    -------
    phi : (nx, ny, nz) float32 array
        Negative inside the fluid, positive outside, m; ``kernel_radius`` where no particle is
        within reach.
    grid : Grid
        Where ``phi`` lives.
    """
    pos = np.ascontiguousarray(positions, dtype=np.float64)
    if pos.ndim != 2 or pos.shape[1] != 3 or len(pos) == 0:
        raise ValueError(f"positions must be a non-empty (N, 3) array, got {pos.shape}")
    if not (radius > 0 and cell > 0 and kernel_radius > 0):
        raise ValueError("radius, cell and kernel_radius must be positive")
    r = radius if surface_radius is None else surface_radius
    if grid is None:
        grid = grid_around(pos, cell, kernel_radius + 2 * cell)
    origin = np.asarray(grid.origin, dtype=np.float64)
    reach = int(math.ceil(kernel_radius / grid.cell))
    slab_cells = 2 * reach + 2
    # particles in grid-cell order (i-major): neighbours in the list splat onto neighbouring
    # memory, which matters more than the arithmetic once the grid outgrows the caches
    cells = np.floor((pos - origin) / grid.cell + 0.5).astype(np.int64)
    np.clip(cells, 0, np.array(grid.shape) - 1, out=cells)
    key = (cells[:, 0] * grid.shape[1] + cells[:, 1]) * grid.shape[2] + cells[:, 2]
    order = np.argsort(key, kind="stable")
    slab = cells[order, 0] // slab_cells  # non-decreasing along ``order``
    n_slabs = int(slab[-1]) + 1
    bounds = np.searchsorted(slab, np.arange(n_slabs + 1)).astype(np.int64)
    acc = np.zeros(grid.shape + (4,), dtype=np.float32)
    _splat_sums(pos, order, bounds, origin, grid.cell, float(kernel_radius), acc)
    phi = np.empty(grid.shape, dtype=np.float32)
    _distance_from_sums(acc, grid.cell, float(r), float(kernel_radius), phi)
    return phi, grid
