"""Marching cubes on a :class:`~vidfluid_cli.surface.field.Grid` field (scikit-image's Lewiner).

scikit-image's ``marching_cubes`` (Lewiner et al. 2003, the topologically consistent table) is the
mesher: it is compiled, its output is indexed (shared vertices), which is what makes a closed
surface watertight as a trimesh, and ``benchmarks/bench_mesh.py`` measures that wrapping it costs
no time. The wrapper finds the bounding box of the inside nodes in one parallel numba pass and
crops the grid to it (plus one node), so the air around the fluid (the field's margin) is never
visited: exactly scikit-image's mesh, on fewer cells. (scikit-image's own ``mask`` option was
tried: it needs a band two cells wide around the surface to give the same mesh, and then it is no
faster on a wavy surface.)

References
----------
Lewiner, T., Lopes, H., Vieira, A. W., Tavares, G. (2003). Efficient implementation of marching
cubes' cases with topological guarantees. Journal of Graphics Tools 8(2), 1-15.
"""
from __future__ import annotations

import numpy as np
from numba import njit, prange
from skimage.measure import marching_cubes as _skimage_marching_cubes

from .field import Grid


@njit(cache=True, parallel=True)
def _inside_extent(phi, level, lo, hi):
    """Per i-plane, the (j, k) index range of nodes at or below ``level`` into lo/hi (i, 2).

    A plane without such nodes keeps hi = -1. One read per node, parallel over i.
    """
    nx, ny, nz = phi.shape
    for i in prange(nx):
        jlo, jhi, klo, khi = ny, -1, nz, -1
        for j in range(ny):
            for k in range(nz):
                if phi[i, j, k] <= level:
                    jlo = min(jlo, j)
                    jhi = max(jhi, j)
                    klo = min(klo, k)
                    khi = max(khi, k)
        lo[i, 0] = jlo
        lo[i, 1] = klo
        hi[i, 0] = jhi
        hi[i, 1] = khi


def marching_cubes(phi: np.ndarray, grid: Grid, *, level: float = 0.0
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Triangle mesh of the level set ``phi = level``, in world coordinates.

    Parameters
    ----------
    phi : (nx, ny, nz) float array
        Field on ``grid``, negative inside, m.
    grid : Grid
        Origin (m) and node spacing (m) of ``phi``.
    level : float
        Iso-value, m.

    Returns
    -------
    verts : (V, 3) float32 array
        Vertex positions, world m.
    faces : (F, 3) int32 array
        Vertex indices, counter-clockwise seen from outside (normals point out of the fluid).
    normals : (V, 3) float32 array
        Unit outward vertex normals (the field's gradient direction).

    Notes
    -----
    The surface is closed whenever ``phi > level`` on the grid's boundary (the field of
    :func:`~vidfluid_cli.surface.field.zhu_bridson_field` is, with its default margin).
    """
    if phi.ndim != 3 or min(phi.shape) < 2:
        raise ValueError(f"phi must be a 3-D array with at least 2 nodes per axis, got {phi.shape}")
    phi = np.ascontiguousarray(phi, dtype=np.float32)
    nx, ny, nz = phi.shape
    lo = np.empty((nx, 2), np.int64)
    hi = np.full((nx, 2), -1, np.int64)
    _inside_extent(phi, np.float32(level), lo, hi)
    planes = np.flatnonzero(hi[:, 0] >= 0)
    if planes.size == 0:
        return (np.zeros((0, 3), np.float32), np.zeros((0, 3), np.int32),
                np.zeros((0, 3), np.float32))
    # every cell that holds the surface has a corner at or below the level: their bounding box
    # grown by one node holds them all, and the air around it is never visited
    box = (slice(max(int(planes[0]) - 1, 0), min(int(planes[-1]) + 2, nx)),
           slice(max(int(lo[planes, 0].min()) - 1, 0), min(int(hi[planes, 0].max()) + 2, ny)),
           slice(max(int(lo[planes, 1].min()) - 1, 0), min(int(hi[planes, 1].max()) + 2, nz)))
    sub = phi[box]
    if min(sub.shape) < 2 or float(sub.max()) <= level:  # no outside node: no surface
        return (np.zeros((0, 3), np.float32), np.zeros((0, 3), np.int32),
                np.zeros((0, 3), np.float32))
    verts, faces, normals, _ = _skimage_marching_cubes(
        sub, level=level, spacing=(grid.cell,) * 3, gradient_direction="descent",
        method="lewiner")
    offset = (np.asarray(grid.origin) + grid.cell * np.array([s.start for s in box]))
    verts = verts.astype(np.float32, copy=False)
    verts += offset.astype(np.float32)  # in place: the arrays are large, copies cost time
    # "descent" winds the faces outward for a field that is low inside; scikit-image's normals
    # point down the gradient whatever the option, i.e. inward for our field: flip them
    normals = normals.astype(np.float32, copy=False)
    np.negative(normals, out=normals)
    return verts, faces.astype(np.int32, copy=False), normals
