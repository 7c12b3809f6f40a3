"""The banks of a masked clip as static walls of the simulation (``simulate``, issue 14).

VOLUME.h5's ``water_mask`` (H, W) bool says which pixels are water; the others are banks, walls
for the SPH (docs/footage.md). This module turns the mask into boundary particles
(:mod:`vidfluid_cli.sph.boundary_banks`) and hands them to the solver once, before the first
step. A volume without the mask, or with an all-true one, gets none: the run is unchanged.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from ..limits import check_allocation
from ..sph.boundary_banks import count_bank_walls, sample_bank_walls
from ..store import read_water_mask

#: Bytes per bank wall particle while it is built and sorted (float64 positions, normals, psi,
#: the concatenation with the box walls and the sort keys), as the box walls' BYTES_PER_SAMPLE.
BYTES_PER_BANK_SAMPLE = 160


def read_volume_mask(vol, path: Path, info: dict) -> tuple[np.ndarray | None, float]:
    """``water_mask`` of an open VOLUME.h5 (None when absent) and the lattice's R in px.

    R is the file's ``particle_radius_px`` (volumize writes it), else particle_radius / s.
    """
    water = (read_water_mask(vol, path, info["rows"], info["cols"])
             if "water_mask" in vol else None)
    a = vol.attrs
    radius_px = (float(a["particle_radius_px"]) if "particle_radius_px" in a
                 else info["particle_radius"] / info["meters_per_pixel"])
    return water, radius_px


def add_bank_walls(solver, info: dict, path: Path) -> int:
    """Give ``solver`` the banks' wall particles; returns how many (0 without banks).

    Parameters
    ----------
    solver : WCSPHSolver or DFSPHSolver
        Built for the final box (after the solids' placement grew it).
    info : dict
        From the stage's volume reader: ``water_mask`` ((H, W) bool or None),
        ``particle_radius_px``, ``particle_radius`` (m), ``meters_per_pixel``, ``domain_min``,
        ``domain_max`` ((3,) m).
    path : Path
        VOLUME.h5, for messages.
    """
    water = info.get("water_mask")
    if water is None or water.all():
        return 0
    kw = dict(radius_px=info["particle_radius_px"], z_bed=float(info["domain_min"][2]),
              z_top=float(info["domain_max"][2]), layers=int(solver.layers))
    n = count_bank_walls(water, radius_m=info["particle_radius"], **kw)
    check_allocation(n, BYTES_PER_BANK_SAMPLE, what=f"the banks' walls ({n} boundary particles)",
                     where=f"{path}: water_mask", fix="use a larger particle_radius")
    pos, nrm = sample_bank_walls(water, meters_per_pixel=info["meters_per_pixel"], **kw)
    # each stands for one lattice cell (2R)^3, as the box walls' particles (sph/solver.py)
    psi = np.full(len(pos), solver.mass / solver.p.rho0)
    solver.add_static_walls(pos, nrm, psi)
    assert len(pos) == n  # the memory check counted what was made
    return len(pos)
