"""Registries of the vision methods: one line per method (style.md, point 3).

:data:`SFS_METHODS` (``reconstruct.method``): a factory takes the frame shape, the light gradient (ps, qs) and the ``reconstruct`` config
section (and, as keywords, ``wave_speed``, the shallow-water wave speed in px per frame, and
``water``, the (H, W) bool water pixels or None, which a method may leave out of its data) and
returns a callable ``E (H, W) -> Z (H, W)`` (height in px, any offset) that is reused for every
frame of a clip (so per-clip set-up, e.g. a Fourier filter, is paid once), or, for the methods of
:data:`SPACE_TIME_METHODS`, an object whose ``stream(iterable of E) -> iterator of Z`` solves over
a window of frames.
:data:`VELOCITY_METHODS` (``velocity.method``): the velocity estimators of
``vision/velocity_*.py``, called alike by the velocity stage.
"""
from __future__ import annotations

import os
from typing import Any, Callable

import numpy as np

from .sfs_fourier import FourierSFS, SpaceTimeSFS
from .sfs_tsai_shah import tsai_shah
from .velocity_continuity import continuity_velocity
from .velocity_momentum import momentum_velocity

SfsSolver = Callable[[np.ndarray], np.ndarray]


def _fourier(shape: tuple[int, int], ps: float, qs: float, cfg: Any, **_: Any) -> SfsSolver:
    return FourierSFS(shape, ps, qs, lam=cfg.fourier_lambda, pad=cfg.fourier_pad,
                      refine=cfg.fourier_refine, stencil=cfg.smooth_stencil)


def _fourier_st(shape: tuple[int, int], ps: float, qs: float, cfg: Any, *,
                wave_speed: float = 0.0, water: np.ndarray | None = None,
                **_: Any) -> SpaceTimeSFS:
    # the window is solved on one thread of the stage: its batched FFTs use the stage's workers
    return SpaceTimeSFS(shape, ps, qs, wave_speed=wave_speed, window=cfg.st_window,
                        lam=cfg.st_lambda, mu=cfg.st_mu, pad=cfg.st_pad,
                        iterations=cfg.st_iterations, stencil=cfg.smooth_stencil,
                        workers=cfg.workers or os.cpu_count() or 1,
                        water=water)


def _tsai_shah(shape: tuple[int, int], ps: float, qs: float, cfg: Any, **_: Any) -> SfsSolver:
    return lambda E: tsai_shah(E, ps, qs, iterations=cfg.iterations, wn=cfg.wn)


#: method name (``reconstruct.method``) -> solver factory
SFS_METHODS: dict[str, Callable[..., Any]] = {
    "fourier": _fourier,
    "fourier-st": _fourier_st,
    "tsai-shah": _tsai_shah,
}

#: the methods that solve over a window of frames (they need the wave speed, hence the depth)
SPACE_TIME_METHODS = ("fourier-st",)

#: method name (``velocity.method``) -> estimator
VELOCITY_METHODS: dict[str, Callable[..., Any]] = {
    "momentum": momentum_velocity,
    "continuity": continuity_velocity,
}
