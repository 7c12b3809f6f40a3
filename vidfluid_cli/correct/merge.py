"""The particle merge of the correction (method.md §7 steps 2-4; the paper's Algorithm 1).

Given the SPH fluid particles (already moved by the ICP transform where that applies) and the next
video frame's particles:

1. Pairing: every SPH particle claims its nearest video particle if it lies within the match
   radius; a video particle claimed several times goes to its nearest claimant (one-to-one pairs).
2. Matched pairs merge into one particle at the video particle's position (or, with
   ``position="average"``, the midpoint) with the averaged velocity and acceleration. The video's
   position is the default: the merged particles then sit on the video's lattice, so the
   corrected fluid near the video data is exactly the video's particle set (no clumps or holes
   from averaging two lattices), and the surface follows the footage without a lag.
3. Unmatched SPH particles closer to the video data than the drop radius are dropped (the video
   frame replaces them); farther ones are splash and kept -- where a solid can have thrown them
   (``splash_allowed``: within the splash radius of a solid, or splash already last frame, i.e.
   in flight). Far particles with no solid nearby are SPH artefacts the footage contradicts and
   are dropped too ("far from solids the surface follows the video").
4. Unmatched video particles are added.

Protection (what makes the method work with solids): SPH particles within the protection radius
of a solid particle, and those whose nearest video particle is, are never merged or dropped; video
particles there are never added, nor those that a protected SPH particle already occupies. So
the splash and the wake that a solid made survive, and no video water is injected into a body or
its wake. Solid particles themselves are not part of the fluid arrays and are never moved.

Particle count: near the video data the result is the video's set (matched + added = the
unprotected video particles), so the count is ``M_unprotected + splash + protected`` every
frame: bounded, whatever the number of frames.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit, prange

from ..grid import BinnedPoints, nearest

ORIGIN_SIMULATED = 0  # simulated, or merged with a video particle
ORIGIN_VIDEO = 1      # added from the video
ORIGIN_SPLASH = 2     # kept: far from the video data (splash) or protected near a solid


@dataclass(frozen=True)
class MergeResult:
    """Outcome of :func:`merge_particles`.

    Attributes
    ----------
    position, velocity : (N', 3) float64
        The corrected fluid: kept SPH particles, then merged pairs, then added video particles.
    acceleration : (N', 3) float64 or None
    origin : (N',) uint8
        :data:`ORIGIN_SIMULATED` (merged), :data:`ORIGIN_VIDEO` (added), :data:`ORIGIN_SPLASH` (kept).
    matched, dropped, dropped_far, added, splash, protected : int
        Pairs merged; SPH particles dropped (``dropped_far`` of them far from the video data but
        not allowed as splash); video particles added; SPH particles kept (splash includes the
        protected ones); SPH particles protected by a solid.
    eligible_video : int
        Video particles outside the solids' protection (the denominator of the matched fraction).
    """

    position: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray | None
    origin: np.ndarray
    matched: int
    dropped: int
    dropped_far: int
    added: int
    splash: int
    protected: int
    eligible_video: int

    @property
    def matched_fraction(self) -> float:
        """Share of the eligible video particles that found an SPH partner."""
        return self.matched / self.eligible_video if self.eligible_video else 0.0


@njit(cache=True)
def _resolve_pairs(nn_j, nn_d, match_dist, sph_protected, video_protected, n_video):
    """One-to-one pairs from the SPH particles' nearest-video claims.

    Returns ``owner`` (n_video,) int64, the SPH index paired with each video particle or -1, and
    ``shadow`` (n_video,) bool, video particles occupied by a protected SPH particle.
    """
    owner = np.full(n_video, -1, np.int64)
    owner_d = np.full(n_video, np.inf)
    shadow = np.zeros(n_video, np.bool_)
    for i in range(nn_j.shape[0]):
        j = nn_j[i]
        if j < 0 or nn_d[i] >= match_dist:
            continue
        if sph_protected[i] or video_protected[j]:
            shadow[j] = True
            continue
        # strict < keeps the lowest index on ties: deterministic pairs
        if nn_d[i] < owner_d[j]:
            owner_d[j] = nn_d[i]
            owner[j] = i
    return owner, shadow


@njit(cache=True, parallel=True)
def _assemble(pos, vel, acc, vpos, vvel, vacc, keep_idx, pair_sph, pair_video, add_idx, rot,
              trans, average_position, out_pos, out_vel, out_acc):
    """Write kept SPH, merged pairs and added video particles into the output arrays.

    Merged SPH contributions are first moved by (rot, trans) (the ICP transform, identity when
    not applied); ``acc``/``vacc`` with zero rows mean 'not given'.
    """
    n_keep = keep_idx.shape[0]
    n_pair = pair_sph.shape[0]
    has_acc = acc.shape[0] > 0
    has_vacc = vacc.shape[0] > 0
    for k in prange(n_keep):
        i = keep_idx[k]
        for c in range(3):
            out_pos[k, c] = pos[i, c]
            out_vel[k, c] = vel[i, c]
            if has_acc:
                out_acc[k, c] = acc[i, c]
    for k in prange(n_pair):
        i = pair_sph[k]
        j = pair_video[k]
        o = n_keep + k
        for c in range(3):
            v_s = rot[c, 0] * vel[i, 0] + rot[c, 1] * vel[i, 1] + rot[c, 2] * vel[i, 2]
            out_vel[o, c] = 0.5 * (v_s + vvel[j, c])
            if average_position:
                p_s = (rot[c, 0] * pos[i, 0] + rot[c, 1] * pos[i, 1] + rot[c, 2] * pos[i, 2]
                       + trans[c])
                out_pos[o, c] = 0.5 * (p_s + vpos[j, c])
            else:
                out_pos[o, c] = vpos[j, c]
            if has_acc:
                a_s = rot[c, 0] * acc[i, 0] + rot[c, 1] * acc[i, 1] + rot[c, 2] * acc[i, 2]
                out_acc[o, c] = 0.5 * (a_s + vacc[j, c]) if has_vacc else a_s
    for k in prange(add_idx.shape[0]):
        j = add_idx[k]
        o = n_keep + n_pair + k
        for c in range(3):
            out_pos[o, c] = vpos[j, c]
            out_vel[o, c] = vvel[j, c]
            if has_acc:
                out_acc[o, c] = vacc[j, c] if has_vacc else 0.0


_assemble_serial = njit(cache=True)(_assemble.py_func)
_PARALLEL_MIN = 20_000  # below, the thread pool's wake-up costs more than the loop


def merge_particles(position: np.ndarray, velocity: np.ndarray, video_grid: BinnedPoints,
                    video_velocity: np.ndarray, *, match_dist: float, drop_dist: float,
                    acceleration: np.ndarray | None = None,
                    video_acceleration: np.ndarray | None = None,
                    sph_protected: np.ndarray | None = None,
                    splash_allowed: np.ndarray | None = None,
                    video_protected: np.ndarray | None = None,
                    position_rule: str = "video",
                    video_position: np.ndarray | None = None,
                    transform: tuple[np.ndarray, np.ndarray] | None = None) -> MergeResult:
    """Merge the SPH fluid with one video frame's particles (see the module docstring).

    Parameters
    ----------
    position, velocity : (N, 3) array
        SPH fluid particles, world m and m/s.
    video_grid : BinnedPoints
        The video particles binned by :meth:`~vidfluid_cli.grid.BinnedPoints.build`, in the
        frame the pairing is done in (world m; with ``transform``, the video moved by its inverse).
    video_velocity : (M, 3) array
        Video particle velocities, m/s.
    match_dist : float
        Pairing radius, m (config ``match_radius`` x particle radius).
    drop_dist : float
        Unmatched SPH particles nearer than this to a video particle are dropped, m
        (``drop_radius`` x particle radius); must be >= ``match_dist``.
    acceleration : (N, 3) array, optional
        SPH accelerations, m/s^2; when given the result carries merged accelerations too
        (averaged with ``video_acceleration`` where that is given, else the SPH value for merged
        particles and zero for added ones).
    video_acceleration : (M, 3) array, optional
    splash_allowed : (N,) bool, optional
        Unmatched SPH particles farther than ``drop_dist`` from the video data are kept as
        splash only where this is true (near a solid, or already splash last frame), and
        dropped elsewhere; default: all kept (the paper's rule).
    sph_protected : (N,) bool, optional
        SPH particles near a solid: kept as they are.
    video_protected : (M,) bool, optional
        Video particles near a solid: never added or merged.
    position_rule : {"video", "average"}
        Position of a merged pair.
    video_position : (M, 3) array, optional
        The video positions written to the output (default: the grid's points).
    transform : (R (3, 3), t (3,)), optional
        Rigid map of the SPH particles onto the video (ICP). Pairing SPH particles against the
        video moved by the inverse map is the same as moving the SPH particles (distances are
        invariant), but only the merged ones are then actually moved (their velocities and
        accelerations rotated): kept splash and protected particles stay where they are.

    Returns
    -------
    MergeResult
    """
    pos = np.ascontiguousarray(position, dtype=np.float64).reshape(-1, 3)
    vel = np.ascontiguousarray(velocity, dtype=np.float64).reshape(-1, 3)
    vpos = (video_grid.points if video_position is None
            else np.ascontiguousarray(video_position, dtype=np.float64).reshape(-1, 3))
    vvel = np.ascontiguousarray(video_velocity, dtype=np.float64).reshape(-1, 3)
    n, m = pos.shape[0], vpos.shape[0]
    if drop_dist < match_dist:
        raise ValueError(f"drop_dist {drop_dist} must be >= match_dist {match_dist}")
    if position_rule not in ("video", "average"):
        raise ValueError(f"position_rule must be 'video' or 'average', got {position_rule!r}")
    sph_prot = np.zeros(n, bool) if sph_protected is None else np.asarray(sph_protected, bool)
    vid_prot = np.zeros(m, bool) if video_protected is None else np.asarray(video_protected, bool)

    nn_j, nn_d = nearest(video_grid, pos, drop_dist)
    # an SPH particle whose nearest video particle lies in a solid's protection zone belongs to
    # that zone too: otherwise it would be dropped and nothing would be added in its place
    near = nn_j >= 0
    sph_prot = sph_prot.copy()
    sph_prot[near] |= vid_prot[nn_j[near]]
    owner, shadow = _resolve_pairs(nn_j, nn_d, float(match_dist), sph_prot, vid_prot, m)

    pair_video = np.flatnonzero(owner >= 0)
    pair_sph = owner[pair_video]
    matched_sph = np.zeros(n, bool)
    matched_sph[pair_sph] = True
    far = ~near if splash_allowed is None else ~near & np.asarray(splash_allowed, bool)
    keep = ~matched_sph & (sph_prot | far)
    dropped_far = int(np.count_nonzero(~near & ~keep))
    keep_idx = np.flatnonzero(keep)
    dropped = n - keep_idx.size - pair_sph.size
    add_video = np.flatnonzero((owner < 0) & ~vid_prot & ~shadow)

    rot, trans = (np.eye(3), np.zeros(3)) if transform is None else (
        np.ascontiguousarray(transform[0], np.float64), np.asarray(transform[1], np.float64))
    n_out = keep_idx.size + pair_sph.size + add_video.size
    empty = np.zeros((0, 3))
    acc = empty if acceleration is None else np.ascontiguousarray(
        acceleration, np.float64).reshape(-1, 3)
    vacc = empty if video_acceleration is None or acceleration is None else np.ascontiguousarray(
        video_acceleration, np.float64).reshape(-1, 3)
    out_pos = np.empty((n_out, 3))
    out_vel = np.empty((n_out, 3))
    out_acc = np.empty((n_out if acceleration is not None else 0, 3))
    kernel = _assemble if n_out >= _PARALLEL_MIN else _assemble_serial
    kernel(pos, vel, acc, vpos, vvel, vacc, keep_idx, pair_sph, pair_video, add_video, rot,
              trans, position_rule == "average", out_pos, out_vel, out_acc)
    origin = np.empty(n_out, np.uint8)
    origin[:keep_idx.size] = ORIGIN_SPLASH
    origin[keep_idx.size:keep_idx.size + pair_sph.size] = ORIGIN_SIMULATED
    origin[keep_idx.size + pair_sph.size:] = ORIGIN_VIDEO
    return MergeResult(out_pos, out_vel, out_acc if acceleration is not None else None, origin,
                       matched=int(pair_sph.size), dropped=int(dropped),
                       dropped_far=dropped_far,
                       added=int(add_video.size), splash=int(keep_idx.size),
                       protected=int(np.count_nonzero(sph_prot & ~matched_sph)),
                       eligible_video=int(np.count_nonzero(~vid_prot)))
