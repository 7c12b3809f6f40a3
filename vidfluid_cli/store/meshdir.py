"""The mesh stage's OUTDIR: ``manifest.json``, skip-or-refuse, atomic folder replacement.

The folder is built under a temporary name beside OUTDIR (``.OUTDIR.<pid>.tmp``, see
:func:`temp_dir`) and moved into place by :func:`replace_dir` once :func:`write_manifest` has
written ``manifest.json`` (last, with ``complete`` true), so a killed or failed run leaves no
OUTDIR (only, at worst, a hidden temporary folder).
"""
from __future__ import annotations

import json
import os
import shutil
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from .. import __version__
from .existing import WRITE, decide, same_inputs
from .stagefile import SCHEMA_VERSION, canonical_json

MANIFEST = "manifest.json"
STAGE = "mesh"


def manifest_staleness(outdir: Path, params: Mapping[str, Any], inputs: Mapping[str, Any]
                       ) -> str | None:
    """None when OUTDIR is a complete mesh output of these inputs and params, else why not."""
    outdir = Path(outdir)
    if not outdir.is_dir():
        return "it is not a folder"
    try:
        m = json.loads((outdir / MANIFEST).read_text())
    except (OSError, ValueError):
        return "it has no readable manifest.json"
    if not isinstance(m, dict) or m.get("vidfluid_stage") != STAGE or not m.get("complete"):
        return "its manifest.json is not a complete mesh output"
    if m.get("params") != json.loads(canonical_json(params)):
        return "it was made with other parameters"
    if not same_inputs(m.get("inputs") or {}, json.loads(canonical_json(inputs))):
        return "it was made from other inputs"
    return None


def should_write_dir(outdir: str | os.PathLike, *, params: Mapping[str, Any],
                     inputs: Mapping[str, Any], overwrite: bool, replace_stale: bool = False
                     ) -> bool:
    """:func:`~vidfluid_cli.store.existing.decide` for OUTDIR: True to (re)write, False to skip."""
    outdir = Path(outdir)
    return decide(outdir, overwrite=overwrite, replace_stale=replace_stale,
                  staleness=lambda: manifest_staleness(outdir, params, inputs)) == WRITE


def temp_dir(outdir: str | os.PathLike) -> Path:
    """A fresh, empty hidden folder beside OUTDIR to build the output in."""
    outdir = Path(outdir)
    tmp = outdir.with_name(f".{outdir.name}.{os.getpid()}.tmp")
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    return tmp


def write_manifest(folder: Path, manifest: Mapping[str, Any], *, params: Mapping[str, Any],
                   inputs: Mapping[str, Any]) -> dict[str, Any]:
    """Write ``manifest.json`` (provenance added, ``complete`` true) into ``folder``; returns it."""
    m = dict(manifest)
    m.update(vidfluid_stage=STAGE, schema_version=SCHEMA_VERSION, vidfluid_version=__version__,
             params=json.loads(canonical_json(params)), inputs=dict(inputs), complete=True)
    tmp = Path(folder) / f".{MANIFEST}.tmp"
    tmp.write_text(json.dumps(m, indent=1, sort_keys=True))
    os.replace(tmp, Path(folder) / MANIFEST)
    return m


def replace_dir(tmp: Path, outdir: Path) -> None:
    """Move the finished ``tmp`` folder to ``outdir``, replacing what is there."""
    tmp, outdir = Path(tmp), Path(outdir)
    old = None
    if outdir.exists() or outdir.is_symlink():
        old = outdir.with_name(f".{outdir.name}.{os.getpid()}.old")
        os.replace(outdir, old)
    os.replace(tmp, outdir)
    if old is not None:
        if old.is_dir() and not old.is_symlink():
            shutil.rmtree(old, ignore_errors=True)
        else:
            old.unlink(missing_ok=True)


def write_ply(path: Path, verts: np.ndarray, faces: np.ndarray, normals: np.ndarray) -> None:
    """Binary little-endian PLY with vertex normals (world m); an empty mesh still gets its file.

    Parameters
    ----------
    path : Path
        The ``.ply`` file.
    verts : (V, 3) float
        Vertices, m.
    faces : (F, 3) int
        Triangles, outward.
    normals : (V, 3) float
        Unit vertex normals.
    """
    import trimesh

    mesh = trimesh.Trimesh(verts, faces, vertex_normals=normals if len(verts) else None,
                           process=False)
    Path(path).write_bytes(trimesh.exchange.ply.export_ply(mesh, encoding="binary",
                                                          include_attributes=True))


#: the vertex and face records :func:`write_ply` writes (trimesh's binary PLY with normals)
_PLY_VERTEX = np.dtype([("x", "<f4"), ("y", "<f4"), ("z", "<f4"),
                        ("nx", "<f4"), ("ny", "<f4"), ("nz", "<f4")])
_PLY_FACE = np.dtype([("n", "u1"), ("i", "<i4", (3,))])
_PLY_VERTEX_PROPS = ["property float x", "property float y", "property float z",
                     "property float nx", "property float ny", "property float nz"]


def read_ply(path: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The arrays :func:`write_ply` wrote, read back without trimesh (a header check and two
    ``numpy.frombuffer`` views: ~0.3 ms for the demo's 24k vertices).

    Parameters
    ----------
    path : Path
        A ``.ply`` file written by :func:`write_ply`.

    Returns
    -------
    verts : (V, 3) float32
        m.
    faces : (F, 3) int32
        Triangles.
    normals : (V, 3) float32
        Unit vertex normals.

    Raises
    ------
    ValueError
        The file is not laid out as :func:`write_ply` writes it (another writer's PLY).
    """
    data = Path(path).read_bytes()
    end = data.find(b"end_header\n")
    if not data.startswith(b"ply\n") or end < 0:
        raise ValueError(f"{path}: not a binary PLY file")
    header = [ln.strip() for ln in data[:end].decode("ascii", "replace").splitlines()]
    header = [ln for ln in header if ln and not ln.startswith("comment")]
    counts, props, element = {}, {}, None
    for ln in header[1:]:
        word = ln.split()
        if word[0] == "element":
            element = word[1]
            counts[element], props[element] = int(word[2]), []
        elif word[0] == "property" and element is not None:
            props[element].append(" ".join(word))
        elif ln != "format binary_little_endian 1.0":
            raise ValueError(f"{path}: unexpected PLY header line {ln!r}")
    nv, nf = counts.get("vertex", 0), counts.get("face", 0)
    vprops = props.get("vertex", [])
    if (nv and vprops != _PLY_VERTEX_PROPS) or (nf and props.get("face") !=
                                                  ["property list uchar int vertex_indices"]):
        raise ValueError(f"{path}: PLY properties {props} are not write_ply's")
    body = end + len(b"end_header\n")
    vdtype = _PLY_VERTEX if vprops == _PLY_VERTEX_PROPS else np.dtype(
        [(p.split()[-1], "<f4") for p in vprops])
    v = np.frombuffer(data, vdtype, nv, offset=body)
    f = np.frombuffer(data, _PLY_FACE, nf, offset=body + nv * vdtype.itemsize)
    if nf and not (f["n"] == 3).all():
        raise ValueError(f"{path}: not a triangle mesh")
    flat = v.view("<f4").reshape(nv, -1) if nv else np.zeros((0, 6), np.float32)
    return (np.ascontiguousarray(flat[:, :3]), np.ascontiguousarray(f["i"]),
            np.ascontiguousarray(flat[:, 3:6]) if nv else np.zeros((0, 3), np.float32))
