"""The scene (docs/contract.md "Scene"): validation of the solids a simulation holds.

Config is the only validator of user input: this module turns the parsed scene (the
``simulate.scene`` section of a config, a ``--scene`` file, or a whole CONFIG.yaml given as
``--scene``) into :class:`~vidfluid_cli.rigid.scene.SolidSpec` objects, or raises a one-line
:class:`~vidfluid_cli.errors.ConfigError` (exit 2) naming the file, the solid and the key.
Reading the YAML and the mesh files is :mod:`vidfluid_cli.store.scenefile`'s.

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
          - {time: 1.0, position: [1.9, 1.4, 0.8], orientation: [1, 0, 0, 0]}

A fixed or scripted solid is kinematic (its physics is rigid/'s): ``density`` is optional for
them (default 1000 kg/m^3; only the recorded mass uses it), ``velocity``/``angular_velocity`` are
refused, a scripted solid's ``center`` is optional (default the first keyframe's position), and
``orientation`` on a keyframe is optional but then required on every keyframe (without any the
solid keeps ``orientation``). ``fixed`` and ``motion`` exclude each other.

Spheres take ``radius`` (m); meshes take ``file`` (any format trimesh reads, relative to the scene
file's folder) and ``scale`` (default 1; the file's units times scale are metres).
"""
from __future__ import annotations

import dataclasses
import math
import reprlib
import re
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from .errors import ConfigError
from .rigid.scene import SolidSpec
from .store.scenefile import load_mesh, read_yaml

SHAPES = ("box", "sphere", "mesh")
_COMMON = {"name", "shape", "center", "density", "velocity", "angular_velocity", "orientation",
           "fixed", "motion"}
_PER_SHAPE = {"box": {"size"}, "sphere": {"radius"}, "mesh": {"file", "scale"}}
_KEYFRAME = {"time", "position", "orientation"}
_NAME = re.compile(r"^[A-Za-z_][A-Za-z0-9_\-]*$")

def _show(value: Any) -> str:
    """A value for an error message: its repr, cut short (a hostile value may be huge)."""
    return reprlib.repr(value)


def _number(value: Any, where: str, *, positive: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ConfigError(f"{where} = {_show(value)} must be a finite number")
    if positive and value <= 0:
        raise ConfigError(f"{where} = {_show(value)} must be > 0")
    return float(value)


def _vector(value: Any, where: str, n: int, *, positive: bool = False) -> np.ndarray:
    if not isinstance(value, (list, tuple)) or len(value) != n:
        raise ConfigError(f"{where} = {_show(value)} must be a list of {n} numbers")
    return np.array([_number(v, where, positive=positive) for v in value], dtype=np.float64)


def _quaternion(value: Any, where: str) -> np.ndarray:
    q = _vector(value, where, 4)
    norm = float(np.linalg.norm(q))
    if norm < 1e-12:
        raise ConfigError(f"{where} = {_show(value)} must be a non-zero quaternion (w, x, y, z)")
    return q / norm


def _unknown(item: Mapping, known: set[str], where: str, what: str) -> None:
    extra = sorted(set(item) - known, key=str)
    if extra:
        raise ConfigError(f"{where}: unknown key '{extra[0]}' {what} "
                          f"(known: {', '.join(sorted(known))})")


def _motion(value: Any, where: str) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """Keyframes ``[{time, position[, orientation]}, ...]`` as (K,), (K, 3), (K, 4) or None."""
    if not isinstance(value, list) or not value:
        raise ConfigError(f"{where} must be a non-empty list of keyframes "
                          f"{{time, position, orientation}}")
    times, positions, orientations = [], [], []
    for j, key in enumerate(value):
        at = f"{where}[{j}]"
        if not isinstance(key, Mapping):
            raise ConfigError(f"{at} must be a mapping with time and position")
        _unknown(key, _KEYFRAME, at, "in a keyframe")
        for req in ("time", "position"):
            if req not in key:
                raise ConfigError(f"{at}.{req} is required")
        times.append(_number(key["time"], f"{at}.time"))
        positions.append(_vector(key["position"], f"{at}.position", 3))
        if key.get("orientation") is not None:
            orientations.append(_quaternion(key["orientation"], f"{at}.orientation"))
    t = np.array(times)
    if np.any(np.diff(t) <= 0):
        k = int(np.flatnonzero(np.diff(t) <= 0)[0]) + 1
        raise ConfigError(f"{where}[{k}].time = {times[k]!r} must be later than the keyframe "
                          f"before it ({times[k - 1]!r}): times strictly increase")
    if orientations and len(orientations) != len(value):
        raise ConfigError(f"{where}: orientation is given on {len(orientations)} of "
                          f"{len(value)} keyframes; give it on every keyframe or on none")
    q = np.array(orientations) if orientations else None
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
        Where it came from, for error messages (the file, or ``CONFIG.yaml: simulate.scene``).
    base_dir : Path, optional
        Folder that relative mesh paths are relative to.

    Returns
    -------
    list of SolidSpec
        Mesh solids carry their loaded ``mesh_vertices``/``mesh_faces`` (scaled, m).

    Raises
    ------
    ConfigError
        Unknown or misspelt keys anywhere, missing keys, wrong types, values out of range, a
        mesh file that is missing, unreadable or not watertight.
    """
    if data is None or data == {}:
        return []
    if not isinstance(data, Mapping):
        raise ConfigError(f"{source}: must be a mapping with a 'solids' list")
    _unknown(data, {"solids"}, source, "in a scene")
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
            raise ConfigError(f"{where}.name = {_show(name)} must be a name of letters, digits, "
                              f"'_' or '-' (it names an HDF5 group and files)")
        if name in names:
            raise ConfigError(f"{where}.name = {_show(name)} is used by two solids")
        names.add(name)
        where = f"{source}: solids[{i}] ({name})"
        shape = item.get("shape")
        if shape not in SHAPES:
            raise ConfigError(f"{where}.shape = {_show(shape)} must be one of {', '.join(SHAPES)}")
        _unknown(item, _COMMON | _PER_SHAPE[shape], where, f"for a {shape}")
        fixed = item.get("fixed", False)
        if not isinstance(fixed, bool):
            raise ConfigError(f"{where}.fixed = {_show(fixed)} must be true or false")
        motion = None
        if item.get("motion") is not None:
            if fixed:
                raise ConfigError(f"{where}: fixed: true and motion exclude each other (a fixed "
                                  f"solid never moves)")
            motion = _motion(item["motion"], f"{where}.motion")
        # a kinematic solid's density only weighs its recorded mass; a scripted one starts at
        # its first keyframe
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
                raise ConfigError(f"{where}.file = {_show(f)} must be a path to a mesh file")
            p = Path(f).expanduser()
            if not p.is_absolute() and base_dir is not None:
                p = Path(base_dir) / p
            if not p.is_file():
                raise ConfigError(f"{where}.file = {_show(f)}: no such file ({p})")
            spec.file, spec.file_text = p, f
            spec.scale = _number(item.get("scale", 1.0), f"{where}.scale", positive=True)
            spec.mesh_vertices, spec.mesh_faces = load_mesh(p, spec.scale,
                                                            where=f"solid {name}")
        out.append(spec)
    return out


def load_scene_file(path: str | Path) -> list[SolidSpec]:
    """The solids of ``--scene PATH``: a scene YAML, or a CONFIG.yaml (its ``simulate.scene``).

    A file is taken for a whole config when it has no ``solids`` key and its top level holds
    one of the config's sections; the whole config is then validated like ``--config``.
    """
    from .config import Config, load_config  # config imports this module lazily

    p = Path(path)
    if not p.is_file():
        raise ConfigError(f"{p}: no such file (--scene)")
    data = read_yaml(p)
    sections = {f.name for f in dataclasses.fields(Config) if not f.metadata.get("internal")}
    if isinstance(data, Mapping) and "solids" not in data and set(data) & sections:
        cfg = load_config(p)  # validates the scene too, naming the file
        return parse_scene(cfg.simulate.scene, source=f"{p}: simulate.scene",
                           base_dir=cfg.base_dir)
    return parse_scene(data, source=str(p), base_dir=p.resolve().parent)


def scene_solids(cfg: Any, scene_path: str | Path | None = None) -> tuple[list[SolidSpec], str]:
    """The simulate stage's solids: ``--scene`` when given, else ``simulate.scene`` of ``cfg``.

    Returns
    -------
    (list of SolidSpec, str)
        The solids and where they came from (for messages).
    """
    if scene_path is not None:
        return load_scene_file(scene_path), str(scene_path)
    source = "config: simulate.scene"
    return parse_scene(cfg.simulate.scene, source=source, base_dir=cfg.base_dir), source


def mesh_inputs(solids: list[SolidSpec]) -> dict[str, Path]:
    """Mesh files of the solids as stage inputs (``{"mesh:<name>": path}``), digested."""
    return {f"mesh:{s.name}": s.file for s in solids if s.shape == "mesh" and s.file is not None}
