"""The active region as a set of water columns on the video's lattice (docs/region.md).

The region is a 2D mask over columns of width one particle spacing 2R, aligned with the
volumize lattice (``domain_min`` is half a spacing outside the first column of particles, so a
lattice column's particles sit at the centre of a mask cell). A column in the mask is SPH from
the bed to the top of the box; a column outside it is the video's. Columns, not 3D cells:
a solid's waves and wake reach the bed in shallow water, and a column is what the correction
and the mesher compare (the highest particle per column of width 2R).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit
from scipy import ndimage


@dataclass(frozen=True)
class ColumnGrid:
    """Columns of width ``spacing`` (m) over the box's footprint.

    Attributes
    ----------
    origin : (2,) float64
        x, y of the lower corner of column (0, 0), m (the box's ``domain_min[:2]``).
    spacing : float
        Column width 2R, m.
    shape : (int, int)
        Columns along x and y.
    """

    origin: np.ndarray
    spacing: float
    shape: tuple[int, int]

    @classmethod
    def covering(cls, domain_min, domain_max, spacing: float, anchor=None) -> "ColumnGrid":
        """The columns of the box ``domain_min..domain_max`` ((3,) m) at ``spacing`` m.

        ``anchor`` ((2,) m, optional) is a point that must sit at a column's centre, e.g. the
        lowest x, y of the video's particles: a lattice column then falls in the middle of a
        mask column, never on an edge where round-off would split it between two. Without it
        the columns start at ``domain_min`` (volumize's box, half a pixel outside its first
        lattice column).
        """
        lo = np.asarray(domain_min, dtype=np.float64)[:2]
        hi = np.asarray(domain_max, dtype=np.float64)[:2]
        if not spacing > 0.0:
            raise ValueError(f"spacing = {spacing!r} m, expected > 0")
        origin = lo.copy()
        if anchor is not None:
            a = np.asarray(anchor, dtype=np.float64)[:2] - 0.5 * spacing
            origin = a - np.ceil((a - lo) / spacing - 1e-9) * spacing
        n = np.maximum(np.ceil((hi - origin) / spacing - 1e-9), 1).astype(np.int64)
        return cls(origin, float(spacing), (int(n[0]), int(n[1])))

    def index(self, points: np.ndarray) -> np.ndarray:
        """(N,) int64 flat column index (x-major, ``ix * ny + iy``) of each point ((N, 3) or
        (N, 2), m); points outside the footprint go to the border column."""
        p = np.asarray(points, dtype=np.float64)
        if p.shape[0] == 0:
            return np.zeros(0, dtype=np.int64)
        p = p.reshape(len(p), -1)
        out = np.empty(len(p), dtype=np.int64)
        _column_index(p, float(self.origin[0]), float(self.origin[1]), float(self.spacing),
                       self.shape[0], self.shape[1], out)
        return out

    def centres(self) -> np.ndarray:
        """(nx, ny, 2) x, y of every column's centre, m."""
        ax = [self.origin[d] + (np.arange(self.shape[d]) + 0.5) * self.spacing for d in (0, 1)]
        X, Y = np.meshgrid(ax[0], ax[1], indexing="ij")
        return np.stack([X, Y], axis=-1)


@njit(cache=True)
def _column_index(p, ox, oy, spacing, nx, ny, out):
    # ColumnGrid.index, one pass (the region finds the columns of ~40k particles five times a
    # frame): floor((x - origin) / spacing) per axis, clamped into the footprint
    for i in range(p.shape[0]):
        ix = min(max(int(math.floor((p[i, 0] - ox) / spacing)), 0), nx - 1)
        iy = min(max(int(math.floor((p[i, 1] - oy) / spacing)), 0), ny - 1)
        out[i] = ix * ny + iy


def near_columns(grid: ColumnGrid, points: np.ndarray, reach: float) -> np.ndarray:
    """(nx, ny) bool: the columns that can hold a point within ``reach`` (m) of one of
    ``points`` ((N, 3) m): those within ``ceil(reach / spacing) + 1`` columns (Chebyshev) of a
    point's column, a superset (clamping into the footprint moves two columns no farther
    apart)."""
    seeds = mark(grid, points)
    if not seeds.any():
        return seeds
    n = int(math.ceil(reach / grid.spacing - 1e-9)) + 1
    return ndimage.binary_dilation(seeds, structure=np.ones((2 * n + 1, 2 * n + 1), bool))


def mark(grid: ColumnGrid, points: np.ndarray) -> np.ndarray:
    """(nx, ny) bool: the columns holding at least one of ``points`` ((N, 3) m)."""
    out = np.zeros(grid.shape[0] * grid.shape[1], dtype=bool)
    if len(points):
        out[grid.index(points)] = True
    return out.reshape(grid.shape)


def swept_points(position: np.ndarray, velocity: np.ndarray, duration: float,
                 samples: int = 3) -> np.ndarray:
    """Points along each particle's straight path over ``duration`` s: x + v t for ``samples``
    times t evenly in [0, duration] ((N, 3) m and m/s in, (samples N, 3) out).

    Why a few samples and not the segment: the margin added afterwards is many columns wide,
    so a path between samples never leaves it (the gap is v duration / (samples - 1), a few
    millimetres at the speeds of floating bodies).
    """
    p = np.asarray(position, dtype=np.float64).reshape(-1, 3)
    v = np.asarray(velocity, dtype=np.float64).reshape(-1, 3)
    if len(p) == 0:
        return p
    ts = np.linspace(0.0, float(duration), max(int(samples), 1))
    return np.concatenate([p + t * v for t in ts])


def region_mask(grid: ColumnGrid, seeds: np.ndarray, *, margin: float) -> np.ndarray:
    """(nx, ny) bool: the columns whose centre lies within ``margin`` (m) of a seed column.

    Parameters
    ----------
    grid : ColumnGrid
    seeds : (nx, ny) bool
        Columns that hold a solid's boundary particle or a splash particle, now or over the
        next frame (:func:`mark` of :func:`swept_points`).
    margin : float
        m; the Euclidean distance between column centres, so the region around a small body
        is round, not square.
    """
    seeds = np.asarray(seeds, dtype=bool)
    if not seeds.any():
        return np.zeros(grid.shape, dtype=bool)
    dist = ndimage.distance_transform_edt(~seeds) * grid.spacing
    return dist <= margin + 1e-9 * grid.spacing


def shell_band(region: np.ndarray, spacing: float, support: float) -> np.ndarray:
    """(nx, ny) bool: the columns outside ``region`` within ``support`` (m) of it (Chebyshev,
    whole columns), the shell of video particles the region's SPH sees as its boundary.

    ``ceil(support / spacing)`` columns all round: every fluid particle inside the region then
    has its whole kernel support (radius ``support`` h) covered by the region or the shell,
    wherever it sits in its column.
    """
    region = np.asarray(region, dtype=bool)
    if not region.any():
        return np.zeros_like(region)
    n = max(int(math.ceil(support / spacing - 1e-9)), 1)
    grown = ndimage.binary_dilation(region, structure=np.ones((2 * n + 1, 2 * n + 1), bool))
    return grown & ~region


def band_normals(region: np.ndarray) -> np.ndarray:
    """(nx, ny, 3) unit outward normal of the region at every column outside it: the
    horizontal direction from the nearest region column's centre to the column's centre
    (zero inside the region, and everywhere when the region is empty).

    The shell's particles take it as their wall normal, so the normal part of the artificial
    viscosity damps the region's fluid against the shell as it does against a box wall.
    """
    region = np.asarray(region, dtype=bool)
    out = np.zeros(region.shape + (3,))
    if not region.any() or region.all():
        return out
    _, (ix, iy) = ndimage.distance_transform_edt(~region, return_indices=True)
    gx, gy = np.meshgrid(np.arange(region.shape[0]), np.arange(region.shape[1]), indexing="ij")
    d = np.stack([gx - ix, gy - iy], axis=-1).astype(np.float64)
    norm = np.linalg.norm(d, axis=-1)
    ok = norm > 0
    out[ok, :2] = d[ok] / norm[ok, None]
    return out
