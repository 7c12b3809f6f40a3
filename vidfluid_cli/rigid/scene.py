"""The scene YAML (docs/contract.md "Scene"): parse and validate the solids of a simulation.

A scene is a mapping with one key, ``solids``, a list of solids::

    solids:
      - name: crate              # used in SIM.h5 and file names
        shape: box               # box | sphere | mesh
        size: [0.3, 0.3, 0.2]    # box: full extents, m
        center: [1.7, 1.4, 0.8]  # m, world frame (the centre of mass)
        density: 500             # kg/m^3
        velocity: [0, 0, 0]      # m/s, optional
        angular_velocity: [0, 0, 0]   # rad/s, world frame, optional (an addition)
        orientation: [1, 0, 0, 0]     # unit quaternion (w, x, y, z), optional (an addition)
        fixed: false             # true: a static obstacle (pier, rock, weir), never moves
        motion:                  # scripted: keyframes the solid follows exactly (a paddle)
          - {time: 0.0, position: [1.7, 1.4, 0.8], orientation: [1, 0, 0, 0]}
          - {time: 1.0, position: [1.9, 1.4, 0.8]}

A fixed or scripted solid is kinematic: the fluid and other solids do not move it (infinite mass
in contacts), its boundary particles carry its prescribed velocity. ``density`` is optional for
them (default 1000 kg/m^3; only the recorded mass uses it). A scripted solid's ``center`` is
optional (default the first keyframe's position); ``orientation`` on a keyframe is optional but
then required on every keyframe (without any the solid keeps ``orientation``).

Spheres take ``radius`` (m); meshes take ``file`` (any format trimesh reads, relative to the scene
file's folder) and ``scale`` (default 1; the file's units times scale are metres). Every error is a
:class:`~vidfluid_cli.errors.ConfigError` naming the source, the solid and the field.
"""
from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import numpy as np
import yaml

from ..errors import ConfigError

SHAPES = ("box", "sphere", "mesh")
_COMMON = {"name", "shape", "center", "density", "velocity", "angular_velocity", "orientation",
           "fixed", "motion"}
_PER_SHAPE = {"box": {"size"}, "sphere": {"radius"}, "mesh": {"file", "scale"}}
_NAME = re.compile(r"^[A-Za-z_][A-Za-z0-9_\-]*$")


@dataclass
class SolidSpec:
    """One validated solid of the scene (SI units, world frame)."""

    name: str
    shape: str
    density: float
    center: np.ndarray                      # (3,) m
    velocity: np.ndarray = field(default_factory=lambda: np.zeros(3))           # (3,) m/s
    angular_velocity: np.ndarray = field(default_factory=lambda: np.zeros(3))   # (3,) rad/s
    orientation: np.ndarray = field(default_factory=lambda: np.array([1.0, 0, 0, 0]))  # (4,)
    size: np.ndarray | None = None          # box full extents (3,) m
    radius: float | None = None             # sphere radius m
    file: Path | None = None                # mesh file (resolved)
    file_text: str | None = None            # mesh file as written in the scene
    scale: float = 1.0                      # mesh scale
    fixed: bool = False                     # a static obstacle (kinematic, zero velocity)
    motion_times: np.ndarray | None = None          # (K,) s, strictly increasing (scripted)
    motion_positions: np.ndarray | None = None      # (K, 3) m, centre of mass at those times
    motion_orientations: np.ndarray | None = None   # (K, 4) unit quaternions (w, x, y, z)

    @property
    def scripted(self) -> bool:
        """The solid follows keyframes (``motion``)."""
        return self.motion_times is not None

    @property
    def kinematic(self) -> bool:
        """Fixed or scripted: nothing the fluid or other solids do moves it."""
        return self.fixed or self.scripted

    def as_params(self) -> dict[str, Any]:
        """Plain data for the stage's ``params`` (so that skip logic sees scene changes)."""
        out: dict[str, Any] = dict(name=self.name, shape=self.shape, density=self.density,
                                   center=self.center.tolist(), velocity=self.velocity.tolist(),
                                   angular_velocity=self.angular_velocity.tolist(),
                                   orientation=self.orientation.tolist())
        if self.shape == "box":
            out["size"] = self.size.tolist()
        elif self.shape == "sphere":
            out["radius"] = self.radius
        else:
            out["file"] = self.file_text
            out["scale"] = self.scale
        if self.fixed:
            out["fixed"] = True
        if self.scripted:
            out["motion_times"] = self.motion_times.tolist()
            out["motion_positions"] = self.motion_positions.tolist()
            if self.motion_orientations is not None:
                out["motion_orientations"] = self.motion_orientations.tolist()
        return out


def _number(value: Any, where: str, *, positive: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ConfigError(f"{where} = {value!r} must be a finite number")
    if positive and value <= 0:
        raise ConfigError(f"{where} = {value!r} must be > 0")
    return float(value)


def _vector(value: Any, where: str, n: int, *, positive: bool = False) -> np.ndarray:
    if not isinstance(value, (list, tuple)) or len(value) != n:
        raise ConfigError(f"{where} = {value!r} must be a list of {n} numbers")
    return np.array([_number(v, where, positive=positive) for v in value], dtype=np.float64)


def _quaternion(value: Any, where: str) -> np.ndarray:
    q = _vector(value, where, 4)
    norm = float(np.linalg.norm(q))
    if norm < 1e-12:
        raise ConfigError(f"{where} = {value!r} must be a non-zero quaternion (w, x, y, z)")
    return q / norm


def _motion(value: Any, where: str) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """Keyframes ``[{time, position, orientation?}, ...]`` -> (times, positions, orientations)."""
    if not isinstance(value, list) or not value:
        raise ConfigError(f"{where} must be a non-empty list of keyframes "
                          f"{{time: s, position: [x, y, z], orientation: [w, x, y, z]}}")
    times, positions, quats = [], [], []
    for k, key in enumerate(value):
        at = f"{where}[{k}]"
        if not isinstance(key, Mapping):
            raise ConfigError(f"{at} must be a mapping with time and position")
        extra = sorted(set(key) - {"time", "position", "orientation"})
        if extra:
            raise ConfigError(f"{at}: unknown key '{extra[0]}' (known: orientation, position, "
                              f"time)")
        for need in ("time", "position"):
            if need not in key:
                raise ConfigError(f"{at}.{need} is required")
        times.append(_number(key["time"], f"{at}.time"))
        positions.append(_vector(key["position"], f"{at}.position", 3))
        if key.get("orientation") is not None:
            quats.append(_quaternion(key["orientation"], f"{at}.orientation"))
    t = np.array(times)
    if np.any(np.diff(t) <= 0):
        k = int(np.flatnonzero(np.diff(t) <= 0)[0]) + 1
        raise ConfigError(f"{where}[{k}].time = {times[k]!r} must be later than the keyframe "
                          f"before it ({times[k - 1]!r}): times strictly increase")
    if quats and len(quats) != len(times):
        raise ConfigError(f"{where}: orientation is given on {len(quats)} of {len(times)} "
                          f"keyframes; give it on every keyframe or on none")
    q = np.array(quats) if quats else None
    if q is not None:
        # slerp takes the short way between neighbours: flip signs so that neighbours agree
        for k in range(1, len(q)):
            if q[k] @ q[k - 1] < 0:
                q[k] = -q[k]
    return t, np.array(positions), q


def parse_scene(data: Any, *, source: str = "scene", base_dir: Path | None = None
                ) -> list[SolidSpec]:
    """Validate a parsed scene mapping and return its solids.

    Parameters
    ----------
    data : mapping or None
        The parsed YAML (``{"solids": [...]}``); None or ``{}`` is a scene without solids.
    source : str
        Name used in error messages (the file, or ``config.yaml: simulate.scene``).
    base_dir : Path, optional
        Folder that relative mesh paths are relative to.

    Returns
    -------
    list of SolidSpec
    """
    if data is None or data == {}:
        return []
    if not isinstance(data, Mapping):
        raise ConfigError(f"{source}: must be a mapping with a 'solids' list")
    unknown = sorted(set(data) - {"solids"})
    if unknown:
        raise ConfigError(f"{source}: unknown key '{unknown[0]}' (known: solids)")
    solids = data.get("solids") or []
    if not isinstance(solids, list):
        raise ConfigError(f"{source}: solids must be a list")
    out: list[SolidSpec] = []
    names: set[str] = set()
    for i, item in enumerate(solids):
        where = f"{source}: solids[{i}]"
        if not isinstance(item, Mapping):
            raise ConfigError(f"{where} must be a mapping")
        name = item.get("name")
        if not isinstance(name, str) or not _NAME.match(name):
            raise ConfigError(f"{where}.name = {name!r} must be a name of letters, digits, "
                              f"'_' or '-' (it names an HDF5 group and files)")
        if name in names:
            raise ConfigError(f"{where}.name = {name!r} is used by two solids")
        names.add(name)
        where = f"{source}: solids[{i}] ({name})"
        shape = item.get("shape")
        if shape not in SHAPES:
            raise ConfigError(f"{where}.shape = {shape!r} must be one of {', '.join(SHAPES)}")
        known = _COMMON | _PER_SHAPE[shape]
        extra = sorted(set(item) - known)
        if extra:
            raise ConfigError(f"{where}: unknown key '{extra[0]}' for a {shape} "
                              f"(known: {', '.join(sorted(known))})")
        fixed = item.get("fixed", False)
        if not isinstance(fixed, bool):
            raise ConfigError(f"{where}.fixed = {fixed!r} must be true or false")
        motion = None
        if item.get("motion") is not None:
            if fixed:
                raise ConfigError(f"{where}: fixed: true and motion exclude each other (a fixed "
                                  f"solid never moves)")
            motion = _motion(item["motion"], f"{where}.motion")
        required = (("density",) if not (fixed or motion) else ()) + (
            ("center",) if motion is None else ())
        for key in required + {"box": ("size",), "sphere": ("radius",),
                               "mesh": ("file",)}[shape]:
            if key not in item:
                raise ConfigError(f"{where}.{key} is required for a {shape}")
        center = (_vector(item["center"], f"{where}.center", 3) if "center" in item
                  else motion[1][0].copy())
        spec = SolidSpec(name=name, shape=shape,
                         density=_number(item.get("density", 1000.0), f"{where}.density",
                                         positive=True),
                         center=center, fixed=fixed)
        if fixed or motion is not None:
            for key in ("velocity", "angular_velocity"):
                if item.get(key) is not None:
                    raise ConfigError(f"{where}.{key}: a {'fixed' if fixed else 'scripted'} "
                                      f"solid's velocity is not free (fixed: zero; scripted: "
                                      f"from its motion keyframes); remove it")
        if motion is not None:
            spec.motion_times, spec.motion_positions, spec.motion_orientations = motion
        if item.get("velocity") is not None:
            spec.velocity = _vector(item["velocity"], f"{where}.velocity", 3)
        if item.get("angular_velocity") is not None:
            spec.angular_velocity = _vector(item["angular_velocity"],
                                            f"{where}.angular_velocity", 3)
        if item.get("orientation") is not None:
            spec.orientation = _quaternion(item["orientation"], f"{where}.orientation")
        if spec.motion_orientations is not None:
            spec.orientation = spec.motion_orientations[0].copy()
        if shape == "box":
            spec.size = _vector(item["size"], f"{where}.size", 3, positive=True)
        elif shape == "sphere":
            spec.radius = _number(item["radius"], f"{where}.radius", positive=True)
        else:
            f = item["file"]
            if not isinstance(f, str) or not f:
                raise ConfigError(f"{where}.file = {f!r} must be a path to a mesh file")
            p = Path(f).expanduser()
            if not p.is_absolute() and base_dir is not None:
                p = Path(base_dir) / p
            if not p.is_file():
                raise ConfigError(f"{where}.file = {f!r}: no such file ({p})")
            spec.file, spec.file_text = p, f
            spec.scale = _number(item.get("scale", 1.0), f"{where}.scale", positive=True)
        out.append(spec)
    return out


def read_scene_file(path: str | Path) -> tuple[Any, Path]:
    """Read a scene YAML file; returns (parsed data, folder for relative mesh paths)."""
    p = Path(path)
    try:
        text = p.read_text()
    except OSError as e:
        raise ConfigError(f"{p}: cannot read the scene file ({e.strerror or e})") from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        at = f" at line {mark.line + 1}" if mark is not None else ""
        raise ConfigError(f"{p}: not valid YAML{at}") from None
    # A scene file may also be a whole CONFIG.yaml: take its simulate.scene section then.
    if isinstance(data, Mapping) and "solids" not in data and isinstance(
            data.get("simulate"), Mapping) and "scene" in data["simulate"]:
        data = data["simulate"]["scene"]
    return data, p.resolve().parent
