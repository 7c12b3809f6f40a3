"""A rigid body made of particles (method.md §6): mass, centre of mass, inertia tensor, motion.

Quaternions are (w, x, y, z), unit, rotating body-frame vectors into the world frame. Angular
velocity ω is in the world frame. The body keeps its angular momentum L = I_world ω as the state
that torques change, so that a torque-free body conserves L exactly; the orientation is advanced
by a midpoint rule (second order), which keeps the rotational energy drift small.

The inertia tensor is the full 3×3 tensor. For boxes and spheres it is the closed form of the solid
shape, for meshes Eberly's polyhedral integral; :func:`particle_inertia` is method.md's particle
sum ``m_s Σ (q_iᵀq_i E − q_i q_iᵀ)`` (plus each particle's own cell), which converges to it
(tests/test_rigid_body.py) — the paper's scalar ``m_s Σ q_iᵀq_i`` is only half its trace.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numba import njit

from .scene import SolidSpec
from . import sampling
from .mass_properties import polyhedron_mass_properties


# --------------------------------------------------------------------------------------------
# quaternions (w, x, y, z)

def quat_multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product a ⊗ b of two (4,) quaternions (w, x, y, z)."""
    return _quat_multiply(np.asarray(a, dtype=np.float64).reshape(4),
                          np.asarray(b, dtype=np.float64).reshape(4))


def quat_from_rotation_vector(theta: np.ndarray) -> np.ndarray:
    """Unit quaternion of a rotation by |θ| rad about θ/|θ| (exact exponential map)."""
    return _quat_from_rotation_vector(np.asarray(theta, dtype=np.float64).reshape(3))


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """(3, 3) rotation matrix of a unit quaternion (w, x, y, z)."""
    return _quat_to_matrix(np.asarray(q, dtype=np.float64).reshape(4))


# The quaternion and 3 x 3 arithmetic, compiled: a body's sub-step (hook.RigidHook.apply)
# evaluates it ~15 times, and numpy's scalar arithmetic costs microseconds each time where numba
# costs a call. The public functions above take any array-like and call these.

@njit(cache=True)
def _quat_to_matrix(q):
    w, x, y, z = q[0], q[1], q[2], q[3]
    r = np.empty((3, 3))
    r[0, 0] = 1 - 2 * (y * y + z * z)
    r[0, 1] = 2 * (x * y - w * z)
    r[0, 2] = 2 * (x * z + w * y)
    r[1, 0] = 2 * (x * y + w * z)
    r[1, 1] = 1 - 2 * (x * x + z * z)
    r[1, 2] = 2 * (y * z - w * x)
    r[2, 0] = 2 * (x * z - w * y)
    r[2, 1] = 2 * (y * z + w * x)
    r[2, 2] = 1 - 2 * (x * x + y * y)
    return r


@njit(cache=True)
def _matmul3(a, b):
    """A B of (3, 3) matrices."""
    out = np.zeros((3, 3))
    for i in range(3):
        for j in range(3):
            acc = 0.0
            for k in range(3):
                acc += a[i, k] * b[k, j]
            out[i, j] = acc
    return out


@njit(cache=True)
def _sandwich(r, a):
    """R A Rᵀ of (3, 3) matrices, in the order of numpy's ``r @ a @ r.T``."""
    return _matmul3(_matmul3(r, a), r.T)


@njit(cache=True)
def _matvec(a, v):
    out = np.zeros(3)
    for i in range(3):
        acc = 0.0
        for k in range(3):
            acc += a[i, k] * v[k]
        out[i] = acc
    return out


@njit(cache=True)
def _quat_multiply(a, b):
    w1, x1, y1, z1 = a[0], a[1], a[2], a[3]
    w2, x2, y2, z2 = b[0], b[1], b[2], b[3]
    out = np.empty(4)
    out[0] = w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2
    out[1] = w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2
    out[2] = w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2
    out[3] = w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2
    return out


@njit(cache=True)
def _quat_from_rotation_vector(theta):
    angle = math.sqrt(theta[0] * theta[0] + theta[1] * theta[1] + theta[2] * theta[2])
    out = np.empty(4)
    if angle < 1e-14:
        d = math.sqrt(1.0 + 0.25 * angle * angle)
        out[0] = 1.0 / d
        for a in range(3):
            out[a + 1] = 0.5 * theta[a] / d
        return out
    s = math.sin(0.5 * angle)
    out[0] = math.cos(0.5 * angle)
    for a in range(3):
        out[a + 1] = (theta[a] / angle) * s
    return out


@njit(cache=True)
def _midpoint_rotation(q, ang_mom, inertia_body_inv, dt):
    """The orientation after ``dt`` at constant angular momentum (:meth:`RigidBody.rotate`)."""
    w0 = _matvec(_sandwich(_quat_to_matrix(q), inertia_body_inv), ang_mom)
    q_half = _quat_multiply(_quat_from_rotation_vector(0.5 * dt * w0), q)
    w_half = _matvec(_sandwich(_quat_to_matrix(q_half), inertia_body_inv), ang_mom)
    out = _quat_multiply(_quat_from_rotation_vector(dt * w_half), q)
    n = math.sqrt(out[0] * out[0] + out[1] * out[1] + out[2] * out[2] + out[3] * out[3])
    return out / n


# --------------------------------------------------------------------------------------------
# mass properties

def box_inertia(mass: float, size: np.ndarray) -> np.ndarray:
    """Inertia tensor (3, 3) kg m² of a solid box of full extents ``size`` (m) about its centre."""
    a, b, c = np.asarray(size, dtype=np.float64)
    return mass / 12.0 * np.diag([b * b + c * c, a * a + c * c, a * a + b * b])


def sphere_inertia(mass: float, radius: float) -> np.ndarray:
    """Inertia tensor (3, 3) kg m² of a solid sphere about its centre: 2/5 M r² E."""
    return 0.4 * mass * radius * radius * np.eye(3)


def particle_inertia(offsets: np.ndarray, particle_mass: float,
                     cell: np.ndarray | None = None) -> np.ndarray:
    """method.md §6: I = m_s Σ_i (q_iᵀq_i E − q_i q_iᵀ), the full tensor (kg m²).

    Parameters
    ----------
    offsets : (K, 3) array
        Particle offsets q_i from the centre of mass, m.
    particle_mass : float
        m_s, kg.
    cell : (3,) array, optional
        Extents of the lattice cell each particle stands for, m; adds each cell's own inertia
        m_s/12 (b²+c², a²+c², a²+b²), which makes a lattice-sampled box exact.
    """
    q = np.asarray(offsets, dtype=np.float64)
    sq = np.einsum("ij,ij->", q, q)
    inertia = particle_mass * (sq * np.eye(3) - q.T @ q)
    if cell is not None:
        inertia += len(q) * box_inertia(particle_mass, cell)
    return inertia


@dataclass
class ShapeSample:
    """A solid's particles and exact mass properties in its body frame (origin: centre of mass)."""

    offsets: np.ndarray      # (K, 3) m
    mass: float              # kg
    volume: float            # m^3
    inertia: np.ndarray      # (3, 3) kg m^2 about the centre of mass, body axes
    center_of_mass: np.ndarray = field(default_factory=lambda: np.zeros(3))  # in the shape's
    # own frame (a mesh file's coordinates, scaled), m; zero for boxes and spheres


def sample_solid(spec: SolidSpec, spacing: float) -> ShapeSample:
    """Sample a solid with particles at ``spacing`` (2R, m) and compute its mass properties."""
    if spec.shape == "box":
        offsets = sampling.sample_box(spec.size, spacing)
        volume = float(np.prod(spec.size))
        mass = spec.density * volume
        return ShapeSample(offsets, mass, volume, box_inertia(mass, spec.size))
    if spec.shape == "sphere":
        offsets = sampling.sample_sphere(spec.radius, spacing)
        volume = 4.0 / 3.0 * np.pi * spec.radius ** 3
        mass = spec.density * volume
        return ShapeSample(offsets, mass, volume, sphere_inertia(mass, spec.radius))
    volume, com, unit_inertia = polyhedron_mass_properties(spec.mesh_vertices, spec.mesh_faces)
    points = sampling.sample_mesh(spec.mesh_vertices, spec.mesh_faces, spacing, centre=com)
    mass = spec.density * volume
    # the tensor is integrated at unit density about the centre of mass
    inertia = unit_inertia * spec.density
    return ShapeSample(points - com, mass, volume, inertia, com)


# --------------------------------------------------------------------------------------------
# the body

@dataclass
class RigidBody:
    """One rigid body: its particles in the body frame and its state in the world frame.

    Attributes
    ----------
    offsets : (K, 3) float64
        Particle offsets q_i in the body frame, m (rows of SIM.h5 ``body_particles``).
    mass : float
        M, kg.
    inertia_body : (3, 3) float64
        Inertia tensor about the centre of mass in body axes, kg m².
    position : (3,) float64
        Centre of mass x_o, m.
    orientation : (4,) float64
        Unit quaternion (w, x, y, z).
    velocity : (3,) float64
        v_o, m/s.
    angular_momentum : (3,) float64
        L = I_world ω, kg m²/s.
    """

    name: str
    offsets: np.ndarray
    mass: float
    inertia_body: np.ndarray
    position: np.ndarray
    orientation: np.ndarray
    velocity: np.ndarray
    angular_momentum: np.ndarray = field(default_factory=lambda: np.zeros(3))

    def __post_init__(self) -> None:
        self.offsets = np.ascontiguousarray(self.offsets, dtype=np.float64)
        self.inertia_body = np.asarray(self.inertia_body, dtype=np.float64)
        self._inertia_body_inv = np.linalg.inv(self.inertia_body)
        self.position = np.array(self.position, dtype=np.float64)
        self.orientation = np.array(self.orientation, dtype=np.float64)
        self.orientation /= np.linalg.norm(self.orientation)
        self.velocity = np.array(self.velocity, dtype=np.float64)
        self.angular_momentum = np.array(self.angular_momentum, dtype=np.float64)

    # -- derived quantities --------------------------------------------------------------
    @property
    def kinematic(self) -> bool:
        """False: the body moves under forces (see :class:`.kinematic.KinematicBody`)."""
        return False

    @property
    def inverse_mass(self) -> float:
        """1/M in contacts, 1/kg (zero for a kinematic body)."""
        return 1.0 / self.mass

    def contact_inertia_inv(self) -> np.ndarray:
        """World inverse inertia used in contacts, 1/(kg m²) (zero for a kinematic body)."""
        return self.inertia_world_inv()

    @property
    def rotation(self) -> np.ndarray:
        """(3, 3) body-to-world rotation."""
        return _quat_to_matrix(self.orientation)

    def inertia_world(self, orientation: np.ndarray | None = None) -> np.ndarray:
        """I_world = R I_body Rᵀ, kg m²."""
        r = quat_to_matrix(self.orientation if orientation is None else orientation)
        return _sandwich(r, self.inertia_body)

    def inertia_world_inv(self, orientation: np.ndarray | None = None) -> np.ndarray:
        """I_world⁻¹ = R I_body⁻¹ Rᵀ, 1/(kg m²)."""
        r = quat_to_matrix(self.orientation if orientation is None else orientation)
        return _sandwich(r, self._inertia_body_inv)

    @property
    def angular_velocity(self) -> np.ndarray:
        """ω = I_world⁻¹ L, rad/s, world frame."""
        return _matvec(self.inertia_world_inv(), self.angular_momentum)

    def set_angular_velocity(self, omega: np.ndarray) -> None:
        """Set ω (rad/s, world frame) by setting L = I_world ω."""
        self.angular_momentum = self.inertia_world() @ np.asarray(omega, dtype=np.float64)

    def kinetic_energy(self) -> float:
        """½ M |v|² + ½ ωᵀ I_world ω, J."""
        w = self.angular_velocity
        return 0.5 * self.mass * float(self.velocity @ self.velocity) + 0.5 * float(
            w @ self.angular_momentum)

    def particle_positions(self, out: np.ndarray | None = None) -> np.ndarray:
        """World positions x_o + R q_i of the particles (K, 3), m: the shape restored exactly."""
        res = np.matmul(self.offsets, self.rotation.T, out=out)
        res += self.position
        return res

    def particle_velocities(self, positions: np.ndarray,
                            out: np.ndarray | None = None) -> np.ndarray:
        """Rigid velocities v_o + ω × (x_i − x_o) at ``positions`` (K, 3), m/s."""
        r = positions - self.position
        res = np.cross(self.angular_velocity, r)
        res += self.velocity
        if out is not None:
            out[...] = res
            return out
        return res

    # -- impulses and integration --------------------------------------------------------
    def apply_impulse(self, impulse: np.ndarray, angular_impulse: np.ndarray) -> None:
        """Change the momenta by a linear impulse (N s) and an angular impulse about x_o (N m s)."""
        self.velocity += np.asarray(impulse) / self.mass
        self.angular_momentum += np.asarray(angular_impulse)

    def advance(self, force: np.ndarray, torque: np.ndarray, dt: float) -> None:
        """Integrate one step: symplectic Euler for x_o and v_o, L += τ dt, midpoint rotation.

        Parameters
        ----------
        force : (3,) array
            Total force on the body, N (gravity included by the caller).
        torque : (3,) array
            Total torque about x_o, N m.
        dt : float
            Step, s.
        """
        self.velocity += np.asarray(force) * (dt / self.mass)
        self.position += self.velocity * dt
        self.angular_momentum += np.asarray(torque) * dt
        self.rotate(dt)

    def rotate(self, dt: float) -> None:
        """Advance the orientation by dt at constant angular momentum (midpoint rule)."""
        self.orientation = _midpoint_rotation(self.orientation, self.angular_momentum,
                                              self._inertia_body_inv, float(dt))

    # -- state for SIM.h5 / resume -------------------------------------------------------
    def state(self) -> dict[str, np.ndarray]:
        return dict(position=self.position.copy(), orientation=self.orientation.copy(),
                    velocity=self.velocity.copy(), angular_velocity=self.angular_velocity.copy())

    def restore(self, state: dict) -> None:
        self.position = np.array(state["position"], dtype=np.float64)
        self.orientation = np.array(state["orientation"], dtype=np.float64)
        self.orientation /= np.linalg.norm(self.orientation)
        self.velocity = np.array(state["velocity"], dtype=np.float64)
        self.set_angular_velocity(np.asarray(state["angular_velocity"], dtype=np.float64))


def make_body(spec: SolidSpec, spacing: float) -> tuple[RigidBody, ShapeSample]:
    """Build a :class:`RigidBody` from a validated scene solid sampled at ``spacing`` (2R, m)."""
    sample = sample_solid(spec, spacing)
    body = RigidBody(name=spec.name, offsets=sample.offsets, mass=sample.mass,
                     inertia_body=sample.inertia, position=spec.center,
                     orientation=spec.orientation, velocity=spec.velocity)
    body.set_angular_velocity(spec.angular_velocity)
    return body, sample
