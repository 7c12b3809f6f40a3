"""Marching cubes on a :class:`~vidfluid_cli.surface.field.Grid` field (scikit-image's Lewiner).

scikit-image's ``marching_cubes`` (Lewiner et al. 2003, the topologically consistent table) is the
mesher: it is compiled, its output is indexed (shared vertices), which is what makes a closed
surface watertight as a trimesh, and ``benchmarks/bench_mesh.py`` measures that wrapping it costs
no time: the wrapper adds only in-place work (offset, flipped normals). Tried and dropped:
cropping the grid to the inside nodes' bounding box (exact, but scikit-image's time follows the
surface cells, not the empty ones, so the extra pass cost more than it saved), and
scikit-image's ``mask`` (it must cover two cells around every surface cell to give the same
mesh, and then it is no faster on a wavy surface).

References
----------
Lewiner, T., Lopes, H., Vieira, A. W., Tavares, G. (2003). Efficient implementation of marching
cubes' cases with topological guarantees. Journal of Graphics Tools 8(2), 1-15.
"""
from __future__ import annotations

import numpy as np
from skimage.measure import marching_cubes as _skimage_marching_cubes

from .field import Grid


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
    try:
        verts, faces, normals, _ = _skimage_marching_cubes(
            phi, level=level, spacing=(grid.cell,) * 3, gradient_direction="descent",
            method="lewiner")
    except ValueError:  # the level is outside the field's range: all air or all water
        return (np.zeros((0, 3), np.float32), np.zeros((0, 3), np.int32),
                np.zeros((0, 3), np.float32))
    offset = np.asarray(grid.origin)
    verts = verts.astype(np.float32, copy=False)
    verts += offset.astype(np.float32)  # in place: the arrays are large, copies cost time
    # "descent" winds the faces outward for a field that is low inside; scikit-image's normals
    # point down the gradient whatever the option, i.e. inward for our field: flip them
    normals = normals.astype(np.float32, copy=False)
    np.negative(normals, out=normals)
    return verts, faces.astype(np.int32, copy=False), normals
