"""Runs INSIDE Blender (``blender -b --factory-startup --python THIS -- JOB.json``): renders the
mesh stage's PLY files with Cycles on the CPU, one PNG per frame.

Not imported by vidfluid itself (``bpy`` exists only in Blender's Python); the mesh stage's
``--renderer blender`` (:mod:`vidfluid_cli.io.blender`) writes the job and runs Blender on this
file. Only the standard library and Blender's own modules are used: Debian's Blender has no numpy.

JOB.json (paths relative to its folder)::

    {"frames": [{"index": 0, "output": "frames/00000.png",
                 "meshes": [{"file": "fluid_00000.ply", "material": "water"},
                            {"file": "crate_00000.ply", "material": "solid", "flat": true}]}],
     "camera": {"position": [x, y, z], "target": [x, y, z], "fov_deg": 60},
     "width": 640, "height": 360, "samples": 32, "sun": [x, y, z] (toward the sun),
     "water_color": [r, g, b], "solid_color": [r, g, b]}

The scene: the water a glass-like principled BSDF (IOR 1.33, full transmission, tinted with the
water colour), the solids a rough principled BSDF of their colour, a sand-coloured ground plane
under the water's bed, a physical (Nishita) sky for the ambient light and the reflections plus a
sun lamp in the same direction for the shadows, Filmic tone mapping.

Prints ``vidfluid-blender: frame K SECONDS`` per rendered frame (the driver parses it for its
progress bar and timings) and exits non-zero on any error (``--python-exit-code``).
"""
import json
import math
import sys
import time
from pathlib import Path

import bpy
from mathutils import Matrix, Vector

#: the ground plane under the water's bed, a display colour
SAND = (0.76, 0.70, 0.60)


def _input(node, *names):
    """The first of ``names`` among a node's inputs (they were renamed in Blender 4.0)."""
    for name in names:
        if name in node.inputs:
            return node.inputs[name]
    return None


def _set(node, value, *names):
    sock = _input(node, *names)
    if sock is not None:
        sock.default_value = value


def principled(name, color, *, transmission=0.0, roughness=0.5, ior=1.45):
    mat = bpy.data.materials.new(name)
    mat.use_nodes = True
    bsdf = next(n for n in mat.node_tree.nodes if n.type == "BSDF_PRINCIPLED")
    _set(bsdf, (*color, 1.0), "Base Color")
    _set(bsdf, transmission, "Transmission", "Transmission Weight")
    _set(bsdf, roughness, "Roughness")
    _set(bsdf, ior, "IOR")
    return mat


def linear(color):
    """sRGB display values to linear: vidfluid's preview draws ``mesh.water_color`` and
    ``mesh.solid_color`` as display colours, so Blender's materials take them so too and the two
    renders agree in hue."""
    return tuple((c / 12.92) if c <= 0.04045 else ((c + 0.055) / 1.055) ** 2.4
                 for c in (max(0.0, min(1.0, c)) for c in color))


def water_tint(color):
    """Base colour of the glass-like water: the water colour, lightened (a transmission tint acts
    at every surface the light crosses, so the colour itself would turn the water black)."""
    return tuple(c ** 0.35 for c in linear(color))


def setup_scene(job):
    scene = bpy.context.scene
    for obj in list(bpy.data.objects):
        bpy.data.objects.remove(obj, do_unlink=True)
    scene.render.engine = "CYCLES"
    scene.cycles.device = "CPU"
    scene.cycles.samples = int(job["samples"])
    scene.cycles.use_adaptive_sampling = True
    # refraction through the water needs a few transmission bounces; caustics through a
    # smooth glass surface are pure noise at tens of samples, so they are left out
    scene.cycles.max_bounces = 8
    scene.cycles.transmission_bounces = 8
    scene.cycles.glossy_bounces = 4
    scene.cycles.diffuse_bounces = 2
    scene.cycles.caustics_reflective = False
    scene.cycles.caustics_refractive = False
    scene.cycles.blur_glossy = 1.0
    # no denoiser in Debian's build (no OpenImageDenoise): clamping the indirect light is what
    # keeps the sparkle of sky paths refracted through the water down at tens of samples
    scene.cycles.sample_clamp_indirect = 1.0
    try:
        scene.cycles.use_denoising = True
        scene.cycles.denoiser = "OPENIMAGEDENOISE"
    except (AttributeError, TypeError):  # a build without OpenImageDenoise
        scene.cycles.use_denoising = False
    scene.render.resolution_x = int(job["width"])
    scene.render.resolution_y = int(job["height"])
    scene.render.resolution_percentage = 100
    scene.render.image_settings.file_format = "PNG"
    scene.render.image_settings.color_mode = "RGB"
    scene.render.image_settings.color_depth = "8"
    scene.view_settings.view_transform = "Filmic"
    for look in ("Medium High Contrast", "Filmic - Medium High Contrast"):  # 3.x, 4.x names
        try:
            scene.view_settings.look = look
            break
        except TypeError:
            pass
    scene.unit_settings.system = "METRIC"
    scene.unit_settings.scale_length = 1.0

    cam = job["camera"]
    data = bpy.data.cameras.new("Camera")
    data.sensor_fit = "VERTICAL"
    data.angle_y = math.radians(float(cam["fov_deg"]))
    data.clip_start, data.clip_end = 0.001, 1000.0
    cam_obj = bpy.data.objects.new("Camera", data)
    scene.collection.objects.link(cam_obj)
    eye, target = Vector(cam["position"]), Vector(cam["target"])
    fwd = (target - eye).normalized()
    right = fwd.cross(Vector((0.0, 0.0, 1.0)))
    if right.length < 1e-9:  # straight down: any right vector will do
        right = Vector((1.0, 0.0, 0.0))
    right.normalize()
    up = right.cross(fwd)
    # Blender's camera looks down its local -Z with +Y up
    cam_obj.matrix_world = Matrix(((right.x, up.x, -fwd.x, eye.x), (right.y, up.y, -fwd.y, eye.y),
                                   (right.z, up.z, -fwd.z, eye.z), (0.0, 0.0, 0.0, 1.0)))
    scene.camera = cam_obj

    sun_dir = Vector(job["sun"]).normalized()
    world = bpy.data.worlds.new("Sky")
    world.use_nodes = True
    nodes = world.node_tree.nodes
    sky = nodes.new("ShaderNodeTexSky")
    sky.sky_type = "NISHITA"
    sky.sun_disc = False  # the sun lamp below casts the shadows, with less noise
    sky.sun_elevation = math.asin(max(-1.0, min(1.0, sun_dir.z)))
    sky.sun_rotation = math.atan2(sun_dir.x, -sun_dir.y) % (2 * math.pi)
    background = next(n for n in nodes if n.type == "BACKGROUND")
    background.inputs["Strength"].default_value = float(job.get("sky_strength", 0.15))
    world.node_tree.links.new(sky.outputs["Color"], background.inputs["Color"])
    scene.world = world

    lamp = bpy.data.lights.new("Sun", "SUN")
    lamp.energy = float(job.get("sun_strength", 2.0))  # W/m^2
    lamp.angle = math.radians(1.0)
    lamp_obj = bpy.data.objects.new("Sun", lamp)
    lamp_obj.rotation_euler = sun_dir.to_track_quat("Z", "Y").to_euler()  # emits along -Z
    scene.collection.objects.link(lamp_obj)

    return dict(water=principled("Water", water_tint(job["water_color"]), transmission=1.0,
                                 roughness=0.02, ior=1.33),
                solid=principled("Solid", linear(job["solid_color"]), roughness=0.6),
                ground=principled("Ground", linear(SAND), roughness=0.9))


def import_ply(path):
    """Import one PLY, return its object (the importer was rewritten in C++ in Blender 3.6)."""
    before = set(bpy.data.objects)
    if bpy.app.version >= (3, 6, 0):  # (hasattr is no test: operators resolve when called)
        bpy.ops.wm.ply_import(filepath=str(path))
    else:
        bpy.ops.import_mesh.ply(filepath=str(path))
    new = [o for o in bpy.data.objects if o not in before]
    return new[0] if new else None


def add_ground(bounds):
    """A sand plane 1 mm under the water's lowest point, reaching to the horizon (50 times the
    water's footprint: a nearer edge would draw a line across the sky)."""
    (x0, y0, z0), (x1, y1, z1) = bounds
    cx, cy = 0.5 * (x0 + x1), 0.5 * (y0 + y1)
    half = 25.0 * max(x1 - x0, y1 - y0, 1e-3)
    mesh = bpy.data.meshes.new("Ground")
    z = z0 - 1e-3
    mesh.from_pydata([(cx - half, cy - half, z), (cx + half, cy - half, z),
                      (cx + half, cy + half, z), (cx - half, cy + half, z)], [],
                     [(0, 1, 2, 3)])
    obj = bpy.data.objects.new("Ground", mesh)
    bpy.context.scene.collection.objects.link(obj)
    return obj


def world_bounds(obj):
    pts = [obj.matrix_world @ Vector(c) for c in obj.bound_box]
    return (tuple(min(p[i] for p in pts) for i in range(3)),
            tuple(max(p[i] for p in pts) for i in range(3)))


def main():
    job_path = Path(sys.argv[sys.argv.index("--") + 1])
    base = job_path.parent
    job = json.loads(job_path.read_text())
    materials = setup_scene(job)
    ground = None
    print(f"vidfluid-blender: Blender {bpy.app.version_string}, {len(job['frames'])} frames",
          flush=True)
    for frame in job["frames"]:
        t0 = time.perf_counter()
        imported = []
        for m in frame["meshes"]:
            obj = import_ply(base / m["file"])
            if obj is None:  # an empty mesh (no particles in this frame)
                continue
            imported.append(obj)
            mesh = obj.data
            flat = bool(m.get("flat", False))
            if flat and hasattr(mesh, "use_auto_smooth"):
                mesh.use_auto_smooth = False  # the PLY's custom normals would round the edges
            for poly in mesh.polygons:
                poly.use_smooth = not flat
            mesh.materials.clear()
            mesh.materials.append(materials[m["material"]])
            if m["material"] == "water":
                # with caustics off, glass would leave the bed under it in black shadow; water
                # that casts no shadow lets the sun reach the bed (the usual stand-in)
                obj.visible_shadow = False
            if ground is None and m["material"] == "water" and len(mesh.vertices):
                ground = add_ground(world_bounds(obj))
                ground.data.materials.append(materials["ground"])
        bpy.context.scene.render.filepath = str(base / frame["output"])
        bpy.ops.render.render(write_still=True)
        for obj in imported:
            mesh = obj.data
            bpy.data.objects.remove(obj, do_unlink=True)
            bpy.data.meshes.remove(mesh)
        print(f"vidfluid-blender: frame {frame['index']} {time.perf_counter() - t0:.3f}",
              flush=True)


main()
