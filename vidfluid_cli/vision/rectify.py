"""Which pixels are water, and how an oblique camera's frame becomes a top-down grid (issue 14).

Pure functions on arrays (no files, no config): the reconstruct stage turns ``input.roi``,
``input.mask`` and ``input.rectify`` into the arguments here.

Rectification assumes the water is a plane (the still-water level) seen through a pinhole
camera without lens distortion; then image points x and plane points X are related by one
homography, x ~ H X (Hartley & Zisserman 2004, §4.1), fixed by four correspondences. Waves of
height eta displace what the camera sees by about eta tan(theta) along the view (theta the
viewing angle from the vertical): the rectified grid is exact for the still surface and good to
that parallax for small waves. Lambertian shading does not depend on the viewing direction, so
the rectified frame is (up to that parallax and the resolution) the frame an overhead camera
would have recorded, which is what shape from shading assumes.

Grid convention (method.md §0): rectified column c is the water point X = X0 + c s, row r is
Y = Y1 - r s (s = metres per rectified pixel, X0 = min X, Y1 = max Y of the water points): +Y of
the water plane points up the rectified frame, so the right-handed map (X, Y) seen from above
looks like the rectified frame, as the world frame of the 3D stages does.

Reference: R. Hartley and A. Zisserman, *Multiple View Geometry in Computer Vision*, 2nd ed.,
Cambridge University Press, 2004, §4.1 (the direct linear transformation).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit
from skimage.draw import polygon2mask


def homography(src: np.ndarray, dst: np.ndarray) -> np.ndarray:
    """The 3x3 homography H with dst ~ H src from four point pairs (DLT, h33 = 1).

    Parameters
    ----------
    src, dst : (4, 2) float arrays
        Corresponding points (any units; here water metres and image pixels).

    Returns
    -------
    (3, 3) float64, normalised to H[2, 2] = 1.

    Raises
    ------
    ValueError
        Three of the points are (nearly) collinear, so no homography is fixed by them.
    """
    src = np.asarray(src, dtype=np.float64).reshape(4, 2)
    dst = np.asarray(dst, dtype=np.float64).reshape(4, 2)
    for pts in (src, dst):
        scale = max(float(np.ptp(pts[:, 0])), float(np.ptp(pts[:, 1])), 1e-300)
        for k in range(4):
            a, b, c = (pts[j] for j in range(4) if j != k)
            # twice the triangle's area against its size: 0 for collinear points
            area = abs((b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0]))
            if area < 1e-6 * scale * scale:
                raise ValueError("three of the four points are collinear")
    # normalise each set (Hartley's conditioning) so the 8x8 system is well scaled
    Ts, Td = _conditioner(src), _conditioner(dst)
    s = _apply(Ts, src)
    d = _apply(Td, dst)
    A = np.zeros((8, 8))
    b = np.zeros(8)
    for k in range(4):
        x, y = s[k]
        u, v = d[k]
        A[2 * k] = [x, y, 1, 0, 0, 0, -u * x, -u * y]
        A[2 * k + 1] = [0, 0, 0, x, y, 1, -v * x, -v * y]
        b[2 * k], b[2 * k + 1] = u, v
    h = np.linalg.solve(A, b)
    Hn = np.append(h, 1.0).reshape(3, 3)
    H = np.linalg.inv(Td) @ Hn @ Ts
    return H / H[2, 2]


def _conditioner(pts: np.ndarray) -> np.ndarray:
    c = pts.mean(axis=0)
    r = float(np.sqrt(((pts - c) ** 2).sum(axis=1)).mean()) or 1.0
    k = math.sqrt(2.0) / r
    return np.array([[k, 0, -k * c[0]], [0, k, -k * c[1]], [0, 0, 1.0]])


def _apply(H: np.ndarray, pts: np.ndarray) -> np.ndarray:
    p = np.column_stack([pts, np.ones(len(pts))]) @ H.T
    return p[:, :2] / p[:, 2:3]


def apply_homography(H: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """Points (N, 2) mapped through H (3, 3): (N, 2) float64."""
    return _apply(np.asarray(H, dtype=np.float64), np.asarray(pts, dtype=np.float64).reshape(-1, 2))


def polygon_area(pts: np.ndarray) -> float:
    """Signed area of a polygon (N, 2) by the shoelace formula (positive counter-clockwise
    in a frame whose second axis points up)."""
    x, y = np.asarray(pts, dtype=np.float64).T
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))


@dataclass(frozen=True)
class Rectification:
    """A top-down grid on the water plane and the homography from it to the input frame.

    Attributes
    ----------
    grid_to_image : (3, 3) float64
        Homography from rectified pixel (column, row, 1) to input pixel (x, y, 1).
    rows, cols : int
        Size of the rectified grid, px.
    meters_per_pixel : float
        Grid spacing s, m.
    origin : (2,) float64
        Water point (X0, Y1) of rectified pixel (0, 0), m.
    """

    grid_to_image: np.ndarray
    rows: int
    cols: int
    meters_per_pixel: float
    origin: tuple[float, float]


def plan_rectification(image_points: np.ndarray, water_points: np.ndarray, *,
                       meters_per_pixel: float | None = None) -> Rectification:
    """The rectified grid for four image points (px) and their water-plane positions (m).

    The grid covers the bounding box of the water points. Its spacing, unless given, keeps the
    number of pixels: s = sqrt(area of the water quadrilateral / area of the image
    quadrilateral), so the rectified frame has as many pixels over the water as the camera
    recorded there (finer near the camera, coarser far away, on average the same).

    Parameters
    ----------
    image_points : (4, 2) float
        Input-frame pixels (x = column, y = row).
    water_points : (4, 2) float
        Positions on the water plane (X, Y), m, right-handed with Z up.
    meters_per_pixel : float, optional
        Grid spacing s, m; default as above.

    Raises
    ------
    ValueError
        Degenerate points, or a homography that sends part of the quadrilateral through the
        horizon (the points do not describe one plane seen from one side).
    """
    img = np.asarray(image_points, dtype=np.float64).reshape(4, 2)
    wat = np.asarray(water_points, dtype=np.float64).reshape(4, 2)
    H = homography(wat, img)
    # every corner of the quadrilateral must lie in front of the camera: the homogeneous w has
    # one sign over it (a quadrilateral that straddles the horizon folds over)
    w = np.column_stack([wat, np.ones(4)]) @ H[2]
    if not (np.all(w > 0) or np.all(w < 0)):
        raise ValueError("the points put part of the water behind the camera (crossed or "
                         "mismatched point order?)")
    if np.sign(polygon_area(wat)) == np.sign(polygon_area(img)):
        # image y points down, water Y up: the same sense of the two orders means a mirror
        raise ValueError("image_points and water_points are in mirrored order (image y runs "
                         "down, water Y up: list both in the same order around the "
                         "quadrilateral)")
    a_img = abs(polygon_area(img))
    a_wat = abs(polygon_area(wat))
    s = float(meters_per_pixel) if meters_per_pixel is not None else math.sqrt(a_wat / a_img)
    x0, y1 = float(wat[:, 0].min()), float(wat[:, 1].max())
    cols = int(math.floor((float(wat[:, 0].max()) - x0) / s + 1e-9)) + 1
    rows = int(math.floor((y1 - float(wat[:, 1].min())) / s + 1e-9)) + 1
    # rectified pixel (c, r) -> water (x0 + c s, y1 - r s) -> image
    G = np.array([[s, 0.0, x0], [0.0, -s, y1], [0.0, 0.0, 1.0]])
    M = H @ G
    w_grid = np.array([[0, 0, 1], [cols - 1, 0, 1], [0, rows - 1, 1],
                       [cols - 1, rows - 1, 1]], dtype=np.float64) @ M[2]
    if not (np.all(w_grid > 0) or np.all(w_grid < 0)):
        raise ValueError("the bounding box of the water points reaches beyond the horizon")
    return Rectification(M / M[2, 2], rows, cols, s, (x0, y1))


@njit(cache=True, nogil=True)
def _warp(src, M, out, valid):
    """Bilinear samples of ``src`` (H, W, C) at the image points of every grid pixel."""
    R, C, K = out.shape
    H, W = src.shape[0], src.shape[1]
    for r in range(R):
        for c in range(C):
            w = M[2, 0] * c + M[2, 1] * r + M[2, 2]
            x = (M[0, 0] * c + M[0, 1] * r + M[0, 2]) / w
            y = (M[1, 0] * c + M[1, 1] * r + M[1, 2]) / w
            # pixel centres at integers: a sample within half a pixel of the frame is inside
            if not (-0.5 <= x <= W - 0.5 and -0.5 <= y <= H - 0.5):
                valid[r, c] = False
                for k in range(K):
                    out[r, c, k] = 0.0
                continue
            valid[r, c] = True
            xc = min(max(x, 0.0), W - 1.0)
            yc = min(max(y, 0.0), H - 1.0)
            j0 = min(int(xc), W - 2) if W > 1 else 0
            i0 = min(int(yc), H - 2) if H > 1 else 0
            j1 = min(j0 + 1, W - 1)
            i1 = min(i0 + 1, H - 1)
            fx = xc - j0
            fy = yc - i0
            for k in range(K):
                out[r, c, k] = ((src[i0, j0, k] * (1 - fx) + src[i0, j1, k] * fx) * (1 - fy)
                                + (src[i1, j0, k] * (1 - fx) + src[i1, j1, k] * fx) * fy)


def warp_to_grid(image: np.ndarray, rect: Rectification) -> tuple[np.ndarray, np.ndarray]:
    """Resample an input frame onto the rectified grid (bilinear).

    Parameters
    ----------
    image : (H, W) or (H, W, C) array
        Grey level or colour of the input frame, any dtype.
    rect : Rectification

    Returns
    -------
    warped : (rows, cols) or (rows, cols, C) float64
        Zero where the grid sees outside the input frame.
    inside : (rows, cols) bool
        Grid pixels whose image point lies inside the input frame.
    """
    a = np.asarray(image)
    squeeze = a.ndim == 2
    src = np.ascontiguousarray((a[..., None] if squeeze else a), dtype=np.float64)
    out = np.empty((rect.rows, rect.cols, src.shape[2]))
    valid = np.empty((rect.rows, rect.cols), dtype=np.bool_)
    _warp(src, np.ascontiguousarray(rect.grid_to_image), out, valid)
    return (out[..., 0] if squeeze else out), valid


def roi_mask(shape: tuple[int, int], roi: tuple[int, int, int, int] | None) -> np.ndarray:
    """(H, W) bool: true inside ``roi = (x0, y0, width, height)`` px (the whole frame if None)."""
    m = np.zeros(shape, dtype=bool)
    if roi is None:
        m[:] = True
        return m
    x0, y0, w, h = (int(v) for v in roi)
    m[max(y0, 0):max(y0 + h, 0), max(x0, 0):max(x0 + w, 0)] = True
    return m


def polygon_mask(shape: tuple[int, int], vertices: np.ndarray) -> np.ndarray:
    """(H, W) bool: pixel centres inside the polygon ``vertices`` (N, 2) of (x, y) pixels."""
    v = np.asarray(vertices, dtype=np.float64).reshape(-1, 2)
    return polygon2mask(shape, v[:, ::-1])


def bounding_box(mask: np.ndarray) -> tuple[slice, slice]:
    """Row and column slices of the smallest box holding every true pixel of ``mask`` (H, W)."""
    rows = np.flatnonzero(mask.any(axis=1))
    cols = np.flatnonzero(mask.any(axis=0))
    if rows.size == 0:
        raise ValueError("the mask holds no pixel")
    return slice(int(rows[0]), int(rows[-1]) + 1), slice(int(cols[0]), int(cols[-1]) + 1)
