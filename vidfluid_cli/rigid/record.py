"""SIM.h5 ``solids/<name>/…`` (docs/contract.md), written from :meth:`RigidHook.state` snapshots.

For the simulate stage: ``create_solids(file, hook.state(), n_frames)`` once, then
``write_solids_frame(file, hook.state(), k)`` after every output frame k (so that a run that
appends frame by frame, or resumes, writes each frame once); ``read_solids_frame`` returns the
state ``RigidHook.restore`` takes for ``--resume``.
"""
from __future__ import annotations

import h5py
import numpy as np

#: per-frame (F, n) float64 datasets of a solid
FRAME_FIELDS = {"position": 3, "orientation": 4, "velocity": 3, "angular_velocity": 3,
                "angular_momentum": 3, "force": 3, "torque": 3}
#: group attributes (those a solid has)
ATTR_FIELDS = ("mass", "density", "shape", "volume", "size", "radius", "file", "scale",
               "mesh_center_of_mass", "fixed", "scripted")


def create_solids(f: h5py.File | h5py.Group, state: dict, n_frames: int) -> None:
    """Create ``solids/<name>`` with (F, ·) datasets, ``body_particles`` and the attributes."""
    for name, s in state.get("solids", {}).items():
        g = f.require_group(f"solids/{name}")
        for key, width in FRAME_FIELDS.items():
            if key not in g:
                g.create_dataset(key, (n_frames, width), dtype="f8", fillvalue=np.nan)
        if "body_particles" not in g:
            g.create_dataset("body_particles", data=np.asarray(s["body_particles"], "f4"),
                             compression="gzip")
        for key in ATTR_FIELDS:
            if key in s:
                g.attrs[key] = s[key]


def write_solids_frame(f: h5py.File | h5py.Group, state: dict, k: int) -> None:
    """Write output frame ``k`` of every solid from a :meth:`RigidHook.state` snapshot."""
    for name, s in state.get("solids", {}).items():
        g = f[f"solids/{name}"]
        for key in FRAME_FIELDS:
            if key in s:
                g[key][k] = np.asarray(s[key], dtype=np.float64)


def read_solids_frame(f: h5py.File | h5py.Group, k: int) -> dict:
    """The state of every solid at output frame ``k`` (for ``RigidHook.restore``)."""
    out = {}
    if "solids" not in f:
        return {"solids": out}
    for name, g in f["solids"].items():
        out[name] = {key: np.asarray(g[key][k]) for key in FRAME_FIELDS if key in g}
    return {"solids": out}
