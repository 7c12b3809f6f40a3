"""Height-field clean-up after outlier removal (method.md §2, steps 2-4): hole filling, box
smoothing and per-frame mean removal. Pure numba kernels on (H, W) arrays, heights in px."""
from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, nogil=True)
def _fill_pass(h, valid, half, out, out_valid):
    H, W = h.shape
    filled = 0
    for i in range(H):
        for j in range(W):
            out[i, j] = h[i, j]
            out_valid[i, j] = valid[i, j]
            if valid[i, j]:
                continue
            s = 0.0
            c = 0
            for ii in range(max(i - half, 0), min(i + half + 1, H)):
                for jj in range(max(j - half, 0), min(j + half + 1, W)):
                    if valid[ii, jj]:
                        s += h[ii, jj]
                        c += 1
            if c > 0:
                out[i, j] = s / c
                out_valid[i, j] = True
                filled += 1
    return filled


def fill_holes(height: np.ndarray, holes: np.ndarray, *, window: int = 3) -> np.ndarray:
    """Each hole takes the mean of the valid pixels in its window; repeated until none is left.

    Pixels filled in one pass count as valid in the next (the hole shrinks from its rim).

    Parameters
    ----------
    height : (H, W) array
        Height, px.
    holes : (H, W) bool
        Pixels to replace.
    window : int
        Odd window size, px.

    Returns
    -------
    (H, W) float64. A frame with no valid pixel at all comes back as zeros.
    """
    h = np.ascontiguousarray(height, dtype=np.float64)
    valid = np.ascontiguousarray(~np.asarray(holes, dtype=bool))
    if valid.all():
        return h.copy()
    if not valid.any():
        return np.zeros_like(h)
    a, va = h.copy(), valid.copy()
    b, vb = np.empty_like(h), np.empty_like(valid)
    while True:
        _fill_pass(a, va, window // 2, b, vb)
        a, b, va, vb = b, a, vb, va
        if va.all():
            return a


@njit(cache=True, nogil=True)
def _box_rows(src, half, out):
    H, W = src.shape
    for i in range(H):
        for j in range(W):
            s = 0.0
            lo, hi = max(j - half, 0), min(j + half + 1, W)
            for jj in range(lo, hi):
                s += src[i, jj]
            out[i, j] = s / (hi - lo)


@njit(cache=True, nogil=True)
def _box_cols(src, half, out):
    H, W = src.shape
    for i in range(H):
        lo, hi = max(i - half, 0), min(i + half + 1, H)
        inv = 1.0 / (hi - lo)
        for j in range(W):
            s = 0.0
            for ii in range(lo, hi):
                s += src[ii, j]
            out[i, j] = s * inv


def box_smooth(height: np.ndarray, *, window: int = 3) -> np.ndarray:
    """k x k box mean (separable); at the frame edge the mean is over the pixels inside.

    Parameters
    ----------
    height : (H, W) array, px
    window : int
        Odd window, px; 1 returns a copy.
    """
    h = np.ascontiguousarray(height, dtype=np.float64)
    if window <= 1:
        return h.copy()
    tmp, out = np.empty_like(h), np.empty_like(h)
    _box_rows(h, window // 2, tmp)
    _box_cols(tmp, window // 2, out)
    return out


def remove_mean(height: np.ndarray) -> np.ndarray:
    """The frame minus its mean (removes global luminance drift, method.md §1-2)."""
    h = np.asarray(height, dtype=np.float64)
    return h - h.mean()
