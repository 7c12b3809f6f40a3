"""Correction of the SPH fluid toward the video (method.md §7, the paper's §5.3 and Algorithm 1).

:func:`correct_toward_video` is what the simulate stage calls after each video-frame interval:

1. Protection: fluid and video particles within ``protect_radius`` of a solid particle are taken
   out of the correction (the splash and the wake that the solids made survive).
2. ICP (:mod:`.icp`): point-to-plane, the SPH free surface (highest fluid particle per column of
   width 2R, away from solids) against the video's surface particles and their normals, pairs
   within ``drop_radius``. How the transform is used (``icp_apply``): by default it moves only
   the fluid particles within ``drop_radius`` of the video data and away from solids, the ones
   about to be merged, so that pairing sees the aligned set; the paper moves every fluid
   particle, which would also move the splash that the correction is meant to leave alone.
   A transform that did not converge, or that moves the fluid by more than ``drop_radius``, is
   not applied (the frame's correction is damped to the plain merge) and the reason is reported.
3. The merge (:mod:`.merge`): pairs, averaged velocities/accelerations, drops, splash, adds.
   Far-from-video particles count as splash only within ``splash_radius`` of a solid or when
   they were splash already (``origin``), i.e. only where a solid can have thrown them.
4. A frame where fewer than ``min_matched_fraction`` of the eligible video particles found a
   partner (a frame the SFS got wrong, a cut in the video) is skipped: the fluid is returned
   unchanged and ``stats["skipped"]`` / ``stats["reason"]`` say why.
"""
from __future__ import annotations

import dataclasses
import logging
import time
from dataclasses import dataclass, field

import numpy as np

from ..grid import BinnedPoints, column_tops, count_within, nearest
from .icp import ICPResult, point_to_plane_icp, rigid_apply
from .merge import ORIGIN_SIMULATED, ORIGIN_SPLASH, ORIGIN_VIDEO, MergeResult, merge_particles
from .params import CorrectionParams

log = logging.getLogger(__name__)

__all__ = ["CorrectionParams", "CorrectionResult", "correct_toward_video", "point_to_plane_icp",
           "merge_particles", "ORIGIN_SIMULATED", "ORIGIN_VIDEO", "ORIGIN_SPLASH"]


@dataclass
class CorrectionResult:
    """Corrected fluid of one frame.

    Attributes
    ----------
    position, velocity : (N', 3) float64
        World m, m/s.
    origin : (N',) uint8
        0 simulated/matched, 1 taken from the video, 2 kept splash (or protected near a solid).
    acceleration : (N', 3) float64 or None
        Only when an ``acceleration`` was passed in.
    stats : dict
        ``iterations`` (ICP), ``residual`` (ICP RMS point-to-plane distance, m), ``converged``,
        ``matched``, ``dropped`` (``dropped_far``: of them, far from the video but not allowed
        as splash), ``added``, ``splash``, ``protected``, ``skipped`` (bool),
        ``reason`` ('' when the frame was fully corrected), ``matched_fraction``,
        ``rotation_deg``, ``translation_m`` (the ICP transform), ``transform_applied``,
        ``seconds``.
    """

    position: np.ndarray
    velocity: np.ndarray
    origin: np.ndarray
    acceleration: np.ndarray | None
    stats: dict = field(default_factory=dict)


def _near_solids(points: np.ndarray, solid_grid, dist: float) -> np.ndarray:
    if solid_grid is None or points.shape[0] == 0:
        return np.zeros(points.shape[0], bool)
    j, _ = nearest(solid_grid, points, dist)
    return j >= 0


def _drop_overlaps(merged: MergeResult, *, min_distance: float) -> tuple[MergeResult, int]:
    """Remove particles placed at video positions closer than ``min_distance`` to a kept one.

    Kept particles (splash, and fluid protected near a solid: origin 2) stay where SPH put them,
    while matched and added particles take the video's lattice positions; where the two sets
    meet (the edge of the protected zone) a video position can land a fraction of a radius from
    a kept particle, and such a pair is a density spike of tens of percent that the next SPH
    step turns into a blow-up. The kept particle wins: it carries what the solid did.
    """
    kept = merged.origin == ORIGIN_SPLASH
    if not kept.any() or kept.all():
        return merged, 0
    _, d = nearest(BinnedPoints.build(merged.position[kept], min_distance),
                   merged.position[~kept], min_distance)
    clash = np.zeros(len(merged.origin), bool)
    clash[np.flatnonzero(~kept)[np.isfinite(d)]] = True
    n = int(clash.sum())
    if n == 0:
        return merged, 0
    keep = ~clash
    removed_added = int(np.count_nonzero(clash & (merged.origin == ORIGIN_VIDEO)))
    return dataclasses.replace(
        merged, position=merged.position[keep], velocity=merged.velocity[keep],
        origin=merged.origin[keep],
        acceleration=None if merged.acceleration is None else merged.acceleration[keep],
        added=merged.added - removed_added, matched=merged.matched - (n - removed_added)), n


def _local_count(points: np.ndarray, queries: np.ndarray, radius: float) -> np.ndarray:
    """(Q,) int64: how many of ``points`` lie closer than ``radius`` (m) to each query."""
    if len(points) == 0 or len(queries) == 0:
        return np.zeros(len(queries), np.int64)
    b = BinnedPoints.build(points, radius)
    g = b.grid
    return count_within(b.sorted_points, b.cell_start, g.origin, g.inv_cell, g.dims, radius,
                        np.ascontiguousarray(queries, dtype=np.float64))


def _fill_protected(merged: MergeResult, video_position: np.ndarray, video_velocity: np.ndarray,
                    video_acceleration: np.ndarray | None, candidates: np.ndarray,
                    solid_grid, *, radius: float, clearance: float, spike: float,
                    emptier: float = 0.7) -> tuple[MergeResult, int]:
    """Add the protected video particles that sit where the corrected fluid is emptier.

    Inside a solid's protection zone the fluid is left to the SPH, so the water the body
    displaced or threw out, and the trough it dug, would never come back: a ring-shaped crater
    around every floating body. This refills the zone from the video by volume, not by pairs: a
    protected video particle farther than ``clearance`` from every solid particle is added
    where the fluid holds fewer than ``emptier`` times as many particles within ``radius`` of
    it as the video does (the video's water outside the bodies), and no fluid particle lies
    within ``spike`` of it (a particle added closer would be a density spike). A relaxed fluid
    with the video's volume has the video's count around every point, whatever its particles'
    offsets from the video lattice, so only water that is really missing is replaced; the
    fluid a body lifted above the video level is left alone: it runs out of the zone and the
    merge drops it there, so the level around the body settles to the video's.

    Parameters
    ----------
    merged : MergeResult
        The corrected fluid before the fill.
    video_position, video_velocity : (M, 3) array
        The video frame, m and m/s.
    video_acceleration : (M, 3) array or None
    candidates : (M,) bool
        Video particles inside a protection zone.
    solid_grid : BinnedPoints
        The solid particles.
    radius, clearance, spike : float
        m.
    emptier : float
        Fluid-to-video count ratio below which a place counts as missing water.

    Returns
    -------
    (MergeResult, int)
        The fluid with the filled particles appended (origin video) and their count.
    """
    idx = np.flatnonzero(candidates)
    if idx.size == 0:
        return merged, 0
    idx = idx[~_near_solids(video_position[idx], solid_grid, clearance)]
    if idx.size == 0:
        return merged, 0
    if len(merged.position):
        q = video_position[idx]
        water = video_position[~_near_solids(video_position, solid_grid, clearance)]
        n_video = _local_count(water, q, radius)
        n_fluid = _local_count(merged.position, q, radius)
        _, d = nearest(BinnedPoints.build(merged.position, spike), q, spike)
        idx = idx[(n_fluid < emptier * n_video) & ~(d < spike)]
    if idx.size == 0:
        return merged, 0
    acc = merged.acceleration
    if acc is not None:
        add_acc = (np.zeros((idx.size, 3)) if video_acceleration is None
                   else np.asarray(video_acceleration, np.float64).reshape(-1, 3)[idx])
        acc = np.concatenate([acc, add_acc])
    return dataclasses.replace(
        merged, position=np.concatenate([merged.position, video_position[idx]]),
        velocity=np.concatenate([merged.velocity, video_velocity[idx]]),
        origin=np.concatenate([merged.origin, np.full(idx.size, ORIGIN_VIDEO, np.uint8)]),
        acceleration=acc, added=merged.added + int(idx.size)), int(idx.size)


def correct_toward_video(position, velocity, video_position, video_velocity, video_normal,
                         video_surface, *, particle_radius: float, params: CorrectionParams,
                         solid_positions: np.ndarray | None = None,
                         acceleration: np.ndarray | None = None,
                         video_acceleration: np.ndarray | None = None,
                         origin: np.ndarray | None = None) -> CorrectionResult:
    """Correct the SPH fluid toward one video frame (see the module docstring).

    Parameters
    ----------
    position, velocity : (N, 3) array
        SPH fluid particles, world m and m/s.
    video_position, video_velocity, video_normal : (M, 3) array
        VOLUME.h5 frame k+1: positions m, velocities m/s, unit normals (zero inside).
    video_surface : (M,) bool
        Surface layer flags of the video particles.
    particle_radius : float
        R, m; every threshold in ``params`` is in units of R.
    params : CorrectionParams
        Thresholds and switches (the stage builds them from ``simulate.correct``).
    solid_positions : (K, 3) array, optional
        All solid (rigid-body) particles, m. They are never corrected; fluid near them is protected.
    acceleration, video_acceleration : (N, 3), (M, 3) array, optional
        Averaged for merged pairs (see :func:`.merge.merge_particles`).
    origin : (N,) uint8, optional
        The fluid's ``origin`` flags from the last correction: particles already splash (2)
        stay splash while they are far from the video data, wherever they have flown. A
        skipped frame keeps the splash flags and sets the others to 0 (simulated).

    Returns
    -------
    CorrectionResult
    """
    t0 = time.perf_counter()
    r = float(particle_radius)
    pos = np.ascontiguousarray(position, dtype=np.float64).reshape(-1, 3)
    vel = np.ascontiguousarray(velocity, dtype=np.float64).reshape(-1, 3)
    vpos = np.ascontiguousarray(video_position, dtype=np.float64).reshape(-1, 3)
    vvel = np.ascontiguousarray(video_velocity, dtype=np.float64).reshape(-1, 3)
    vnrm = np.ascontiguousarray(video_normal, dtype=np.float64).reshape(-1, 3)
    vsurf = np.asarray(video_surface, bool).reshape(-1)
    acc = None if acceleration is None else np.asarray(acceleration, np.float64).reshape(-1, 3)
    match_dist, drop_dist = params.match_radius * r, params.drop_radius * r
    stats = dict(iterations=0, residual=float("nan"), converged=False, matched=0, dropped=0,
                 dropped_far=0,
                 added=0, splash=0, protected=0, skipped=False, reason="",
                 matched_fraction=0.0, rotation_deg=0.0, translation_m=0.0,
                 transform_applied=False, seconds=0.0)

    pos0, vel0, acc0 = pos, vel, acc
    # a skipped frame merged and added nothing, so everything is simulated (0) except the
    # splash in flight, which stays splash (2) through a bad video frame
    origin0 = np.zeros(pos.shape[0], np.uint8)
    if origin is not None:
        origin0[np.asarray(origin).reshape(-1) == ORIGIN_SPLASH] = ORIGIN_SPLASH

    def unchanged(reason: str) -> CorrectionResult:
        log.warning("correction skipped: %s", reason)
        stats.update(skipped=True, reason=reason, seconds=time.perf_counter() - t0)
        return CorrectionResult(pos0.copy(), vel0.copy(), origin0.copy(),
                                None if acc0 is None else acc0.copy(), stats)

    if vpos.shape[0] == 0:
        return unchanged("empty video frame")
    if pos.shape[0] == 0:
        # nothing simulated (yet): the video frame is the fluid
        stats.update(added=vpos.shape[0], seconds=time.perf_counter() - t0)
        return CorrectionResult(vpos.copy(), vvel.copy(), np.full(vpos.shape[0], ORIGIN_VIDEO,
                                                                  np.uint8),
                                None if acc is None else (
                                    np.zeros_like(vpos) if video_acceleration is None
                                    else np.asarray(video_acceleration, np.float64).copy()),
                                stats)

    solid_grid = None
    if solid_positions is not None and len(solid_positions):
        solid_grid = BinnedPoints.build(np.asarray(solid_positions, np.float64).reshape(-1, 3),
                                        max(params.protect_radius, 2.0) * r)
    protect_dist = params.protect_radius * r
    sph_prot = _near_solids(pos, solid_grid, protect_dist)
    vid_prot = _near_solids(vpos, solid_grid, protect_dist)
    splash_allowed = (_near_solids(pos, solid_grid, params.splash_radius * r)
                      if solid_grid is not None else np.zeros(pos.shape[0], bool))
    if origin is not None:
        splash_allowed |= np.asarray(origin).reshape(-1) == ORIGIN_SPLASH

    # --- ICP: SPH free surface against the video's surface particles
    target_mask = vsurf & ~vid_prot & (np.einsum("ij,ij->i", vnrm, vnrm) > 0.25)
    icp: ICPResult | None = None
    if np.count_nonzero(target_mask) >= 6:
        source = pos[column_tops(pos, 2.0 * r, ~sph_prot)]
        icp = point_to_plane_icp(source, vpos[target_mask], vnrm[target_mask],
                                 max_distance=drop_dist, max_iterations=params.icp_max_iterations,
                                 tolerance=params.icp_tolerance, length_scale=r, cell=2.0 * r)
        stats.update(iterations=icp.iterations, residual=icp.residual, converged=icp.converged,
                     rotation_deg=icp.angle_deg,
                     translation_m=float(np.linalg.norm(icp.translation)))
    reasons = []
    pair_video = vpos  # the video positions the pairing is done against
    transform = None
    if icp is None:
        reasons.append("too few video surface particles for ICP")
    elif not icp.converged:
        reasons.append(f"ICP did not converge in {icp.iterations} iterations "
                       f"(residual {icp.residual:.3g} m); transform not applied")
    elif params.icp_apply != "none":
        # the largest displacement of the transform over the fluid's extent
        lo, hi = pos.min(axis=0), pos.max(axis=0)
        corners = np.array(np.meshgrid(*zip(lo, hi))).T.reshape(-1, 3)
        shift = np.linalg.norm(icp.apply(corners) - corners, axis=1).max()
        if shift > drop_dist:
            reasons.append(f"ICP transform moves the fluid by {shift:.3g} m > drop radius; "
                           f"not applied")
        elif params.icp_apply == "all":
            # the paper: every fluid particle moves, splash and protected fluid included
            pos = icp.apply(pos)
            vel = rigid_apply(vel, icp.rotation)
            if acc is not None:
                acc = rigid_apply(acc, icp.rotation)
            sph_prot = _near_solids(pos, solid_grid, protect_dist)
            stats["transform_applied"] = True
        else:
            # 'near': pair against the video moved by the inverse transform, which equals
            # moving the fluid (distances are invariant), and move only the merged particles
            pair_video = rigid_apply(vpos, *icp.inverse())
            transform = (icp.rotation, icp.translation)
            stats["transform_applied"] = True

    # cells of one lattice spacing 2R: the nearest video particle is almost always within the
    # 27 cells around a query
    def merge(pair_video, transform) -> MergeResult:
        return merge_particles(
            pos, vel, BinnedPoints.build(pair_video, 2.0 * r), vvel, match_dist=match_dist,
            drop_dist=drop_dist, acceleration=acc, video_acceleration=video_acceleration,
            sph_protected=sph_prot, video_protected=vid_prot, position_rule=params.merge_position,
            video_position=vpos, transform=transform, splash_allowed=splash_allowed)

    merged = merge(pair_video, transform)
    if transform is not None and merged.matched_fraction < params.min_matched_fraction:
        # The surfaces align under the transform but the volumes' lattices do not: a shift of
        # about one radius (a lagging wave crest) puts every interior pair more than
        # match_radius apart. Pair the untransformed sets instead, if that pairs more.
        plain = merge(vpos, None)
        if plain.matched_fraction > merged.matched_fraction:
            reasons.append(f"ICP transform pairs only {merged.matched_fraction:.1%} of the "
                           f"video particles; not applied")
            stats["transform_applied"] = False
            merged = plain
    stats["matched_fraction"] = merged.matched_fraction
    if merged.matched_fraction < params.min_matched_fraction:
        reasons.append(f"only {merged.matched_fraction:.1%} of the video particles matched "
                       f"(< {params.min_matched_fraction:.0%}); frame skipped")
        return unchanged("; ".join(reasons))
    if reasons:
        log.debug("correction damped: %s", "; ".join(reasons))
    merged, overlaps = _drop_overlaps(merged, min_distance=match_dist)
    filled = 0
    if params.fill_protected and solid_grid is not None:
        merged, filled = _fill_protected(merged, vpos, vvel, video_acceleration, vid_prot,
                                         solid_grid, radius=3.0 * r, clearance=2.0 * r,
                                         spike=1.5 * r)
    stats.update(matched=merged.matched, dropped=merged.dropped, dropped_far=merged.dropped_far,
                 added=merged.added, overlaps_removed=overlaps, filled=filled,
                 splash=merged.splash, protected=merged.protected, reason="; ".join(reasons),
                 seconds=time.perf_counter() - t0)
    return CorrectionResult(merged.position, merged.velocity, merged.origin, merged.acceleration,
                            stats)
