"""Footage for the active-region tests: exact linear waves as VOLUME.h5 frames, and measures.

The frames are what volumize writes for a perfect reconstruction (``synthetic.lattice.
wave_lattice``: lattice columns of width 2R from the bed to the exact surface, surface flags and
normals), so the stage's auto region is compared against the truth the correction aims at.
"""
from __future__ import annotations

from pathlib import Path

import h5py
import numpy as np

from vidfluid_cli.scenarios.volumes import write_volume_frames
from vidfluid_cli.synthetic import LinearWaves, Wave
from vidfluid_cli.synthetic.lattice import wave_lattice

S = 0.01          # m per pixel
R_PX = 1.0        # particle radius, px
R = R_PX * S      # m
DEPTH = 0.06      # m
FPS = 25.0


def wave_footage(path: Path, *, cols: int = 40, rows: int = 40, frames: int = 51,
                 amplitude_px: float = 0.6, headroom: float = 1.5) -> Path:
    """VOLUME.h5 of ``frames`` frames of two crossing linear waves (1 cm/px, R = 1 px)."""
    waves = LinearWaves([Wave(amplitude_px, 32.0, 20.0),
                         Wave(0.5 * amplitude_px, 22.0, 115.0, 1.0)],
                        depth_px=DEPTH / S, g_px=9.81 / S)
    out = []
    for k in range(frames):
        fr = wave_lattice(waves, k / FPS, rows=rows, cols=cols, meters_per_pixel=S,
                          bed_depth_m=DEPTH, radius_px=R_PX)
        out.append(dict(position=fr.position, velocity=fr.velocity, surface=fr.surface,
                        normal=fr.normal))
    # wave_lattice puts the columns at x = 0, 2R, ... and y = (rows - 1) s, (rows - 1) s - 2R, ...
    lo = np.array([-R, (rows - 1) * S - 2 * R * (rows // 2) + R, 0.0])
    hi = np.array([(cols - 1) * S + R, (rows - 1) * S + R, DEPTH * (1 + headroom)])
    return write_volume_frames(path, out, particle_radius=R, domain_min=lo, domain_max=hi,
                               fps=FPS, bed_depth_m=DEPTH,
                               params={"scene": "region test waves", "cols": cols,
                                       "rows": rows, "frames": frames})


def frames_of(path: Path, dataset: str = "position") -> list[np.ndarray]:
    """Every frame's rows of ``dataset`` of a VOLUME.h5 or SIM.h5."""
    with h5py.File(path, "r") as f:
        off = f["frame_offsets"][()]
        data = f[dataset][()]
    return [data[off[k]:off[k + 1]] for k in range(len(off) - 1)]


def column_tops(points: np.ndarray, lo: np.ndarray, shape: tuple[int, int],
                spacing: float = 2 * R) -> np.ndarray:
    """(nx, ny) highest z per column of width ``spacing`` (NaN where empty)."""
    ij = np.floor((points[:, :2] - lo[:2]) / spacing).astype(int)
    ij[:, 0] = np.clip(ij[:, 0], 0, shape[0] - 1)
    ij[:, 1] = np.clip(ij[:, 1], 0, shape[1] - 1)
    top = np.full(shape[0] * shape[1], -np.inf)
    np.maximum.at(top, ij[:, 0] * shape[1] + ij[:, 1], points[:, 2].astype(np.float64))
    top[~np.isfinite(top)] = np.nan
    return top.reshape(shape)


def column_counts(points: np.ndarray, lo: np.ndarray, shape: tuple[int, int],
                  spacing: float = 2 * R) -> np.ndarray:
    """(nx, ny) particles per column of width ``spacing``."""
    ij = np.floor((points[:, :2] - lo[:2]) / spacing).astype(int)
    ij[:, 0] = np.clip(ij[:, 0], 0, shape[0] - 1)
    ij[:, 1] = np.clip(ij[:, 1], 0, shape[1] - 1)
    return np.bincount(ij[:, 0] * shape[1] + ij[:, 1],
                       minlength=shape[0] * shape[1]).reshape(shape)
