"""The paper's wall model: a spring-damper push-back at the box faces (paper §5.1).

The OCR'd formula f = k_s n + k_d (v·n) n is read as a penalty acceleration along the inward
wall normal n, active when a particle comes closer than ``margin`` (its radius) to a face:

    a += (k_s d - k_d (v·n)) n,   d = margin - distance to the face (penetration, m)

with k_s = (c / h)^2 (1/s^2) and k_d = 2 c / h (1/s): a spring that balances the fluid's own
stiffness and is critically damped, so a particle neither sinks into nor bounces off the wall.
Unlike boundary particles, it adds nothing to the density, so the fluid near walls is
under-dense (the known weakness of this model; kept as an option for fidelity to the paper).
"""
from __future__ import annotations

from numba import njit, prange


@njit(cache=True, parallel=True)
def penalty_acceleration(pos, vel, acc, lo, hi, margin, ks, kd):
    """Add the spring-damper wall acceleration to ``acc`` (N, 3) m/s^2 in place.

    ``pos`` (N, 3) m, ``vel`` (N, 3) m/s, box ``lo``/``hi`` (3,) m, ``margin`` m, ``ks`` 1/s^2,
    ``kd`` 1/s.
    """
    for i in prange(pos.shape[0]):
        for d in range(3):
            pen = lo[d] + margin - pos[i, d]
            if pen > 0.0:
                acc[i, d] += ks * pen - kd * vel[i, d]
            pen = pos[i, d] - (hi[d] - margin)
            if pen > 0.0:
                acc[i, d] -= ks * pen + kd * vel[i, d]
