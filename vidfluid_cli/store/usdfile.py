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
crate format) and renamed into place when complete.
"""
from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from ..errors import ConfigError

#: the install hint every "no USD library" message gives
INSTALL_HINT = "pip install 'vidfluid[usd]' (the usd-core package)"

#: vertical aperture of the exported camera, in USD's lens units; only its ratio to the focal
#: length matters (it fixes the field of view)
APERTURE = 24.0


def require_usd(where: str = "mesh.usd") -> Any:
    """The ``pxr`` package, or a one-line :class:`ConfigError` (exit 2) saying how to get it."""
    try:
        import pxr  # noqa: F401
        from pxr import Usd  # noqa: F401
    except ImportError:
        raise ConfigError(f"{where}: writing USD needs the USD Python library: "
                          f"{INSTALL_HINT}") from None
    return pxr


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
        self._tmp = self.path.with_name(f".{self.path.stem}.{os.getpid()}.tmp{self.path.suffix}")
        # authored in memory (an anonymous layer: nothing registered under the file's name, so
        # a second export in the same process starts clean) and exported once in save()
        self.stage = stage = Usd.Stage.Open(Sdf.Layer.CreateAnonymous(".usdc"))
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
            if not self.stage.GetRootLayer().Export(str(self._tmp)):
                raise OSError(f"{self.path}: USD could not write the file")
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
