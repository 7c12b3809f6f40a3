"""Linear shallow-water plane waves over a flat bed: exact solutions with known height and velocity.

For still-water depth d and gravity g, the linearised shallow-water equations

    eta_t + d (u_x + v_y) = 0,        u_t + g eta_x = 0,        v_t + g eta_y = 0

are solved exactly by any sum of plane waves (on a uniform current U, below)

    eta = sum_i a_i cos(k_i . x - omega_i t + phi_i),   omega_i = |k_i| c,  c = sqrt(g d),
    u   = sum_i a_i cos(...) (c / d) k_i / |k_i|       (depth-averaged velocity).

On a uniform current U (px/s) the same waves are carried along (Galilean invariance of the
equations linearised about U): eta(x, t) = eta_0(x - U t, t), u = U + u_0(x - U t, t), so their
frequency is Doppler-shifted, omega_i = |k_i| c + k_i . U.

Everything here is in image units: x = column, y = row (pixels), t in seconds, so g and d are
in pixels (g_px = 9.81 / meters_per_pixel, d_px = bed_depth_m / meters_per_pixel), eta in pixels,
u, v in px/s along +column and +row.

``stokes=True`` adds to each wave its second-order Stokes bound harmonic (finite depth, Dean &
Dalrymple 1991, eq. 11.22): eta_2 = b cos(2 theta), b = k a^2 (3 - s^2) / (4 s^3), s = tanh(k d),
capped at b = a / 4 (beyond it the trough would grow a second crest: the expansion has left its
range, the long-wave regime of cnoidal waves). It gives the crests real water has, sharper and
higher than the troughs (positive height skewness); self-interactions only, no sum/difference
terms between different waves, and the velocity stays first order. It is what tells the light's
side apart when the light is estimated (method.md section 1, "Light estimated"): linear waves lit
from tilt tau and their mirror image -eta lit from tau + 180 deg render to the same frames.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..sph.constants import G  # m/s^2, one gravity for the whole product


@dataclass(frozen=True)
class Wave:
    """One plane wave. amplitude and wavelength in pixels, direction in degrees from +x toward +y."""

    amplitude: float
    wavelength: float
    direction_deg: float
    phase: float = 0.0


@dataclass
class LinearWaves:
    """A sum of linear shallow-water plane waves (see module docstring).

    Parameters
    ----------
    waves : list of Wave
    depth_px : float
        Still-water depth d, px.
    g_px : float
        Gravity, px/s^2.
    """

    waves: list[Wave] = field(default_factory=list)
    depth_px: float = 10.0
    g_px: float = G / 0.01
    #: uniform current (u, v) along +column / +row, px/s
    current: tuple[float, float] = (0.0, 0.0)
    #: add each wave's second-order Stokes harmonic to the height (module docstring)
    stokes: bool = False

    @property
    def celerity(self) -> float:
        """Wave speed c = sqrt(g d), px/s."""
        return float(np.sqrt(self.g_px * self.depth_px))

    def _phases(self, t: float, x: np.ndarray, y: np.ndarray):
        c = self.celerity
        for w in self.waves:
            k = 2 * np.pi / w.wavelength
            th = np.deg2rad(w.direction_deg)
            kx, ky = k * np.cos(th), k * np.sin(th)
            yield w, kx, ky, k, (kx * (x - self.current[0] * t) + ky * (y - self.current[1] * t)
                                 - k * c * t + w.phase)

    def _harmonic(self, w: Wave, k: float) -> float:
        """Amplitude b (px) of the wave's second-order Stokes harmonic (0 unless ``stokes``)."""
        if not self.stokes:
            return 0.0
        s = float(np.tanh(k * self.depth_px))
        b = k * w.amplitude ** 2 * (3.0 - s * s) / (4.0 * s ** 3)
        return min(b, 0.25 * abs(w.amplitude))

    def grid(self, rows: int, cols: int) -> tuple[np.ndarray, np.ndarray]:
        """Pixel coordinates (x, y), each (rows, cols) float64."""
        y, x = np.mgrid[0:rows, 0:cols].astype(np.float64)
        return x, y

    def height(self, t: float, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """eta (px), same shape as x."""
        out = np.zeros(np.broadcast(x, y).shape)
        for w, _, _, k, ph in self._phases(t, x, y):
            out += w.amplitude * np.cos(ph)
            b = self._harmonic(w, k)
            if b:
                out += b * np.cos(2 * ph)
        return out

    def slopes(self, t: float, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Exact (p, q) = (d eta/dx, d eta/dy), dimensionless."""
        p = np.zeros(np.broadcast(x, y).shape)
        q = np.zeros_like(p)
        for w, kx, ky, k, ph in self._phases(t, x, y):
            s = -w.amplitude * np.sin(ph)
            b = self._harmonic(w, k)
            if b:
                s = s - 2 * b * np.sin(2 * ph)
            p += kx * s
            q += ky * s
        return p, q

    def height_t(self, t: float, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """d eta / dt, px/s."""
        out = np.zeros(np.broadcast(x, y).shape)
        c = self.celerity
        for w, kx, ky, k, ph in self._phases(t, x, y):
            omega = k * c + kx * self.current[0] + ky * self.current[1]
            out += w.amplitude * omega * np.sin(ph)
            b = self._harmonic(w, k)
            if b:
                out += 2 * b * omega * np.sin(2 * ph)
        return out

    def velocity(self, t: float, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Depth-averaged (u, v), px/s."""
        u = np.full(np.broadcast(x, y).shape, float(self.current[0]))
        v = np.full_like(u, float(self.current[1]))
        scale = self.celerity / self.depth_px
        for w, kx, ky, k, ph in self._phases(t, x, y):
            e = w.amplitude * np.cos(ph) * scale
            u += e * kx / k
            v += e * ky / k
        return u, v
