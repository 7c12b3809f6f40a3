"""Marching cubes on a :class:`~vidfluid_cli.surface.field.Grid` field (scikit-image's Lewiner).

scikit-image's ``marching_cubes`` (Lewiner et al. 2003, the topologically consistent table) is the
mesher: it is compiled, its output is indexed (shared vertices), which is what makes a closed
surface watertight as a trimesh, and ``benchmarks/bench_mesh.py`` measures that wrapping it costs
no time. The wrapper crops the grid to the nodes next to a sign change before meshing, so empty
air and deep water above and below the surface band are not visited.

References
----------
Lewiner, T., Lopes, H., Vieira, A. W., Tavares, G. (2003). Efficient implementation of marching
cubes' cases with topological guarantees. Journal of Graphics Tools 8(2), 1-15.
"""
from __future__ import annotations

import numpy as np
from skimage.measure import marching_cubes as _skimage_marching_cubes

from .field import Grid


def _band_box(phi: np.ndarray, level: float) -> tuple[slice, slice, slice] | None:
    """Index box of the nodes whose cell may hold the level set (one node of slack each side)."""
    inside = phi < level
    boxes = []
    for axis in range(3):
        other = tuple(a for a in range(3) if a != axis)
        has_in = inside.any(axis=other)
        has_out = (~inside).any(axis=other)
        # a cell straddles the level only where both signs occur in two neighbouring planes
        mixed = has_in & has_out
        mixed[:-1] |= has_in[:-1] & has_out[1:] | has_out[:-1] & has_in[1:]
        idx = np.flatnonzero(mixed)
        if idx.size == 0:
            return None
        boxes.append(slice(max(int(idx[0]) - 1, 0), min(int(idx[-1]) + 2, phi.shape[axis])))
    return tuple(boxes)  # type: ignore[return-value]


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
    box = _band_box(phi, level)
    empty = (np.zeros((0, 3), np.float32), np.zeros((0, 3), np.int32), np.zeros((0, 3), np.float32))
    if box is None:
        return empty
    sub = phi[box]
    if min(sub.shape) < 2:
        return empty
    verts, faces, normals, _ = _skimage_marching_cubes(
        np.ascontiguousarray(sub, dtype=np.float32), level=level, spacing=(grid.cell,) * 3,
        gradient_direction="descent", method="lewiner")
    offset = np.asarray(grid.origin) + grid.cell * np.array([s.start for s in box])
    verts = (verts + offset).astype(np.float32)
    # "descent" winds the faces outward for a field that is low inside; scikit-image's normals
    # point down the gradient whatever the option, i.e. inward for our field: flip them
    return verts, faces.astype(np.int32), (-normals).astype(np.float32)
