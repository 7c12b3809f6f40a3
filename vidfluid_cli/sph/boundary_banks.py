"""Static walls along the banks: boundary particles where the stage files' ``water_mask`` says no.

A bank (a pixel of the grid that is not water, docs/footage.md) is solid: water does not flow
into it. Volumize leaves its lattice columns empty (:func:`~vidfluid_cli.volume.lattice
.wet_columns`); here those columns become walls of the same kind as the box's
(:mod:`.boundary_akinci2012`): boundary particles on the fluid's own lattice, continued into the
bank, so a fluid particle resting beside the bank sees the lattice continued through it (no gap,
no density bump), each standing for one lattice cell (psi = m / rho0, what the box walls get).

Only the shell the fluid can feel is sampled: the bank columns within ``layers`` lattice steps
(the kernel support, as for the box walls; Chebyshev distance, so the corners of the outline
are closed), each from the bed up to the box top at the fluid's levels Z = R + 2R k. Deeper in
the bank no fluid particle is within the support of a wall particle, so none is needed there.
The box's own walls stay as they are (bed, lid and the grid's edges).

Normals (for the wall-normal artificial viscosity, :func:`.boundary_akinci2012
.boundary_pair_acceleration`): horizontal, the sum of the unit vectors from the water columns
within reach to the wall column, normalised: outward from the fluid, as the box walls' are.
"""
from __future__ import annotations

import numpy as np
from scipy.ndimage import binary_dilation

from ..volume.lattice import lattice_columns, wet_columns


def bank_shell(water: np.ndarray, radius_px: float, layers: int) -> tuple[np.ndarray, ...]:
    """The lattice columns of the banks' wall shell.

    Parameters
    ----------
    water : (H, W) bool
        Water pixels (``water_mask``).
    radius_px : float
        Particle radius R, px (lattice spacing 2R).
    layers : int
        Shell thickness in lattice steps (>= 1).

    Returns
    -------
    xs, ys : (nx,), (ny,) float64
        The lattice's column centres, px (:func:`~vidfluid_cli.volume.lattice.lattice_columns`).
    wet : (ny, nx) bool
        Water columns.
    shell : (ny, nx) bool
        Bank columns within ``layers`` steps (Chebyshev) of a water column.
    """
    rows, cols = np.asarray(water).shape
    xs, ys = lattice_columns(rows, cols, radius_px)
    wet = wet_columns(water, xs, ys)
    reach = np.ones((2 * layers + 1, 2 * layers + 1), bool)
    shell = binary_dilation(wet, structure=reach) & ~wet
    return xs, ys, wet, shell


def count_bank_walls(water: np.ndarray | None, *, radius_px: float, radius_m: float,
                     z_bed: float, z_top: float, layers: int) -> int:
    """Number of particles :func:`sample_bank_walls` makes, without making them (the stage's
    memory check); 0 for None or an all-water mask."""
    if water is None or np.all(water):
        return 0
    shell = bank_shell(water, radius_px, layers)[3]
    return int(shell.sum()) * _levels(radius_m, z_bed, z_top).size


def _levels(radius_m: float, z_bed: float, z_top: float) -> np.ndarray:
    """The fluid lattice's levels Z = bed + R + 2R k below ``z_top`` (m)."""
    n = max(int(np.ceil((z_top - z_bed - radius_m) / (2.0 * radius_m))) + 1, 0)
    z = z_bed + radius_m * (1.0 + 2.0 * np.arange(n))
    return z[z < z_top]


def sample_bank_walls(water: np.ndarray, *, radius_px: float, meters_per_pixel: float,
                      z_bed: float, z_top: float, layers: int) -> tuple[np.ndarray, np.ndarray]:
    """Boundary particles of the banks' walls (module docstring).

    Parameters
    ----------
    water : (H, W) bool
        Water pixels (``water_mask``); all true gives no particle.
    radius_px : float
        Particle radius R, px (the volume's lattice spacing is 2R).
    meters_per_pixel : float
        Scene scale s, m/px.
    z_bed, z_top : float
        Bed and top of the box, m: the walls stand on the bed and reach up to the top.
    layers : int
        Shell thickness in lattice steps: ceil(h / 2R), the box walls' count.

    Returns
    -------
    position : (K, 3) float64
        World metres (method.md §0: X = col s, Y = (rows - 1 - row) s).
    normal : (K, 3) float64
        Unit, horizontal, outward from the water.
    """
    water = np.asarray(water, dtype=bool)
    rows = water.shape[0]
    s = float(meters_per_pixel)
    xs, ys, wet, shell = bank_shell(water, radius_px, layers)
    z = _levels(radius_px * s, z_bed, z_top)
    a, b = np.nonzero(shell)
    if len(a) == 0 or len(z) == 0:
        return np.zeros((0, 3)), np.zeros((0, 3))
    # outward normal: sum of unit vectors water column -> wall column over the water within reach
    # (world axes: +X along columns, +Y against rows); the lattice is continued past the grid's
    # edge by its edge columns, so a straight bank's normal stays square to it up to the box wall
    wet_pad = np.pad(wet, layers, mode="edge")
    nrm_xy = np.zeros((len(a), 2))
    for da in range(-layers, layers + 1):
        for db in range(-layers, layers + 1):
            if da == 0 and db == 0:
                continue
            hit = wet_pad[a + da + layers, b + db + layers]
            length = np.hypot(da, db)
            nrm_xy[hit, 0] += -db / length
            nrm_xy[hit, 1] += da / length
    norm = np.linalg.norm(nrm_xy, axis=1, keepdims=True)
    nrm_xy = np.where(norm > 1e-12, nrm_xy / np.maximum(norm, 1e-300), 0.0)
    X = xs[b] * s
    Y = (rows - 1 - ys[a]) * s
    nz = len(z)
    pos = np.empty((len(a) * nz, 3))
    pos[:, 0] = np.repeat(X, nz)
    pos[:, 1] = np.repeat(Y, nz)
    pos[:, 2] = np.tile(z, len(a))
    nrm = np.zeros_like(pos)
    nrm[:, 0] = np.repeat(nrm_xy[:, 0], nz)
    nrm[:, 1] = np.repeat(nrm_xy[:, 1], nz)
    return pos, nrm
