"""Outlier removal on a height field (method.md §2, step 1), and the highlight mask.

:func:`local_outliers` (the stage's default, ``reconstruct.outlier_method: local``) tests each
pixel's residual against the median of its window (neighbours 2 px apart) in local robust
standard deviations.
:func:`statistical_outliers` is method.md's statistical outlier removal on the points (x, y, h),
kept as ``outlier_method: knn``: with sub-pixel heights the 1 px grid spacing dominates the
distances, so it flags mainly the frame border (whose points have farther neighbours).

Statistical outlier removal (knn):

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


@njit(cache=True, nogil=True, inline="always")
def _neighbour(h, valid, i, j, ii, jj):
    """(ok, value) of neighbour (ii, jj) of the centre (i, j); see :func:`_median_residual`."""
    H, W = h.shape
    ci = min(max(ii, 0), H - 1)
    cj = min(max(jj, 0), W - 1)
    if ii == ci and jj == cj:
        return valid[ii, jj], h[ii, jj]
    ri = min(max(2 * ci - ii, 0), H - 1)
    rj = min(max(2 * cj - jj, 0), W - 1)
    # a reflection through, or onto, the centre would copy a spike into its own window
    if (ci == i and cj == j) or (ri == i and rj == j):
        return False, 0.0
    if not (valid[ci, cj] and valid[ri, rj]):
        return False, 0.0
    return True, 2.0 * h[ci, cj] - h[ri, rj]


@njit(cache=True, nogil=True, inline="always")
def _insert(buf, n, v):
    """Insert v into the ascending ``buf[:n]``; returns n + 1 (at most 48 values: insertion is
    cheaper than a selection)."""
    m = n
    while m > 0 and buf[m - 1] > v:
        buf[m] = buf[m - 1]
        m -= 1
    buf[m] = v
    return n + 1


def _batcher_pairs(n: int) -> list[tuple[int, int]]:
    """Comparators (a, b), a < b, of Batcher's odd-even merge sort of n (a power of 2) inputs."""
    pairs = []
    p = 1
    while p < n:
        k = p
        while k >= 1:
            for j in range(k % p, n - k, 2 * k):
                for i in range(min(k, n - j - k)):
                    if (i + j) // (2 * p) == (i + j + k) // (2 * p):
                        pairs.append((i + j, i + j + k))
            k //= 2
        p *= 2
    return pairs


_NETWORKS: dict[int, tuple[int, np.ndarray, np.ndarray]] = {}


def _median_network(n_values: int) -> tuple[int, np.ndarray, np.ndarray]:
    """(P, a, b): a comparator network whose outputs P/2 - 1 and P/2 are the two middle values
    of n_values (even) inputs padded to P = 2^m with equally many -big and +big values (padding
    both ends alike leaves the middle unchanged). Batcher's network pruned to the comparators
    those two outputs depend on: 157 of 191 for the 24 neighbours of a 5x5 window."""
    if n_values not in _NETWORKS:
        P = 1
        while P < n_values:
            P *= 2
        need = {P // 2 - 1, P // 2}
        kept = []
        for a, b in reversed(_batcher_pairs(P)):
            if a in need or b in need:
                kept.append((a, b))
                need.update((a, b))
        kept.reverse()
        _NETWORKS[n_values] = (P, np.array([a for a, _ in kept], np.int64),
                               np.array([b for _, b in kept], np.int64))
    return _NETWORKS[n_values]


_BIG = 1e300  # padding: beyond any height, finite so that min/max stay fast


@njit(cache=True, nogil=True, fastmath=True)
def _median_residual_interior(h, valid, all_valid, half, P, pa, pb, out):
    """:func:`_median_residual` on the interior pixels (window inside the frame).

    A whole row at a time through a comparator network (:func:`_median_network`): branch-free
    min/max over the row, which the compiler vectorises; a quickselect per pixel mispredicts its
    branches on noisy heights and took 4-8x longer. A missing pair (invalid neighbour or partner)
    enters as one -big and one +big, which leaves the middle of the rest unchanged.
    """
    H, W = h.shape
    n = (2 * half + 1) * (2 * half + 1) - 1
    pad = (P - n) // 2
    Wi = W - 2 * half
    if Wi <= 0:
        return
    B = np.empty((P, Wi), dtype=np.float64)
    pairs = np.empty(Wi, dtype=np.int64)
    for s in range(pad):
        for j in range(Wi):
            B[s, j] = -_BIG
            B[P - 1 - s, j] = _BIG
    for i in range(half, H - half):
        s = pad
        for j in range(Wi):
            pairs[j] = 0
        for di in range(0, half + 1):
            for dj in range(-half, half + 1):
                if di == 0 and dj <= 0:
                    continue  # each pair (d, -d) once
                ra = h[i + di]
                rb = h[i - di]
                xa = B[s]
                xb = B[s + 1]
                if all_valid:
                    for j in range(Wi):
                        xa[j] = ra[j + half + dj]
                        xb[j] = rb[j + half - dj]
                else:
                    va = valid[i + di]
                    vb = valid[i - di]
                    for j in range(Wi):
                        if va[j + half + dj] and vb[j + half - dj]:
                            xa[j] = ra[j + half + dj]
                            xb[j] = rb[j + half - dj]
                            pairs[j] += 1
                        else:
                            xa[j] = -_BIG
                            xb[j] = _BIG
                s += 2
        for c in range(pa.shape[0]):
            x = B[pa[c]]
            y = B[pb[c]]
            for j in range(Wi):
                u = x[j]
                v = y[j]
                x[j] = min(u, v)
                y[j] = max(u, v)
        lo = B[P // 2 - 1]
        hi = B[P // 2]
        for j in range(Wi):
            if all_valid or (pairs[j] > 0 and valid[i, j + half]):
                out[i, j + half] = h[i, j + half] - 0.5 * (lo[j] + hi[j])
            else:
                out[i, j + half] = 0.0


@njit(cache=True, nogil=True)
def _median_residual(h, valid, half, out):
    """Height minus the median of its (2 half + 1)^2 window, centre left out.

    Neighbours outside the frame are taken from the point reflection through the nearest border
    pixel (2 h[border] - h[mirror]): that continues a plane exactly, where an even (mirror) or
    one-sided window would report the slope of a sloping surface as an outlier at the border.
    Neighbours enter in point-symmetric pairs (offset d and -d): when one of the pair is missing
    (invalid, or a reflection that would involve the centre) both are left out, so the window
    stays symmetric and the median of a plane is exactly its centre value. A pixel with no
    neighbour pair gets residual 0. Only the band of ``half`` pixels along the border is done
    here; the interior is :func:`_median_residual_interior`'s.
    """
    H, W = h.shape
    n_max = (2 * half + 1) * (2 * half + 1) - 1
    buf = np.empty(n_max, dtype=np.float64)
    for i in range(H):
        inner_row = half <= i < H - half
        for j in range(W):
            if inner_row and half <= j < W - half:
                continue  # done by _median_residual_interior
            n = 0
            for di in range(0, half + 1):
                for dj in range(-half, half + 1):
                    if di == 0 and dj <= 0:
                        continue  # each pair once: di > 0, or di == 0 and dj > 0
                    ok_a, a = _neighbour(h, valid, i, j, i + di, j + dj)
                    if not ok_a:
                        continue
                    ok_b, b = _neighbour(h, valid, i, j, i - di, j - dj)
                    if not ok_b:
                        continue
                    n = _insert(buf, n, a)
                    n = _insert(buf, n, b)
            if n == 0:
                out[i, j] = 0.0
            else:
                out[i, j] = h[i, j] - 0.5 * (buf[n // 2 - 1] + buf[n // 2])


def _lattice_residual(h: np.ndarray, ok: np.ndarray, window: int, r: np.ndarray) -> None:
    """:func:`_median_residual_interior` and :func:`_median_residual` on one lattice, into r."""
    if ok.any():
        P, pa, pb = _median_network(window * window - 1)
        _median_residual_interior(h, ok, bool(ok.all()), window // 2, P, pa, pb, r)
        _median_residual(h, ok, window // 2, r)
        r[~ok] = 0.0


def median_residual(height: np.ndarray, *, window: int = 5, stride: int = 1,
                    valid: np.ndarray | None = None
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Residual of each pixel against the median of its window (see :func:`local_outliers`).

    Parameters
    ----------
    height : (H, W) array
        Height, px.
    window : int
        Odd window size in lattice steps (>= 3): the neighbours are the pixels at offsets
        ``stride * (di, dj)``, ``|di|, |dj| <= window // 2``, the centre left out.
    stride : int
        Lattice spacing, px (>= 1). With ``stride`` s the residual of pixel (i, j) is taken on
        the sub-lattice ``h[i % s::s, j % s::s]``, whose every pixel is an s-th one of the
        frame: 1 is the plain window; 2 is blind to a pattern that alternates sign from pixel to
        pixel (see :func:`local_outliers`).
    valid : (H, W) bool, optional
        Pixels that may serve as neighbours and get a residual (default all).

    Returns
    -------
    h : (H, W) float64
        The height, non-finite values set to 0.
    ok : (H, W) bool
        ``valid`` (default all) and finite.
    r : (H, W) float64
        h - window median, px; 0 where not ``ok`` or no neighbour pair is.
    """
    h = np.ascontiguousarray(height, dtype=np.float64)
    if h.ndim != 2:
        raise ValueError(f"height must be 2-D, got shape {h.shape}")
    if window < 3 or window % 2 == 0:
        raise ValueError(f"outlier window must be odd and >= 3, got {window}")
    if stride < 1:
        raise ValueError(f"outlier stride must be >= 1, got {stride}")
    ok = np.ones(h.shape, dtype=bool) if valid is None else np.ascontiguousarray(valid, bool)
    if ok.shape != h.shape:
        raise ValueError(f"valid mask shape {ok.shape} != height shape {h.shape}")
    finite = np.isfinite(h)
    if not finite.all():  # NaN/inf are holes, not values (and would break the min/max network)
        ok = ok & finite
        h = np.where(finite, h, 0.0)
    r = np.zeros_like(h)
    if stride == 1:
        _lattice_residual(h, ok, window, r)
        return h, ok, r
    for a in range(min(stride, h.shape[0])):
        for b in range(min(stride, h.shape[1])):
            rs = np.zeros(h[a::stride, b::stride].shape)
            _lattice_residual(np.ascontiguousarray(h[a::stride, b::stride]),
                              np.ascontiguousarray(ok[a::stride, b::stride]), window, rs)
            r[a::stride, b::stride] = rs
    return h, ok, r


@njit(cache=True, nogil=True, inline="always")
def _box_rms(r, ok, clip, clip_scale, half, S, N, out):
    """out = sqrt(mean of min(r^2, c^2) over the ``ok`` pixels of each (2 half + 1)^2 box), with
    c = clip (a scalar) where ``clip_scale`` is None, else clip * clip_scale[pixel].

    Summed-area tables S, N ((H + 1, W + 1), first row and column 0): O(1) per pixel whatever
    the box. A box with no ``ok`` pixel gets 0.
    """
    H, W = r.shape
    for i in range(H):
        rs = 0.0
        rn = 0.0
        for j in range(W):
            if ok[i, j]:
                c = clip if clip_scale is None else clip * clip_scale[i, j]
                rs += min(r[i, j] * r[i, j], c * c)
                rn += 1.0
            S[i + 1, j + 1] = S[i, j + 1] + rs
            N[i + 1, j + 1] = N[i, j + 1] + rn
    for i in range(H):
        i0 = max(i - half, 0)
        i1 = min(i + half + 1, H)
        for j in range(W):
            j0 = max(j - half, 0)
            j1 = min(j + half + 1, W)
            n = N[i1, j1] - N[i0, j1] - N[i1, j0] + N[i0, j0]
            v = S[i1, j1] - S[i0, j1] - S[i1, j0] + S[i0, j0]
            out[i, j] = math.sqrt(max(v, 0.0) / n) if n > 0.5 else 0.0


@njit(cache=True, nogil=True)
def _two_pass_scale(r, ok, clip1, clip2, half, out):
    """:func:`local_scale`'s two passes: clipped at the scalar ``clip1``, then at ``clip2``
    times the first pass's scale of each pixel."""
    H, W = r.shape
    S = np.zeros((H + 1, W + 1))
    N = np.zeros((H + 1, W + 1))
    s1 = np.empty((H, W))
    _box_rms(r, ok, clip1, None, half, S, N, s1)
    _box_rms(r, ok, clip2, s1, half, S, N, out)


_SCALE_HALF = 7         # local noise scale: a 15 x 15 px box
_SCALE_FIRST_CLIP = 10.0  # first pass: residuals clipped at this many global robust sigmas
_SCALE_CLIP = 3.0       # second pass: clipped at this many first-pass local sigmas


def local_scale(residual: np.ndarray, ok: np.ndarray, *, half: int = _SCALE_HALF
                ) -> np.ndarray:
    """Local noise scale of a residual field: a clipped RMS over a box, in two passes.

    Pass 1 clips each squared residual at (10 sigma_g)^2, sigma_g = 1.4826 median |r| (over
    the ``ok`` pixels of every second row and column: a quarter fixes a median well enough),
    and averages over the ``ok`` pixels of the (2 half + 1)^2 box; pass 2 clips at
    (3 sigma_1)^2 with the pass-1 scale of the pixel itself and averages again. The clip keeps
    the outliers (a one-pixel spike, a 3x3 pit) from raising the scale of their own window by
    more than a few per cent; the RMS, unlike a median, follows the heavier-than-Gaussian tails
    of a curvature-dominated residual, so that the crests of clean waves do not pass for spikes.

    Parameters
    ----------
    residual : (H, W) array
        Residual, px (:func:`median_residual`).
    ok : (H, W) bool
        Pixels that enter the average.
    half : int
        Half-width of the box, px.

    Returns
    -------
    (H, W) float64, px; 0 where the box holds no ``ok`` pixel.
    """
    r = np.ascontiguousarray(residual, dtype=np.float64)
    ok = np.ascontiguousarray(ok, dtype=bool)
    sample = r[::2, ::2][ok[::2, ::2]]
    if sample.size == 0:
        sample = r[ok]
    sigma_g = 1.4826 * float(np.median(np.abs(sample))) if sample.size else 0.0
    out = np.empty_like(r)
    _two_pass_scale(r, ok, _SCALE_FIRST_CLIP * sigma_g, _SCALE_CLIP, int(half), out)
    return out


def local_outliers(height: np.ndarray, *, window: int = 5, stride: int = 2,
                   n_sigma: float = 2.8, valid: np.ndarray | None = None) -> np.ndarray:
    """Outliers of a height field: residuals against a robust local fit, in local sigmas.

    Each pixel's residual r = h - median of its neighbours at offsets ``stride * (di, dj)``,
    ``|di|, |dj| <= window // 2`` (centre left out; a plane is continued exactly across the
    frame border). Smooth water leaves only a small curvature residual; a spike, or a pit of up
    to 4 x 4 px at the defaults, stands out by its full height because fewer than half the
    neighbours share it.

    Why stride 2: the Fourier SFS with central differences in both the data term and the
    regulariser (``smooth_stencil: central``, the solver before issue 15), whose symbol sin k
    vanishes at the Nyquist frequency, leaves amplified noise that alternates sign from pixel to
    pixel along the light (the residual of a noisy clip is correlated +0.5 to +0.7 at 2 px and
    negatively at 1 px; docs/reconstruct.md). Neighbours at even offsets share that pattern and
    cancel it; on white noise the 24 neighbours of stride 2 are as good as those of stride 1,
    and only the curvature residual of clean water grows (about 2x), which the local scale
    absorbs. The default forward-difference smoothness damps that noise at its source; stride 2
    still flags fewer clean pixels of clean water (0.15-0.27 % against 0.6-0.75 % at stride 1,
    docs/reconstruct.md), so it stays the default.

    The noise scale is local (:func:`local_scale`: a two-pass clipped RMS over a 15 x 15 px
    box), because it is not uniform: a clean wave's residual follows its curvature, glints and
    texture raise the noise where they are. It is floored at 1e-3 std(h), so that a noise-free
    field does not flag its own rounding. Pixels with |r| > n_sigma sigma are outliers; on
    Gaussian noise n_sigma = 2.8 flags 0.5 % of the pixels, half of issue 15's 1 % false-alarm
    budget, spent to find spikes down to about 3 noise sigmas. Unlike the mean k-NN distance in (x, y, h)
    (:func:`statistical_outliers`), whose in-plane spacing of 1 px swamps sub-pixel heights,
    the test is in height units and does not flag the frame border.

    Parameters
    ----------
    height : (H, W) array
        Height, px.
    window : int
        Odd window size in lattice steps (>= 3).
    stride : int
        Lattice spacing of the neighbours, px (>= 1).
    n_sigma : float
        Threshold in local robust standard deviations of the residual.
    valid : (H, W) bool, optional
        Pixels that may serve as neighbours and be tested (default all); the others are not
        flagged (the caller already holds them as holes).

    Returns
    -------
    (H, W) bool
    """
    h, ok, r = median_residual(height, window=window, stride=stride, valid=valid)
    if not ok.any():
        return np.zeros(h.shape, dtype=bool)
    floor = max(1e-3 * float(h.std() if ok.all() else h[ok].std()), 1e-300)
    sigma = np.maximum(local_scale(r, ok), floor)
    return ok & (np.abs(r) > n_sigma * sigma)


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
