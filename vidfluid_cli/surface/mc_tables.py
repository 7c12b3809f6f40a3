"""Marching-cubes case tables, generated (not copied) by walking the cube's faces.

For each of the 256 inside/outside patterns of a cube's corners, every face contributes
segments between the crossings on its edges; a face with two diagonal inside corners (the
ambiguous case) always separates the inside corners. That choice depends only on the face's
own four corners, so two cells sharing a face draw the same segments on it, and the surface is
crack-free (watertight) across cells. Segments are directed (from the crossing before a run of
inside corners to the one after it, counter-clockwise seen from outside the cube), they chain
into closed loops, and each loop is triangulated as a fan.

Corner numbering: corner c sits at offset ``CORNERS[c]`` (x, y, z) from the cell's lowest
node; edge e joins corners ``EDGES[e]``.
"""
from __future__ import annotations

import numpy as np

CORNERS = np.array([(0, 0, 0), (1, 0, 0), (1, 1, 0), (0, 1, 0),
                    (0, 0, 1), (1, 0, 1), (1, 1, 1), (0, 1, 1)], dtype=np.int64)
EDGES = np.array([(0, 1), (1, 2), (2, 3), (3, 0), (4, 5), (5, 6), (6, 7), (7, 4),
                  (0, 4), (1, 5), (2, 6), (3, 7)], dtype=np.int64)
#: faces as corner cycles, counter-clockwise seen from outside the cube
FACES = ((0, 3, 2, 1), (4, 5, 6, 7), (0, 1, 5, 4), (3, 7, 6, 2), (0, 4, 7, 3), (1, 2, 6, 5))


def _edge_of(a: int, b: int) -> int:
    for e, (p, q) in enumerate(EDGES):
        if {int(p), int(q)} == {a, b}:
            return e
    raise KeyError((a, b))


_FACE_EDGES = [{_edge_of(c[t - 1], c[t]) for t in range(4)} for c in FACES]


def _triangles(case: int) -> list[tuple[int, int, int]]:
    inside = [(case >> c) & 1 == 1 for c in range(8)]
    nxt: dict[int, int] = {}
    for cyc in FACES:
        n = len(cyc)
        for t in range(n):
            if inside[cyc[t]] and not inside[cyc[t - 1]]:
                u = t
                while inside[cyc[(u + 1) % n]]:
                    u = (u + 1) % n
                start = _edge_of(cyc[t - 1], cyc[t])
                end = _edge_of(cyc[u], cyc[(u + 1) % n])
                assert start not in nxt
                nxt[start] = end
    tris = []
    while nxt:
        first = min(nxt)
        loop = [first]
        e = nxt.pop(first)
        while e != first:
            loop.append(e)
            e = nxt.pop(e)
        tris += _fan(loop)
    return tris


def _fan(loop: list[int]) -> list[tuple[int, int, int]]:
    """Fan triangulation of a loop from the first apex whose triangles leave every cube face.

    A triangle with all three corners on one face's edges would lie in the face, and the cell
    on the other side may draw the same triangle: a doubled sheet. Such fans are skipped.
    """
    for r in range(len(loop)):
        lp = loop[r:] + loop[:r]
        fan = [(lp[0], lp[k], lp[k + 1]) for k in range(1, len(lp) - 1)]
        if not any(set(t) <= face for t in fan for face in _FACE_EDGES):
            return fan
    raise AssertionError(f"no valid fan for loop {loop}")


def build_tables() -> tuple[np.ndarray, np.ndarray]:
    """``(counts, table)``: triangles per case (256,) and their cube edges (256, T, 3), -1 padded."""
    cases = [_triangles(c) for c in range(256)]
    most = max(len(t) for t in cases)
    table = np.full((256, most, 3), -1, dtype=np.int64)
    counts = np.zeros(256, dtype=np.int64)
    for c, tris in enumerate(cases):
        counts[c] = len(tris)
        if tris:
            table[c, :len(tris)] = tris
    return counts, table


TRI_COUNTS, TRI_TABLE = build_tables()
#: cube edge -> (axis, dx, dy, dz): the grid edge along ``axis`` from the node at that offset
EDGE_GRID = np.array([(int(np.flatnonzero(CORNERS[a] != CORNERS[b])[0]),
                       *np.minimum(CORNERS[a], CORNERS[b])) for a, b in EDGES], dtype=np.int64)
