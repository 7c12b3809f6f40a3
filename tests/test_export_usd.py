"""``vidfluid mesh --usd``: scene.usdc read back with USD's own Python API.

The demo (configs/demo.yaml on the built-in clip, cut to 4 frames) is meshed by the CLI as a user
runs it; the file must hold what the PLY files and SIM.h5 hold, frame by frame: the water's
points and faces, the crate's body mesh moved by its time-sampled rigid transform, the particles
with their velocity and origin, the preview camera, metres, Z up, the clip's frame rate, and pass
USD's validators.
"""
from __future__ import annotations

import json
import sys

import h5py
import numpy as np
import pytest
import trimesh

from vidfluid_cli.surface.velocity import vertex_velocity

from conftest import assert_one_line_error

pxr = pytest.importorskip("pxr", reason="usd-core is not installed (pip install 'vidfluid[usd]')")
from pxr import Gf, Usd, UsdGeom  # noqa: E402


def _validation_errors(stage) -> list[str]:
    """Every error USD's registered validators find (what ``usdchecker`` runs)."""
    from pxr import UsdValidation
    validators = UsdValidation.ValidationRegistry().GetOrLoadAllValidators()
    assert len(validators) > 10  # the validator plugins loaded
    return [e.GetErrorAsString() for e in UsdValidation.ValidationContext(validators)
            .Validate(stage) if e.GetType() == UsdValidation.ValidationErrorType.Error]


@pytest.fixture(scope="module")
def exported(demo_chain, tmp_path_factory):
    out = tmp_path_factory.mktemp("usd") / "mesh"
    from click.testing import CliRunner
    from vidfluid_cli.cli.main import cli
    res = CliRunner().invoke(cli, ["mesh", str(demo_chain["SIM.h5"]), "-o", str(out),
                                   "--config", str(demo_chain["config"]), "--usd"],
                             catch_exceptions=False)
    assert res.exit_code == 0, res.output
    return out, Usd.Stage.Open(str(out / "scene.usdc"))


def test_stage_metadata_and_validators(exported, demo_chain):
    out, stage = exported
    with h5py.File(demo_chain["SIM.h5"]) as f:
        fps, frames = float(f.attrs["fps"]), len(f["time"])
    assert UsdGeom.GetStageUpAxis(stage) == UsdGeom.Tokens.z
    assert UsdGeom.GetStageMetersPerUnit(stage) == 1.0
    assert stage.GetTimeCodesPerSecond() == fps == stage.GetFramesPerSecond() == 25.0
    assert (stage.GetStartTimeCode(), stage.GetEndTimeCode()) == (0, frames - 1)
    assert stage.GetDefaultPrim().GetPath() == "/World"
    assert _validation_errors(stage) == []
    assert json.loads((out / "manifest.json").read_text())["usd"] == "scene.usdc"


def test_validators_report_a_broken_stage(tmp_path):
    """The validator run above can fail: a stage without units or up axis is reported."""
    stage = Usd.Stage.CreateNew(str(tmp_path / "bad.usda"))
    stage.SetDefaultPrim(UsdGeom.Xform.Define(stage, "/World").GetPrim())
    UsdGeom.Mesh.Define(stage, "/World/M")
    errors = _validation_errors(stage)
    assert any("metersPerUnit" in e or "upAxis" in e for e in errors), errors


def test_water_frame_by_frame_is_the_ply(exported, demo_chain):
    """Every time code's water mesh is that frame's PLY: points, faces, normals, bounds."""
    out, stage = exported
    water = UsdGeom.Mesh(stage.GetPrimAtPath("/World/Water"))
    frames = json.loads((out / "manifest.json").read_text())["frames"]
    for attr in (water.GetPointsAttr(), water.GetFaceVertexIndicesAttr(),
                 water.GetFaceVertexCountsAttr(), water.GetNormalsAttr(),
                 water.GetVelocitiesAttr(), water.GetExtentAttr()):
        assert attr.GetTimeSamples() == list(map(float, range(frames))), attr.GetName()
    assert water.GetSubdivisionSchemeAttr().Get() == "none"
    bounds = []
    with h5py.File(demo_chain["SIM.h5"]) as f:
        off = f["frame_offsets"][...]
        for k in range(frames):
            ply = trimesh.load(out / f"fluid_{k:05d}.ply", process=False)
            pts = np.asarray(water.GetPointsAttr().Get(k))
            assert len(pts) == len(ply.vertices) > 1000
            np.testing.assert_allclose(pts, ply.vertices, atol=1e-6)
            idx = np.asarray(water.GetFaceVertexIndicesAttr().Get(k)).reshape(-1, 3)
            np.testing.assert_array_equal(idx, ply.faces)
            assert set(np.asarray(water.GetFaceVertexCountsAttr().Get(k))) == {3}
            assert len(water.GetNormalsAttr().Get(k)) == len(pts)
            ext = np.asarray(water.GetExtentAttr().Get(k))
            np.testing.assert_allclose(ext, ply.bounds, atol=1e-6)
            bounds.append(ext)
            # the velocity primvar is the particles' velocity carried to the vertices
            sl = slice(off[k], off[k + 1])
            want = vertex_velocity(ply.vertices, f["position"][sl], f["velocity"][sl],
                                   kernel_radius=3 * float(f.attrs["particle_radius"]))
            np.testing.assert_allclose(np.asarray(water.GetVelocitiesAttr().Get(k)), want,
                                       atol=1e-6)
    # the water moves: the surface's top changes between the frames
    assert np.ptp([b[1][2] for b in bounds]) > 1e-4


def test_crate_is_one_mesh_under_a_time_sampled_rigid_transform(exported, demo_chain):
    out, stage = exported
    crate = UsdGeom.Mesh(stage.GetPrimAtPath("/World/Solids/crate"))
    assert crate, [p.GetPath() for p in stage.Traverse()]
    assert crate.GetPointsAttr().GetNumTimeSamples() == 0  # authored once, in the body frame
    ops = crate.GetOrderedXformOps()
    assert [op.GetOpType() for op in ops] == [UsdGeom.XformOp.TypeTranslate,
                                              UsdGeom.XformOp.TypeOrient]
    with h5py.File(demo_chain["SIM.h5"]) as f:
        pos = f["solids/crate/position"][...]
        quat = f["solids/crate/orientation"][...]
    frames = len(pos)
    assert [op.GetNumTimeSamples() for op in ops] == [frames, frames]
    body = np.asarray(crate.GetPointsAttr().Get(), np.float64)
    cache = UsdGeom.XformCache()
    for k in range(frames):
        cache.SetTime(Usd.TimeCode(k))
        m = np.array(cache.GetLocalToWorldTransform(crate.GetPrim()))  # row-vector convention
        world = body @ m[:3, :3] + m[3, :3]
        ply = trimesh.load(out / f"crate_{k:05d}.ply", process=False)
        np.testing.assert_allclose(world, ply.vertices, atol=1e-5)
        np.testing.assert_allclose(np.array(ops[0].Get(k)), pos[k], atol=1e-12)
        q = ops[1].Get(k)
        np.testing.assert_allclose([q.GetReal(), *q.GetImaginary()], quat[k], atol=1e-9)
    # the crate falls into the water over these frames
    assert pos[0, 2] - pos[-1, 2] > 0.01
    # world-space bounds per frame through USD's own bounding-box computation
    bbox = UsdGeom.BBoxCache(Usd.TimeCode(frames - 1), [UsdGeom.Tokens.default_])
    lo = np.array(bbox.ComputeWorldBound(crate.GetPrim()).ComputeAlignedRange().GetMin())
    ply = trimesh.load(out / f"crate_{frames - 1:05d}.ply", process=False)
    np.testing.assert_allclose(lo, ply.bounds[0], atol=1e-5)


def test_particles_with_velocity_and_origin(exported, demo_chain):
    out, stage = exported
    pts = UsdGeom.Points(stage.GetPrimAtPath("/World/Particles"))
    origin = UsdGeom.PrimvarsAPI(pts).GetPrimvar("origin")
    assert origin.GetInterpolation() == UsdGeom.Tokens.vertex
    with h5py.File(demo_chain["SIM.h5"]) as f:
        off = f["frame_offsets"][...]
        radius = float(f.attrs["particle_radius"])
        assert pts.GetPointsAttr().GetNumTimeSamples() == len(off) - 1
        for k in range(len(off) - 1):
            sl = slice(off[k], off[k + 1])
            np.testing.assert_allclose(np.asarray(pts.GetPointsAttr().Get(k)), f["position"][sl],
                                       atol=1e-6)
            np.testing.assert_allclose(np.asarray(pts.GetVelocitiesAttr().Get(k)),
                                       f["velocity"][sl], atol=1e-6)
            np.testing.assert_array_equal(np.asarray(origin.Get(k)), f["origin"][sl])
        # frames after the first hold particles taken from the video by the correction
        assert set(np.unique(f["origin"][off[1]:])) >= {0, 1}
    assert list(pts.GetWidthsAttr().Get()) == pytest.approx([2 * radius])


def test_camera_is_the_preview_camera(exported):
    out, stage = exported
    manifest = json.loads((out / "manifest.json").read_text())
    cam = UsdGeom.Camera(stage.GetPrimAtPath("/World/Camera"))
    gf = cam.GetCamera(Usd.TimeCode.Default())
    np.testing.assert_allclose(np.array(gf.transform.ExtractTranslation()),
                               manifest["camera"]["position"], atol=1e-9)
    assert gf.GetFieldOfView(Gf.Camera.FOVVertical) == pytest.approx(  # degrees
        manifest["camera"]["fov_deg"])
    # it looks at the target: the target projects onto the image centre
    view = gf.frustum.ComputeViewMatrix()
    tgt = view.Transform(Gf.Vec3d(*manifest["camera"]["target"]))
    assert abs(tgt[0]) < 1e-9 and abs(tgt[1]) < 1e-9 and tgt[2] < 0


def test_vertex_velocity_is_the_kernel_average():
    rng = np.random.default_rng(3)
    p = rng.random((500, 3))
    # a uniform flow is carried exactly, at any point within reach of a particle
    v = np.tile([0.1, -0.2, 0.3], (500, 1))
    x = rng.random((50, 3)) * 0.6 + 0.2
    np.testing.assert_allclose(vertex_velocity(x, p, v, kernel_radius=0.2), v[:50], rtol=1e-6)
    # a linear flow exactly inside a lattice (the node averages of a symmetric neighbourhood are
    # the flow at the node, and trilinear interpolation of a linear field is the field)
    g = np.arange(0.0, 1.0001, 0.06)  # on the nodes (spacing h/2, from the lowest corner - h)
    lat = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)
    a = np.array([[0.3, -0.1, 0.0], [0.2, 0.5, 0.1], [0.0, 0.4, -0.2]])
    x = rng.random((200, 3)) * 0.4 + 0.3
    np.testing.assert_allclose(vertex_velocity(x, lat, lat @ a.T, kernel_radius=0.12),
                               x @ a.T, atol=1e-6)
    # a smooth non-linear flow: near the per-point kernel average over every particle, computed
    # here by brute force (the node grid smooths it by about a node spacing, h/2)
    p = rng.random((4000, 3))
    flow = np.stack([np.sin(4 * p[:, 1]), np.cos(3 * p[:, 0]), p[:, 2] ** 2], axis=1)
    h = 0.12
    w = np.clip(1 - (np.linalg.norm(x[:, None] - p[None], axis=2) / h) ** 2, 0, None) ** 3
    exact = (w @ flow) / w.sum(1, keepdims=True)
    got = vertex_velocity(x, p, flow, kernel_radius=h)
    rms = np.sqrt(np.mean(np.sum((got - exact) ** 2, axis=1)))
    assert rms < 0.05 * np.sqrt(np.mean(np.sum(exact ** 2, axis=1))), rms
    # a vertex beyond the kernel takes its nearest particle's velocity
    far = vertex_velocity([[5.0, 5, 5]], p, flow, kernel_radius=0.1)
    np.testing.assert_allclose(far[0], flow[np.argmin(np.linalg.norm(p - 5.0, axis=1))],
                               rtol=1e-6)


def test_usd_without_usd_core_is_a_one_line_error(demo_chain, tmp_path, invoke, monkeypatch):
    monkeypatch.setitem(sys.modules, "pxr", None)  # `import pxr` now raises ImportError
    out = tmp_path / "mesh"
    res = invoke("mesh", demo_chain["SIM.h5"], "-o", out, "--usd", "--no-render")
    assert_one_line_error(res, "mesh.usd", "vidfluid[usd]")
    assert not out.exists()


def test_a_failing_usd_writer_process_is_exit_1_quoting_it(demo_chain, tmp_path, invoke,
                                                            monkeypatch):
    """The file is written by a child process (store/usdfile.py, UsdSceneProcess): when it
    fails, the stage fails with its error in one line, and leaves no OUTDIR and no process."""
    import multiprocessing
    from vidfluid_cli.store import meshdir

    def broken(path):
        raise ValueError(f"{path}: cannot read this")
    monkeypatch.setattr(meshdir, "read_ply", broken)  # the forked writer inherits it
    if multiprocessing.get_start_method() != "fork":
        pytest.skip("the writer process is not forked here: a patch would not reach it")
    out = tmp_path / "mesh"
    res = invoke("mesh", demo_chain["SIM.h5"], "-o", out, "--config", demo_chain["config"],
                 "--usd", "--no-render")
    assert res.exit_code == 1, res.output
    err = res.stderr.strip().splitlines()[-1]  # after the stage's progress lines
    assert err.startswith("vidfluid: error: scene.usdc: the USD writer process failed"), err
    assert "ValueError" in err and "cannot read this" in err and "Traceback" not in res.stderr
    assert not out.exists()
    assert not multiprocessing.active_children()


def _write_two_frames(folder):
    """UsdSceneProcess driven by hand: two frames of a random mesh and particles."""
    from vidfluid_cli.store.meshdir import write_ply
    from vidfluid_cli.store.usdfile import UsdSceneProcess
    rng = np.random.default_rng(0)
    w = UsdSceneProcess(folder / "scene.usdc", kernel_radius=0.3, fps=10.0, n_frames=2,
                        particle_radius=0.01)
    for k in range(2):
        v = rng.random((30, 3)).astype(np.float32)
        write_ply(folder / f"fluid_{k:05d}.ply", v, rng.integers(0, 30, (20, 3)), v)
        p = rng.random((50, 3)).astype(np.float32)
        w.add_frame(k, particles=p, particle_velocity=p, origin=np.full(50, 2, np.uint8))
    w.save()
    return w.cpu_seconds


def test_writer_in_a_daemonic_process_writes_in_that_process(tmp_path):
    """A daemonic process (a multiprocessing pool's worker) may not start children: the file is
    then written in that process, the same file."""
    import multiprocessing
    with multiprocessing.get_context("fork").Pool(1) as pool:
        cpu = pool.apply(_write_two_frames, (tmp_path,))
    assert cpu == 0.0  # no writer process: its CPU is the caller's
    stage = Usd.Stage.Open(str(tmp_path / "scene.usdc"))
    assert stage.GetPrimAtPath("/World/Water").GetAttribute("points").GetTimeSamples() == [0, 1]
    origin = stage.GetPrimAtPath("/World/Particles").GetAttribute("primvars:origin").Get(1)
    assert list(origin) == [2] * 50
    assert sorted(p.name for p in tmp_path.iterdir()) == ["fluid_00000.ply", "fluid_00001.ply",
                                                         "scene.usdc"]


def test_solid_names_usd_cannot_spell(tmp_path):
    """Names the scene allows but USD prim names do not ('-', a leading digit) still export, each
    to its own prim, with the original name kept."""
    from vidfluid_cli.store.usdfile import UsdSceneWriter
    from vidfluid_cli.surface.solids import box_mesh
    w = UsdSceneWriter(tmp_path / "s.usdc", fps=10.0, n_frames=2, particle_radius=0.01)
    box = box_mesh(np.array([0.1, 0.1, 0.1]))
    for name in ("a-b", "a_b", "2nd"):
        w.add_solid(name, box.vertices, box.faces, box.normals, np.zeros((2, 3)),
                    np.tile([1.0, 0, 0, 0], (2, 1)), color=(1, 0, 0), flat=True)
    w.save()
    stage = Usd.Stage.Open(str(tmp_path / "s.usdc"))
    kids = stage.GetPrimAtPath("/World/Solids").GetChildren()
    assert sorted(p.GetCustomDataByKey("vidfluid:name") for p in kids) == ["2nd", "a-b", "a_b"]
    assert len({p.GetPath() for p in kids}) == 3
    assert not list(tmp_path.glob(".*tmp*"))  # the temporary file was renamed into place
