"""The SPH step hook for rigid bodies (``vidfluid_cli.sph.hooks.StepHook``), two-way coupled.

Per sub-step the SPH solver (vidfluid_cli/sph/hooks.py gives the order) sees the bodies' shell
particles as moving Akinci-2012 boundary particles, computes the fluid, updates the fluid
velocities and calls :meth:`RigidHook.apply`, which

1. sums the pressure + viscous force the fluid exerted on each body's particles (force and torque
   about the centre of mass) and kicks the body's momenta with it and gravity;
2. applies direct forcing (method.md §6, :mod:`.direct_forcing`) between fluid particles and body
   particles closer than 2R: +J on the fluid velocities (in place), −J on the bodies;
3. drifts the bodies (x_o += v_o dt, orientation by the angular momentum) and restores their
   shapes (x_i = x_o + Rot q_i);
4. resolves solid–wall contact with the domain box and solid–solid contact (:mod:`.contact`).

Fixed and scripted solids (:mod:`.kinematic`) skip 1–3: they are put at their prescribed pose at
the end of the sub-step (the hook keeps the simulation time, advanced by each dt and reset by the
stage at every frame through :meth:`RigidHook.set_time`), take part in direct forcing and
solid–solid contact with infinite mass, and have no wall contact. The fluid's force on every
solid (pressure + viscosity + direct forcing) is averaged over each frame and recorded.

The fluid positions are drifted by the solver after this call, with the velocities changed here.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from ..sph.constants import GRAVITY as SPH_GRAVITY
from ..sph.kernels import KERNEL_IDS, lattice_mass
from . import contact
from .body import RigidBody, _matvec, make_body
from .kinematic import Keyframes, KinematicBody
from .direct_forcing import direct_forcing
from .sampling import shell_mask
from .scene import SolidSpec

GRAVITY = np.array(SPH_GRAVITY)  # (3,) m/s^2, the fluid's (sph.constants)


@dataclass
class Solid:
    """A body with what the hook needs besides its motion: scene entry and shell particles."""

    spec: SolidSpec
    body: RigidBody
    density: float
    volume: float
    shell: np.ndarray        # (Ks,) indices into body.offsets of the particles the fluid sees
    psi: np.ndarray          # (Ks,) Akinci volumes, m^3
    center_of_mass: np.ndarray  # (3,) in the shape's own frame (mesh file, scaled), m

    def attrs(self) -> dict:
        """Group attributes of ``solids/<name>`` in SIM.h5 (so the mesher builds exact shapes)."""
        out = dict(mass=float(self.body.mass), density=float(self.density),
                   shape=self.spec.shape, volume=float(self.volume),
                   fixed=bool(self.spec.fixed), scripted=bool(self.spec.scripted))
        if self.spec.shape == "box":
            out["size"] = np.asarray(self.spec.size, dtype=np.float64)
        elif self.spec.shape == "sphere":
            out["radius"] = float(self.spec.radius)
        else:
            out["file"] = str(self.spec.file)
            out["scale"] = float(self.spec.scale)
            # the mesh file's point that sits at the body's centre of mass, after scaling, m
            out["mesh_center_of_mass"] = np.asarray(self.center_of_mass, dtype=np.float64)
        return out


class RigidHook:
    """Rigid bodies two-way coupled to the SPH fluid (implements ``sph.hooks.StepHook``).

    Parameters
    ----------
    solids : list of SolidSpec
        Validated scene solids (:func:`vidfluid_cli.config_scene.parse_scene`).
    particle_radius : float
        R, m: solids are sampled at spacing 2R, contacts at 2R.
    smoothing_length : float
        Kernel support h of the fluid, m (the depth of the shell the fluid sees, and psi).
    domain_min, domain_max : (3,) arrays
        The domain box, m (solid–wall contact).
    rho0 : float
        Rest density of the fluid, kg/m³ (recorded; psi is a volume).
    beta : float
        Direct forcing: share of the tangential relative velocity kept (method.md §6, paper 0.5).
    kernel : str
        The fluid's kernel set (``simulate.kernel``), for psi.
    gravity : (3,) array
        m/s²; (0, 0, −9.81) by default.
    friction, restitution : float
        Coulomb friction coefficient and restitution of solid–wall and solid–solid contact.
    forcing : bool
        Apply the direct forcing contact impulses (False: the fluid acts on the bodies through
        the boundary particles' pressure and viscosity only; an ablation for validation).
    forcing_gap : float or None
        Closest centre distance a fluid particle may reach to a solid particle, in particle
        radii R: direct forcing corrects only the approach that would cross it within the
        sub-step, to exactly that bound (a speculative contact, docs/rigid.md "Direct
        forcing"; ``simulate.forcing_gap``, default 1.75). None: the paper's rule, every
        approaching contact within 2R to zero.
    open_top : bool
        The box's top face is no wall for the solids (the SPH box is closed on all six faces,
        so by default neither is the solids').
    """

    def __init__(self, solids: list[SolidSpec], *, particle_radius: float,
                 smoothing_length: float, domain_min, domain_max, rho0: float = 1000.0,
                 beta: float = 0.5, kernel: str = "muller2003", gravity=GRAVITY,
                 friction: float = 0.4, restitution: float = 0.0, open_top: bool = False,
                 forcing: bool = True, forcing_gap: float | None = 1.75):
        self.radius = float(particle_radius)
        self.h = float(smoothing_length)
        self.domain_min = np.asarray(domain_min, dtype=np.float64)
        self.domain_max = np.asarray(domain_max, dtype=np.float64)
        self.rho0 = float(rho0)
        self.beta = float(beta)
        self.gravity = np.asarray(gravity, dtype=np.float64)
        self.friction = float(friction)
        self.restitution = float(restitution)
        self.open_top = bool(open_top)
        self.forcing = bool(forcing)
        self.forcing_gap = None if forcing_gap is None else float(forcing_gap)
        self.last_contacts = np.zeros(len(solids), np.int64)
        kid = KERNEL_IDS[kernel]
        spacing = 2.0 * self.radius
        # The bodies are sampled through their volume on the fluid's lattice, so a body
        # particle stands for one lattice cell, exactly like a fluid particle: psi = V0 =
        # 1 / sum_lattice W. Akinci's psi_b = 1 / sum_k W_bk is meant for single-layer surface
        # samplings; on a volume sampling it doubles the face particles' volume (x4 at edges)
        # and makes the fluid next to a body ~5 % too dense (measured on the SPH box walls).
        v0 = lattice_mass(spacing, self.h, kid, 1.0)
        self.solids: list[Solid] = []
        for spec in solids:
            body, sample = make_body(spec, spacing)
            if spec.kinematic:
                body = _kinematic(spec, body)
            shell = np.flatnonzero(shell_mask(body.offsets, spacing, self.h))
            solid = Solid(spec=spec, body=body, density=spec.density, volume=sample.volume,
                          shell=shell, psi=np.full(len(shell), v0), center_of_mass=sample.center_of_mass)
            self.solids.append(solid)
        counts = [len(s.shell) for s in self.solids]
        self._slices = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
        self._body_of = np.repeat(np.arange(len(self.solids)), counts).astype(np.int64)
        self._psi = (np.concatenate([s.psi for s in self.solids]) if self.solids
                     else np.zeros(0))
        # the fluid's force and torque on each solid, summed over the sub-steps of a frame
        self.time = 0.0
        self._force_acc = np.zeros((len(self.solids), 3))
        self._torque_acc = np.zeros((len(self.solids), 3))
        self._acc_time = 0.0
        self._last_force = np.zeros((len(self.solids), 3))
        self._last_torque = np.zeros((len(self.solids), 3))
        # each body's reach (m): its farthest particle from its centre plus R, for max_speed,
        # which the solver asks every sub-step (the offsets never change)
        self._reach = [float(np.sqrt((s.body.offsets ** 2).sum(axis=1).max())) + self.radius
                       for s in self.solids]
        # each body's shell offsets, gathered once (the shape restored every sub-step from them)
        self._shell_offsets = [np.ascontiguousarray(s.body.offsets[s.shell]) for s in self.solids]
        # and their largest |offset| along each body axis, for a body's extent in the world
        self._half = [np.abs(o).max(axis=0) if len(o) else np.zeros(3)
                      for o in self._shell_offsets]
        self._update_particles()

    def set_time(self, t: float) -> None:
        """Set the simulation time (s): scripted solids jump to their pose at ``t``.

        The stage calls it at the start of every frame, so that round-off in the sum of the
        sub-steps never accumulates and scripted poses at frame times are exact. It also starts a
        new average of the fluid force (``state()['solids'][name]['force']``).
        """
        self.time = float(t)
        for s in self.solids:
            if s.body.kinematic:
                s.body.set_time(self.time)
        self._force_acc[:] = 0.0
        self._torque_acc[:] = 0.0
        self._acc_time = 0.0
        self._update_particles()

    # -- helpers -----------------------------------------------------------------------------
    def _update_particles(self, shells: list[np.ndarray] | None = None) -> None:
        """The shell particles' positions and rigid velocities from the bodies' state
        (``shells``: the positions, where the caller has them for this state)."""
        k = int(self._slices[-1])
        self._pos = np.empty((k, 3))
        self._vel = np.empty((k, 3))
        for i, s in enumerate(self.solids):
            sl = slice(self._slices[i], self._slices[i + 1])
            b = s.body
            self._pos[sl] = self._shell_positions(i) if shells is None else shells[i]
            if b.kinematic:
                b.particle_velocities(self._pos[sl], out=self._vel[sl])
            else:
                # RigidBody.particle_velocities (v_o + w x r), compiled
                _rigid_velocities(self._pos[sl], b.position, b.angular_velocity, b.velocity,
                                  self._vel[sl])

    def _shell_positions(self, i: int) -> np.ndarray:
        b = self.solids[i].body
        return _rigid_positions(self._shell_offsets[i], b.rotation, b.position)

    def _apart(self, i: int, j: int) -> bool:
        """Whether bodies i and j are too far apart for any two of their particles to touch
        (centres farther than their reaches, which hold 2R of contact distance, plus R)."""
        d = self.solids[i].body.position - self.solids[j].body.position
        return float(np.sqrt(d @ d)) > self._reach[i] + self._reach[j] + self.radius

    def _clear_of_walls(self, i: int) -> bool:
        """Whether body i is too far from every wall for a shell particle to touch one: along
        each world axis its particles lie within sum_j |Rot_aj| max|q_j| of the centre, and a
        wall contact needs one within R of the face (2R kept)."""
        b = self.solids[i].body
        reach = np.abs(b.rotation) @ self._half[i] + 2.0 * self.radius
        p = b.position
        return bool(np.all(p - self.domain_min > reach) and np.all(self.domain_max - p > reach))

    # -- StepHook ----------------------------------------------------------------------------
    def boundary_particles(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return self._pos, self._vel, self._psi

    def max_speed(self) -> float:
        top = 0.0
        for s, reach in zip(self.solids, self._reach):
            b = s.body
            top = max(top, float(np.linalg.norm(b.velocity))
                      + float(np.linalg.norm(b.angular_velocity)) * reach)
        return top

    def apply(self, fluid, boundary_force: np.ndarray, dt: float) -> None:
        if not self.solids:
            return
        nb = len(self.solids)
        f = np.asarray(boundary_force, dtype=np.float64).reshape(-1, 3)
        # 1. fluid pressure/viscosity + gravity (kinematic solids: recorded only)
        bpos = np.array([s.body.position for s in self.solids])
        force, torque = _force_and_torque(self._pos, f, self._body_of, bpos)
        for i, s in enumerate(self.solids):
            b = s.body
            if not b.kinematic:
                b.velocity += (force[i] / b.mass + self.gravity) * dt
                b.angular_momentum += torque[i] * dt
        # 2. direct forcing, with the bodies' kicked velocities; a kinematic solid has infinite
        # mass (1/M = 0, I^-1 = 0): the fluid particle takes the whole correction
        # (the kick changed velocities and angular momenta, not positions: bpos holds)
        bvel = np.array([s.body.velocity for s in self.solids])
        bmass = np.array([np.inf if s.body.kinematic else s.body.mass for s in self.solids])
        # a free body's world inverse inertia once: omega = I^-1 L is the same product
        iinvs = [s.body.contact_inertia_inv() for s in self.solids]
        bome = np.array([s.body.angular_velocity if s.body.kinematic
                         else _matvec(iinv, s.body.angular_momentum)
                         for iinv, s in zip(iinvs, self.solids)])
        biinv = np.array(iinvs)
        if self.forcing:
            gap = ({} if self.forcing_gap is None
                   else dict(dt=dt, min_gap=self.forcing_gap * self.radius))
            imp, ang, cnt = direct_forcing(fluid.position, fluid.velocity, fluid.mass,
                                           self._pos, self._body_of, bpos, bvel, bome, bmass,
                                           biinv, radius=self.radius, beta=self.beta,
                                           **gap)
            self.last_contacts = cnt
            force += imp / dt
            torque += ang / dt
            for i, s in enumerate(self.solids):
                s.body.apply_impulse(imp[i], ang[i])  # a no-op on kinematic solids
        self._last_force, self._last_torque = force, torque
        self._force_acc += force * dt
        self._torque_acc += torque * dt
        self._acc_time += dt
        # 3. drift and restore the shapes; kinematic solids go to their pose at t + dt
        self.time += dt
        for s in self.solids:
            if s.body.kinematic:
                s.body.set_time(self.time)
                continue
            s.body.position += s.body.velocity * dt
            s.body.rotate(dt)
        # 4. walls and solid–solid contact; a body far from every wall, or a pair far apart,
        # has no contact to resolve (what the contact search would find), and the shells
        # stay those of the drifted bodies
        shells = [self._shell_positions(i) for i in range(nb)]
        moved = False
        for i, s in enumerate(self.solids):
            if s.body.kinematic or self._clear_of_walls(i):
                continue  # kinematic: it goes where it is told, walls or not
            contact.resolve_wall(s.body, shells[i], self.domain_min, self.domain_max,
                                 self.radius, friction=self.friction,
                                 restitution=self.restitution, open_top=self.open_top)
            moved = True
        if nb > 1:
            if moved:
                shells = [self._shell_positions(i) for i in range(nb)]
            for i in range(nb):
                for j in range(i + 1, nb):
                    if self._apart(i, j):
                        continue
                    contact.resolve_pair(self.solids[i].body, self.solids[j].body, shells[i],
                                         shells[j], self.radius, friction=self.friction,
                                         restitution=self.restitution)
                    moved = True
        self._update_particles(None if moved else shells)

    def state(self) -> dict:
        out = {}
        if self._acc_time > 0:
            force, torque = self._force_acc / self._acc_time, self._torque_acc / self._acc_time
        else:
            force, torque = self._last_force, self._last_torque
        for i, s in enumerate(self.solids):
            d = s.body.state()
            d["body_particles"] = s.body.offsets.copy()
            d["angular_momentum"] = s.body.angular_momentum.copy()
            # mean fluid force (N) and torque about the centre of mass (N m) on the solid since
            # the last set_time (the frame), pressure + viscosity + direct forcing
            d["force"] = force[i].copy()
            d["torque"] = torque[i].copy()
            d.update(s.attrs())
            out[s.spec.name] = d
        return {"solids": out, "time": float(self.time)}

    def restore(self, state: dict) -> None:
        solids = state.get("solids", state)
        for s in self.solids:
            if s.spec.name not in solids:
                raise KeyError(f"solids/{s.spec.name}: missing from the resume state")
            d = solids[s.spec.name]
            s.body.restore(d)
            if "angular_momentum" in d and not s.body.kinematic:
                s.body.angular_momentum = np.array(d["angular_momentum"], dtype=np.float64)
        if "time" in state:
            self.time = float(state["time"])
        self._update_particles()

    # -- diagnostics ---------------------------------------------------------------------------
    def momentum(self) -> np.ndarray:
        """Total linear momentum of the bodies (3,), kg m/s."""
        out = np.zeros(3)
        for s in self.solids:
            out += s.body.mass * s.body.velocity
        return out

    def body(self, name: str) -> RigidBody:
        for s in self.solids:
            if s.spec.name == name:
                return s.body
        raise KeyError(name)



@njit(cache=True)
def _force_and_torque(pos, force, body_of, body_pos):
    """Per body, the sum of ``force`` (K, 3) N over its particles and of (x_i - x_o) x f_i
    about its centre ``body_pos`` (B, 3): ((B, 3) N, (B, 3) N m), summed in particle order."""
    nb = body_pos.shape[0]
    f_sum = np.zeros((nb, 3))
    t_sum = np.zeros((nb, 3))
    for i in range(pos.shape[0]):
        o = body_of[i]
        rx = pos[i, 0] - body_pos[o, 0]
        ry = pos[i, 1] - body_pos[o, 1]
        rz = pos[i, 2] - body_pos[o, 2]
        fx, fy, fz = force[i, 0], force[i, 1], force[i, 2]
        f_sum[o, 0] += fx
        f_sum[o, 1] += fy
        f_sum[o, 2] += fz
        t_sum[o, 0] += ry * fz - rz * fy
        t_sum[o, 1] += rz * fx - rx * fz
        t_sum[o, 2] += rx * fy - ry * fx
    return f_sum, t_sum


@njit(cache=True)
def _rigid_positions(offsets, rot, centre):
    """x_i = x_o + Rot q_i for body-frame offsets (K, 3), Rot (3, 3), x_o (3,): (K, 3) m."""
    out = np.empty_like(offsets)
    for i in range(offsets.shape[0]):
        for a in range(3):
            out[i, a] = (rot[a, 0] * offsets[i, 0] + rot[a, 1] * offsets[i, 1]
                         + rot[a, 2] * offsets[i, 2]) + centre[a]
    return out


@njit(cache=True)
def _rigid_velocities(pos, centre, omega, vel, out):
    """out_i = v_o + w x (x_i - x_o) at positions (K, 3), m/s, written into ``out`` (K, 3)."""
    wx, wy, wz = omega[0], omega[1], omega[2]
    for i in range(pos.shape[0]):
        rx = pos[i, 0] - centre[0]
        ry = pos[i, 1] - centre[1]
        rz = pos[i, 2] - centre[2]
        out[i, 0] = (wy * rz - wz * ry) + vel[0]
        out[i, 1] = (wz * rx - wx * rz) + vel[1]
        out[i, 2] = (wx * ry - wy * rx) + vel[2]


def _kinematic(spec: SolidSpec, body: RigidBody) -> KinematicBody:
    """The fixed or scripted version of a sampled body (same particles and mass properties)."""
    kb = KinematicBody(name=body.name, offsets=body.offsets, mass=body.mass,
                       inertia_body=body.inertia_body, position=body.position,
                       orientation=body.orientation, velocity=np.zeros(3))
    if spec.scripted:
        kb.keyframes = Keyframes(spec.motion_times, spec.motion_positions,
                                 spec.motion_orientations, spec.orientation)
        kb.set_time(0.0)
    return kb
