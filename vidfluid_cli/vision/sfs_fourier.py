"""Shape from shading by a regularised least-squares solution of the linearised reflectance,
solved in the Fourier domain (vidfluid's default; method.md §1).

To first order in the slopes, R(p, q) ~ (1 + p ps + q qs) / sqrt(1 + ps^2 + qs^2), so

    d(x, y) := (E - mean E) sqrt(1 + ps^2 + qs^2) ~ ps dz/dx + qs dz/dy

(subtracting the frame mean instead of 1 absorbs the second-order darkening and any ambient
error). The height minimises

    sum (ps Dx z + qs Dy z - d)^2 + lam (|Dx z|^2 + |Dy z|^2)

with central differences Dx, Dy. On a periodic grid that is diagonal in Fourier space:

    z^(k) = conj(A(k)) d^(k) / (|A(k)|^2 + lam |G(k)|^2),  A = i (ps sin kx + qs sin ky),
    |G|^2 = sin^2 kx + sin^2 ky,  z^(0) = 0.

Boundary handling: the frame is not periodic, so the data are padded by ``pad`` px on each side
with a mirror image faded to zero by a raised cosine; the wrap-around then never meets the frame.
Components of the gradient perpendicular to the light are invisible in one image (A = 0 there):
the regulariser sets them to zero, a limit of single-light SFS, not of the solver.

Optional refinement on the full non-linear R: ``refine`` fixed-point steps
z <- z + F^-1(residual), with the residual E - R(p, q) of the current surface (mean removed)
mapped through the same linear operator.
"""
from __future__ import annotations

import math

import numpy as np
import scipy.fft as sfft
from numba import njit

from .reflectance import render_lambertian


def _fast_len(n: int) -> int:
    return sfft.next_fast_len(n, real=True)


class FourierSFS:
    """Precomputed filter for frames of one size and light (reused across a clip).

    Parameters
    ----------
    shape : (H, W)
        Frame size, px.
    ps, qs : float
        Light gradient (method.md §0).
    lam : float
        Weight of the smoothness term (dimensionless; relative to |L|^2 = ps^2 + qs^2).
    pad : int
        Padding on each side, px.
    refine : int
        Non-linear refinement steps.
    workers : int
        Threads of scipy.fft (1: the stage runs frames in parallel instead).
    """

    def __init__(self, shape: tuple[int, int], ps: float, qs: float, *, lam: float = 0.1,
                 pad: int = 8, refine: int = 0, workers: int = 1) -> None:
        H, W = int(shape[0]), int(shape[1])
        self.shape = (H, W)
        self.ps, self.qs = float(ps), float(qs)
        self.pad = int(pad)
        self.refine = int(refine)
        self.workers = workers
        self.norm_s = math.sqrt(1.0 + ps * ps + qs * qs)
        self.PH, self.PW = _fast_len(H + 2 * self.pad), _fast_len(W + 2 * self.pad)
        ky = 2 * np.pi * np.fft.fftfreq(self.PH)[:, None]
        kx = 2 * np.pi * np.fft.rfftfreq(self.PW)[None, :]
        sx, sy = np.sin(kx), np.sin(ky)
        A = 1j * (ps * sx + qs * sy)
        l2 = ps * ps + qs * qs
        denom = np.abs(A) ** 2 + lam * max(l2, 1e-12) * (sx * sx + sy * sy)
        with np.errstate(divide="ignore", invalid="ignore"):
            filt = np.where(denom > 0, np.conj(A) / denom, 0.0)
        filt[0, 0] = 0.0
        self.filter = filt.astype(np.complex128)
        self.taper_y = _taper(H, self.PH, self.pad)
        self.taper_x = _taper(W, self.PW, self.pad)

    def _solve(self, d: np.ndarray) -> np.ndarray:
        H, W = self.shape
        padded = _pad_mirror_taper(d, self.PH, self.PW, self.pad, self.taper_y, self.taper_x)
        spec = sfft.rfft2(padded, workers=self.workers)
        spec *= self.filter
        z = sfft.irfft2(spec, s=(self.PH, self.PW), workers=self.workers)
        return z[self.pad:self.pad + H, self.pad:self.pad + W]

    def __call__(self, E: np.ndarray) -> np.ndarray:
        """Height (H, W) float64, px, mean zero, from normalised intensity E (H, W)."""
        E = np.asarray(E, dtype=np.float64)
        d = (E - E.mean()) * self.norm_s
        z = self._solve(d)
        for _ in range(self.refine):
            r = np.empty_like(z)
            render_lambertian(z, self.ps, self.qs, 1.0 / self.norm_s, r)
            r = E - r  # the residual E - R(p, q)
            r -= r.mean()
            z = z + self._solve(r * self.norm_s)
        return z - z.mean()


def _taper(n: int, padded: int, pad: int) -> np.ndarray:
    """Weights (padded,) of the mirror padding: 1 on the frame, cosine fade to 0 within ``pad``."""
    w = np.zeros(padded)
    w[pad:pad + n] = 1.0
    if pad > 0:
        ramp = 0.5 * (1 + np.cos(np.pi * (np.arange(1, pad + 1)) / (pad + 1)))
        w[pad - np.arange(1, pad + 1)] = ramp
        hi = pad + n - 1 + np.arange(1, pad + 1)
        w[hi[hi < padded]] = ramp[: int((hi < padded).sum())]
    return w


@njit(cache=True, inline="always")
def _mirror(i, n):
    """Index ``i`` of a padded axis mirrored into [0, n) (reflect without repeating the edge)."""
    if i < 0:
        i = -i
    elif i >= n:
        i = 2 * (n - 1) - i
    return min(max(i, 0), n - 1)


@njit(cache=True, nogil=True)
def _pad_fill(d, out, pad, wy, wx):
    H, W = d.shape
    PH, PW = out.shape
    for i in range(PH):
        ii = _mirror(i - pad, H)
        for j in range(PW):
            out[i, j] = d[ii, _mirror(j - pad, W)] * wy[i] * wx[j]


def _pad_mirror_taper(d, PH, PW, pad, wy, wx):
    out = np.empty((PH, PW))
    _pad_fill(np.ascontiguousarray(d, dtype=np.float64), out, pad, wy, wx)
    return out


def fourier_sfs(E: np.ndarray, ps: float, qs: float, *, lam: float = 0.1, pad: int = 8,
                refine: int = 0) -> np.ndarray:
    """One-shot :class:`FourierSFS` (for a single frame). See the class for the parameters."""
    return FourierSFS(np.shape(E), ps, qs, lam=lam, pad=pad, refine=refine)(E)
