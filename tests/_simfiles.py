"""Hand-made stage files for the stage tests: SIM.h5 (and upstream RECON/VOLUME) per the
contract, and a check that two SIM.h5 files hold the same fluid."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from vidfluid_cli.store import StageWriter, describe_inputs


#: SIM.h5's per-frame fluid datasets (docs/contract.md)
FLUID_DATASETS = ("frame_offsets", "position", "velocity", "origin", "time")


def assert_same_fluid(a, b) -> None:
    """Every per-frame fluid dataset of two open SIM.h5 files (h5py.File) equal to the bit."""
    for name in FLUID_DATASETS:
        np.testing.assert_array_equal(a[name][()], b[name][()], err_msg=name)


def lattice(lo, hi, spacing):
    """Points of a regular lattice from ``lo`` to ``hi`` (inclusive, (3,) m) at ``spacing`` m."""
    axes = [np.arange(a, b + 1e-9 * spacing, spacing) for a, b in zip(lo, hi)]
    return np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)


def write_recon(path: Path, *, frames=2, rows=16, cols=20, fps=25.0, s=0.01):
    rng = np.random.default_rng(1)
    with StageWriter(path, "reconstruct", params={}, inputs={}, fps=fps, meters_per_pixel=s,
                     rows=rows, cols=cols) as w:
        shape = (frames, rows, cols)
        w.create_dataset("intensity", shape, "f4")[...] = rng.random(shape, dtype=np.float32)
        w.create_dataset("height_raw", shape, "f4")[...] = 0
        w.create_dataset("outlier_mask", shape, "bool")[...] = False
        w.create_dataset("height", shape, "f4")[...] = 0
        w.create_dataset("remap", shape + (3,), "u1")[...] = 128
        for k, v in dict(method="fourier", light_tilt_deg=30.0, light_slant_deg=45.0,
                         light_estimated=False, albedo=0.7).items():
            w.attrs[k] = v
    return path


def write_volume(path: Path, positions, radius, *, upstream: Path | None = None, fps=25.0,
                 s=0.01, rows=16, cols=20, bed_depth=0.1):
    pos = np.asarray(positions, np.float32)
    inputs = describe_inputs({"velocity": upstream}) if upstream is not None else {}
    with StageWriter(path, "volumize", params={}, inputs=inputs, fps=fps, meters_per_pixel=s,
                     rows=rows, cols=cols) as w:
        w.create_dataset("frame_offsets", (2,), "i8")[...] = [0, len(pos)]
        w.create_dataset("position", pos.shape, "f4")[...] = pos
        w.create_dataset("velocity", pos.shape, "f4")[...] = 0
        w.create_dataset("surface", (len(pos),), "bool")[...] = False
        w.create_dataset("normal", pos.shape, "f4")[...] = 0
        w.attrs["particle_radius"] = float(radius)
        w.attrs["domain_min"] = pos.min(axis=0).astype(float)
        w.attrs["domain_max"] = pos.max(axis=0).astype(float) + radius
        w.attrs["bed_depth_m"] = float(bed_depth)
    return path


def write_sim(path: Path, frames, *, radius: float | None = None, solids=None,
              upstream: Path | None = None, fps=25.0, s=0.01, rows=16, cols=20):
    """SIM.h5 with one particle set per frame and solids ``{name: dict(position=(F,3),
    orientation=(F,4), body_particles=(M,3), attrs={...})}``."""
    frames = [np.asarray(f, np.float32).reshape(-1, 3) for f in frames]
    off = np.concatenate([[0], np.cumsum([len(f) for f in frames])]).astype(np.int64)
    pos = np.concatenate(frames) if frames else np.zeros((0, 3), np.float32)
    inputs = describe_inputs({"volume": upstream}) if upstream is not None else {}
    with StageWriter(path, "simulate", params={}, inputs=inputs, fps=fps, meters_per_pixel=s,
                     rows=rows, cols=cols) as w:
        w.create_dataset("frame_offsets", off.shape, "i8")[...] = off
        w.create_dataset("position", pos.shape, "f4")[...] = pos
        w.create_dataset("velocity", pos.shape, "f4")[...] = 0
        w.create_dataset("origin", (len(pos),), "u1")[...] = 0
        w.create_dataset("time", (len(frames),), "f8")[...] = np.arange(len(frames)) / fps
        for k, v in dict(frames_done=len(frames) - 1, substeps=0, dt_min=1e-3,
                         dt_max=1e-3).items():
            w.attrs[k] = v
        if radius is not None:
            w.attrs["particle_radius"] = float(radius)
        for name, sd in (solids or {}).items():
            g = w.require_group(f"solids/{name}")
            for ds in ("position", "orientation"):
                a = np.asarray(sd[ds], np.float64)
                g.create_dataset(ds, data=a)
            n = len(sd["position"])
            g.create_dataset("velocity", data=np.zeros((n, 3)))
            g.create_dataset("angular_velocity", data=np.zeros((n, 3)))
            if "body_particles" in sd:
                g.create_dataset("body_particles", data=np.asarray(sd["body_particles"],
                                                                   np.float32))
            for k, v in dict(mass=1.0, density=500.0, **sd.get("attrs", {})).items():
                g.attrs[k] = v
    return path
