"""``mesh`` stage: SIM.h5 -> OUTDIR of PLY surfaces per frame, rendered PNGs and MP4s.

OUTDIR holds ``fluid_%05d.ply`` and ``<solid>_%05d.ply`` per frame, with rendering
``frames/%05d.png`` and ``render.mp4``, where RECON.h5 is reachable through the ``inputs``
provenance also ``side_by_side.mp4`` (input frame | remapped height | render), and
``manifest.json``, written last.

Atomic output: the folder is built under a temporary name beside OUTDIR (``.OUTDIR.<pid>.tmp``) and
renamed into place when complete, so a killed or failed run leaves no OUTDIR (only, at worst, a
hidden temporary folder, removed on failure). Skip-or-refuse: an OUTDIR whose manifest says
complete and records the same inputs (digests) and parameters is skipped; any other existing,
non-empty OUTDIR is refused unless ``overwrite``.
"""
from __future__ import annotations

import json
import logging
import os
import shutil
import time
from pathlib import Path
from typing import Any

import cv2
import h5py
import numpy as np
import trimesh
from scipy.ndimage import gaussian_filter
from scipy.spatial import cKDTree
from tqdm import tqdm

from .. import __version__
from ..config import Config, to_dict
from ..errors import OutputExistsError, StageFileError
from ..io.video import VideoWriter, side_by_side
from ..store import (SCHEMA_VERSION, canonical_json, decide_existing, describe_inputs,
                     file_digest, open_stage, require_finite)
from ..surface.field import zhu_bridson_field
from ..surface.marching import marching_cubes
from ..surface.render import SOLID, WATER, Camera, SceneMesh, Shading, paper_camera, render
from ..surface.solids import body_mesh, posed_vertices
from . import StageResult

log = logging.getLogger(__name__)

MANIFEST = "manifest.json"
STAGE = "mesh"


# --------------------------------------------------------------------------- output folder
def _manifest_staleness(outdir: Path, params: dict, inputs: dict) -> str | None:
    """None when OUTDIR is a complete mesh output of these inputs and params, else why not."""
    try:
        m = json.loads((outdir / MANIFEST).read_text())
    except (OSError, ValueError):
        return "it has no readable manifest.json"
    if m.get("vidfluid_stage") != STAGE or not m.get("complete"):
        return "its manifest.json is not a complete mesh output"
    if m.get("params") != json.loads(canonical_json(params)):
        return "it was made with other parameters"
    old = m.get("inputs") or {}
    if set(old) != set(inputs) or any(old[k].get("digest") != inputs[k]["digest"]
                                      for k in inputs):
        return "it was made from other inputs"
    return None


def _must_write(outdir: Path, params: dict, inputs: dict, overwrite: bool) -> bool:
    if not outdir.exists():
        return True
    if not outdir.is_dir():
        if overwrite:
            return True
        raise OutputExistsError(f"{outdir}: exists and is not a folder; pass --overwrite to "
                                f"replace it")
    if not any(outdir.iterdir()):
        return True
    return decide_existing(outdir, _manifest_staleness(outdir, params, inputs),
                           overwrite=overwrite)


def _replace_dir(tmp: Path, outdir: Path) -> None:
    """Move the finished ``tmp`` folder to ``outdir``, replacing what is there."""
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


# --------------------------------------------------------------------------- provenance chain
def find_upstream(path: Path, stage: str, *, max_hops: int = 6) -> Path | None:
    """The ``stage`` file that ``path`` was made from, following the ``inputs`` attributes.

    Each hop must still exist and have the recorded content digest (a file that changed since
    is not what the output was made from). Returns None when the chain breaks.
    """
    frontier = [path]
    seen: set[Path] = set()
    for _ in range(max_hops):
        nxt = []
        for p in frontier:
            try:
                with h5py.File(p, "r") as f:
                    inputs = json.loads(f.attrs.get("inputs", "{}"))
            except (OSError, ValueError, TypeError):
                continue
            for role, rec in (inputs or {}).items():
                q = Path(str(rec.get("path", "")))
                if q in seen or not q.is_file():
                    continue
                seen.add(q)
                if rec.get("digest") and file_digest(q) != rec["digest"]:
                    log.info("%s (%s of %s) changed since; not following it", q, role, p)
                    continue
                try:
                    with h5py.File(q, "r") as f:
                        found = f.attrs.get("vidfluid_stage")
                except OSError:
                    continue
                found = found.decode() if isinstance(found, bytes) else found
                if found == stage:
                    return q
                nxt.append(q)
        frontier = nxt
        if not frontier:
            break
    return None


def _upstream_attr(path: Path, stage: str, name: str) -> Any:
    up = find_upstream(path, stage)
    if up is None:
        return None
    with h5py.File(up, "r") as f:
        return f.attrs.get(name)


# --------------------------------------------------------------------------- helpers
def _particle_radius(sim, path: Path) -> tuple[float, str]:
    if "particle_radius" in sim.attrs:
        return float(sim.attrs["particle_radius"]), "SIM.h5 particle_radius"
    r = _upstream_attr(path, "volumize", "particle_radius")
    if r is not None:
        return float(r), "VOLUME.h5 particle_radius"
    pos = np.asarray(sim["position"][sim.frame_slice(0)], dtype=np.float64)
    if len(pos) < 2:
        raise StageFileError(f"{path}: attribute 'particle_radius' missing and frame 0 has too "
                             f"few particles to estimate it")
    d, _ = cKDTree(pos).query(pos, k=2)
    # the lattice spacing is 2R: half the median nearest-neighbour distance
    return 0.5 * float(np.median(d[:, 1])), "half the median nearest-neighbour spacing"


def _surface_z(sim, path: Path) -> float:
    """World Z of the mean water surface (= bed depth d), for the default camera."""
    if "bed_depth_m" in sim.attrs:
        return float(sim.attrs["bed_depth_m"])
    d = _upstream_attr(path, "volumize", "bed_depth_m")
    if d is not None:
        return float(d)
    z = np.asarray(sim["position"][sim.frame_slice(0), 2], dtype=np.float64)
    return float(np.percentile(z, 99)) if len(z) else 0.0


def _write_ply(path: Path, verts: np.ndarray, faces: np.ndarray, normals: np.ndarray) -> None:
    """Binary PLY with vertex normals; a frame without water still gets its (empty) file."""
    mesh = trimesh.Trimesh(verts, faces, vertex_normals=normals if len(verts) else None,
                           process=False)
    path.write_bytes(trimesh.exchange.ply.export_ply(mesh, encoding="binary",
                                                    include_attributes=True))


def _read_solids(sim, radius: float, cell: float, kernel: float, base_dir: Path
                 ) -> list[dict[str, Any]]:
    solids = []
    if "solids" not in sim.file:
        return solids
    n_frames = sim.n_frames
    for name, g in sim.file["solids"].items():
        if not isinstance(g, h5py.Group):
            continue
        for ds in ("position", "orientation"):
            if ds not in g:
                raise StageFileError(f"{sim.path}: dataset 'solids/{name}/{ds}' missing")
        pos = np.asarray(g["position"][()], dtype=np.float64)
        rot = np.asarray(g["orientation"][()], dtype=np.float64)
        if pos.shape != (n_frames, 3) or rot.shape != (n_frames, 4):
            raise StageFileError(f"{sim.path}: solids/{name}: position {pos.shape} and "
                                 f"orientation {rot.shape} must be ({n_frames}, 3) and "
                                 f"({n_frames}, 4)")
        require_finite(pos, sim.path, f"solids/{name}/position")
        require_finite(rot, sim.path, f"solids/{name}/orientation")
        if np.any(np.linalg.norm(rot, axis=1) < 1e-9):
            raise StageFileError(f"{sim.path}: dataset 'solids/{name}/orientation' holds a zero "
                                 f"quaternion, expected unit (w, x, y, z)")
        attrs = {k: (v.decode() if isinstance(v, bytes) else v) for k, v in g.attrs.items()}
        body = np.asarray(g["body_particles"][()], dtype=np.float64) \
            if "body_particles" in g else None
        try:
            mesh, source = body_mesh(attrs, body, radius, cell=cell, kernel_radius=kernel,
                                     base_dir=base_dir)
        except ValueError as e:
            raise StageFileError(f"{sim.path}: solids/{name}: {e}") from None
        solids.append(dict(name=name, mesh=mesh, position=pos, orientation=rot, source=source,
                           volume=float(mesh.volume)))
    return solids


def _camera(cfg_mesh, sim, path: Path) -> Camera:
    if cfg_mesh.camera_position is not None and cfg_mesh.camera_target is not None:
        return Camera(position=tuple(cfg_mesh.camera_position),
                      target=tuple(cfg_mesh.camera_target), fov_deg=cfg_mesh.fov_deg,
                      width=cfg_mesh.width, height=cfg_mesh.height)
    cam = paper_camera(sim.rows, sim.cols, sim.meters_per_pixel, _surface_z(sim, path),
                       fov_deg=cfg_mesh.fov_deg, width=cfg_mesh.width, height=cfg_mesh.height)
    return Camera(position=tuple(cfg_mesh.camera_position or cam.position),
                  target=tuple(cfg_mesh.camera_target or cam.target), fov_deg=cam.fov_deg,
                  width=cam.width, height=cam.height)


# --------------------------------------------------------------------------- the stage
def run(input_path: Path, output_path: Path, cfg: Config, *, overwrite: bool = False,
        render_frames: bool | None = None) -> StageResult:
    """Mesh every frame of SIM.h5 into OUTDIR (and render it).

    Parameters
    ----------
    input_path : Path
        SIM.h5.
    output_path : Path
        OUTDIR.
    cfg : Config
        Reads the ``mesh`` section.
    overwrite : bool
        Replace an existing OUTDIR that is not current.
    render_frames : bool, optional
        Overrides ``mesh.render`` (``--render/--no-render``).
    """
    t_start = time.perf_counter()
    input_path, output_path = Path(input_path), Path(output_path)
    mcfg = cfg.mesh
    if render_frames is not None:
        mcfg = type(mcfg)(**{**to_dict(mcfg), "render": bool(render_frames)})
    # the colours' bounds are config's (mesh.water_color, mesh.solid_color)
    shading = Shading(water=tuple(mcfg.water_color), solid=tuple(mcfg.solid_color))
    params = to_dict(mcfg)
    sim = open_stage(input_path, "simulate")
    try:
        inputs = describe_inputs({"simulation": input_path})
        if not _must_write(output_path, params, inputs, overwrite):
            return StageResult(output_path, skipped=True, seconds=time.perf_counter() - t_start,
                               summary=f"{output_path} is current: skipped")
        tmp = output_path.with_name(f".{output_path.name}.{os.getpid()}.tmp")
        shutil.rmtree(tmp, ignore_errors=True)
        tmp.mkdir(parents=True)
        try:
            manifest = _mesh_all(sim, input_path, tmp, mcfg, shading)
            manifest.update(vidfluid_stage=STAGE, schema_version=SCHEMA_VERSION,
                            vidfluid_version=__version__, params=json.loads(canonical_json(
                                params)), inputs=inputs)
            manifest["complete"] = True
            (tmp / MANIFEST).write_text(json.dumps(manifest, indent=1, sort_keys=True))
            _replace_dir(tmp, output_path)
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise
    finally:
        sim.close()
    sec = time.perf_counter() - t_start
    t = manifest["timing_s"]
    summary = (f"{manifest['frames']} frames, {len(manifest['solids'])} solids -> {output_path} "
               f"in {sec:.1f} s (per frame: field {1e3 * t['field'] / manifest['frames']:.0f} ms, "
               f"marching cubes {1e3 * t['marching_cubes'] / manifest['frames']:.0f} ms, render "
               f"{1e3 * t['render'] / manifest['frames']:.0f} ms)")
    return StageResult(output_path, skipped=False, seconds=sec, summary=summary, extra=manifest)


def _mesh_all(sim, input_path: Path, out: Path, mcfg, shading: Shading) -> dict[str, Any]:
    radius, radius_source = _particle_radius(sim, input_path)
    if not (np.isfinite(radius) and radius > 0):
        raise StageFileError(f"{input_path}: particle radius {radius} (from {radius_source}) "
                             f"must be a positive number of metres")
    cell = mcfg.cell_radii * radius
    kernel = mcfg.kernel_radii * radius
    # fail on bad data before any work (or any progress message): a one-line error, no output
    for k in range(sim.n_frames):
        require_finite(np.asarray(sim["position"][sim.frame_slice(k)]), input_path, "position", k)
    # a solid is meshed once, so its particle fallback affords a finer grid than the fluid's
    solids = _read_solids(sim, radius, min(cell, 0.5 * radius), kernel, input_path.parent)
    for s in solids:
        if not s["name"].replace("-", "").replace("_", "").isalnum():
            raise StageFileError(f"{input_path}: solids/{s['name']}: a solid's name must be "
                                 f"letters, digits, '-' or '_' (it names the PLY files)")
    log.info("particle radius %.4g m (%s); grid cell %.3g m, kernel %.3g m", radius,
             radius_source, cell, kernel)
    for s in solids:
        log.info("solid %s: meshed from its %s (%d triangles, volume %.4g m^3)", s["name"],
                 s["source"], len(s["mesh"].faces), s["volume"])

    camera = _camera(mcfg, sim, input_path) if mcfg.render else None
    recon = None
    if mcfg.render and mcfg.side_by_side:
        recon_path = find_upstream(input_path, "reconstruct")
        if recon_path is None:
            log.info("side-by-side video skipped: RECON.h5 is not reachable through the "
                     "inputs of %s", input_path)
        else:
            recon = open_stage(recon_path, "reconstruct")
            log.info("side-by-side video with %s", recon_path)

    n_frames = sim.n_frames
    timing = dict(field=0.0, marching_cubes=0.0, render=0.0, write=0.0)
    stats = []
    render_writer = sbs_writer = None
    if mcfg.render:
        (out / "frames").mkdir()
    try:
        for k in tqdm(range(n_frames), desc="mesh", unit="frame", disable=None, leave=False):
            t0 = time.perf_counter()
            pos = np.asarray(sim["position"][sim.frame_slice(k)], dtype=np.float64)
            if len(pos):
                phi, grid = zhu_bridson_field(pos, radius, cell=cell, kernel_radius=kernel)
                if mcfg.smoothing_cells > 0:
                    phi = gaussian_filter(phi, mcfg.smoothing_cells, mode="nearest")
                t1 = time.perf_counter()
                verts, faces, normals = marching_cubes(phi, grid, method=mcfg.mesher)
            else:
                t1 = time.perf_counter()
                verts = normals = np.zeros((0, 3), np.float32)
                faces = np.zeros((0, 3), np.int32)
            t2 = time.perf_counter()
            _write_ply(out / f"fluid_{k:05d}.ply", verts, faces, normals)
            scene = [SceneMesh(verts, faces, normals, WATER)]
            for s in solids:
                sv, sn = posed_vertices(s["mesh"], s["position"][k], s["orientation"][k])
                _write_ply(out / f"{s['name']}_{k:05d}.ply", sv, s["mesh"].faces, sn)
                scene.append(SceneMesh(sv, np.asarray(s["mesh"].faces), sn, SOLID,
                                       flat=s["source"] == "box"))
            t3 = time.perf_counter()
            timing["field"] += t1 - t0
            timing["marching_cubes"] += t2 - t1
            timing["write"] += t3 - t2
            stats.append(dict(particles=int(len(pos)), vertices=int(len(verts)),
                              triangles=int(len(faces))))
            if camera is None:
                continue
            img = render(scene, camera, shading)
            t4 = time.perf_counter()
            timing["render"] += t4 - t3
            cv2.imwrite(str(out / "frames" / f"{k:05d}.png"), img)
            if render_writer is None:
                render_writer = VideoWriter(out / "render.mp4", sim.fps,
                                            (img.shape[1], img.shape[0]))
            render_writer.write(img)
            if recon is not None:
                panels: list[np.ndarray | None] = [None, None, img]
                if k < recon.n_frames:
                    grey = np.clip(np.asarray(recon["intensity"][k]) * 255 + 0.5, 0, 255)
                    panels[0] = grey.astype(np.uint8)
                    panels[1] = np.ascontiguousarray(np.asarray(recon["remap"][k])[..., ::-1])
                combo = side_by_side(panels, img.shape[0], missing_aspect=sim.cols / sim.rows)
                if sbs_writer is None:
                    sbs_writer = VideoWriter(out / "side_by_side.mp4", sim.fps,
                                             (combo.shape[1], combo.shape[0]))
                sbs_writer.write(combo)
            timing["write"] += time.perf_counter() - t4
    except BaseException:
        for w in (render_writer, sbs_writer):
            if w is not None:
                w.__exit__(RuntimeError, None, None)
        raise
    finally:
        if recon is not None:
            recon.close()
    for w in (render_writer, sbs_writer):
        if w is not None:
            w.__exit__(None, None, None)
    return dict(frames=n_frames, particle_radius=radius, particle_radius_source=radius_source,
                cell=cell, kernel_radius=kernel,
                solids=[dict(name=s["name"], source=s["source"], volume=s["volume"])
                        for s in solids],
                camera=None if camera is None else dict(position=list(camera.position),
                                                        target=list(camera.target),
                                                        fov_deg=camera.fov_deg),
                side_by_side=recon is not None, per_frame=stats,
                timing_s={k: round(v, 4) for k, v in timing.items()})
