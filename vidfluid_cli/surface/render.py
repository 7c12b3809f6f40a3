"""Headless rendering: a numba software rasteriser with a z-buffer and deferred shading.

Why a software rasteriser: vidfluid renders on CI machines and render farms without a display or a
GPU, where OpenGL needs an EGL/OSMesa stack that pip cannot install; the meshes are a few hundred
thousand triangles, which a z-buffer rasteriser in numba draws in tens of milliseconds per frame
(``benchmarks/bench_mesh.py`` measures it), and the images are bit-for-bit reproducible.

Pipeline per frame: vertices to camera space (pinhole, look-at), triangles culled when facing away
(the meshes are closed and wound outward), rasterised with edge functions into per-pixel face id
and perspective-correct barycentrics, in horizontal bands processed in parallel (each band owns
its rows: no write races); then every pixel is shaded once: water with Lambert + Schlick-Fresnel
sky reflection + Blinn-Phong highlight, solids with Lambert + a weak highlight on face normals
(flat, so a box's edges stay crisp), the background a sky gradient.

Camera (method.md §8): the paper places it at (176, -50, 50) looking at (176, 144, 0) in the pixel
frame of its 352x288 video; :func:`paper_camera` scales that to any frame size and to metres.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numba import njit, prange

WATER, SOLID = 0, 1

#: paper camera in its 352 x 288 pixel frame (x = column, y from the near image edge, z up)
PAPER_FRAME = (352.0, 288.0)
PAPER_EYE = (176.0, -50.0, 50.0)
PAPER_TARGET = (176.0, 144.0, 0.0)


@dataclass(frozen=True)
class Camera:
    """A pinhole camera.

    Attributes
    ----------
    position, target : (3,) float
        Eye and look-at point, world m.
    fov_deg : float
        Vertical field of view, degrees.
    width, height : int
        Image size, px.
    up : (3,) float
        World up (Z).
    """

    position: tuple[float, float, float]
    target: tuple[float, float, float]
    fov_deg: float = 60.0
    width: int = 640
    height: int = 360
    up: tuple[float, float, float] = (0.0, 0.0, 1.0)

    def basis(self) -> np.ndarray:
        """(4, 3) float64: eye, right, up, forward (unit vectors)."""
        eye = np.asarray(self.position, dtype=np.float64)
        fwd = np.asarray(self.target, dtype=np.float64) - eye
        fwd /= np.linalg.norm(fwd)
        right = np.cross(fwd, np.asarray(self.up, dtype=np.float64))
        if np.linalg.norm(right) < 1e-9:  # looking straight down: any right vector will do
            right = np.array([1.0, 0.0, 0.0])
        right /= np.linalg.norm(right)
        up = np.cross(right, fwd)
        return np.stack([eye, right, up, fwd])


def paper_camera(rows: int, cols: int, meters_per_pixel: float, surface_z: float, *,
                 fov_deg: float = 60.0, width: int = 640, height: int = 360) -> Camera:
    """The paper's camera (method.md §8) scaled to a ``rows`` x ``cols`` scene.

    The paper's pixel frame has x along the columns, y from the near image edge (our Y = 0, the
    bottom row, since Y = (rows - 1 - row) s) and z = 0 at the mean water surface (its heights are
    relative to it). x scales with the frame width, y and z with its height, then by s to metres.

    Parameters
    ----------
    rows, cols : int
        Video frame size, px.
    meters_per_pixel : float
        Scene scale s, m/px.
    surface_z : float
        World Z of the mean water surface (the bed depth d), m.
    """
    sx = (cols - 1) / PAPER_FRAME[0] * meters_per_pixel
    sy = (rows - 1) / PAPER_FRAME[1] * meters_per_pixel
    eye = (PAPER_EYE[0] * sx, PAPER_EYE[1] * sy, surface_z + PAPER_EYE[2] * sy)
    target = (PAPER_TARGET[0] * sx, PAPER_TARGET[1] * sy, surface_z + PAPER_TARGET[2] * sy)
    return Camera(position=eye, target=target, fov_deg=fov_deg, width=width, height=height)


@dataclass(frozen=True)
class Shading:
    """Colours (linear RGB in [0, 1]) and the light of :func:`render`.

    Attributes
    ----------
    water, solid : (3,) float
        Base colours.
    sky_top, sky_horizon : (3,) float
        Background gradient, also what the water reflects.
    light : (3,) float
        Direction toward the sun, world (normalised here).
    ambient : float
        Share of the base colour lit by the sky alone.
    """

    water: tuple[float, float, float] = (0.05, 0.28, 0.45)
    solid: tuple[float, float, float] = (0.85, 0.45, 0.15)
    sky_top: tuple[float, float, float] = (0.35, 0.55, 0.85)
    sky_horizon: tuple[float, float, float] = (0.85, 0.9, 0.95)
    light: tuple[float, float, float] = (0.3, -0.6, 0.75)
    ambient: float = 0.3


@dataclass
class SceneMesh:
    """One mesh to draw: vertices (V, 3) world m, faces (F, 3), vertex normals (V, 3), material."""

    verts: np.ndarray
    faces: np.ndarray
    normals: np.ndarray
    material: int = WATER
    flat: bool = False
    extra: dict = field(default_factory=dict)


@njit(cache=True, parallel=True)
def _project(verts, basis, focal, cx, cy, near, screen):
    """screen[v] = (x px, y px, 1/depth); 1/depth = 0 marks a vertex behind the near plane."""
    for v in prange(verts.shape[0]):
        dx = verts[v, 0] - basis[0, 0]
        dy = verts[v, 1] - basis[0, 1]
        dz = verts[v, 2] - basis[0, 2]
        xc = dx * basis[1, 0] + dy * basis[1, 1] + dz * basis[1, 2]
        yc = dx * basis[2, 0] + dy * basis[2, 1] + dz * basis[2, 2]
        zc = dx * basis[3, 0] + dy * basis[3, 1] + dz * basis[3, 2]
        if zc > near:
            screen[v, 0] = cx + focal * xc / zc
            screen[v, 1] = cy - focal * yc / zc
            screen[v, 2] = 1.0 / zc
        else:
            screen[v, 0] = 0.0
            screen[v, 1] = 0.0
            screen[v, 2] = 0.0


@njit(cache=True)
def _bin_faces(verts, screen, faces, face_normal, eye, height, band_rows):
    """Bucket the faces that may be drawn into the row bands they overlap (CSR layout).

    A face is dropped when a vertex is behind the near plane (the camera stands outside the
    scene), when it faces away from the eye (the meshes are closed and wound outward), or
    when it lies off the image rows. Returns ``band_start`` (n_bands + 1,) and the face
    indices of band b in ``band_faces[band_start[b]:band_start[b + 1]]``.
    """
    n_bands = (height + band_rows - 1) // band_rows
    band_start = np.zeros(n_bands + 1, np.int64)
    lo = np.full(faces.shape[0], -1, np.int64)
    hi = np.full(faces.shape[0], -2, np.int64)
    counts = np.zeros(n_bands, np.int64)
    for f in range(faces.shape[0]):
        a = faces[f, 0]
        b = faces[f, 1]
        c = faces[f, 2]
        if screen[a, 2] <= 0.0 or screen[b, 2] <= 0.0 or screen[c, 2] <= 0.0:
            continue
        nx = face_normal[f, 0]
        ny = face_normal[f, 1]
        nz = face_normal[f, 2]
        if nx * (eye[0] - verts[a, 0]) + ny * (eye[1] - verts[a, 1]) + \
                nz * (eye[2] - verts[a, 2]) <= 0.0:
            continue
        ymin = min(screen[a, 1], min(screen[b, 1], screen[c, 1]))
        ymax = max(screen[a, 1], max(screen[b, 1], screen[c, 1]))
        if ymax < 0.0 or ymin >= height:
            continue
        b0 = max(int(math.floor(ymin)), 0) // band_rows
        b1 = min(int(math.ceil(ymax)), height - 1) // band_rows
        lo[f] = b0
        hi[f] = b1
        for bb in range(b0, b1 + 1):
            counts[bb] += 1
    for bb in range(n_bands):
        band_start[bb + 1] = band_start[bb] + counts[bb]
    band_faces = np.empty(band_start[n_bands], np.int64)
    fill = band_start[:-1].copy()
    for f in range(faces.shape[0]):
        for bb in range(lo[f], hi[f] + 1):
            band_faces[fill[bb]] = f
            fill[bb] += 1
    return band_start, band_faces


@njit(cache=True, parallel=True)
def _rasterise(screen, faces, band_start, band_faces, band_rows, inv_depth, face_id, bary):
    """Z-buffered rasterisation into face ids and perspective-correct barycentrics.

    Each band of ``band_rows`` rows draws its own faces (:func:`_bin_faces`) into its own rows,
    so the bands run in parallel without write races.
    """
    height, width = face_id.shape
    n_bands = band_start.shape[0] - 1
    for b in prange(n_bands):
        r0 = b * band_rows
        r1 = min(r0 + band_rows, height)
        for q in range(band_start[b], band_start[b + 1]):
            f = band_faces[q]
            a = faces[f, 0]
            c1 = faces[f, 1]
            c2 = faces[f, 2]
            wa = screen[a, 2]
            wb = screen[c1, 2]
            wc = screen[c2, 2]
            ya = screen[a, 1]
            yb = screen[c1, 1]
            yc = screen[c2, 1]
            ymin = min(ya, min(yb, yc))
            ymax = max(ya, max(yb, yc))
            xa = screen[a, 0]
            xb = screen[c1, 0]
            xc = screen[c2, 0]
            area = (xb - xa) * (yc - ya) - (yb - ya) * (xc - xa)
            if area == 0.0:
                continue
            inv_area = 1.0 / area
            i0 = max(int(math.floor(min(xa, min(xb, xc)))), 0)
            i1 = min(int(math.ceil(max(xa, max(xb, xc)))), width - 1)
            j0 = max(int(math.floor(ymin)), r0)
            j1 = min(int(math.ceil(ymax)), r1 - 1)
            for j in range(j0, j1 + 1):
                py = j + 0.5
                for i in range(i0, i1 + 1):
                    px = i + 0.5
                    l0 = ((xb - px) * (yc - py) - (yb - py) * (xc - px)) * inv_area
                    l1 = ((xc - px) * (ya - py) - (yc - py) * (xa - px)) * inv_area
                    l2 = 1.0 - l0 - l1
                    if l0 < 0.0 or l1 < 0.0 or l2 < 0.0:
                        continue
                    w = l0 * wa + l1 * wb + l2 * wc  # 1/depth is affine in screen space
                    if w <= inv_depth[j, i]:
                        continue
                    inv_depth[j, i] = w
                    face_id[j, i] = f
                    bary[j, i, 0] = l0 * wa / w
                    bary[j, i, 1] = l1 * wb / w
                    bary[j, i, 2] = l2 * wc / w


@njit(cache=True, inline="always")
def _put(image, j, i, ch, value):
    """Store a linear [0, 1] RGB channel value as 8-bit BGR (OpenCV's order)."""
    image[j, i, 2 - ch] = np.uint8(min(max(value * 255.0 + 0.5, 0.0), 255.0))


@njit(cache=True, parallel=True)
def _shade(verts, normals, faces, face_normal, face_mat, face_flat, face_id, bary, eye, light,
           colours, ambient, image):
    """Shade every pixel once (deferred): water, solid or sky, into ``image`` (H, W, 3) uint8 BGR."""
    height, width = face_id.shape
    for j in prange(height):
        t = j / max(height - 1, 1)
        for i in range(width):
            f = face_id[j, i]
            if f < 0:
                for ch in range(3):
                    _put(image, j, i, ch, (1.0 - t) * colours[2, ch] + t * colours[3, ch])
                continue
            a = faces[f, 0]
            b = faces[f, 1]
            c = faces[f, 2]
            l0 = bary[j, i, 0]
            l1 = bary[j, i, 1]
            l2 = bary[j, i, 2]
            px = l0 * verts[a, 0] + l1 * verts[b, 0] + l2 * verts[c, 0]
            py = l0 * verts[a, 1] + l1 * verts[b, 1] + l2 * verts[c, 1]
            pz = l0 * verts[a, 2] + l1 * verts[b, 2] + l2 * verts[c, 2]
            if face_flat[f]:
                nx = face_normal[f, 0]
                ny = face_normal[f, 1]
                nz = face_normal[f, 2]
            else:
                nx = l0 * normals[a, 0] + l1 * normals[b, 0] + l2 * normals[c, 0]
                ny = l0 * normals[a, 1] + l1 * normals[b, 1] + l2 * normals[c, 1]
                nz = l0 * normals[a, 2] + l1 * normals[b, 2] + l2 * normals[c, 2]
            nn = math.sqrt(nx * nx + ny * ny + nz * nz) + 1e-30
            nx /= nn
            ny /= nn
            nz /= nn
            vx = eye[0] - px
            vy = eye[1] - py
            vz = eye[2] - pz
            vn = math.sqrt(vx * vx + vy * vy + vz * vz) + 1e-30
            vx /= vn
            vy /= vn
            vz /= vn
            ndv = nx * vx + ny * vy + nz * vz
            if ndv < 0.0:  # an interpolated normal may tip away at a silhouette
                nx, ny, nz, ndv = -nx, -ny, -nz, -ndv
            ndl = max(nx * light[0] + ny * light[1] + nz * light[2], 0.0)
            hx = light[0] + vx
            hy = light[1] + vy
            hz = light[2] + vz
            hn = math.sqrt(hx * hx + hy * hy + hz * hz) + 1e-30
            ndh = max((nx * hx + ny * hy + nz * hz) / hn, 0.0)
            m = face_mat[f]
            diffuse = ambient + (1.0 - ambient) * ndl
            if m == 0:
                fresnel = 0.02 + 0.98 * (1.0 - ndv) ** 5
                spec = 0.8 * ndh ** 80
                for ch in range(3):
                    base = colours[0, ch] * diffuse
                    sky = colours[3, ch]
                    _put(image, j, i, ch, (1.0 - fresnel) * base + fresnel * sky + spec)
            else:
                spec = 0.15 * ndh ** 16
                for ch in range(3):
                    _put(image, j, i, ch, colours[1, ch] * diffuse + spec)


def render(meshes: list[SceneMesh], camera: Camera, shading: Shading = Shading(), *,
           band_rows: int = 8) -> np.ndarray:
    """Render meshes to an image.

    Parameters
    ----------
    meshes : list of SceneMesh
        Closed, outward-wound triangle meshes in world m (fluid: ``WATER``, solids: ``SOLID``).
    camera : Camera
        View and image size.
    shading : Shading
        Colours and light.
    band_rows : int
        Rows per parallel rasterisation band.

    Returns
    -------
    (height, width, 3) uint8 array
        BGR (OpenCV order, ready for ``cv2.imwrite``).
    """
    meshes = [m for m in meshes if len(m.faces)]
    if meshes:
        offsets = np.cumsum([0] + [len(m.verts) for m in meshes])
        verts = np.concatenate([m.verts for m in meshes]).astype(np.float64)
        normals = np.concatenate([m.normals for m in meshes]).astype(np.float64)
        faces = np.concatenate([m.faces.astype(np.int64) + o for m, o in zip(meshes, offsets)])
        face_mat = np.concatenate([np.full(len(m.faces), m.material, np.int64) for m in meshes])
        face_flat = np.concatenate([np.full(len(m.faces), m.flat, np.bool_) for m in meshes])
    else:
        verts = normals = np.zeros((0, 3))
        faces = np.zeros((0, 3), np.int64)
        face_mat = np.zeros(0, np.int64)
        face_flat = np.zeros(0, np.bool_)
    basis = camera.basis()
    w, h = int(camera.width), int(camera.height)
    focal = 0.5 * h / math.tan(math.radians(camera.fov_deg) / 2)
    scene_size = float(np.ptp(verts, axis=0).max()) if len(verts) else 1.0
    screen = np.empty((len(verts), 3))
    _project(verts, basis, focal, 0.5 * w, 0.5 * h, 1e-6 * max(scene_size, 1e-9), screen)
    inv_depth = np.zeros((h, w))
    face_id = np.full((h, w), -1, np.int64)
    bary = np.zeros((h, w, 3))
    eye = basis[0].copy()
    # unnormalised face normals (V_b - V_a) x (V_c - V_a), once per face: culling and flat
    # shading both use them
    face_normal = np.ascontiguousarray(np.cross(verts[faces[:, 1]] - verts[faces[:, 0]],
                                                verts[faces[:, 2]] - verts[faces[:, 0]]))
    band_start, band_faces = _bin_faces(verts, screen, faces, face_normal, eye, h, band_rows)
    _rasterise(screen, faces, band_start, band_faces, band_rows, inv_depth, face_id, bary)
    light = np.asarray(shading.light, dtype=np.float64)
    light /= np.linalg.norm(light)
    colours = np.array([shading.water, shading.solid, shading.sky_top, shading.sky_horizon],
                       dtype=np.float64)
    image = np.empty((h, w, 3), np.uint8)
    _shade(verts, normals, faces, face_normal, face_mat, face_flat, face_id, bary, eye, light,
           colours, float(shading.ambient), image)
    return image
