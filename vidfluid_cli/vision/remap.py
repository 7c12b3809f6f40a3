"""Colour remapping of a height field (the paper's eq. 2-3, method.md §2).

Heights map linearly to grey levels spanning the frame's own Y range,

    G = (h - hmin) (Gmax - Gmin) / (hmax - hmin) + Gmin,

and a table from grey level to colour, built from the frame, gives each grey an RGB colour that
carries that grey in the frame. Where a grey level has several colours the table keeps the one
whose pixel is most like its 8 neighbours (smallest sum of squared RGB differences), i.e. a colour
from the inside of a smooth region rather than an edge or a speck of noise. Grey levels the frame
does not contain take the nearest level that it does.
"""
from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, nogil=True)
def _neighbour_ssd(rgb, out):
    H, W, _ = rgb.shape
    for i in range(H):
        for j in range(W):
            s = 0.0
            for di in range(-1, 2):
                ii = min(max(i + di, 0), H - 1)
                for dj in range(-1, 2):
                    if di == 0 and dj == 0:
                        continue
                    jj = min(max(j + dj, 0), W - 1)
                    for c in range(3):
                        d = float(rgb[i, j, c]) - float(rgb[ii, jj, c])
                        s += d * d
            out[i, j] = s


@njit(cache=True, nogil=True)
def _build_table(grey8, rgb, ssd, table, have):
    H, W = grey8.shape
    best = np.full(256, np.inf)
    for i in range(H):
        for j in range(W):
            g = grey8[i, j]
            if ssd[i, j] < best[g]:
                best[g] = ssd[i, j]
                for c in range(3):
                    table[g, c] = rgb[i, j, c]
                have[g] = True
    # grey levels absent from the frame: nearest present level
    last = -1
    for g in range(256):
        if have[g]:
            last = g
    if last < 0:
        return
    nearest = np.empty(256, dtype=np.int64)
    prev = -1
    for g in range(256):
        if have[g]:
            prev = g
        nearest[g] = prev
    nxt = -1
    for g in range(255, -1, -1):
        if have[g]:
            nxt = g
        if not have[g]:
            a, b = nearest[g], nxt
            if a < 0:
                src = b
            elif b < 0:
                src = a
            else:
                src = a if g - a <= b - g else b
            for c in range(3):
                table[g, c] = table[src, c]


@njit(cache=True, nogil=True)
def _apply(height, hmin, scale, gmin, table, out):
    H, W = height.shape
    for i in range(H):
        for j in range(W):
            g = int((height[i, j] - hmin) * scale + gmin + 0.5)
            g = min(max(g, 0), 255)
            for c in range(3):
                out[i, j, c] = table[g, c]


def colour_remap(height: np.ndarray, bgr: np.ndarray, grey: np.ndarray) -> np.ndarray:
    """Colour-remapped height of one frame.

    Parameters
    ----------
    height : (H, W) array
        Height, px.
    bgr : (H, W, 3) uint8
        The frame as decoded (OpenCV's BGR order).
    grey : (H, W) array
        The frame's Y (YUV) in [0, 1].

    Returns
    -------
    (H, W, 3) uint8, RGB.
    """
    rgb = np.ascontiguousarray(bgr[..., ::-1])
    grey8 = np.clip(np.rint(np.asarray(grey) * 255.0), 0, 255).astype(np.int64)
    ssd = np.empty(grey8.shape)
    _neighbour_ssd(rgb, ssd)
    table = np.zeros((256, 3), dtype=np.uint8)
    have = np.zeros(256, dtype=np.bool_)
    _build_table(grey8, rgb, ssd, table, have)
    gmin, gmax = int(grey8.min()), int(grey8.max())
    h = np.ascontiguousarray(height, dtype=np.float64)
    hmin, hmax = float(h.min()), float(h.max())
    scale = (gmax - gmin) / (hmax - hmin) if hmax > hmin else 0.0
    out = np.empty(h.shape + (3,), dtype=np.uint8)
    _apply(h, hmin, scale, float(gmin), table, out)
    return out
