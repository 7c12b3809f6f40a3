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
   frame replaces them); farther ones are splash and kept.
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
from numba import njit

from .grid import UniformGrid, nearest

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
    matched, dropped, added, splash, protected : int
        Pairs merged; SPH particles dropped; video particles added; SPH particles kept (splash
        includes the protected ones); SPH particles protected by a solid.
    eligible_video : int
        Video particles outside the solids' protection (the denominator of the matched fraction).
    """

    position: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray | None
    origin: np.ndarray
    matched: int
    dropped: int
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


def merge_particles(position: np.ndarray, velocity: np.ndarray, video_grid: UniformGrid,
                    video_velocity: np.ndarray, *, match_dist: float, drop_dist: float,
                    acceleration: np.ndarray | None = None,
                    video_acceleration: np.ndarray | None = None,
                    sph_protected: np.ndarray | None = None,
                    video_protected: np.ndarray | None = None,
                    position_rule: str = "video") -> MergeResult:
    """Merge the SPH fluid with one video frame's particles (see the module docstring).

    Parameters
    ----------
    position, velocity : (N, 3) array
        SPH fluid particles, world m and m/s.
    video_grid : UniformGrid
        The video particles (positions in world m) binned by :func:`~.grid.build_grid`.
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
    sph_protected : (N,) bool, optional
        SPH particles near a solid: kept as they are.
    video_protected : (M,) bool, optional
        Video particles near a solid: never added or merged.
    position_rule : {"video", "average"}
        Position of a merged pair.

    Returns
    -------
    MergeResult
    """
    pos = np.ascontiguousarray(position, dtype=np.float64).reshape(-1, 3)
    vel = np.ascontiguousarray(velocity, dtype=np.float64).reshape(-1, 3)
    vpos = video_grid.points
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
    keep = ~matched_sph & (sph_prot | ~near)
    dropped = int(np.count_nonzero(~matched_sph & ~keep))
    add_video = np.flatnonzero((owner < 0) & ~vid_prot & ~shadow)

    if position_rule == "video":
        merged_pos = vpos[pair_video]
    else:
        merged_pos = 0.5 * (vpos[pair_video] + pos[pair_sph])
    merged_vel = 0.5 * (vvel[pair_video] + vel[pair_sph])
    out_pos = np.concatenate([pos[keep], merged_pos, vpos[add_video]])
    out_vel = np.concatenate([vel[keep], merged_vel, vvel[add_video]])
    out_acc = None
    if acceleration is not None:
        acc = np.asarray(acceleration, np.float64).reshape(-1, 3)
        if video_acceleration is not None:
            vacc = np.asarray(video_acceleration, np.float64).reshape(-1, 3)
            merged_acc = 0.5 * (vacc[pair_video] + acc[pair_sph])
            added_acc = vacc[add_video]
        else:
            merged_acc = acc[pair_sph]
            added_acc = np.zeros((add_video.size, 3))
        out_acc = np.concatenate([acc[keep], merged_acc, added_acc])
    n_keep = int(np.count_nonzero(keep))
    origin = np.concatenate([np.full(n_keep, ORIGIN_SPLASH, np.uint8),
                             np.full(pair_video.size, ORIGIN_SIMULATED, np.uint8),
                             np.full(add_video.size, ORIGIN_VIDEO, np.uint8)])
    return MergeResult(out_pos, out_vel, out_acc, origin, matched=int(pair_video.size),
                       dropped=dropped, added=int(add_video.size), splash=n_keep,
                       protected=int(np.count_nonzero(sph_prot & ~matched_sph)),
                       eligible_video=int(np.count_nonzero(~vid_prot)))
