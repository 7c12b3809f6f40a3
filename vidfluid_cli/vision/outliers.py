"""Statistical outlier removal on a height field's points (x, y, h) (method.md §2, step 1).

For each pixel the mean 3D distance to its k nearest other points; pixels whose mean exceeds
mu + n_std sigma (global mean and standard deviation of those means) are outliers. This is PCL's
/Open3D's ``statistical outlier removal``, but the points lie on the pixel grid, so instead of a
tree the k nearest are found by scanning pixel offsets in order of growing in-plane distance: a
point at in-plane squared distance r2 is at least that far in 3D, so the scan stops as soon as
r2 reaches the current k-th smallest squared distance. Beyond the precomputed disc the scan goes
on ring by ring. The result is the exact k-NN (the same neighbours as scipy's cKDTree, up to ties).
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

_DISC = 8  # Chebyshev radius of the precomputed, distance-sorted offsets


def _sorted_offsets(radius: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    dy, dx = np.mgrid[-radius:radius + 1, -radius:radius + 1]
    dy, dx = dy.ravel(), dx.ravel()
    r2 = dx * dx + dy * dy
    keep = r2 > 0
    dy, dx, r2 = dy[keep], dx[keep], r2[keep]
    order = np.argsort(r2, kind="stable")
    return dy[order].astype(np.int64), dx[order].astype(np.int64), r2[order].astype(np.float64)


_OFF_DY, _OFF_DX, _OFF_R2 = _sorted_offsets(_DISC)


@njit(cache=True, inline="always")
def _sorted_push(buf, n, k, v):
    """Keep the k smallest values ascending in ``buf[:n]``; returns the new n.

    Candidates arrive in order of in-plane distance and heights vary slowly, so a new value
    usually lands at the end: insertion from the back costs a compare or two, less than a heap.
    """
    if n == k:
        if v >= buf[k - 1]:
            return n
        i = k - 1
    else:
        i = n
        n += 1
    while i > 0 and buf[i - 1] > v:
        buf[i] = buf[i - 1]
        i -= 1
    buf[i] = v
    return n


@njit(cache=True, nogil=True, fastmath={"reassoc", "nsz", "contract"})
def _mean_sqrt(buf, n):
    s = 0.0
    for m in range(n):
        s += math.sqrt(buf[m])
    return s / max(n, 1)


@njit(cache=True, nogil=True)
def _knn_pixel(h, i, j, k, off_dy, off_dx, off_r2, disc, buf):
    """Exact mean distance of pixel (i, j) to its k nearest: scan by in-plane distance."""
    H, W = h.shape
    hij = h[i, j]
    n = 0
    for o in range(off_dy.shape[0]):
        r2 = off_r2[o]
        if n == k and r2 >= buf[k - 1]:
            return _mean_sqrt(buf, n)
        ii = i + off_dy[o]
        jj = j + off_dx[o]
        if ii < 0 or ii >= H or jj < 0 or jj >= W:
            continue
        dh = h[ii, jj] - hij
        n = _sorted_push(buf, n, k, r2 + dh * dh)
    w = disc
    # rings beyond the disc: every unvisited point is at least (w + 1)^2 away in-plane
    while not (n == k and buf[k - 1] <= (w + 1) * (w + 1)) and w <= H + W:
        w += 1
        for di in range(-w, w + 1):
            ii = i + di
            if ii < 0 or ii >= H:
                continue
            step = 1 if (di == -w or di == w) else 2 * w
            for dj in range(-w, w + 1, step):
                jj = j + dj
                if jj < 0 or jj >= W:
                    continue
                dh = h[ii, jj] - hij
                n = _sorted_push(buf, n, k, float(di * di + dj * dj) + dh * dh)
    return _mean_sqrt(buf, n)


@njit(cache=True, nogil=True, fastmath={"reassoc", "nsz", "contract"})
def _knn_mean_distance(h, k, off_dy, off_dx, off_r2, disc, n_full, n_part, r2_next, out):
    """Mean k-NN distance of every pixel.

    Fast path (interior pixels): the k nearest are almost always the ``n_full`` offsets of the
    complete in-plane shells plus the ``k - n_full`` nearest of the next shell (offsets
    ``n_full:n_part``). That holds exactly when every full-shell distance is at most every
    partial-shell distance and the (k - n_full)-th partial one is at most ``r2_next``, the in-plane
    distance of everything farther; both are checked, and pixels that fail (and the border) take
    the general scan. The full shells are summed row by row, a loop the compiler vectorises.
    """
    H, W = h.shape
    buf = np.empty(k, dtype=np.float64)
    acc = np.empty(W, dtype=np.float64)
    mx = np.empty(W, dtype=np.float64)
    need = k - n_full
    part = np.empty(max(n_part - n_full, 1), dtype=np.float64)
    fast = n_part > 0
    for i in range(H):
        if not fast or i < disc or i >= H - disc:
            for j in range(W):
                out[i, j] = _knn_pixel(h, i, j, k, off_dy, off_dx, off_r2, disc, buf)
            continue
        j0, j1 = disc, W - disc
        for j in range(j0, j1):
            acc[j] = 0.0
            mx[j] = 0.0
        for o in range(n_full):
            ri = i + off_dy[o]
            dx = off_dx[o]
            r2 = off_r2[o]
            for j in range(j0, j1):
                dh = h[ri, j + dx] - h[i, j]
                d2 = r2 + dh * dh
                acc[j] += math.sqrt(d2)
                mx[j] = max(mx[j], d2)
        for j in range(W):
            if j < j0 or j >= j1:
                out[i, j] = _knn_pixel(h, i, j, k, off_dy, off_dx, off_r2, disc, buf)
                continue
            hij = h[i, j]
            m = 0
            for o in range(n_full, n_part):  # the partial shell, sorted (4 or 8 values)
                dh = h[i + off_dy[o], j + off_dx[o]] - hij
                v = off_r2[o] + dh * dh
                ii = m
                while ii > 0 and part[ii - 1] > v:
                    part[ii] = part[ii - 1]
                    ii -= 1
                part[ii] = v
                m += 1
            if need == 0:
                ok = mx[j] <= part[0]
            else:
                ok = mx[j] <= part[0] and part[need - 1] <= r2_next
            if ok:
                s = acc[j]
                for q in range(need):
                    s += math.sqrt(part[q])
                out[i, j] = s / k
            else:
                out[i, j] = _knn_pixel(h, i, j, k, off_dy, off_dx, off_r2, disc, buf)


def _shells(k: int) -> tuple[int, int, float]:
    """(n_full, n_part, r2_next) of the fast path for k neighbours; n_part 0 disables it."""
    r2 = _OFF_R2
    n = len(r2)
    if k >= n:
        return 0, 0, 0.0
    shell_r2 = r2[k - 1] if k > 0 else r2[0]
    n_full = int(np.searchsorted(r2, shell_r2, side="left"))
    n_part = int(np.searchsorted(r2, shell_r2, side="right"))
    if n_full == k:  # k ends exactly on a shell boundary: the "partial" shell is the next one
        n_part = int(np.searchsorted(r2, r2[k], side="right"))
    if n_part >= n or r2[min(n_part, n - 1)] > (_DISC + 1) ** 2 - 1:
        return 0, 0, 0.0  # shells reach past the precomputed disc's complete circle
    return n_full, n_part, float(r2[n_part])


def knn_mean_distance(height: np.ndarray, k: int = 30) -> np.ndarray:
    """Mean distance (px) of every pixel's point (x, y, h) to its k nearest other points.

    Parameters
    ----------
    height : (H, W) array
        Height, px.
    k : int
        Neighbours (the point itself excluded).

    Returns
    -------
    (H, W) float64, px.
    """
    h = np.ascontiguousarray(height, dtype=np.float64)
    k = int(min(k, h.size - 1))
    out = np.empty_like(h)
    if k < 1:
        out[:] = 0.0
        return out
    n_full, n_part, r2_next = _shells(k)
    _knn_mean_distance(h, k, _OFF_DY, _OFF_DX, _OFF_R2, _DISC, n_full, n_part, r2_next, out)
    return out


def statistical_outliers(height: np.ndarray, *, k: int = 30, n_std: float = 2.0) -> np.ndarray:
    """Outlier mask (H, W) bool: mean k-NN distance above mu + n_std sigma (method.md §2)."""
    md = knn_mean_distance(height, k)
    mu, sigma = float(md.mean()), float(md.std())
    return md > mu + n_std * sigma


def statistical_outliers_kdtree(height: np.ndarray, *, k: int = 30, n_std: float = 2.0
                                ) -> np.ndarray:
    """Reference implementation with scipy's exact cKDTree (tests and benchmarks)."""
    from scipy.spatial import cKDTree

    H, W = height.shape
    yy, xx = np.mgrid[0:H, 0:W]
    pts = np.column_stack([xx.ravel(), yy.ravel(), np.asarray(height, float).ravel()])
    d, _ = cKDTree(pts).query(pts, k=k + 1)
    md = d[:, 1:].mean(axis=1)
    return (md > md.mean() + n_std * md.std()).reshape(H, W)


def highlight_mask(intensity: np.ndarray, *, n_sigma: float = 4.0) -> np.ndarray:
    """Specular highlights: pixels brighter than median + n_sigma robust standard deviations.

    Lambertian shading of gentle water varies smoothly around its median; glints add a
    saturating bright spike on top. The global SFS solver would spread such a spike along the
    light direction (a streak, not a local spike the height-domain outlier removal could catch), so
    the stage masks and fills them in the intensity before SFS (an addition to method.md §2).

    Parameters
    ----------
    intensity : (H, W) array
        Normalised grey level E.
    n_sigma : float
        Threshold in robust standard deviations (1.4826 x median absolute deviation).

    Returns
    -------
    (H, W) bool
    """
    E = np.asarray(intensity, dtype=np.float64)
    sample = E[::2, ::2]  # a quarter of the pixels fixes median and MAD well enough, 4x cheaper
    med = float(np.median(sample))
    mad = 1.4826 * float(np.median(np.abs(sample - med)))
    if mad <= 0.0:
        return np.zeros(E.shape, dtype=bool)
    return E > med + n_sigma * mad
