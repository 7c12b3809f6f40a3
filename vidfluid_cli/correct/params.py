"""The correction's own parameters (what :func:`~vidfluid_cli.correct.correct_toward_video` reads).

correct/ takes no config object: the simulate stage builds a :class:`CorrectionParams` from the
``simulate.correct`` section (``stages.simulate.correction_params``), where the user's values
were validated. Lengths are multiples of the particle radius R (the function takes R in m), so the
same numbers hold at every resolution.
"""
from __future__ import annotations

from dataclasses import dataclass

#: values of ``CorrectionParams.icp_apply``: which fluid particles the ICP transform moves
ICP_APPLY = ("near", "all", "none")
#: values of ``CorrectionParams.merge_position``: where a merged pair goes
MERGE_POSITIONS = ("video", "average")


@dataclass(frozen=True)
class CorrectionParams:
    """Thresholds and switches of the correction toward the video (method.md §7).

    Attributes
    ----------
    match_radius : float
        An SPH and a video particle closer than ``match_radius * R`` (m) are paired.
    drop_radius : float
        Unmatched SPH particles within ``drop_radius * R`` (m) of the video data are dropped;
        farther ones may be kept as splash. Also the ICP pairing distance and the largest
        displacement an ICP transform may make.
    protect_radius : float
        Fluid and video particles within ``protect_radius * R`` (m) of a solid particle are not
        corrected; 0 turns protection off.
    splash_radius : float
        Far-from-video particles count as splash only within ``splash_radius * R`` (m) of a
        solid, or when they were splash already.
    icp_max_iterations : int
        ICP iteration cap per frame.
    icp_tolerance : float
        ICP stops when its update is below this (rad for the rotation, R for the translation).
    icp_apply : str
        One of :data:`ICP_APPLY`: move the fluid particles about to be merged (``near``), every
        fluid particle as in the paper (``all``), or none.
    merge_position : str
        One of :data:`MERGE_POSITIONS`: a merged pair takes the video particle's position or the
        midpoint.
    min_matched_fraction : float
        A frame where fewer of the eligible video particles (share in [0, 1]) found a partner
        is skipped.
    fill_protected : bool
        Refill a solid's protection zone from the video where the fluid has a hole of more than
        one lattice spacing 2R (no crater around floating bodies).
    """

    match_radius: float
    drop_radius: float
    protect_radius: float
    splash_radius: float
    icp_max_iterations: int
    icp_tolerance: float
    icp_apply: str
    merge_position: str
    min_matched_fraction: float
    fill_protected: bool
