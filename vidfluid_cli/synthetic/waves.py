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

    def grid(self, rows: int, cols: int) -> tuple[np.ndarray, np.ndarray]:
        """Pixel coordinates (x, y), each (rows, cols) float64."""
        y, x = np.mgrid[0:rows, 0:cols].astype(np.float64)
        return x, y

    def height(self, t: float, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """eta (px), same shape as x."""
        out = np.zeros(np.broadcast(x, y).shape)
        for w, _, _, _, ph in self._phases(t, x, y):
            out += w.amplitude * np.cos(ph)
        return out

    def slopes(self, t: float, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Exact (p, q) = (d eta/dx, d eta/dy), dimensionless."""
        p = np.zeros(np.broadcast(x, y).shape)
        q = np.zeros_like(p)
        for w, kx, ky, _, ph in self._phases(t, x, y):
            s = -w.amplitude * np.sin(ph)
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
