"""``scene.usdc``: the whole meshed simulation as one time-sampled USD file (Pixar's Universal Scene
Description, read by Blender's and Houdini's USD importers, usdview and every USD pipeline).

Why USD: the mesh stage's PLY folder is one file per frame per object, which an artist has to
import by script and re-animate by hand; one USD file carries the animation itself (time samples
at the clip's frame rate), the solids as rigid transforms, the particles and the camera.

Layout (world metres, ``metersPerUnit`` 1, Z up, one time code per output frame, time code k at
k / fps seconds, ``timeCodesPerSecond`` = ``framesPerSecond`` = the clip's fps)::

    /World                      Xform, the default prim
    /World/Water                Mesh: points, faceVertexCounts, faceVertexIndices, normals
                                (vertex), velocities (m/s, the particles' velocity carried to the
                                vertices, for motion blur) and extent, all time-sampled (the
                                topology changes every frame)
    /World/Solids/<name>        Mesh in the body frame (static points and faces) under
                                xformOp:translate (centre of mass, m) and xformOp:orient (unit
                                quaternion), both time-sampled: the rigid motion, not the points
    /World/Particles            Points: points, velocities, widths (2R), primvars:origin (int,
                                0 simulated / 1 from the video / 2 kept splash), time-sampled
    /World/Camera               Camera of the preview render (static)
    /World/Looks/{Water,Solid}  UsdPreviewSurface materials (water: IOR 1.33, partly opaque)

The file is written under a temporary name beside its path (ending ``.usdc``, so USD picks the
crate format) and renamed into place when complete. A crate file is saved every
:data:`SAVE_EVERY` frames while the frames come: USD's crate writer appends the new values to
the file it saved before and rewrites only its table of contents, so the last save writes the
last few frames instead of the whole file (demo: 0.02-0.06 s instead of 0.10-0.25 s, the same
45.6 MB file).
"""
from __future__ import annotations

import gc
import importlib.util
import math
import os
import time
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from ..errors import ConfigError, RunFailure

#: the install hint every "no USD library" message gives
INSTALL_HINT = "pip install 'vidfluid[usd]' (the usd-core package)"

#: vertical aperture of the exported camera, in USD's lens units; only its ratio to the focal
#: length matters (it fixes the field of view)
APERTURE = 24.0

#: frames between two saves of a crate file (about 9 MB of the demo's arrays each)
SAVE_EVERY = 8

_serial = iter(range(1 << 62))  # distinct temporary names for writers of one process


def require_usd(where: str = "mesh.usd") -> None:
    """A one-line :class:`ConfigError` (exit 2) saying how to get USD, unless ``pxr`` is there.

    Looks the package up without importing it: the import (~0.1-0.15 s, mostly its one 54 MB
    shared library) is paid by the process that writes the file (:class:`UsdSceneProcess`), not
    by the stage that asks.
    """
    try:
        found = importlib.util.find_spec("pxr") is not None
    except (ImportError, ValueError):
        found = False
    if not found:
        raise ConfigError(f"{where}: writing USD needs the USD Python library: "
                          f"{INSTALL_HINT}")


def _vec3f(a: np.ndarray):
    from pxr import Vt
    return Vt.Vec3fArray.FromNumpy(np.ascontiguousarray(np.asarray(a, np.float32).reshape(-1, 3)))


def _ints(a: np.ndarray):
    from pxr import Vt
    return Vt.IntArray.FromNumpy(np.ascontiguousarray(np.asarray(a, np.int32).reshape(-1)))


def _extent(points: np.ndarray, pad: float = 0.0):
    from pxr import Vt, Gf
    if len(points) == 0:
        return Vt.Vec3fArray([Gf.Vec3f(0.0), Gf.Vec3f(0.0)])
    # min/max along a contiguous axis: numpy's axis-0 reduction of an (N, 3) array was 2 ms of
    # the demo's water mesh, a tenth of the export
    by_axis = np.ascontiguousarray(np.asarray(points).reshape(-1, 3).T)
    lo = by_axis.min(axis=1) - pad
    hi = by_axis.max(axis=1) + pad
    return Vt.Vec3fArray([Gf.Vec3f(*map(float, lo)), Gf.Vec3f(*map(float, hi))])


def camera_matrix(position: Sequence[float], target: Sequence[float],
                  up: Sequence[float] = (0.0, 0.0, 1.0)) -> np.ndarray:
    """Local-to-world matrix (4, 4) of a camera at ``position`` looking at ``target`` (world m).

    USD's camera looks down its local -Z with +Y up; the matrix is in USD's row-vector
    convention (rows: right, up, backward, eye).
    """
    eye = np.asarray(position, np.float64)
    fwd = np.asarray(target, np.float64) - eye
    fwd /= np.linalg.norm(fwd)
    right = np.cross(fwd, np.asarray(up, np.float64))
    if np.linalg.norm(right) < 1e-9:  # straight down: any right vector will do
        right = np.array([1.0, 0.0, 0.0])
    right /= np.linalg.norm(right)
    cam_up = np.cross(right, fwd)
    m = np.eye(4)
    m[0, :3], m[1, :3], m[2, :3], m[3, :3] = right, cam_up, -fwd, eye
    return m


class UsdSceneWriter:
    """Author ``scene.usdc`` frame by frame: :meth:`add_solid` once per solid, :meth:`add_frame`
    once per output frame, then :meth:`save`.

    Parameters
    ----------
    path : Path
        The ``.usdc`` (or ``.usda``) file.
    fps : float
        Frames per second of the clip (time code k is at k / fps s).
    n_frames : int
        Output frames (time codes 0 .. n_frames - 1).
    particle_radius : float
        R, m (the particles' width is 2R).
    camera : dict, optional
        ``position``, ``target`` (world m), ``fov_deg`` (vertical), ``width``, ``height`` (px).
    water_color, solid_color : (3,) float
        Linear RGB in [0, 1].
    """

    def __init__(self, path: str | os.PathLike, *, fps: float, n_frames: int,
                 particle_radius: float, camera: dict[str, Any] | None = None,
                 water_color: Sequence[float] = (0.05, 0.28, 0.45),
                 solid_color: Sequence[float] = (0.85, 0.45, 0.15)) -> None:
        require_usd()
        from pxr import Gf, Sdf, Usd, UsdGeom, UsdShade

        self.path = Path(path)
        self._tmp = self.path.with_name(f".{self.path.stem}.{os.getpid()}.{next(_serial)}"
                                        f".tmp{self.path.suffix}")
        # authored into the temporary file itself (a crate file is saved along the way, see
        # SAVE_EVERY) under a name no other writer uses, renamed into place by save()
        self._layer = Sdf.Layer.CreateNew(str(self._tmp))
        if self._layer is None:
            raise OSError(f"{self._tmp}: USD could not create the file")
        self._incremental = self.path.suffix == ".usdc"
        self._unsaved = 0
        self.stage = stage = Usd.Stage.Open(self._layer)
        UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.z)
        UsdGeom.SetStageMetersPerUnit(stage, 1.0)
        stage.SetTimeCodesPerSecond(float(fps))
        stage.SetFramesPerSecond(float(fps))
        stage.SetStartTimeCode(0)
        stage.SetEndTimeCode(max(int(n_frames) - 1, 0))
        world = UsdGeom.Xform.Define(stage, "/World")
        stage.SetDefaultPrim(world.GetPrim())
        stage.GetRootLayer().documentation = "vidfluid mesh: water, solids, particles, camera"
        self.radius = float(particle_radius)

        self._materials = {}
        for name, color, opacity, ior, rough in (("Water", water_color, 0.35, 1.33, 0.05),
                                                 ("Solid", solid_color, 1.0, 1.5, 0.6)):
            mat = UsdShade.Material.Define(stage, f"/World/Looks/{name}")
            shader = UsdShade.Shader.Define(stage, f"/World/Looks/{name}/PreviewSurface")
            shader.CreateIdAttr("UsdPreviewSurface")
            shader.CreateInput("diffuseColor", Sdf.ValueTypeNames.Color3f).Set(
                Gf.Vec3f(*map(float, color)))
            shader.CreateInput("opacity", Sdf.ValueTypeNames.Float).Set(float(opacity))
            shader.CreateInput("ior", Sdf.ValueTypeNames.Float).Set(float(ior))
            shader.CreateInput("roughness", Sdf.ValueTypeNames.Float).Set(float(rough))
            mat.CreateSurfaceOutput().ConnectToSource(shader.ConnectableAPI(), "surface")
            self._materials[name] = mat

        self.water = UsdGeom.Mesh.Define(stage, "/World/Water")
        self._bind(self.water, "Water", water_color)
        self.water.CreateNormalsAttr()
        self.water.SetNormalsInterpolation(UsdGeom.Tokens.vertex)

        self.particles = UsdGeom.Points.Define(stage, "/World/Particles")
        self.particles.CreateWidthsAttr(_float_array([2.0 * self.radius]))
        self.particles.SetWidthsInterpolation(UsdGeom.Tokens.constant)
        self._origin = UsdGeom.PrimvarsAPI(self.particles).CreatePrimvar(
            "origin", Sdf.ValueTypeNames.IntArray, UsdGeom.Tokens.vertex)
        self._origin.GetAttr().SetDocumentation(
            "0 simulated/matched, 1 taken from the video, 2 kept splash (SIM.h5 origin)")
        UsdGeom.Scope.Define(stage, "/World/Solids")

        if camera is not None:
            cam = UsdGeom.Camera.Define(stage, "/World/Camera")
            fov = math.radians(float(camera["fov_deg"]))
            aspect = float(camera["width"]) / float(camera["height"])
            cam.CreateProjectionAttr(UsdGeom.Tokens.perspective)
            cam.CreateVerticalApertureAttr(APERTURE)
            cam.CreateHorizontalApertureAttr(APERTURE * aspect)
            cam.CreateFocalLengthAttr(0.5 * APERTURE / math.tan(0.5 * fov))
            cam.CreateClippingRangeAttr(Gf.Vec2f(0.001, 1000.0))
            m = camera_matrix(camera["position"], camera["target"])
            cam.AddTransformOp().Set(Gf.Matrix4d(*m.ravel().tolist()))

    def _bind(self, gprim, material: str, color: Sequence[float]) -> None:
        from pxr import Gf, UsdShade
        gprim.CreateDisplayColorAttr([Gf.Vec3f(*map(float, color))])
        gprim.CreateSubdivisionSchemeAttr("none")  # a triangle mesh, not a subdivision cage
        UsdShade.MaterialBindingAPI.Apply(gprim.GetPrim()).Bind(self._materials[material])

    def add_solid(self, name: str, vertices: np.ndarray, faces: np.ndarray,
                  normals: np.ndarray, positions: np.ndarray, orientations: np.ndarray, *,
                  color: Sequence[float], flat: bool = False) -> None:
        """One solid: its body-frame mesh and its pose per frame.

        Parameters
        ----------
        name : str
            Letters, digits, ``_`` and ``-`` (``-`` becomes ``_`` in the prim name, a leading
            digit gets a ``_`` before it, a clash a ``_N`` after it; the name itself is kept in
            the prim's ``customData["vidfluid:name"]``).
        vertices : (V, 3) float
            Body frame, m (offsets from the centre of mass).
        faces : (T, 3) int
            Outward (counter-clockwise seen from outside) triangles.
        normals : (V, 3) float
            Unit vertex normals; ignored when ``flat`` (face normals are authored instead,
            face-varying, so a box's edges stay crisp).
        positions : (F, 3) float
            Centre of mass per frame, world m.
        orientations : (F, 4) float
            Unit quaternion (w, x, y, z), body to world, per frame.
        color : (3,) float
            Linear RGB.
        flat : bool
            Shade with face normals.
        """
        from pxr import Gf, UsdGeom

        prim_name = name.replace("-", "_")
        if prim_name[:1].isdigit():
            prim_name = f"_{prim_name}"
        base, n = prim_name, 1
        while self.stage.GetPrimAtPath(f"/World/Solids/{prim_name}"):  # "a-b" beside "a_b"
            prim_name, n = f"{base}_{n}", n + 1
        mesh = UsdGeom.Mesh.Define(self.stage, f"/World/Solids/{prim_name}")
        mesh.GetPrim().SetCustomDataByKey("vidfluid:name", name)
        self._bind(mesh, "Solid", color)
        vertices = np.asarray(vertices, np.float64)
        faces = np.asarray(faces, np.int64).reshape(-1, 3)
        mesh.CreatePointsAttr(_vec3f(vertices))
        mesh.CreateFaceVertexCountsAttr(_ints(np.full(len(faces), 3)))
        mesh.CreateFaceVertexIndicesAttr(_ints(faces))
        mesh.CreateExtentAttr(_extent(vertices))
        if flat:
            tri = vertices[faces]
            fn = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
            fn /= np.maximum(np.linalg.norm(fn, axis=1, keepdims=True), 1e-30)
            mesh.CreateNormalsAttr(_vec3f(np.repeat(fn, 3, axis=0)))
            mesh.SetNormalsInterpolation(UsdGeom.Tokens.faceVarying)
        else:
            mesh.CreateNormalsAttr(_vec3f(normals))
            mesh.SetNormalsInterpolation(UsdGeom.Tokens.vertex)
        translate = mesh.AddTranslateOp(UsdGeom.XformOp.PrecisionDouble)
        orient = mesh.AddOrientOp(UsdGeom.XformOp.PrecisionDouble)
        positions = np.asarray(positions, np.float64).reshape(-1, 3)
        orientations = np.asarray(orientations, np.float64).reshape(-1, 4)
        for k, (p, q) in enumerate(zip(positions, orientations)):
            translate.Set(Gf.Vec3d(*p.tolist()), k)
            q = q / np.linalg.norm(q)
            orient.Set(Gf.Quatd(float(q[0]), Gf.Vec3d(*q[1:].tolist())), k)

    def add_frame(self, k: int, *, water_vertices: np.ndarray, water_faces: np.ndarray,
                  water_normals: np.ndarray, water_velocity: np.ndarray,
                  particles: np.ndarray, particle_velocity: np.ndarray,
                  origin: np.ndarray) -> None:
        """Time code ``k``: the water mesh and the particles of output frame k.

        Parameters
        ----------
        k : int
            Output frame (time code).
        water_vertices, water_normals, water_velocity : (V, 3) float
            World m, unit normals, m/s.
        water_faces : (T, 3) int
            Outward triangles.
        particles, particle_velocity : (N, 3) float
            World m, m/s.
        origin : (N,) int
            SIM.h5 ``origin`` (0 simulated, 1 from the video, 2 kept splash).
        """
        from pxr import Sdf
        with Sdf.ChangeBlock():  # one change notice for the frame's ten values, not ten
            self._author_frame(k, water_vertices, water_faces, water_normals, water_velocity,
                               particles, particle_velocity, origin)
        self._unsaved += 1
        if self._incremental and self._unsaved >= SAVE_EVERY:
            self._save_layer()
            self._unsaved = 0

    def _save_layer(self) -> None:
        if not self._layer.Save():
            raise OSError(f"{self.path}: USD could not write the file")

    def _author_frame(self, k, water_vertices, water_faces, water_normals, water_velocity,
                      particles, particle_velocity, origin) -> None:
        w = self.water
        w.GetPointsAttr().Set(_vec3f(water_vertices), k)
        w.GetFaceVertexCountsAttr().Set(_ints(np.full(len(water_faces), 3, np.int32)), k)
        w.GetFaceVertexIndicesAttr().Set(_ints(water_faces), k)
        w.GetNormalsAttr().Set(_vec3f(water_normals), k)
        w.GetVelocitiesAttr().Set(_vec3f(water_velocity), k)
        w.GetExtentAttr().Set(_extent(water_vertices), k)
        p = self.particles
        p.GetPointsAttr().Set(_vec3f(particles), k)
        p.GetVelocitiesAttr().Set(_vec3f(particle_velocity), k)
        p.GetExtentAttr().Set(_extent(particles, self.radius), k)
        self._origin.Set(_ints(origin), k)

    def save(self) -> Path:
        """Write the file and rename it into place; returns its path."""
        try:
            self._save_layer()
            os.replace(self._tmp, self.path)
        finally:
            self._tmp.unlink(missing_ok=True)
        return self.path

    def discard(self) -> None:
        """Drop the temporary file (after a failure)."""
        self._tmp.unlink(missing_ok=True)


def _float_array(values: Sequence[float]):
    from pxr import Vt
    return Vt.FloatArray([float(v) for v in values])


class UsdSceneProcess:
    """:class:`UsdSceneWriter` in a child process, beside the ``mesh`` stage's loop.

    Why a process: written in the stage's own process, the USD file cost the demo's stage about
    a fifth of its time (the ``pxr`` import ~0.1-0.15 s, the vertex velocities ~0.1 s, USD's
    element-by-element array copies ~0.1 s, the crate file ~0.1 s), all of it holding the GIL,
    so a thread could not overlap it, while the stage keeps about one of the 2 cores busy.

    The child is forked where the platform forks (Linux), so it starts with the stage's
    modules and numba's compiled kernels already loaded (a fresh interpreter as the writer
    spent 1.2-1.5 s of CPU a run, against 0.65-0.79 s forked: the imports and numba's start)
    and imports only ``pxr``; it uses no thread,
    HDF5 handle or lock of the parent. Per frame the stage sends the frame index and the
    particles it read from SIM.h5 (positions, velocities, origins: ~0.2 MB through a pipe
    widened to 1 MB, so the stage does not wait for a busy child); the child reads the water
    from the ``fluid_%05d.ply`` the stage has just written (:func:`.meshdir.read_ply`: the very
    arrays :func:`.meshdir.write_ply` got), computes the vertex velocities
    (:func:`vidfluid_cli.surface.velocity.vertex_velocity`) and authors the frame. The stage
    pays the fork, the pipe and, at :meth:`save`, what the child has left: the last frames and
    the last save (:data:`SAVE_EVERY`).

    Parameters
    ----------
    path : Path
        The ``.usdc`` file; the PLY files are read from its folder.
    kernel_radius : float
        h of the vertex velocities' kernel, m (the surface field's).
    **writer_args
        :class:`UsdSceneWriter`'s keyword arguments (``fps``, ``n_frames``, ...).
    """

    def __init__(self, path: str | os.PathLike, *, kernel_radius: float,
                 **writer_args: Any) -> None:
        require_usd()
        self.path = Path(path)
        self.cpu_seconds: float | None = None
        self._proc = self._local = None
        self._pending: list[tuple[str, dict[str, Any]]] = []
        self._send("init", dict(path=str(self.path), kernel_radius=float(kernel_radius),
                                **writer_args))

    def _start(self) -> None:
        """Fork (or spawn) the child and hand it the calls made so far.

        Called by the first :meth:`add_frame`: by then the stage has loaded numba and its
        kernels for the frame, which the forked child inherits with the two kernels of the
        vertex velocities, loaded here first (a child that loaded them itself spent ~0.4 s more
        CPU starting numba: 1.2 s against 0.8 s, demo, load 5).
        """
        import multiprocessing

        if multiprocessing.current_process().daemon:
            # a daemonic process may not have children: write in this process instead
            self._local = _Calls()
            for op, args in self._pending:
                self._local(op, args)
            self._pending = []
            return
        fork = "fork" in multiprocessing.get_all_start_methods()
        if fork:
            from ..surface.velocity import vertex_velocity
            one = np.zeros((1, 3))
            vertex_velocity(one, one, one, kernel_radius=1.0)
        ctx = multiprocessing.get_context("fork" if fork else "spawn")
        calls_in, self._calls = ctx.Pipe(duplex=False)
        self._replies, reply_out = ctx.Pipe(duplex=False)
        _widen_pipe(self._calls.fileno())
        self._proc = ctx.Process(target=_serve, args=(calls_in, reply_out, self._calls),
                                 name="vidfluid-usd", daemon=True)
        # the stage's objects frozen out of the child's garbage collector: its collections
        # would touch every inherited page and copy it (copy-on-write); measured on the demo,
        # the child's CPU 0.73-0.76 -> 0.65-0.70 s, its minor page faults 37-39k -> 15-27k
        gc.freeze()
        try:
            self._proc.start()
        finally:
            gc.unfreeze()
        calls_in.close()
        reply_out.close()
        pending, self._pending = self._pending, []
        for op, args in pending:
            self._send(op, args)

    def _send(self, op: str, args: dict[str, Any]) -> None:
        if self._local is not None:
            self._local(op, args)
            return
        if self._proc is None:
            self._pending.append((op, args))
            return
        try:
            self._calls.send((op, args))
        except OSError:  # the child is gone: say why
            self._fail()

    def add_solid(self, name: str, vertices: np.ndarray, faces: np.ndarray,
                  normals: np.ndarray, positions: np.ndarray, orientations: np.ndarray, *,
                  color: Sequence[float], flat: bool = False) -> None:
        """:meth:`UsdSceneWriter.add_solid`, in the child (a few kB: the body mesh, the poses)."""
        self._send("add_solid", dict(name=name, vertices=np.asarray(vertices),
                                     faces=np.asarray(faces), normals=np.asarray(normals),
                                     positions=np.asarray(positions),
                                     orientations=np.asarray(orientations),
                                     color=tuple(map(float, color)), flat=bool(flat)))

    def add_frame(self, k: int, *, particles: np.ndarray, particle_velocity: np.ndarray,
                  origin: np.ndarray) -> None:
        """Frame ``k``: the water from ``fluid_%05d.ply`` (written by now), the particles given.

        Parameters
        ----------
        k : int
            Output frame (time code).
        particles, particle_velocity : (N, 3) float32
            World m, m/s (as SIM.h5 stores them).
        origin : (N,) int
            SIM.h5 ``origin``.
        """
        if self._proc is None and self._local is None:
            self._start()
        self._send("add_frame", dict(k=int(k), particles=np.asarray(particles),
                                     particle_velocity=np.asarray(particle_velocity),
                                     origin=np.asarray(origin)))

    def save(self) -> Path:
        """Wait for the child to write the file (renamed into place); returns its path.

        Raises
        ------
        RunFailure
            The child failed; the message quotes its error.
        """
        if self._proc is None and self._local is None:
            self._start()
        if self._local is not None:
            self._local("save", {})
            self.cpu_seconds = 0.0  # spent in this process, inside timing_s.usd
            return self.path
        self._send("save", {})
        self._calls.close()
        reply = self._reply()
        self._proc.join()
        if reply[0] != "ok":
            self._fail(reply)
        self._replies.close()
        self.cpu_seconds = float(reply[1])
        return self.path

    def _reply(self) -> tuple[str, Any]:
        try:
            return self._replies.recv()
        except (EOFError, OSError):
            return ("error", "it ended without a word")

    def _fail(self, reply: tuple[str, Any] | None = None) -> None:
        if reply is None:
            self._proc.join(5.0)
            reply = self._reply() if self._replies.poll(0) else ("error", "it ended")
        self.discard()
        raise RunFailure(f"{self.path.name}: the USD writer process failed (exit "
                         f"{self._proc.exitcode}): {reply[1]}")

    def discard(self) -> None:
        """Stop the child and drop its temporary file (after a failure)."""
        if self._local is not None:
            self._local.discard()
        elif self._proc is not None:
            if self._proc.is_alive():
                self._proc.kill()
            self._proc.join()
            for conn in (self._calls, self._replies):
                conn.close()
        for tmp in self.path.parent.glob(f".{self.path.stem}.*.tmp{self.path.suffix}"):
            tmp.unlink(missing_ok=True)


def _widen_pipe(fd: int, size: int = 1 << 20) -> None:
    """Give a pipe a 1 MB buffer (Linux's default limit; 64 kB otherwise), where Linux allows."""
    try:
        import fcntl
        fcntl.fcntl(fd, getattr(fcntl, "F_SETPIPE_SZ", 1031), size)
    except (ImportError, OSError):
        pass  # another system, or a lower limit: the sender waits a little more


class _Calls:
    """What the writer process does with each call: ``init`` makes the writer, ``add_solid``
    and ``add_frame`` author (the water from the frame's PLY file, its vertex velocities from
    the particles), ``save`` writes the file."""

    def __init__(self) -> None:
        self.writer: UsdSceneWriter | None = None
        self.kernel = 0.0

    def __call__(self, op: str, args: dict[str, Any]) -> None:
        from .meshdir import read_ply
        from ..surface.velocity import vertex_velocity

        if op == "init":
            self.kernel = args.pop("kernel_radius")
            self.writer = UsdSceneWriter(args.pop("path"), **args)
        elif op == "add_solid":
            self.writer.add_solid(**args)
        elif op == "add_frame":
            k = args.pop("k")
            verts, faces, normals = read_ply(self.writer.path.with_name(f"fluid_{k:05d}.ply"))
            pos = args["particles"]
            self.writer.add_frame(k, water_vertices=verts, water_faces=faces,
                                  water_normals=normals,
                                  water_velocity=vertex_velocity(
                                      verts, pos.astype(np.float64), args["particle_velocity"],
                                      kernel_radius=self.kernel), **args)
        elif op == "save":
            self.writer.save()
        else:
            raise ValueError(f"unknown call {op!r}")

    def discard(self) -> None:
        if self.writer is not None:
            self.writer.discard()


def _serve(calls, replies, parent_end) -> None:
    """The child of :class:`UsdSceneProcess`: ``(op, args)`` calls on ``calls`` (see
    :class:`_Calls`); ``save`` answers ``("ok", cpu_seconds)``, any error ``("error", text)``.
    """
    if parent_end is not None:
        parent_end.close()  # a forked child holds the stage's end too: EOF needs it closed
    handle = _Calls()
    try:
        while True:
            op, args = calls.recv()
            handle(op, args)
            if op == "save":
                replies.send(("ok", time.process_time()))
                return
    except BaseException as e:  # noqa: BLE001 - every failure goes back to the stage
        handle.discard()
        try:
            replies.send(("error", f"{type(e).__name__}: {e}"))
        except OSError:
            pass  # the stage is gone
        raise SystemExit(1)
