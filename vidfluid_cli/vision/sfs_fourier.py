"""Shape from shading by a regularised least-squares solution of the linearised reflectance,
solved in the Fourier domain (vidfluid's default; method.md §1).

To first order in the slopes, R(p, q) ~ (1 + p ps + q qs) / sqrt(1 + ps^2 + qs^2), so

    d(x, y) := (E - mean E) sqrt(1 + ps^2 + qs^2) ~ ps dz/dx + qs dz/dy

(subtracting the frame mean instead of 1 absorbs the second-order darkening and any ambient
error). The height minimises

    sum (ps Dx z + qs Dy z - d)^2 + lam (|Gx z|^2 + |Gy z|^2)

with central differences Dx, Dy in the data term and, in the smoothness term, forward
differences Gx, Gy (``stencil="forward"``, the default) or the same central differences
(``"central"``, the solver before issue 15). On a periodic grid that is diagonal in Fourier
space:

    z^(k) = conj(A(k)) d^(k) / (|A(k)|^2 + lam |G(k)|^2),  A = i (ps sin kx + qs sin ky),
    |G|^2 = 4 sin^2(kx / 2) + 4 sin^2(ky / 2)  (forward)  or  sin^2 kx + sin^2 ky  (central),
    z^(0) = 0.

Why forward differences in the regulariser: sin k vanishes at the Nyquist frequency k = pi as
at k = 0, so with the central symbol in both terms the filter near Nyquist behaves as near
k = 0, ~ 1 / (pi - k): noise at 2 px period (codec, sensor) is amplified like a long wave and
appears as a checkerboard. 4 sin^2(k/2) is k^2 + O(k^4) at small k (the same long waves) but
4 at Nyquist, so the filter there goes to 0, as it should: the data say nothing there.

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


#: ``stencil`` choices of the smoothness term (``reconstruct.smooth_stencil``)
SMOOTH_STENCILS = ("forward", "central")


def smooth_symbol(kx: np.ndarray, ky: np.ndarray, stencil: str = "forward") -> np.ndarray:
    """|G(k)|^2 of the smoothness term ||Gx z||^2 + ||Gy z||^2 (module docstring).

    Parameters
    ----------
    kx, ky : arrays broadcasting to (PH, PWr)
        Angular spatial frequencies, rad / px.
    stencil : {"forward", "central"}
        "forward": 4 sin^2(k/2) per axis (zero at k = 0 only); "central": sin^2 k per axis
        (zero at k = 0 and at the Nyquist frequency, where it lets noise through).

    Returns
    -------
    (PH, PWr) float64, 1 / px^2.
    """
    if stencil == "forward":
        return 4.0 * np.sin(kx / 2) ** 2 + 4.0 * np.sin(ky / 2) ** 2
    if stencil == "central":
        return np.sin(kx) ** 2 + np.sin(ky) ** 2
    raise ValueError(f"smooth stencil {stencil!r}: expected one of {SMOOTH_STENCILS}")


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
    stencil : {"forward", "central"}
        Differences of the smoothness term (:func:`smooth_symbol`).
    """

    def __init__(self, shape: tuple[int, int], ps: float, qs: float, *, lam: float = 0.1,
                 pad: int = 8, refine: int = 0, workers: int = 1,
                 stencil: str = "forward") -> None:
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
        denom = np.abs(A) ** 2 + lam * max(l2, 1e-12) * smooth_symbol(kx, ky, stencil)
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
                refine: int = 0, stencil: str = "forward") -> np.ndarray:
    """One-shot :class:`FourierSFS` (for a single frame). See the class for the parameters."""
    return FourierSFS(np.shape(E), ps, qs, lam=lam, pad=pad, refine=refine, stencil=stencil)(E)


class SpaceTimeSFS:
    """Joint shape from shading over a window of frames with a wave-equation prior
    (``reconstruct.method: fourier-st``; method.md §1, "Space-time solve").

    Over a window of n frames the heights z_t (t = 0 .. n-1) on a grid padded by ``pad`` px minimise

        sum_t || M (ps Dx z_t + qs Dy z_t - d_t) ||^2
        + lam |L|^2 sum_t ||G z_t||^2
        + mu  |L|^2 sum_{t=1}^{n-2} || z_{t+1} + z_{t-1} - 2 cos(Omega(k) dt) z_t ||^2_k

    where M keeps the frame's water pixels only (the data outside the frame are unknown, not
    mirrored, and so are those of pixels that are not water: banks, islands, which ``water``
    leaves out: the prior fills them as it fills the border),
    d_t = (E_t - mean E_t) sqrt(1 + ps^2 + qs^2) as in :class:`FourierSFS`, and the last term,
    written per spatial frequency k, vanishes exactly for waves that obey the dispersion relation
    Omega(k) = c |k| (linear shallow water, c = sqrt(g d) in px per frame; method.md §3). One frame
    leaves the height undetermined up to a function constant along the light's direction (the
    integration constant of each line the light's slope is read along, fixed only where that line
    enters the frame); the moving waves carry that information across the window.

    Solved by preconditioned conjugate gradients in the padded spatial-Fourier domain; the
    preconditioner is the same problem with M = 1, diagonal in (k, DST-I index along t).

    Parameters
    ----------
    shape : (H, W)
        Frame size, px.
    ps, qs : float
        Light gradient (method.md §0).
    wave_speed : float
        c dt: shallow-water wave speed sqrt(g d) times the frame interval, px per frame.
    window : int
        Frames per solve (n); consecutive windows overlap by half.
    lam, mu : float
        Weights of the smoothness and wave terms, relative to |L|^2 = ps^2 + qs^2.
    pad : int
        Free border on each side, px: the height there is free (no data), so the frame's edge
        is not a boundary condition.
    iterations : int
        Conjugate-gradient iterations per window (each window starts from zero).
    workers : int
        Threads of scipy.fft.
    stencil : {"forward", "central"}
        Differences G of the smoothness term (:func:`smooth_symbol`; forward: no noise
        amplified at the Nyquist frequency, as in :class:`FourierSFS`).
    water : (H, W) bool, optional
        The frame's water pixels (default: all): only they carry data; the mean of each frame's
        E is taken over them.
    """

    def __init__(self, shape: tuple[int, int], ps: float, qs: float, *, wave_speed: float,
                 window: int = 16, lam: float = 0.01, mu: float = 0.1, pad: int = 24,
                 iterations: int = 15, workers: int = 1, stencil: str = "forward",
                 water: np.ndarray | None = None) -> None:
        H, W = int(shape[0]), int(shape[1])
        self.shape = (H, W)
        self.ps, self.qs = float(ps), float(qs)
        self.window = max(int(window), 1)
        self.hop = max(self.window // 2, 1)
        self.pad = int(pad)
        self.iterations = int(iterations)
        self.lam, self.mu = float(lam), float(mu)
        self.workers = workers
        self.norm_s = math.sqrt(1.0 + ps * ps + qs * qs)
        self.PH, self.PW = _fast_len(H + 2 * self.pad), _fast_len(W + 2 * self.pad)
        ky = 2 * np.pi * np.fft.fftfreq(self.PH)[:, None]
        kx = 2 * np.pi * np.fft.rfftfreq(self.PW)[None, :]
        sx, sy = np.sin(kx), np.sin(ky)
        A = 1j * (ps * sx + qs * sy)
        l2 = max(ps * ps + qs * qs, 1e-12)
        self.A = A.astype(np.complex64)
        self.smooth = (self.lam * l2 * smooth_symbol(kx, ky, stencil)).astype(np.float32)
        self.A2 = np.abs(A) ** 2
        self.wave_l2 = self.mu * l2
        # 2 cos(Omega dt): a wave exp(-i Omega t) satisfies z_{t+1} + z_{t-1} = 2 cos(Omega dt) z_t
        self.cw = (2.0 * np.cos(float(wave_speed) * np.sqrt(kx * kx + ky * ky))).astype(np.float32)
        # weights of the half spectrum in the inner product (rfft columns other than 0 and
        # Nyquist stand for two bins), which makes the operator self-adjoint
        w = np.full((1, kx.shape[1]), 2.0)
        w[0, 0] = 1.0
        if self.PW % 2 == 0:
            w[0, -1] = 1.0
        self.wts = w[0]
        self.mask = np.zeros((self.PH, self.PW), dtype=np.float32)
        self.mask[self.pad:self.pad + H, self.pad:self.pad + W] = 1.0
        self.water = None
        if water is not None and not np.asarray(water, dtype=bool).all():
            self.water = np.asarray(water, dtype=bool)
            if self.water.shape != (H, W):
                raise ValueError(f"water mask {self.water.shape} for frames {(H, W)}")
            self.mask[self.pad:self.pad + H, self.pad:self.pad + W] = self.water
        self._precond: dict[int, np.ndarray] = {}

    def _apply(self, Z: np.ndarray) -> np.ndarray:
        """The normal operator A^H M A + smooth + wave term applied to spectra Z (n, PH, PWr)."""
        z = sfft.irfft2(self.A * Z, s=(self.PH, self.PW), workers=self.workers)
        z *= self.mask
        F = sfft.rfft2(z, workers=self.workers)
        _normal_rest(F, Z, self.A, self.smooth, self.cw, self.wave_l2)
        return F

    def _pre(self, R: np.ndarray) -> np.ndarray:
        """The preconditioner: the operator with M = 1 inverted, diagonal in (DST-I along t, k)."""
        n = R.shape[0]
        if n not in self._precond:
            ev = np.zeros((n, 1, 1))
            if n >= 3 and self.mu > 0:
                j = np.arange(1, n + 1)[:, None, None]
                ev = (2 * np.cos(np.pi * j / (n + 1)) - self.cw[None]) ** 2 * self.wave_l2
            P = 1.0 / (self.A2[None] + self.smooth[None] + ev + 1e-12)
            P[:, 0, 0] = 0.0  # the mean height is not determined: kept at 0
            # DST-I, orthonormal and its own inverse, as an n x n matrix: along the (short)
            # time axis a matrix product beats a strided FFT
            i = np.arange(1, n + 1)
            S = np.sqrt(2.0 / (n + 1)) * np.sin(np.pi * np.outer(i, i) / (n + 1))
            self._precond[n] = (P.astype(R.real.dtype), S.astype(R.real.dtype))
        P, S = self._precond[n]
        if n == 1:
            return P * R
        m = R.shape[1] * R.shape[2]
        Rr = R.view(R.real.dtype).reshape(n, 2 * m)
        Y = (S @ Rr).reshape(n, R.shape[1], R.shape[2], 2)
        Y *= P[..., None]
        return (S @ Y.reshape(n, 2 * m)).view(R.dtype).reshape(R.shape)

    def solve_window(self, E: np.ndarray, Z0: np.ndarray | None = None
                     ) -> tuple[np.ndarray, np.ndarray]:
        """Heights of a window of frames.

        Parameters
        ----------
        E : (n, H, W) array
            Normalised intensities of n consecutive frames.
        Z0 : (n, PH, PW // 2 + 1) complex, optional
            Starting spectra (default zero; :meth:`stream` starts every window from zero).

        Returns
        -------
        z : (n, H, W) float64
            Heights, px, mean zero per frame.
        Z : (n, PH, PW // 2 + 1) complex128
            Their padded spectra.
        """
        E = np.asarray(E, dtype=np.float64)
        n, (H, W), p = E.shape[0], self.shape, self.pad
        # single precision: ten CG iterations do not need more, and it halves the memory
        # traffic, which is what the iteration costs
        d = np.zeros((n, self.PH, self.PW), dtype=np.float32)
        if self.water is None:
            mean = E.mean(axis=(1, 2), keepdims=True)
        else:
            mean = E[:, self.water].mean(axis=1)[:, None, None]
        # the data term sees d only through the mask M: zero it outside, so that b = A^H M d
        d[:, p:p + H, p:p + W] = (E - mean) * self.norm_s
        d *= self.mask
        b = np.conj(self.A) * sfft.rfft2(d, workers=self.workers)
        b[:, 0, 0] = 0.0
        if Z0 is None:
            Z = np.zeros_like(b)
            r = b.copy()
        else:
            Z = np.array(Z0, dtype=b.dtype)
            r = b - self._apply(Z)
        r[:, 0, 0] = 0.0
        y = self._pre(r)
        s = y.copy()
        ry = _inner(r, y, self.wts)
        # stop once the residual is at single precision's rounding level (relative to the data):
        # there the curvature s^T H s can round to <= 0 and a step would be inf / NaN
        floor = 1e-10 * _inner(b, self._pre(b), self.wts)
        for _ in range(self.iterations):
            if not ry > floor:
                break
            Hs = self._apply(s)
            Hs[:, 0, 0] = 0.0
            sHs = _inner(s, Hs, self.wts)
            if not (sHs > 0.0 and math.isfinite(sHs)):
                break
            a = ry / sHs
            _axpy(Z, s, a)
            _axpy(r, Hs, -a)
            y = self._pre(r)
            ry_new = _inner(r, y, self.wts)
            _xpby(s, y, ry_new / ry)
            ry = ry_new
        Z[:, 0, 0] = 0.0
        z = sfft.irfft2(Z, s=(self.PH, self.PW), workers=self.workers)[:, p:p + H, p:p + W]
        z = z.astype(np.float64)
        return z - z.mean(axis=(1, 2), keepdims=True), Z

    def stream(self, frames):
        """Heights of a clip's frames in order, from an iterable of E (H, W): bounded memory.

        Windows of ``window`` frames start every ``hop`` = window // 2 frames; each frame is
        taken from the window in which it lies at least a quarter window from either end (the
        wave term holds the least at a window's ends), except at the clip's two ends. At most
        ``window`` frames are held. Yields (H, W) float64 heights, px.
        """
        n, hop = self.window, self.hop
        keep = (n - hop) // 2  # frames left for the next window at the end of a solve
        buf: list[np.ndarray] = []
        first = 0  # clip index of buf[0]
        emitted = 0  # frames yielded so far
        for E in frames:
            buf.append(np.asarray(E, dtype=np.float64))
            if len(buf) < n:
                continue
            # every window starts cold: a warm start from the overlapping window carries the
            # components the problem barely determines (long waves, linear trends in time, on
            # which the wave and smoothness terms are nearly flat) from window to window, and
            # over a long clip they grew without bound (measured: 10^17 after 220 windows)
            z, _ = self.solve_window(np.stack(buf))
            upto = first + n - keep
            for i in range(emitted, upto):
                yield z[i - first]
            emitted = upto
            buf = buf[hop:]
            first += hop
        if emitted < first + len(buf):
            # the last window: the clip's last frames (fewer than ``window``)
            z, _ = self.solve_window(np.stack(buf))
            for i in range(emitted, first + len(buf)):
                yield z[i - first]


@njit(cache=True, nogil=True)
def _normal_rest(F, Z, A, smooth, cw, wave_l2):
    """F <- conj(A) F + smooth Z + wave_l2 W^T W Z, in place; F, Z (n, PH, PWr) complex,
    W the rows t = 1 .. n-2 of z_{t+1} + z_{t-1} - cw z_t (one pass instead of a dozen numpy
    temporaries)."""
    n, PH, PWr = Z.shape
    for i in range(PH):
        for j in range(PWr):
            a = A[i, j].conjugate()
            sm = smooth[i, j]
            c = cw[i, j]
            for t in range(n):
                F[t, i, j] = a * F[t, i, j] + sm * Z[t, i, j]
            if n >= 3 and wave_l2 != 0.0:
                for t in range(1, n - 1):
                    R = (Z[t + 1, i, j] + Z[t - 1, i, j] - c * Z[t, i, j]) * wave_l2
                    F[t + 1, i, j] += R
                    F[t - 1, i, j] += R
                    F[t, i, j] -= c * R


@njit(cache=True, nogil=True)
def _inner(X, Y, wts):
    """Re sum_k w_k conj(X_k) Y_k over spectra (n, PH, PWr), accumulated in float64; w (PWr,)
    counts the rfft columns that stand for two bins twice (the half spectrum's inner product)."""
    n, PH, PWr = X.shape
    acc = 0.0
    for t in range(n):
        for i in range(PH):
            for j in range(PWr):
                x, y = X[t, i, j], Y[t, i, j]
                acc += wts[j] * (float(x.real) * float(y.real) + float(x.imag) * float(y.imag))
    return acc


@njit(cache=True, nogil=True)
def _axpy(y, x, a):
    """y <- y + a x, in place."""
    yf, xf = y.reshape(-1), x.reshape(-1)
    for i in range(yf.size):
        yf[i] += a * xf[i]


@njit(cache=True, nogil=True)
def _xpby(s, y, b):
    """s <- y + b s, in place."""
    sf, yf = s.reshape(-1), y.reshape(-1)
    for i in range(sf.size):
        sf[i] = yf[i] + b * sf[i]
