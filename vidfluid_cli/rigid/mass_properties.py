"""Volume, centre of mass and inertia tensor of a closed triangle mesh, in numpy.

The integrals of 1, x, y, z, x², y², z², xy, yz, zx over the solid are turned into surface
integrals by the divergence theorem and summed in closed form over the triangles (each triangle
and the origin span a signed tetrahedron), following

    D. Eberly, "Polyhedral Mass Properties (Revisited)", Geometric Tools, 2002 (revised 2009),
    https://www.geometrictools.com/Documentation/PolyhedralMassProperties.pdf

which is exact for a polyhedron: a box's mesh gives the box's closed form to rounding.
"""
from __future__ import annotations

import numpy as np

#: the factors of Eberly's ten integrals (1, x, y, z, x², y², z², xy, yz, zx)
_MULT = np.array([1 / 6, 1 / 24, 1 / 24, 1 / 24, 1 / 60, 1 / 60, 1 / 60, 1 / 120, 1 / 120,
                  1 / 120])


def _triangles(vertices, faces) -> tuple[np.ndarray, np.ndarray]:
    """Checked (V, 3) float64 vertices and (F, 3) int64 faces; ValueError when unusable."""
    if vertices is None or faces is None or len(faces) == 0:
        raise ValueError("no mesh triangles (a mesh solid needs its vertices and faces, "
                         "loaded when the scene is validated)")
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    if v.ndim != 2 or v.shape[1] != 3 or f.ndim != 2 or f.shape[1] != 3:
        raise ValueError(f"vertices {v.shape} and faces {f.shape} must be (V, 3) and (F, 3)")
    if f.min() < 0 or f.max() >= len(v):
        raise ValueError(f"faces index vertices 0..{len(v) - 1} out of range "
                         f"({f.min()}..{f.max()})")
    return v, f


def signed_volume(vertices: np.ndarray, faces: np.ndarray) -> float:
    """Volume enclosed by a closed triangle mesh, m³: positive when it is wound outward.

    Parameters
    ----------
    vertices : (V, 3) float array
        m.
    faces : (F, 3) int array
        Counter-clockwise seen from outside for a positive volume.

    Returns
    -------
    float
        Sum over triangles of the signed tetrahedra ``a · (b × c) / 6``; 0 without triangles.
    """
    if vertices is None or faces is None or len(faces) == 0:
        return 0.0
    v, f = _triangles(vertices, faces)
    # about a vertex of the mesh rather than the origin: a mesh far from the origin would
    # otherwise sum large tetrahedra that cancel
    t = v[f] - v[f[0, 0]]
    return float(np.einsum("ij,ij->", t[:, 0], np.cross(t[:, 1], t[:, 2])) / 6.0)


def polyhedron_mass_properties(vertices: np.ndarray, faces: np.ndarray
                               ) -> tuple[float, np.ndarray, np.ndarray]:
    """Volume, centre of mass and inertia tensor of a solid bounded by a triangle mesh.

    Eberly's polyhedral mass properties (module docstring): exact for the polyhedron, at unit
    density (multiply the tensor by the density in kg/m³ for kg m²).

    Parameters
    ----------
    vertices : (V, 3) float array
        m.
    faces : (F, 3) int array
        Vertex indices of a closed (watertight) surface, counter-clockwise seen from outside
        (as :func:`vidfluid_cli.store.load_mesh` returns them).

    Returns
    -------
    volume : float
        m³.
    centre : (3,) float64
        Centre of mass (of the uniform solid), m, in the vertices' frame.
    inertia : (3, 3) float64
        Inertia tensor about ``centre`` along the frame's axes, m⁵ (kg m² per kg/m³):
        ``∫ (|r|² E − r rᵀ) dV`` with ``r`` from the centre.

    Raises
    ------
    ValueError
        No triangles, malformed arrays, or a volume that is not positive (an inward-wound or
        flat mesh has no inside to weigh).
    """
    v, f = _triangles(vertices, faces)
    # The integrals about a point near the mesh (not the origin) keep the second moments of a
    # far-off mesh from cancelling catastrophically when moved to the centre of mass.
    ref = 0.5 * (v.min(axis=0) + v.max(axis=0))
    t = v[f] - ref                                   # (F, 3 corners, 3 axes)
    w0, w1, w2 = t[:, 0], t[:, 1], t[:, 2]           # (F, 3): per axis, Eberly's x/y/z columns
    # Eberly's subexpressions, per axis at once
    temp0 = w0 + w1
    f1 = temp0 + w2
    temp1 = w0 * w0
    temp2 = temp1 + w1 * temp0
    f2 = temp2 + w2 * f1
    f3 = w0 * temp1 + w1 * temp2 + w2 * f2
    g0 = f2 + w0 * (f1 + w0)
    g1 = f2 + w1 * (f1 + w1)
    g2 = f2 + w2 * (f1 + w2)
    d = np.cross(w1 - w0, w2 - w0)                   # (F, 3): twice the area times the normal
    x, y, z = 0, 1, 2
    integral = np.array([
        np.sum(d[:, x] * f1[:, x]),
        np.sum(d[:, x] * f2[:, x]), np.sum(d[:, y] * f2[:, y]), np.sum(d[:, z] * f2[:, z]),
        np.sum(d[:, x] * f3[:, x]), np.sum(d[:, y] * f3[:, y]), np.sum(d[:, z] * f3[:, z]),
        np.sum(d[:, x] * (w0[:, y] * g0[:, x] + w1[:, y] * g1[:, x] + w2[:, y] * g2[:, x])),
        np.sum(d[:, y] * (w0[:, z] * g0[:, y] + w1[:, z] * g1[:, y] + w2[:, z] * g2[:, y])),
        np.sum(d[:, z] * (w0[:, x] * g0[:, z] + w1[:, x] * g1[:, z] + w2[:, x] * g2[:, z])),
    ]) * _MULT
    volume = float(integral[0])
    if not volume > 0:
        raise ValueError(f"the mesh encloses a volume of {volume:.6g} m^3: it must be closed "
                         f"and wound outward")
    c = integral[1:4] / volume
    # second moments about ref, then moved to the centre of mass (parallel axis theorem)
    xx = integral[5] + integral[6] - volume * (c[1] ** 2 + c[2] ** 2)
    yy = integral[4] + integral[6] - volume * (c[2] ** 2 + c[0] ** 2)
    zz = integral[4] + integral[5] - volume * (c[0] ** 2 + c[1] ** 2)
    xy = -(integral[7] - volume * c[0] * c[1])
    yz = -(integral[8] - volume * c[1] * c[2])
    zx = -(integral[9] - volume * c[2] * c[0])
    inertia = np.array([[xx, xy, zx], [xy, yy, yz], [zx, yz, zz]])
    return volume, c + ref, inertia
