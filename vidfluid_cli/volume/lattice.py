"""Volume particles under a height field (paper §4.4, method.md §4): a lattice, bed to surface.

World frame (method.md §0): X = col s, Y = (rows - 1 - row) s, Z = d + eta s, bed at Z = 0, with
s = meters_per_pixel (m/px) and d the bed depth (m). The fluid's footprint is the frame's pixel
area, X in [-s/2, (cols - 1/2) s], Y likewise.

Columns stand on a square horizontal lattice of spacing 2R (R the particle radius), centred in
the frame. In each column of water depth H = d + eta s (eta bilinear at the column centre):

* interior particles sit on the lattice Z = R + 2R k, k = 0 .. m - 1;
* one surface particle sits exactly on the surface, Z = H, flagged ``surface``, with the unit
  normal (-p, q, 1) / |.| from the height gradient (p = d eta / d col, q = d eta / d row; the
  row axis points down, Y up, hence +q);
* the column holds n = m + 1 particles, n the rounding of H / 2R + e, with e the rounding error
  carried over from the previous column (error diffusion along a serpentine over the columns).
  Each particle stands for a (2R)^3 cell, so a column should hold H / 2R of them; plain rounding
  is off by up to half a particle per column (15 % for flat water 3.3 cells deep), the carried
  error keeps the total within one particle of the filled volume / (2R)^3 for any depth (tested
  within 1 %), and keeps it unbiased locally too.

Banks: where the stage files' ``water_mask`` says a pixel is not water, the column whose centre
is nearest to it holds no particle (it is a wall for the simulation, docs/footage.md).

Velocity: horizontal (u s, -v s) x factor x Z / H, decreasing linearly from the surface value to
0 at the bed; vertical eta_t s Z / H (the kinematic surface condition at the top, 0 at the bed).
A steady current (VELOCITY.h5 ``current_u``, ``current_v``: its surface value u_c, which the
depth-averaged u includes as u_c / (1 + e)) follows the power law u_c (Z / H)^e instead
(e = 1/7, the classic turbulent open-channel profile, Chen 1991): the waves' part
u - u_c / (1 + e) keeps the linear profile, the current's part the power law.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit, prange



def lattice_columns(rows: int, cols: int, radius_px: float,
                    offset_px: tuple[float, float] = (0.0, 0.0)) -> tuple[np.ndarray, np.ndarray]:
    """Column centres of the 2R lattice, in fractional pixel coordinates.

    Parameters
    ----------
    rows, cols : int
        Frame size, px.
    radius_px : float
        Particle radius R, px (the lattice's spacing is 2R).
    offset_px : (2,) float
        Shift of the lattice along +column and +row, px (volumize moves the lattice with the
        current, docs/current.md). Taken modulo 2R; the columns kept are those whose whole
        2R cell lies in the frame, so a shifted lattice may hold one column fewer along an axis.
        (0, 0): the centred lattice, exactly as without it.

    Returns
    -------
    xs : (nx,) float64
        Column coordinate (px) of each lattice column.
    ys : (ny,) float64
        Row coordinate (px) of each lattice row.
    """
    step = 2.0 * radius_px

    def axis(n_px: int, offset: float) -> np.ndarray:
        n = max(1, int(math.floor(n_px / step + 1e-9)))
        first = -0.5 + 0.5 * (n_px - n * step) + radius_px
        o = math.fmod(float(offset), step)
        if o == 0.0 or n_px < step:
            return first + step * np.arange(n)
        # the centred lattice moved by o (mod 2R): the columns whose cell lies in the frame
        c = first + o + step * np.arange(-1, n + 1)
        keep = (c - radius_px >= -0.5 - 1e-9) & (c + radius_px <= n_px - 0.5 + 1e-9)
        return c[keep]

    return axis(cols, offset_px[0]), axis(rows, offset_px[1])


@njit(cache=True, inline="always")
def _bilinear(f, x, y):
    H, W = f.shape
    x = min(max(x, 0.0), W - 1.0)
    y = min(max(y, 0.0), H - 1.0)
    j0 = min(int(x), W - 2) if W > 1 else 0
    i0 = min(int(y), H - 2) if H > 1 else 0
    fx = x - j0
    fy = y - i0
    j1 = min(j0 + 1, W - 1)
    i1 = min(i0 + 1, H - 1)
    return ((1 - fy) * ((1 - fx) * f[i0, j0] + fx * f[i0, j1])
            + fy * ((1 - fx) * f[i1, j0] + fx * f[i1, j1]))


@njit(cache=True)
def _column_counts(eta, xs, ys, radius_m, s, d, wet, counts):
    ny, nx = counts.shape
    carry = 0.0
    for a in range(ny):
        for bb in range(nx):
            b = bb if a % 2 == 0 else nx - 1 - bb  # serpentine: the carry stays local
            if not wet[a, b]:
                # a bank column (water_mask false) is a wall: empty, and it neither takes nor
                # passes on rounding error, so the water's columns count as they would alone
                counts[a, b] = 0
                continue
            depth = d + _bilinear(eta, xs[b], ys[a]) * s
            if depth <= 0.0:
                counts[a, b] = 0
                continue
            target = depth / (2.0 * radius_m)
            n = max(1, int(math.floor(target + carry + 0.5)))
            carry += target - n
            counts[a, b] = n


def wet_columns(water: np.ndarray | None, xs: np.ndarray, ys: np.ndarray) -> np.ndarray:
    """Which lattice columns are water, (ny, nx) bool.

    A column is water when the pixel nearest its centre is (``water`` (H, W) bool, the stage
    files' ``water_mask``; None: every column). The nearest pixel, not a majority of the 2R x 2R
    pixels a column covers: then no particle ever stands over a bank pixel.

    Parameters
    ----------
    water : (H, W) bool or None
    xs, ys : (nx,), (ny,) float64
        Column centres in fractional pixels (:func:`lattice_columns`).
    """
    if water is None:
        return np.ones((len(ys), len(xs)), np.bool_)
    water = np.asarray(water, dtype=bool)
    H, W = water.shape
    cols = np.clip(np.rint(xs).astype(np.int64), 0, W - 1)
    rows = np.clip(np.rint(ys).astype(np.int64), 0, H - 1)
    return np.ascontiguousarray(water[np.ix_(rows, cols)])


def column_counts(eta: np.ndarray, radius_px: float, *, meters_per_pixel: float,
                  bed_depth_m: float, water: np.ndarray | None = None,
                  lattice_offset_px: tuple[float, float] = (0.0, 0.0)) -> np.ndarray:
    """Particles per lattice column, (ny, nx) int64 (for the count before writing).

    ``water`` (H, W) bool marks the water pixels (None: all); bank columns hold none.
    ``lattice_offset_px``: the lattice's shift, px (:func:`lattice_columns`).
    """
    eta = np.ascontiguousarray(eta, dtype=np.float64)
    xs, ys = lattice_columns(*eta.shape, radius_px, lattice_offset_px)
    counts = np.empty((len(ys), len(xs)), np.int64)
    _column_counts(eta, xs, ys, radius_px * meters_per_pixel, float(meters_per_pixel),
                   float(bed_depth_m), wet_columns(water, xs, ys), counts)
    return counts


@njit(cache=True, parallel=True)
def _fill(eta, eta_t, u, v, cu, cv, expo, p, q, xs, ys, radius_m, s, d, rows, factor, offsets,
          pos, vel, surf, nrm):
    ny, nx = len(ys), len(xs)
    for a in prange(ny):
        for b in range(nx):
            c = a * nx + b
            start = offsets[c]
            n = offsets[c + 1] - start
            if n == 0:
                continue
            x, y = xs[b], ys[a]
            depth = d + _bilinear(eta, x, y) * s
            cus = _bilinear(cu, x, y) * s
            cvs = -_bilinear(cv, x, y) * s
            cmean = 1.0 / (1.0 + expo)
            us = (_bilinear(u, x, y) * s - cmean * cus) * factor
            vs = (-_bilinear(v, x, y) * s - cmean * cvs) * factor
            ws = _bilinear(eta_t, x, y) * s
            X = x * s
            Y = (rows - 1 - y) * s
            for k in range(n):
                z = depth if k == n - 1 else radius_m * (1.0 + 2.0 * k)
                f = z / depth
                fc = f ** expo if f > 0.0 else 0.0
                i = start + k
                pos[i, 0] = X
                pos[i, 1] = Y
                pos[i, 2] = z
                vel[i, 0] = us * f + cus * fc
                vel[i, 1] = vs * f + cvs * fc
                vel[i, 2] = ws * f
                surf[i] = False
                nrm[i, 0] = 0.0
                nrm[i, 1] = 0.0
                nrm[i, 2] = 0.0
            i = start + n - 1
            surf[i] = True
            gx = _bilinear(p, x, y)
            gy = _bilinear(q, x, y)
            norm = math.sqrt(gx * gx + gy * gy + 1.0)
            nrm[i, 0] = -gx / norm
            nrm[i, 1] = gy / norm
            nrm[i, 2] = 1.0 / norm


def volume_particles(eta: np.ndarray, eta_t: np.ndarray, u: np.ndarray, v: np.ndarray, *,
                     radius_px: float, meters_per_pixel: float, bed_depth_m: float,
                     surface_velocity_factor: float = 1.0,
                     water: np.ndarray | None = None,
                     current_u: np.ndarray | None = None, current_v: np.ndarray | None = None,
                     current_exponent: float = 1.0 / 7.0,
                     lattice_offset_px: tuple[float, float] = (0.0, 0.0)
                     ) -> dict[str, np.ndarray]:
    """Particles of one frame, from the bed to the surface (module docstring).

    Parameters
    ----------
    eta, eta_t : (H, W) float
        Height (px) and its time derivative (px/s).
    u, v : (H, W) float
        Depth-averaged velocity along +column and +row, px/s.
    radius_px : float
        Particle radius R, px (lattice spacing 2R).
    meters_per_pixel, bed_depth_m : float
        Scene scale s (m/px) and bed depth d (m).
    surface_velocity_factor : float
        Surface velocity = this x (u, v).
    water : (H, W) bool, optional
        The water pixels (``water_mask``); columns whose centre's nearest pixel is not water
        (banks, walls for the simulation) hold no particle. None: all water.
    current_u, current_v : (H, W) float, optional
        Surface value of the steady current, px/s (VELOCITY.h5 ``current_u``/``current_v``);
        ``u``, ``v`` include its depth average current / (1 + current_exponent). None: no current
        (the result is then exactly that of the linear profile alone).
    current_exponent : float
        e of the current's power-law profile (Z / H)^e.
    lattice_offset_px : (2,) float
        Shift of the lattice along +column and +row, px (:func:`lattice_columns`): volumize
        moves it with the surface current, so the surface particles of consecutive frames are
        the same water carried downstream (docs/current.md). (0, 0): the centred lattice.

    Returns
    -------
    dict with ``position`` (N, 3) float32 m, ``velocity`` (N, 3) float32 m/s, ``surface`` (N,)
    bool, ``normal`` (N, 3) float32 (unit for surface particles, zero inside), ``offsets``
    (ncol + 1,) int64 (particles of column c are ``offsets[c]:offsets[c+1]``, surface last),
    ``columns`` (ny, nx) shape as a (2,) int64.
    """
    eta = np.ascontiguousarray(eta, dtype=np.float64)
    rows, cols = eta.shape
    s, d = float(meters_per_pixel), float(bed_depth_m)
    xs, ys = lattice_columns(rows, cols, radius_px, lattice_offset_px)
    counts = np.empty((len(ys), len(xs)), np.int64)
    radius_m = radius_px * s
    _column_counts(eta, xs, ys, radius_m, s, d, wet_columns(water, xs, ys), counts)
    offsets = np.zeros(counts.size + 1, np.int64)
    np.cumsum(counts.ravel(), out=offsets[1:])
    n = int(offsets[-1])
    pos = np.empty((n, 3), np.float32)
    vel = np.empty((n, 3), np.float32)
    surf = np.empty(n, np.bool_)
    nrm = np.empty((n, 3), np.float32)
    q, p = np.gradient(eta)
    zero = np.zeros((rows, cols))
    cu = zero if current_u is None else np.ascontiguousarray(current_u, np.float64)
    cv = zero if current_v is None else np.ascontiguousarray(current_v, np.float64)
    _fill(eta, np.ascontiguousarray(eta_t, np.float64), np.ascontiguousarray(u, np.float64),
          np.ascontiguousarray(v, np.float64), cu, cv, float(current_exponent), p, q, xs, ys, radius_m, s, d, rows,
          float(surface_velocity_factor), offsets, pos, vel, surf, nrm)
    return dict(position=pos, velocity=vel, surface=surf, normal=nrm, offsets=offsets,
                columns=np.array(counts.shape, np.int64))
