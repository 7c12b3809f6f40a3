"""``mesh`` stage: SIM.h5 -> OUTDIR of PLY surfaces per frame, rendered PNGs and MP4s.

OUTDIR holds ``fluid_%05d.ply`` and ``<solid>_%05d.ply`` per frame, with rendering
``frames/%05d.png`` and ``render.mp4`` (drawn by vidfluid's rasteriser, or with
``mesh.renderer: blender`` by Cycles in a headless Blender from the PLY files), where RECON.h5 is
reachable through the ``inputs`` provenance also ``side_by_side.mp4`` (input frame | remapped
height | render), with ``mesh.usd`` ``scene.usdc`` (the whole animation in one USD file,
:mod:`vidfluid_cli.store.usdfile`), and ``manifest.json``, written last.

The folder's format, its atomic replacement and the skip-or-replace-or-refuse rule live in
:mod:`vidfluid_cli.store.meshdir`: an OUTDIR whose manifest says complete and records the same
inputs (digests) and parameters is skipped unless ``overwrite``; any other existing, non-empty
OUTDIR is refused unless ``overwrite`` (or ``replace_stale``).
"""
from __future__ import annotations

import logging
import shutil
import time
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from scipy.ndimage import gaussian_filter
from scipy.spatial import cKDTree
from tqdm import tqdm

from ..config import Config, to_dict
from ..errors import ConfigError, RunFailure, StageFileError
from ..io import blender as blender_io
from ..io.video import VideoWriter, side_by_side
from ..limits import check_allocation
from ..store import (describe_inputs, find_upstream, load_mesh, open_stage,
                     remove_dead_temporaries, require_finite, upstream_attr)
from ..store.meshdir import replace_dir, should_write_dir, temp_dir, write_manifest, write_ply
from ..store.simfile import read_solids
from ..store.usdfile import UsdSceneProcess, require_usd
from ..surface.field import zhu_bridson_field
from ..surface.marching import marching_cubes
from ..surface.render import SOLID, WATER, Camera, SceneMesh, Shading, paper_camera, render
from ..surface.solids import body_mesh, posed_vertices
from . import StageResult

#: Bytes per field-grid node: the splat sums (4 float32), phi (float32) and the marching cubes'
#: and smoothing's temporaries.
BYTES_PER_FIELD_NODE = 40

log = logging.getLogger(__name__)



# --------------------------------------------------------------------------- helpers
def _particle_radius(sim, path: Path) -> tuple[float, str]:
    if "particle_radius" in sim.attrs:
        return float(sim.attrs["particle_radius"]), "SIM.h5 particle_radius"
    r = upstream_attr(path, "volumize", "particle_radius")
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
    d = upstream_attr(path, "volumize", "bed_depth_m")
    if d is not None:
        return float(d)
    z = np.asarray(sim["position"][sim.frame_slice(0), 2], dtype=np.float64)
    return float(np.percentile(z, 99)) if len(z) else 0.0




def _read_solids(sim, radius: float, cell: float, kernel: float, base_dir: Path
                 ) -> list[dict[str, Any]]:
    solids = []
    for rec in read_solids(sim.file, sim.path, sim.n_frames):
        arrays = _solid_file(rec, base_dir)
        try:
            mesh, source = body_mesh(rec["attrs"], rec["body_particles"], radius, cell=cell,
                                     kernel_radius=kernel, mesh_arrays=arrays)
        except ValueError as e:
            raise StageFileError(f"{sim.path}: solids/{rec['name']}: {e}") from None
        solids.append(dict(name=rec["name"], mesh=mesh, position=rec["position"],
                           orientation=rec["orientation"], source=source,
                           volume=float(mesh.volume)))
    return solids


def _solid_file(rec: dict[str, Any], base_dir: Path) -> tuple[np.ndarray, np.ndarray] | None:
    """A mesh solid's file (``file`` relative to SIM.h5's folder, ``scale``), if still readable."""
    attrs = rec["attrs"]
    if str(attrs.get("shape", "")) != "mesh" or "file" not in attrs:
        return None
    path = Path(str(attrs["file"]))
    if not path.is_absolute():
        path = base_dir / path
    if not path.is_file():
        log.warning("mesh file %s not found: meshing solid %s from its particles", path,
                    rec["name"])
        return None
    try:
        return load_mesh(path, float(np.asarray(attrs.get("scale", 1.0)).reshape(-1)[0]),
                         where=f"solid {rec['name']}")
    except ConfigError as e:
        log.warning("%s: meshing solid %s from its particles", e, rec["name"])
        return None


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
        render_frames: bool | None = None, renderer: str | None = None, usd: bool | None = None,
        replace_stale: bool = False) -> StageResult:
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
        Mesh again whatever OUTDIR holds (``--overwrite``).
    render_frames : bool, optional
        Overrides ``mesh.render`` (``--render/--no-render``).
    renderer : {"preview", "blender"}, optional
        Overrides ``mesh.renderer`` (``--renderer``).
    usd : bool, optional
        Overrides ``mesh.usd`` (``--usd/--no-usd``).
    replace_stale : bool
        Replace an OUTDIR that is not current instead of refusing (``vidfluid run``).
    """
    t_start = time.perf_counter()
    input_path, output_path = Path(input_path), Path(output_path)
    mcfg = cfg.mesh
    overrides = {k: v for k, v in dict(render=render_frames, renderer=renderer, usd=usd).items()
                 if v is not None}
    if overrides:
        mcfg = type(mcfg)(**{**to_dict(mcfg), **overrides})
    # the colours' bounds are config's (mesh.water_color, mesh.solid_color)
    shading = Shading(water=tuple(mcfg.water_color), solid=tuple(mcfg.solid_color))
    params = to_dict(mcfg)
    sim = open_stage(input_path, "simulate")
    try:
        inputs = describe_inputs({"simulation": input_path})
        if not should_write_dir(output_path, params=params, inputs=inputs, overwrite=overwrite,
                                replace_stale=replace_stale):
            return StageResult(output_path, skipped=True, seconds=time.perf_counter() - t_start,
                               summary=f"{output_path} is current: skipped")
        # what the options need from the machine is checked before any work: a one-line error
        use_blender = mcfg.render and mcfg.renderer == "blender"
        blender = blender_io.find_blender(mcfg.blender) if use_blender else None
        if mcfg.usd:
            require_usd()
        remove_dead_temporaries(output_path)
        tmp = temp_dir(output_path)
        try:
            manifest = write_manifest(tmp, _mesh_all(sim, input_path, tmp, mcfg, shading,
                                                     blender),
                                      params=params, inputs=inputs)
            replace_dir(tmp, output_path)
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
               f"{1e3 * t['render'] / manifest['frames']:.0f} ms"
               + (f" ({mcfg.renderer})" if mcfg.render else "")
               + (f", USD {1e3 * t['usd'] / manifest['frames']:.0f} ms" if mcfg.usd else "")
               + ")")
    return StageResult(output_path, skipped=False, seconds=sec, summary=summary, extra=manifest)


class _Videos:
    """render.mp4 and side_by_side.mp4, one frame at a time (opened on the first frame)."""

    def __init__(self, out: Path, fps: float, recon, aspect: float) -> None:
        self.out, self.fps, self.recon, self.aspect = out, fps, recon, aspect
        self.render = self.sbs = None

    def add(self, k: int, img: np.ndarray) -> None:
        if self.render is None:
            self.render = VideoWriter(self.out / "render.mp4", self.fps,
                                      (img.shape[1], img.shape[0]))
        self.render.write(img)
        if self.recon is None:
            return
        panels: list[np.ndarray | None] = [None, None, img]
        if k < self.recon.n_frames:
            grey = np.clip(np.asarray(self.recon["intensity"][k]) * 255 + 0.5, 0, 255)
            panels[0] = grey.astype(np.uint8)
            panels[1] = np.ascontiguousarray(np.asarray(self.recon["remap"][k])[..., ::-1])
        combo = side_by_side(panels, img.shape[0], missing_aspect=self.aspect)
        if self.sbs is None:
            self.sbs = VideoWriter(self.out / "side_by_side.mp4", self.fps,
                                   (combo.shape[1], combo.shape[0]))
        self.sbs.write(combo)

    def close(self, failed: bool = False) -> None:
        for w in (self.render, self.sbs):
            if w is not None:
                w.__exit__(RuntimeError if failed else None, None, None)
        self.render = self.sbs = None


def _blender_job(mcfg, camera: Camera, shading: Shading, n_frames: int,
                 solids: list[dict[str, Any]]) -> dict[str, Any]:
    """What :func:`vidfluid_cli.io.blender.render_frames` renders: the PLY files of every frame."""
    return dict(
        frames=[dict(index=k, output=f"frames/{k:05d}.png",
                     meshes=[dict(file=f"fluid_{k:05d}.ply", material="water")]
                     + [dict(file=f"{s['name']}_{k:05d}.ply", material="solid",
                             flat=s["source"] == "box") for s in solids])
                for k in range(n_frames)],
        camera=dict(position=list(camera.position), target=list(camera.target),
                    fov_deg=camera.fov_deg),
        width=camera.width, height=camera.height, samples=mcfg.samples,
        sun=list(shading.light), water_color=list(shading.water),
        solid_color=list(shading.solid))


def _mesh_all(sim, input_path: Path, out: Path, mcfg, shading: Shading,
              blender: str | None) -> dict[str, Any]:
    radius, radius_source = _particle_radius(sim, input_path)
    if not (np.isfinite(radius) and radius > 0):
        raise StageFileError(f"{input_path}: particle radius {radius} (from {radius_source}) "
                             f"must be a positive number of metres")
    cell = mcfg.cell_radii * radius
    kernel = mcfg.kernel_radii * radius
    # fail on bad data before any work (or any progress message): a one-line error, no output
    for k in range(sim.n_frames):
        pos_k = np.asarray(sim["position"][sim.frame_slice(k)])
        require_finite(pos_k, input_path, "position", k)
        if len(pos_k):  # one far-away particle stretches the field grid over the whole span
            nodes = np.prod(np.ceil((np.ptp(pos_k.astype(np.float64), axis=0)
                                     + 2 * (kernel + 2 * cell)) / cell) + 1)
            check_allocation(float(nodes), BYTES_PER_FIELD_NODE,
                             what=f"the field grid of frame {k} ({nodes:.3g} nodes of "
                                  f"{cell:.3g} m)", where=f"{input_path}: position",
                             fix="a particle lies far from the others; raise mesh.cell_radii "
                                 "or remove it")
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

    camera = _camera(mcfg, sim, input_path) if mcfg.render or mcfg.usd else None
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
    timing = dict(field=0.0, marching_cubes=0.0, render=0.0, write=0.0, usd=0.0)
    stats = []
    preview = mcfg.render and blender is None
    videos = _Videos(out, sim.fps, recon, sim.cols / sim.rows) if mcfg.render else None
    usd = None
    if mcfg.render:
        (out / "frames").mkdir()
    try:
        if mcfg.usd:
            t0 = time.perf_counter()
            # written by a child process beside this loop (store/usdfile.py says why)
            usd = UsdSceneProcess(out / "scene.usdc", kernel_radius=kernel, fps=sim.fps,
                                  n_frames=n_frames, particle_radius=radius,
                                  camera=dict(position=camera.position, target=camera.target,
                                              fov_deg=camera.fov_deg, width=camera.width,
                                              height=camera.height),
                                  water_color=shading.water, solid_color=shading.solid)
            for s in solids:
                usd.add_solid(s["name"], s["mesh"].vertices, s["mesh"].faces, s["mesh"].normals,
                              s["position"], s["orientation"], color=shading.solid,
                              flat=s["source"] == "box")
            timing["usd"] += time.perf_counter() - t0
        for k in tqdm(range(n_frames), desc="mesh", unit="frame", disable=None, leave=False):
            t0 = time.perf_counter()
            sl = sim.frame_slice(k)
            stored = np.asarray(sim["position"][sl])  # float32, as the USD file stores it
            pos = stored.astype(np.float64)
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
            write_ply(out / f"fluid_{k:05d}.ply", verts, faces, normals)
            scene = [SceneMesh(verts, faces, normals, WATER)]
            for s in solids:
                sv, sn = posed_vertices(s["mesh"], s["position"][k], s["orientation"][k])
                write_ply(out / f"{s['name']}_{k:05d}.ply", sv, s["mesh"].faces, sn)
                scene.append(SceneMesh(sv, np.asarray(s["mesh"].faces), sn, SOLID,
                                       flat=s["source"] == "box"))
            t3 = time.perf_counter()
            timing["field"] += t1 - t0
            timing["marching_cubes"] += t2 - t1
            timing["write"] += t3 - t2
            stats.append(dict(particles=int(len(pos)), vertices=int(len(verts)),
                              triangles=int(len(faces))))
            if usd is not None:  # after write_ply: the writer reads fluid_%05d.ply
                usd.add_frame(k, particles=stored, particle_velocity=sim["velocity"][sl],
                              origin=(sim["origin"][sl] if "origin" in sim
                                      else np.zeros(len(pos), np.uint8)))
                t_usd = time.perf_counter()
                timing["usd"] += t_usd - t3
                t3 = t_usd
            if not preview:
                continue
            img = render(scene, camera, shading)
            t4 = time.perf_counter()
            timing["render"] += t4 - t3
            cv2.imwrite(str(out / "frames" / f"{k:05d}.png"), img)
            videos.add(k, img)
            timing["write"] += time.perf_counter() - t4
        if usd is not None:
            t0 = time.perf_counter()
            usd.save()
            timing["usd"] += time.perf_counter() - t0
            timing["usd_process_cpu"] = usd.cpu_seconds
            usd = None
        render_seconds = None
        if mcfg.render and blender is not None:
            render_seconds = _render_blender(blender, out, mcfg, camera, shading, n_frames,
                                             solids, videos, timing)
    except BaseException:
        if videos is not None:
            videos.close(failed=True)
        if usd is not None:
            usd.discard()
        raise
    finally:
        if recon is not None:
            recon.close()
    if videos is not None:
        videos.close()
    return dict(frames=n_frames, particle_radius=radius, particle_radius_source=radius_source,
                cell=cell, kernel_radius=kernel,
                solids=[dict(name=s["name"], source=s["source"], volume=s["volume"])
                        for s in solids],
                camera=None if camera is None else dict(position=list(camera.position),
                                                        target=list(camera.target),
                                                        fov_deg=camera.fov_deg),
                renderer=mcfg.renderer if mcfg.render else None,
                render_seconds_per_frame=render_seconds,
                usd="scene.usdc" if mcfg.usd else None,
                side_by_side=recon is not None, per_frame=stats,
                timing_s={k: round(v, 4) for k, v in timing.items()})


def _render_blender(blender: str, out: Path, mcfg, camera: Camera, shading: Shading,
                    n_frames: int, solids: list[dict[str, Any]], videos: "_Videos",
                    timing: dict[str, float]) -> list[float]:
    """Cycles frames of the PLY files in ``out`` into ``frames/``, then the videos from them."""
    t0 = time.perf_counter()
    with tqdm(total=n_frames, desc="blender", unit="frame", disable=None, leave=False) as bar:
        seconds = blender_io.render_frames(blender, out,
                                           _blender_job(mcfg, camera, shading, n_frames, solids),
                                           on_frame=lambda k, sec: bar.update(1))
    timing["render"] += time.perf_counter() - t0
    t1 = time.perf_counter()
    for k in range(n_frames):
        img = cv2.imread(str(out / "frames" / f"{k:05d}.png"), cv2.IMREAD_COLOR)
        if img is None:
            raise RunFailure(f"{out / 'frames' / f'{k:05d}.png'}: blender wrote no image")
        videos.add(k, img)
    timing["write"] += time.perf_counter() - t1
    log.info("blender: %d frames, %.1f s per frame (Cycles, %d samples, %dx%d)", n_frames,
             sum(seconds.values()) / max(n_frames, 1), mcfg.samples, camera.width,
             camera.height)
    return [round(seconds[k], 3) for k in range(n_frames)]
