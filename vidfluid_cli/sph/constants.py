"""Physical constants of vidfluid's world frame (method.md §0), defined once.

``rigid/`` and ``correct/`` import them from here, so the fluid, the solids and the expected-speed
estimate all fall under the same gravity.
"""
from __future__ import annotations

#: standard gravity, m/s^2 (magnitude)
G = 9.81
#: gravity vector (3,) m/s^2 in the world frame (z up)
GRAVITY = (0.0, 0.0, -G)
#: rest density of water, kg/m^3
RHO0 = 1000.0
