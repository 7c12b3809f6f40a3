"""The active region (issue 13, docs/region.md): simulate SPH only where solids make the water
differ from the video, and take the rest from the video.

* :mod:`.columns` -- the region as a mask of water columns of width 2R, grown by a margin
  around every solid and splash particle; the shell band around it;
* :mod:`.shell` -- the shell of video particles that is the region's boundary for the SPH
  (moving Akinci boundary particles along the video's interpolated velocity);
* :mod:`.interval` -- one video-frame interval: region, SPH, correction, and the whole scene's
  fluid of the next frame.

Plain functions on arrays (no files, no config): the simulate stage builds the margin from
``simulate.region_margin`` and calls :func:`advance_interval` once per frame.
"""
from .columns import ColumnGrid, mark, region_mask, shell_band, swept_points
from .interval import RegionStats, advance_interval, label_frame, margin_metres, region_of, seeds
from .shell import ShellHook, VideoShell

#: values of ``simulate.region``
REGION_MODES = ("auto", "full")

__all__ = ["REGION_MODES", "ColumnGrid", "RegionStats", "ShellHook", "VideoShell",
           "advance_interval", "label_frame", "margin_metres", "mark", "region_mask",
           "region_of", "seeds", "shell_band", "swept_points"]
