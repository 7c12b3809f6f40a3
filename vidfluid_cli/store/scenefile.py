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


def read_yaml(path: str | os.PathLike, what: str = "scene file") -> Any:
    """Parse a YAML file; a missing, unreadable or malformed file is a one-line ConfigError."""
    p = Path(path)
    try:
        text = p.read_text()
    except OSError as e:
        raise ConfigError(f"{p}: cannot read the {what} ({e.strerror or e})") from None
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        at = f" at line {mark.line + 1}" if mark is not None else ""
        raise ConfigError(f"{p}: not valid YAML{at}") from None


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
