"""Point-to-plane ICP with the linearisation of Low (2004).

Finds the rigid transform ``x -> R x + t`` that moves the source points onto the target surface,
minimising the point-to-plane error

    E(R, t) = sum_i ((R s_i + t - d_i) . n_i)^2,

with d_i the target point nearest to the (transformed) source point s_i and n_i its unit normal.
For a small rotation R ~ I + [w]x about the centre c, each pair's residual is linear in
x = (w, t):

    r_i = (s_i - d_i) . n_i + ((s_i - c) x n_i) . w + n_i . t,

so each iteration solves the 6x6 normal equations (A^T A) x = -A^T b, with a_i = ((s_i - c) x n_i,
n_i) and b_i = (s_i - d_i) . n_i, applies the exact rotation exp([w]x) (so R stays orthonormal),
re-pairs and repeats until the update is below the tolerance or the iteration cap is reached.
The pairing (nearest neighbour in a uniform grid built once on the target) and the accumulation
of A^T A and A^T b are one fused numba pass over the source points per iteration.

Reference: K.-L. Low, "Linear least-squares optimization for point-to-plane ICP surface
registration", Tech. Rep. TR04-004, UNC Chapel Hill, 2004.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import get_num_threads, njit, prange

from ..grid import BinnedPoints, nearest_one

# 21 entries of the symmetric A^T A (upper triangle), 6 of A^T b, sum of b^2, pair count
_N_ACC = 21 + 6 + 2


@dataclass(frozen=True)
class ICPResult:
    """Outcome of :func:`point_to_plane_icp`.

    Attributes
    ----------
    rotation : (3, 3) float64
        R of the transform ``x -> R x + t`` that maps the source onto the target.
    translation : (3,) float64
        t, in the units of the points.
    iterations : int
        Linearised solves done.
    converged : bool
        Before the iteration cap, the last update was below the tolerance (rotation in rad,
        translation in ``tolerance * length_scale``) or the RMS residual changed by less than
        ``tolerance`` relative to the previous iteration.
    residual : float
        RMS point-to-plane distance of the last iteration's pairs (before its update, which on
        convergence is below the tolerance), units of the points.
    pairs : int
        Source points paired with a target point within ``max_distance`` in the last iteration
        (of the subsample, if the coarse stage was still running).
    history : (iterations,) float64
        RMS residual before each solve (for the convergence report).
    """

    rotation: np.ndarray
    translation: np.ndarray
    iterations: int
    converged: bool
    residual: float
    pairs: int
    history: np.ndarray

    @property
    def angle_deg(self) -> float:
        """Rotation angle of ``rotation``, degrees."""
        c = (np.trace(self.rotation) - 1.0) / 2.0
        return float(np.degrees(np.arccos(np.clip(c, -1.0, 1.0))))

    def apply(self, points: np.ndarray) -> np.ndarray:
        """``R p + t`` for (N, 3) points."""
        return rigid_apply(points, self.rotation, self.translation)

    def inverse(self) -> tuple[np.ndarray, np.ndarray]:
        """(R^T, -R^T t): the transform that undoes this one."""
        return self.rotation.T.copy(), -self.rotation.T @ self.translation


@njit(cache=True, parallel=True)
def _rigid_apply(points, rot, trans, out):
    for i in prange(points.shape[0]):
        x, y, z = points[i, 0], points[i, 1], points[i, 2]
        for r in range(3):
            out[i, r] = rot[r, 0] * x + rot[r, 1] * y + rot[r, 2] * z + trans[r]


_rigid_apply_serial = njit(cache=True)(_rigid_apply.py_func)


def rigid_apply(points: np.ndarray, rotation: np.ndarray,
                translation: np.ndarray | None = None) -> np.ndarray:
    """``R p + t`` for (N, 3) points (a new float64 array); ``t = 0`` rotates vectors.

    A numba loop rather than ``points @ R.T``: the BLAS call behind ``@`` is tens of times slower
    for an (N, 3) x (3, 3) product on a busy machine (thread spin-up for a tiny inner dimension).
    """
    pts = np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 3)
    out = np.empty_like(pts)
    t = np.zeros(3) if translation is None else np.asarray(translation, np.float64)
    if pts.shape[0]:
        kernel = _rigid_apply if pts.shape[0] >= _PARALLEL_MIN else _rigid_apply_serial
        kernel(pts, np.ascontiguousarray(rotation, dtype=np.float64), t, out)
    return out


@njit(cache=True, parallel=True)
def _accumulate(src, rot, trans, center, tgt, nrm, spts, order, origin, cell, dims, cs, max_dist,
                n_chunks):
    """Pair every transformed source point with its nearest target point and sum A^T A, A^T b.

    ``tgt`` (M, 3) and ``nrm`` (M, 3) are the target points and normals in input order;
    ``spts, order, origin, cell, dims, cs`` the binned target (:meth:`BinnedPoints.kernel_args`).
    Returns (n_chunks, 29) partial sums: per-chunk rows keep the reduction race-free and its
    result independent of the thread schedule (same chunks, same order of summation).
    """
    n = src.shape[0]
    out = np.zeros((n_chunks, _N_ACC))
    size = (n + n_chunks - 1) // n_chunks
    for ch in prange(n_chunks):
        acc = out[ch]
        for i in range(ch * size, min(n, (ch + 1) * size)):
            sx = rot[0, 0] * src[i, 0] + rot[0, 1] * src[i, 1] + rot[0, 2] * src[i, 2] + trans[0]
            sy = rot[1, 0] * src[i, 0] + rot[1, 1] * src[i, 1] + rot[1, 2] * src[i, 2] + trans[1]
            sz = rot[2, 0] * src[i, 0] + rot[2, 1] * src[i, 1] + rot[2, 2] * src[i, 2] + trans[2]
            j, d2 = nearest_one(sx, sy, sz, spts, order, origin, cell, dims, cs, max_dist)
            if j < 0:
                continue
            nx = nrm[j, 0]
            ny = nrm[j, 1]
            nz = nrm[j, 2]
            if nx * nx + ny * ny + nz * nz < 0.25:
                # interior video particle (zero normal): no plane to project on
                continue
            b = (sx - tgt[j, 0]) * nx + (sy - tgt[j, 1]) * ny + (sz - tgt[j, 2]) * nz
            px = sx - center[0]
            py = sy - center[1]
            pz = sz - center[2]
            a0 = py * nz - pz * ny
            a1 = pz * nx - px * nz
            a2 = px * ny - py * nx
            a = (a0, a1, a2, nx, ny, nz)
            k = 0
            for r in range(6):
                ar = a[r]
                for c in range(r, 6):
                    acc[k] += ar * a[c]
                    k += 1
            for r in range(6):
                acc[21 + r] += a[r] * b
            acc[27] += b * b
            acc[28] += 1.0
    return out


# Below this many source points the thread pool's wake-up costs more than the pass itself
# (measured: ~7 ms per parallel call for 1k points on a loaded 2-core machine, 0.2 ms serial).
_PARALLEL_MIN = 20_000
_accumulate_serial = njit(cache=True)(_accumulate.py_func)


def _rotation_from_vector(w: np.ndarray) -> np.ndarray:
    """exp([w]x): the rotation by |w| rad about w (Rodrigues)."""
    theta = float(np.linalg.norm(w))
    if theta < 1e-300:
        return np.eye(3)
    k = w / theta
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + math.sin(theta) * kx + (1 - math.cos(theta)) * (kx @ kx)


def _solve(sums: np.ndarray) -> np.ndarray | None:
    ata = np.empty((6, 6))
    k = 0
    for r in range(6):
        for c in range(r, 6):
            ata[r, c] = ata[c, r] = sums[k]
            k += 1
    atb = sums[21:27]
    # a flat or cylindrical target leaves some directions unconstrained; lstsq returns the
    # minimum-norm update there (no motion along the free directions) instead of failing
    x, *_ = np.linalg.lstsq(ata, -atb, rcond=1e-12)
    return x if np.all(np.isfinite(x)) else None


def point_to_plane_icp(source: np.ndarray, target: np.ndarray | BinnedPoints,
                       target_normal: np.ndarray, *, max_distance: float,
                       max_iterations: int = 30, tolerance: float = 1e-6,
                       length_scale: float = 1.0, cell: float | None = None,
                       init: tuple[np.ndarray, np.ndarray] | None = None,
                       coarse_points: int = 4096, coarse_tolerance: float = 1e-3) -> ICPResult:
    """Rigid transform aligning ``source`` to the ``target`` surface (point-to-plane ICP).

    Parameters
    ----------
    source : (N, 3) array
        Points to move (the SPH free surface in the pipeline), world metres or any unit.
    target : (M, 3) array or BinnedPoints
        Target points (the video's surface particles), same unit; a prebuilt grid is reused.
    target_normal : (M, 3) array
        Unit normals of the target points; rows of (near) zero length are ignored as targets of
        the projection (their pairs are skipped).
    max_distance : float
        Pairs farther apart than this are rejected (same unit as the points).
    max_iterations : int
        Iteration cap.
    tolerance : float
        Convergence: rotation update below ``tolerance`` rad and translation update below
        ``tolerance * length_scale``.
    length_scale : float
        Length that makes the translation tolerance relative (the particle radius in the pipeline).
    cell : float, optional
        Grid cell edge; default ``max_distance / 2``.
    init : (R, t), optional
        Initial transform.
    coarse_points : int
        Iterate first on an evenly strided subsample of about this many source points, until the
        update is below ``coarse_tolerance``; 0 uses every point throughout.
    coarse_tolerance : float
        Update (rad, and ``length_scale``) below which the coarse stage hands over to all points.

    Returns
    -------
    ICPResult
    """
    src = np.ascontiguousarray(source, dtype=np.float64).reshape(-1, 3)
    grid = target if isinstance(target, BinnedPoints) else BinnedPoints.build(
        target, cell if cell is not None else max_distance / 2)
    nrm = np.ascontiguousarray(target_normal, dtype=np.float64).reshape(-1, 3)
    if nrm.shape[0] != grid.points.shape[0]:
        raise ValueError(f"target_normal has {nrm.shape[0]} rows, target {grid.points.shape[0]}")
    rot = np.eye(3) if init is None else np.array(init[0], np.float64)
    trans = np.zeros(3) if init is None else np.array(init[1], np.float64)
    # linearising about the target's centroid keeps A^T A well conditioned for world coordinates
    # far from the origin (a rotation about the origin would couple with a large translation)
    center = grid.points.mean(axis=0)
    n_chunks = max(4 * get_num_threads(), 1)
    # Coarse to fine: while the pairs are far apart (first iterations) a subsample of a few
    # thousand points (6 unknowns) pins the
    # transform down as well as every point would, at a fraction of the cost of the long
    # ring searches; the full set then refines to the tolerance.
    stride = max(1, src.shape[0] // coarse_points) if coarse_points else 1
    coarse = np.ascontiguousarray(src[::stride]) if stride > 1 else src
    history = []
    converged = False
    it = 0
    pairs = 0
    residual = float("nan")
    prev_residual = math.inf
    for it in range(1, max_iterations + 1):
        pts = coarse if stride > 1 else src
        kernel = _accumulate if pts.shape[0] >= _PARALLEL_MIN else _accumulate_serial
        sums = kernel(pts, rot, trans, center, grid.points, nrm, *grid.kernel_args(),
                      float(max_distance), n_chunks).sum(axis=0)
        if sums[28] < 6:
            history.append(np.nan)
            pairs, residual = int(sums[28]), float("nan")
            break
        pairs, residual = int(sums[28]), math.sqrt(sums[27] / sums[28])
        history.append(residual)
        x = _solve(sums)
        if x is None:
            break
        d_rot = _rotation_from_vector(x[:3])
        # x -> d_rot (x - c) + c + dt composed after the current transform
        rot = d_rot @ rot
        trans = d_rot @ (trans - center) + center + x[3:]
        small = (np.linalg.norm(x[:3]) < coarse_tolerance
                 and np.linalg.norm(x[3:]) < coarse_tolerance * length_scale)
        if stride > 1:
            # hand over once the subsample's estimate has settled: the update is small, or
            # (noisy data) the residual has stopped falling
            if small or abs(prev_residual - residual) <= 10 * coarse_tolerance * residual:
                stride = 1
                prev_residual = math.inf
            else:
                prev_residual = residual
            continue
        if (np.linalg.norm(x[:3]) < tolerance
                and np.linalg.norm(x[3:]) < tolerance * length_scale):
            converged = True
            break
        # On noisy or non-rigid data the pairs keep switching and the update dithers around a
        # fixed point instead of vanishing; a residual that no longer falls is the same
        # optimum (Open3D's relative-RMSE criterion).
        if abs(prev_residual - residual) <= tolerance * max(residual, 1e-300):
            converged = True
            break
        prev_residual = residual
    return ICPResult(rot, trans, it, converged, residual, pairs, np.array(history))
