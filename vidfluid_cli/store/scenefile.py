"""Files a scene is made of: the scene YAML (or a CONFIG.yaml holding one) and solids' mesh files.

Reading only: what the YAML *means* is validated by :mod:`vidfluid_cli.config_scene`.
"""
from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from ..errors import ConfigError


#: Bounds on a parsed config or scene: values counted with every alias expanded (a
#: "billion laughs" file of a few lines expands to 10^9 values once walked, printed or written
#: to ``params``) and nesting depth (the parser and every walker recurse).
MAX_YAML_VALUES = 100_000
MAX_YAML_DEPTH = 64


def read_yaml(path: str | os.PathLike, what: str = "scene file") -> Any:
    """Parse a YAML file; a missing, unreadable or malformed file is a one-line ConfigError."""
    p = Path(path)
    try:
        text = p.read_text()
    except OSError as e:
        raise ConfigError(f"{p}: cannot read the {what} ({e.strerror or e})") from None
    except UnicodeDecodeError as e:
        raise ConfigError(f"{p}: the {what} is not UTF-8 text (byte {e.start})") from None
    return parse_yaml(text, p)


def parse_yaml(text: str, source: str | os.PathLike) -> Any:
    """``yaml.safe_load`` with bounded depth and size; any failure is a one-line ConfigError.

    Raises
    ------
    ConfigError
        Not YAML, nested deeper than :data:`MAX_YAML_DEPTH`, or more than
        :data:`MAX_YAML_VALUES` values with its aliases expanded.
    """
    # Count brackets and indentation before parsing: the parser itself recurses per level and
    # would hit Python's recursion limit on a deep enough file.
    depth = 0
    deepest = 0
    for ch in text:
        if ch in "[{":
            depth += 1
            deepest = max(deepest, depth)
        elif ch in "]}":
            depth -= 1
    if deepest > MAX_YAML_DEPTH:
        raise ConfigError(f"{source}: nested {deepest} levels deep, more than the "
                          f"{MAX_YAML_DEPTH} a config or scene may have")
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        at = f" at line {mark.line + 1}" if mark is not None else ""
        raise ConfigError(f"{source}: not valid YAML{at}") from None
    except RecursionError:
        raise ConfigError(f"{source}: nested too deep to parse (more than "
                          f"{MAX_YAML_DEPTH} levels)") from None
    _check_size(data, source)
    return data


def _check_size(data: Any, source: str | os.PathLike) -> None:
    """Walk ``data`` as a consumer would (aliases expanded), refusing what exceeds the bounds."""
    count = 0
    stack = [(data, 0)]
    while stack:
        node, depth = stack.pop()
        count += 1
        if count > MAX_YAML_VALUES:
            raise ConfigError(f"{source}: more than {MAX_YAML_VALUES} values once its aliases "
                              f"(&anchor / *alias) are expanded; a config or scene is small")
        if depth > MAX_YAML_DEPTH:
            raise ConfigError(f"{source}: nested more than {MAX_YAML_DEPTH} levels deep")
        if isinstance(node, dict):
            stack.extend((v, depth + 1) for v in node.values())
            stack.extend((k, depth + 1) for k in node.keys() if isinstance(k, (tuple, list)))
        elif isinstance(node, (list, tuple)):
            stack.extend((v, depth + 1) for v in node)


def load_mesh(path: str | os.PathLike, scale: float, *, where: str = "mesh"
              ) -> tuple[np.ndarray, np.ndarray]:
    """Load a mesh file (any format trimesh reads), scaled to metres, checked watertight.

    Holes are filled when trimesh can; the faces are oriented outward (positive volume).

    Parameters
    ----------
    path : path-like
        The mesh file.
    scale : float
        The file's units times ``scale`` are metres.
    where : str
        What the mesh is, for error messages (``solid lid``).

    Returns
    -------
    vertices : (V, 3) float64
        m, in the file's frame.
    faces : (F, 3) int64
        Vertex indices, outward (counter-clockwise seen from outside).

    Raises
    ------
    ConfigError
        trimesh cannot read the file, it holds no triangles, or the mesh is not watertight (it
        then has no inside to sample and no volume to weigh).
    """
    import trimesh

    try:
        mesh = trimesh.load(str(path), force="mesh", process=True)
    except Exception as e:  # trimesh raises many types for foreign files
        raise ConfigError(f"{path}: {where}: trimesh cannot read this mesh ({e})") from None
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise ConfigError(f"{path}: {where}: no triangles in the file")
    if not mesh.is_watertight:
        trimesh.repair.fill_holes(mesh)
    if not mesh.is_watertight:
        raise ConfigError(f"{path}: {where}: the mesh is not watertight ({len(mesh.faces)} "
                          f"faces, open edges remain after hole filling); a solid needs a "
                          f"closed surface")
    mesh.apply_scale(scale)
    if mesh.volume < 0:
        mesh.invert()
    return (np.asarray(mesh.vertices, dtype=np.float64).copy(),
            np.asarray(mesh.faces, dtype=np.int64).copy())
