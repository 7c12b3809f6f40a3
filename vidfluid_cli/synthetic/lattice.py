"""Exact VOLUME.h5-like particle frames of linear waves, for the correction's tests and benchmarks.

The same construction as the volumize stage (method.md §4), but from the exact wave solution
rather than from a reconstructed height field: particles on a lattice of spacing 2R from the bed
Z = 0 up to the surface, one surface particle per lattice column at the surface with the exact
normal, horizontal velocity falling linearly from the surface value to 0 at the bed, vertical
velocity from eta_t (linear in Z, as the shallow-water kinematics give).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .waves import LinearWaves, Wave


@dataclass(frozen=True)
class LatticeFrame:
    """One frame of particles in world coordinates (method.md §0).

    Attributes
    ----------
    position, velocity, normal : (M, 3) float64
        m, m/s, unit normal (zero inside).
    surface : (M,) bool
    """

    position: np.ndarray
    velocity: np.ndarray
    normal: np.ndarray
    surface: np.ndarray


def wave_lattice(waves: LinearWaves, t: float, *, rows: int, cols: int, meters_per_pixel: float,
                 bed_depth_m: float, radius_px: float) -> LatticeFrame:
    """Lattice particles of the wave field at time ``t`` (s).

    Parameters
    ----------
    waves : LinearWaves
        In image units (pixels), as :mod:`.waves` defines them.
    rows, cols : int
        Image size, px; lattice columns at multiples of 2R inside it.
    meters_per_pixel, bed_depth_m : float
        s (m/px) and d (m).
    radius_px : float
        Particle radius R, px.
    """
    s = float(meters_per_pixel)
    step = 2.0 * radius_px
    xs = np.arange(0.0, cols - 1 + 1e-9, step)
    ys = np.arange(0.0, rows - 1 + 1e-9, step)
    y, x = np.meshgrid(ys, xs, indexing="ij")
    x, y = x.ravel(), y.ravel()
    eta = waves.height(t, x, y)
    p, q = waves.slopes(t, x, y)
    u, v = waves.velocity(t, x, y)
    eta_t = waves.height_t(t, x, y)
    zs = bed_depth_m + eta * s
    r_m = radius_px * s
    # interior layers at (k + 1/2) 2R above the bed, at least 1.5 R below the surface particle
    # (closer, the pair would start compressed and the SPH would spray it apart)
    n_layers = np.maximum(np.floor((zs - 1.5 * r_m) / (2 * r_m) + 0.5).astype(np.int64), 0)
    col = np.repeat(np.arange(x.size), n_layers)
    k = np.arange(col.size) - np.repeat(np.cumsum(n_layers) - n_layers, n_layers)
    z_in = (k + 0.5) * 2 * r_m
    all_col = np.concatenate([col, np.arange(x.size)])
    z = np.concatenate([z_in, zs])
    frac = z / zs[all_col]
    X = x[all_col] * s
    Y = (rows - 1 - y[all_col]) * s
    position = np.column_stack([X, Y, z])
    # image velocity (u along +col, v along +row) -> world (u s, -v s)
    velocity = np.column_stack([u[all_col] * s * frac, -v[all_col] * s * frac,
                                eta_t[all_col] * s * frac])
    # world slopes: dZ/dX = p, dZ/dY = -q (Y runs against the rows)
    nrm = np.column_stack([-p, q, np.ones_like(p)])
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    normal = np.zeros_like(position)
    surface = np.zeros(position.shape[0], bool)
    surface[col.size:] = True
    normal[col.size:] = nrm
    return LatticeFrame(position, velocity, normal, surface)


def wave_surface_points(n: int) -> tuple[np.ndarray, np.ndarray]:
    """A two-wave surface sampled on an n x n grid of unit spacing, with exact unit normals.

    Image-like units (spacing 1, heights of a few spacings); the point cloud of the ICP
    acceptance test and benchmark (n = 470 gives 220,900 points).

    Returns
    -------
    points : (n*n, 3) float64
    normals : (n*n, 3) float64
    """
    y, x = np.mgrid[0:n, 0:n].astype(np.float64)
    waves = LinearWaves([Wave(3.0, 60.0, np.degrees(0.3)), Wave(2.0, 45.0, np.degrees(1.9), 1.0)])
    z = waves.height(0.0, x, y)
    p, q = waves.slopes(0.0, x, y)
    pts = np.column_stack([x.ravel(), y.ravel(), z.ravel()])
    nrm = np.column_stack([-p.ravel(), -q.ravel(), np.ones(x.size)])
    return pts, nrm / np.linalg.norm(nrm, axis=1, keepdims=True)
