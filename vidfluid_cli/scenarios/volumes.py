"""Hand-written VOLUME.h5 scenes for validation: a dam-break column and a hydrostatic tank.

They are exactly what a user writes by hand (contract.md, volumize → VOLUME.h5: one frame with
``frame_offsets``, ``position``, ``velocity``, ``particle_radius``, ``domain_min``, ``domain_max``
and the root attributes), so the simulate stage treats them like any other volume file.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from ..store import StageWriter


def lattice_block(lo, hi, spacing: float) -> np.ndarray:
    """Particles (N, 3) m on a cubic lattice of ``spacing`` filling the box [lo, hi]
    (nodes half a spacing inside its faces)."""
    lo = np.asarray(lo, dtype=np.float64)
    hi = np.asarray(hi, dtype=np.float64)
    counts = np.maximum(np.round((hi - lo) / spacing).astype(int), 1)
    axes = [lo[d] + (np.arange(counts[d]) + 0.5) * spacing for d in range(3)]
    g = np.meshgrid(*axes, indexing="ij")
    return np.stack([a.ravel() for a in g], axis=1)


def write_volume(path: str | Path, position: np.ndarray, velocity: np.ndarray, *,
                 particle_radius: float, domain_min, domain_max, fps: float,
                 bed_depth_m: float | None = None, params: dict | None = None) -> Path:
    """Write a one-frame VOLUME.h5 (contract: volumize) from particle arrays in world metres."""
    position = np.asarray(position, dtype=np.float32)
    return write_volume_frames(path, [dict(position=position, velocity=velocity)],
                               particle_radius=particle_radius, domain_min=domain_min,
                               domain_max=domain_max, fps=fps, bed_depth_m=bed_depth_m,
                               params=params)


def write_volume_frames(path: str | Path, frames: list[dict], *, particle_radius: float,
                        domain_min, domain_max, fps: float, bed_depth_m: float | None = None,
                        params: dict | None = None) -> Path:
    """Write a VOLUME.h5 of several frames (contract: volumize), e.g. hand-made video frames.

    Parameters
    ----------
    frames : list of dict
        Per frame ``position`` (N_k, 3) m and ``velocity`` (N_k, 3) m/s, optionally ``surface``
        (N_k,) bool and ``normal`` (N_k, 3) unit vectors (default: no surface layer).
    particle_radius : float
        R, m.
    domain_min, domain_max : (3,) array
        The box, m.
    fps : float
        Frame rate, 1/s.
    bed_depth_m : float, optional
        Default: the highest particle of frame 0 above ``domain_min[2]``.
    """
    path = Path(path)
    pos = [np.asarray(f["position"], dtype=np.float32).reshape(-1, 3) for f in frames]
    vel = [np.asarray(f["velocity"], dtype=np.float32).reshape(-1, 3) for f in frames]
    surf = [np.asarray(f.get("surface", np.zeros(len(p), bool)), bool) for f, p in zip(frames, pos)]
    nrm = [np.asarray(f.get("normal", np.zeros((len(p), 3))), np.float32).reshape(-1, 3)
           for f, p in zip(frames, pos)]
    offsets = np.cumsum([0] + [len(p) for p in pos]).astype(np.int64)
    n = int(offsets[-1])
    spacing = 2.0 * particle_radius
    lo, hi = np.asarray(domain_min, float), np.asarray(domain_max, float)
    rows = max(int(round((hi[1] - lo[1]) / spacing)), 1)
    cols = max(int(round((hi[0] - lo[0]) / spacing)), 1)
    with StageWriter(path, "volumize", params=params or {"scene": "hand-written"}, inputs={},
                     fps=fps, meters_per_pixel=spacing, rows=rows, cols=cols) as w:
        w.create_dataset("frame_offsets", (len(offsets),), "i8")[:] = offsets
        w.create_dataset("position", (n, 3), "f4")[:] = np.concatenate(pos)
        w.create_dataset("velocity", (n, 3), "f4")[:] = np.concatenate(vel)
        w.create_dataset("surface", (n,), "bool")[:] = np.concatenate(surf)
        w.create_dataset("normal", (n, 3), "f4")[:] = np.concatenate(nrm)
        w.attrs["particle_radius"] = float(particle_radius)
        w.attrs["domain_min"] = lo
        w.attrs["domain_max"] = hi
        w.attrs["bed_depth_m"] = float(bed_depth_m if bed_depth_m is not None
                                       else pos[0][:, 2].max() - lo[2])
    return path


def dam_break(path: str | Path, *, a: float = 0.05715, resolution: int = 20,
              depth_layers: int = 4, tank_length: float = 5.0, tank_height: float = 2.5,
              fps: float = 200.0) -> Path:
    """Martin & Moyce (1952) n^2 = 2 dam break: a column a wide, 2a high, at x in [0, a].

    A slab ``depth_layers`` spacings thick between frictionless walls stands in for the 2D
    experiment (with free-slip walls the flow has no reason to vary across the slab).

    Parameters
    ----------
    a : column width, m (Martin & Moyce: 2.25 in = 0.05715 m).
    resolution : particles across the column width (spacing = a / resolution).
    depth_layers : particle layers across the slab.
    tank_length, tank_height : box size in units of a.
    fps : frame rate of the scene (output frames of simulate).
    """
    dx = a / resolution
    lo = np.zeros(3)
    hi = np.array([tank_length * a, depth_layers * dx, tank_height * a])
    pos = lattice_block([0, 0, 0], [a, depth_layers * dx, 2 * a], dx)
    return write_volume(path, pos, np.zeros_like(pos), particle_radius=dx / 2, domain_min=lo,
                        domain_max=hi, fps=fps, bed_depth_m=2 * a,
                        params={"scene": "dam_break", "a": a, "resolution": resolution,
                                "depth_layers": depth_layers})


def hydrostatic_tank(path: str | Path, *, depth: float = 0.1, width: float = 0.05,
                     spacing: float = 0.005, headroom: float = 0.3, fps: float = 50.0) -> Path:
    """A tank of still water, ``depth`` m deep over a ``width`` x ``width`` m floor."""
    lo = np.zeros(3)
    hi = np.array([width, width, depth * (1 + headroom)])
    pos = lattice_block([0, 0, 0], [width, width, depth], spacing)
    return write_volume(path, pos, np.zeros_like(pos), particle_radius=spacing / 2,
                        domain_min=lo, domain_max=hi, fps=fps, bed_depth_m=depth,
                        params={"scene": "hydrostatic_tank", "depth": depth, "width": width,
                                "spacing": spacing})
