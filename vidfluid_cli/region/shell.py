"""The video as the region's boundary: a shell of video particles the SPH sees as a moving wall.

Treatment (docs/region.md "The shell"): the video particles of the columns around the region
(:func:`.columns.shell_band`, at least one kernel support h thick) become moving Akinci 2012
boundary particles for the interval, exactly like a solid's: they add rho0 psi W to the
density of the region's particles (psi = m / rho0, the volume of one lattice particle, so a
region particle next to the shell sees the density it would see in the full fluid), and they
push with the boundary pressure of ``simulate.wall_pressure`` (by default the region
particle's own pressure extrapolated hydrostatically, p_b = p_i + rho_i g . (x_b - x_i)).

Why a wall and not inactive fluid particles (``FluidState.active`` false): an inactive video
particle would push with its own pressure, from its own density sum; the video's lattice sits
at rest density, so its pressure is 0 at every depth, while the region's water carries rho g d
at the bed. The region would then drain into the shell at depth. The mirrored pressure of the
boundary model holds a still region in equilibrium at any depth, and a moving shell still
pushes the footage's waves into the region (its particles move) and lets the solid's waves
press against the footage.

Motion: over the interval [t_k, t_k + tau] a shell particle starts at its video position x_k
with its video velocity v_k and ends with v_{k+1}, the velocity of the nearest video particle
of frame k + 1 to x_k + v_k tau; the velocity is linear in time in between,

    v(t) = v_k + (t / tau) (v_{k+1} - v_k),   x(t) = x_k + t v_k + t^2 / (2 tau) (v_{k+1} - v_k),

"moved along the video's velocity and interpolated between frames". The fluid's reaction on
the shell is discarded: the footage is not pushed back by the solid (outside the region the
video is the truth).
"""
from __future__ import annotations

import numpy as np

from ..grid import BinnedPoints, nearest


#: least volume of a gap-filling shell particle, in lattice particles (see :func:`fill_gaps`)
GAP_WEIGHT_MIN = 0.75


def fill_gaps(position: np.ndarray, velocity: np.ndarray, column: np.ndarray, *,
              spacing: float, bed_z: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Extra shell particles (positions m, velocities m/s, volume weights) where a video column
    has a vertical gap wider than the lattice spacing.

    Volumize (like ``synthetic.lattice``) puts the interior layers at the lattice heights and
    the surface particle at the surface, at least 1.5 R above the last layer: the gap under
    the surface particle is up to 3 R, and the region's settled surface particles slip
    sideways through it into the shell's columns (measured: 6 % of a still region's water
    in 1 s without correction). Each gap wider than 1.25 spacings gets evenly spaced
    particles at no more than one spacing apart, with the velocities interpolated linearly in
    height; a gap between the bed and a column's lowest particle likewise. The new particles
    of a gap g share the volume the gap lacks, g / spacing - 1 lattice particles, but each
    carries at least :data:`GAP_WEIGHT_MIN` of a lattice particle's volume psi. Measured
    (tests/_region_scenes.py footage, 2 s of waves with correction, and 1 s of still water
    without): full-volume particles 1.5 R from the surface particle made a density spike that
    threw the region's edge up as spray (64 splash particle-frames, the full mode none);
    the exact missing volume (0.5 psi in a 3 R gap) let 1.5 % of a still region leak in 1 s
    at up to 0.12 m/s; a floor of 0.75 kept all of it, top speed 0.05 m/s, and one splash
    particle-frame; 0.9 gave 30.

    Parameters
    ----------
    position, velocity : (K, 3) array
        The shell's video particles, m and m/s.
    column : (K,) int
        Each particle's column.
    spacing : float
        Lattice spacing 2R, m.
    bed_z : float
        Height of the bed, m.
    """
    if len(position) == 0:
        return np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0)
    order = np.lexsort((position[:, 2], column))
    p, v, c = position[order], velocity[order], np.asarray(column)[order]
    first = np.r_[True, c[1:] != c[:-1]]
    # the point each particle's gap starts from: the particle below, or the bed
    below_p = np.empty_like(p)
    below_p[1:] = p[:-1]
    below_v = np.empty_like(v)
    below_v[1:] = v[:-1]
    below_p[first] = p[first]
    below_p[first, 2] = bed_z - 0.5 * spacing  # a bed layer half a spacing below the first
    below_v[first] = 0.0
    gap = p[:, 2] - below_p[:, 2]
    n_new = np.where(gap > 1.25 * spacing, np.ceil(gap / spacing - 1e-9).astype(np.int64) - 1, 0)
    if not n_new.any():
        return np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0)
    idx = np.repeat(np.arange(len(p)), n_new)
    k = np.arange(idx.size) - np.repeat(np.cumsum(n_new) - n_new, n_new) + 1
    frac = (k / (n_new[idx] + 1.0))[:, None]
    new_p = below_p[idx] + frac * (p[idx] - below_p[idx])
    new_v = below_v[idx] + frac * (v[idx] - below_v[idx])
    weight = np.maximum((gap[idx] / spacing - 1.0) / n_new[idx], GAP_WEIGHT_MIN)
    return new_p, new_v, weight


class VideoShell:
    """Shell particles of one interval with their interpolated motion.

    Parameters
    ----------
    position, velocity : (K, 3) array
        Video frame k: m, m/s.
    velocity_next : (K, 3) array
        v_{k+1} of each shell particle, m/s.
    psi : float or (K,) array
        Akinci volume of each shell particle, m^3 (m / rho0 for a video particle).
    duration : float
        tau, the interval, s.
    normal : (K, 3) array, optional
        Outward unit normal of the region at each shell particle (horizontal); default 0.
    """

    def __init__(self, position, velocity, velocity_next, *, psi: float, duration: float,
                 normal=None):
        self.x0 = np.ascontiguousarray(position, dtype=np.float64).reshape(-1, 3)
        self.v0 = np.ascontiguousarray(velocity, dtype=np.float64).reshape(-1, 3)
        self.v1 = np.ascontiguousarray(velocity_next, dtype=np.float64).reshape(-1, 3)
        self.dv = self.v1 - self.v0
        self.psi = np.ascontiguousarray(np.broadcast_to(np.asarray(psi, np.float64),
                                                        (len(self.x0),)))
        self.normal = (np.zeros_like(self.x0) if normal is None
                       else np.ascontiguousarray(normal, dtype=np.float64).reshape(-1, 3))
        self.tau = float(duration)
        self.t = 0.0
        self._top_speed = float(np.sqrt(max((self.v0 ** 2).sum(axis=1).max(initial=0.0),
                                            (self.v1 ** 2).sum(axis=1).max(initial=0.0))))
        self._update()

    @classmethod
    def from_frames(cls, position, velocity, next_position, next_velocity, *, psi,
                    duration: float, search: float, normal=None) -> "VideoShell":
        """A shell from video frame k's particles and the whole frame k + 1.

        ``search`` (m) bounds the nearest-particle search in frame k + 1; a shell particle with
        none that close keeps its velocity (v_{k+1} = v_k).
        """
        x0 = np.ascontiguousarray(position, dtype=np.float64).reshape(-1, 3)
        v0 = np.ascontiguousarray(velocity, dtype=np.float64).reshape(-1, 3)
        v1 = v0.copy()
        nxt = np.ascontiguousarray(next_position, dtype=np.float64).reshape(-1, 3)
        if len(x0) and len(nxt):
            j, _ = nearest(BinnedPoints.build(nxt, search), x0 + duration * v0, search)
            hit = j >= 0
            v1[hit] = np.asarray(next_velocity, dtype=np.float64).reshape(-1, 3)[j[hit]]
        return cls(x0, v0, v1, psi=psi, duration=duration, normal=normal)

    def __len__(self) -> int:
        return int(self.x0.shape[0])

    def _update(self) -> None:
        t = self.t
        s = t / self.tau if self.tau > 0 else 0.0
        self.position = self.x0 + t * self.v0 + (0.5 * t * s) * self.dv
        self.velocity = self.v0 + s * self.dv

    def advance(self, dt: float) -> None:
        """Move the shell by ``dt`` s along its path."""
        self.t += float(dt)
        self._update()

    def max_speed(self) -> float:
        """Largest speed over the interval, m/s (v is linear in time: an end's)."""
        return self._top_speed


class ShellHook:
    """A step hook (``sph.hooks.StepHook``): the solids' hook plus the video shell.

    The solver sees the solids' boundary particles followed by the shell's; the reaction on
    the first K (the solids') goes to the solids' hook, the rest is never computed
    (:meth:`reaction_count`; see the module docstring). ``inner`` may be None (a region
    around splash only).
    """

    def __init__(self, inner, shell: VideoShell):
        self.inner = inner
        self.shell = shell

    def _inner_particles(self):
        if self.inner is None:
            return np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0)
        return self.inner.boundary_particles()

    def boundary_particles(self):
        pos, vel, psi = self._inner_particles()
        s = self.shell
        return (np.concatenate([np.asarray(pos, np.float64).reshape(-1, 3), s.position]),
                np.concatenate([np.asarray(vel, np.float64).reshape(-1, 3), s.velocity]),
                np.concatenate([np.asarray(psi, np.float64).reshape(-1), s.psi]))

    def boundary_normals(self) -> np.ndarray:
        """(K + Ks, 3) wall normals of :meth:`boundary_particles`: 0 for the solids', the
        region's outward normal for the shell's (read by the solver, ``sph.solver``)."""
        return np.concatenate([np.zeros((self.reaction_count(), 3)), self.shell.normal])

    def reaction_count(self) -> int:
        """The solids' particles, the first of :meth:`boundary_particles`: the only ones whose
        reaction :meth:`apply` reads (the solver computes no other)."""
        return len(self._inner_particles()[0])

    def apply(self, fluid, boundary_force, dt: float) -> None:
        k = self.reaction_count()
        if self.inner is not None:
            self.inner.apply(fluid, np.asarray(boundary_force)[:k], dt)
        self.shell.advance(dt)

    def max_speed(self) -> float:
        inner = self.inner.max_speed() if self.inner is not None else 0.0
        return max(float(inner), self.shell.max_speed())

    def state(self) -> dict:
        return self.inner.state() if self.inner is not None else {}

    def restore(self, state: dict) -> None:
        if self.inner is not None:
            self.inner.restore(state)
