"""CFL-adaptive time step (method.md §5) and exact sub-stepping of a video-frame interval."""
from __future__ import annotations

import math


def cfl_timestep(*, h: float, sound_speed: float, max_speed: float, max_accel: float,
                 viscosity: float, rho0: float, cfl: float, dt_max: float) -> float:
    """Largest stable step, s.

    dt = min(dt_max, cfl h / (c + |v|max), 0.25 sqrt(h / |a|max), 0.125 h^2 rho0 / mu)
    (acoustic CFL, force and viscous conditions, Monaghan 1992 / Morris 1997), h in m.
    """
    dt = min(dt_max, cfl * h / (sound_speed + max_speed))
    if max_accel > 0.0:
        dt = min(dt, 0.25 * math.sqrt(h / max_accel))
    if viscosity > 0.0:
        dt = min(dt, 0.125 * h * h * rho0 / viscosity)
    return dt


def split_remaining(remaining: float, dt: float) -> float:
    """Step for the rest of an interval: ``remaining / ceil(remaining / dt)`` (s).

    Stepping equal parts of what is left keeps every step <= dt and lands on the frame time
    exactly, without the sliver step that ``min(dt, remaining)`` leaves at the end.
    """
    if dt >= remaining:
        return remaining
    n = math.ceil(remaining / dt * (1.0 - 1e-12))
    return remaining / n
