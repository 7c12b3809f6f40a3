"""Kinematic solids: fixed obstacles and scripted (keyframed) solids (issue 12 item 3).

Neither the fluid nor other solids move a kinematic solid: it enters every contact with infinite
mass and inertia (inverse mass and inverse inertia zero), and its boundary particles carry its
prescribed velocity, so a paddle pushes the water and a pier stops it. The fluid's force on it is
still summed (and recorded in SIM.h5 as ``force``/``torque``).

A scripted solid's trajectory (scene ``motion``, :class:`Keyframes`) is

* position: piecewise **linear** in time between keyframes (C0: the velocity is the segment's
  slope, constant on each segment and jumping at keyframes; the pose passes through every
  keyframe exactly);
* orientation: slerp between neighbouring keyframes, i.e. a constant world-frame angular
  velocity ω = θ / Δt per segment, θ the rotation vector of q_{k+1} ⊗ q_k⁻¹ (short way);
* before the first and after the last keyframe: the end pose, at rest.

The velocity at a keyframe time is the following segment's (right derivative), so that the
boundary particles of a sub-step starting at a keyframe move as the pose will.
"""
from __future__ import annotations

import numpy as np

from .body import RigidBody, quat_from_rotation_vector, quat_multiply


def quat_conjugate(q: np.ndarray) -> np.ndarray:
    """Inverse of a unit quaternion (w, x, y, z)."""
    return np.array([q[0], -q[1], -q[2], -q[3]])


def rotation_vector(q: np.ndarray) -> np.ndarray:
    """Rotation vector θ (rad, |θ| ≤ π) of a unit quaternion (the short way)."""
    q = np.asarray(q, dtype=np.float64)
    if q[0] < 0:
        q = -q
    s = float(np.linalg.norm(q[1:]))
    if s < 1e-15:
        return 2.0 * q[1:]
    return (2.0 * np.arctan2(s, q[0]) / s) * q[1:]


class Keyframes:
    """A scripted trajectory: position piecewise linear, orientation slerped, end poses held.

    Parameters
    ----------
    times : (K,) array
        Keyframe times, s, strictly increasing.
    positions : (K, 3) array
        Centre of mass at those times, m (world).
    orientations : (K, 4) array or None
        Unit quaternions (w, x, y, z); None keeps ``orientation`` throughout.
    orientation : (4,) array
        The orientation used when ``orientations`` is None.
    """

    def __init__(self, times, positions, orientations=None, orientation=(1.0, 0.0, 0.0, 0.0)):
        self.t = np.asarray(times, dtype=np.float64).reshape(-1)
        self.x = np.asarray(positions, dtype=np.float64).reshape(-1, 3)
        if len(self.t) != len(self.x) or len(self.t) < 1:
            raise ValueError("keyframes: times and positions differ in length or are empty")
        if np.any(np.diff(self.t) <= 0):
            raise ValueError("keyframes: times must strictly increase")
        if orientations is None:
            q0 = np.asarray(orientation, dtype=np.float64)
            self.q = np.tile(q0 / np.linalg.norm(q0), (len(self.t), 1))
        else:
            self.q = np.asarray(orientations, dtype=np.float64).reshape(-1, 4).copy()
            self.q /= np.linalg.norm(self.q, axis=1, keepdims=True)
        dt = np.diff(self.t)
        # per segment: linear velocity and world angular velocity (constant on the segment)
        self.seg_v = np.diff(self.x, axis=0) / dt[:, None] if len(dt) else np.zeros((0, 3))
        self.seg_theta = np.array([rotation_vector(quat_multiply(self.q[k + 1],
                                                                 quat_conjugate(self.q[k])))
                                   for k in range(len(dt))]).reshape(-1, 3)
        self.seg_w = self.seg_theta / dt[:, None] if len(dt) else np.zeros((0, 3))

    def _segment(self, t: float) -> int:
        """Index k of the segment [t_k, t_k+1) holding t, or -1 / K-1 outside the keyframes."""
        if t < self.t[0]:
            return -1
        if t >= self.t[-1]:
            return len(self.t) - 1
        return int(np.searchsorted(self.t, t, side="right")) - 1

    def pose(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """Centre of mass (3,) m and orientation (4,) at time ``t`` (s)."""
        k = self._segment(t)
        if k < 0:
            return self.x[0].copy(), self.q[0].copy()
        if k == len(self.t) - 1:
            return self.x[-1].copy(), self.q[-1].copy()
        s = (t - self.t[k]) / (self.t[k + 1] - self.t[k])
        pos = self.x[k] + s * (self.x[k + 1] - self.x[k])
        q = quat_multiply(quat_from_rotation_vector(s * self.seg_theta[k]), self.q[k])
        return pos, q / np.linalg.norm(q)

    def velocity(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """Velocity (3,) m/s and world angular velocity (3,) rad/s at ``t`` (right derivative)."""
        k = self._segment(t)
        if k < 0 or k == len(self.t) - 1:
            return np.zeros(3), np.zeros(3)
        return self.seg_v[k].copy(), self.seg_w[k].copy()


class KinematicBody(RigidBody):
    """A body whose motion is prescribed: fixed (``keyframes`` None) or scripted.

    Its angular velocity is stored directly (not derived from an angular momentum), and for
    contacts it has zero inverse mass and zero inverse inertia. :meth:`set_time` moves it to its
    pose at a time; :meth:`apply_impulse` and :meth:`advance` leave it where it is.
    """

    keyframes: Keyframes | None = None

    def __post_init__(self) -> None:
        super().__post_init__()
        self._omega = np.zeros(3)
        self.velocity = np.zeros(3)

    @property
    def kinematic(self) -> bool:
        return True

    @property
    def inverse_mass(self) -> float:
        return 0.0

    def contact_inertia_inv(self) -> np.ndarray:
        return np.zeros((3, 3))

    @property
    def angular_velocity(self) -> np.ndarray:
        return self._omega.copy()

    def set_angular_velocity(self, omega: np.ndarray) -> None:
        self._omega = np.array(omega, dtype=np.float64)
        self.angular_momentum = self.inertia_world() @ self._omega

    def set_time(self, t: float) -> None:
        """Put the body at its prescribed pose and velocity at time ``t`` (s)."""
        if self.keyframes is None:
            return
        self.position, self.orientation = self.keyframes.pose(t)
        v, w = self.keyframes.velocity(t)
        self.velocity = v
        self.set_angular_velocity(w)

    def apply_impulse(self, impulse, angular_impulse) -> None:  # noqa: D102 - immovable
        return None

    def advance(self, force, torque, dt) -> None:  # noqa: D102 - moved by set_time only
        return None

    def rotate(self, dt) -> None:  # noqa: D102
        return None
