"""Video input and output through OpenCV/FFmpeg: containers (mp4, avi, mov, mkv) and frame folders.

Frames are streamed: :func:`iter_frames` holds one decoded frame at a time, so a long clip never
sits in memory. Grey is the Y of YUV (BT.601, as OpenCV's ``COLOR_BGR2YUV``), scaled to [0, 1].
:func:`side_by_side` lays frames out for a comparison video (the mesh stage's
``side_by_side.mp4``).
"""
from __future__ import annotations

import logging
import os
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable, Iterator

import cv2
import numpy as np

from ..errors import InputError

log = logging.getLogger(__name__)

# OpenCV's own logger writes decoder and codec warnings ("[ WARN:0@...] TIFFReadDirectory: ...")
# straight to stderr, beside vidfluid's one-line errors; a file it cannot read is reported by
# vidfluid, naming the file, so OpenCV keeps to its errors
cv2.utils.logging.setLogLevel(cv2.utils.logging.LOG_LEVEL_ERROR)

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".tif", ".tiff", ".bmp")
#: FourCC per container suffix for writing, all encoded by the FFmpeg inside OpenCV: MPEG-4 Part 2
#: (lossy) for mp4/mov, FFV1 (lossless, compressed) for mkv, Motion JPEG (lossy) for avi.
WRITE_CODECS = {".mp4": "mp4v", ".mov": "mp4v", ".mkv": "FFV1", ".avi": "MJPG"}
DEFAULT_FOLDER_FPS = 25.0


@dataclass(frozen=True)
class VideoInfo:
    """What a video input holds.

    Attributes
    ----------
    path : Path
    kind : str
        ``"container"`` or ``"folder"``.
    fps : float
        Frames per second (the container's, or the override).
    n_frames : int
        Decodable frames (counted by decoding, not trusted from the header).
    rows, cols : int
        Frame size, px.
    """

    path: Path
    kind: str
    fps: float
    n_frames: int
    rows: int
    cols: int


@dataclass(frozen=True)
class Frame:
    """One decoded frame: its index, grey level Y in [0, 1] (H, W) float32, colour (H, W, 3) BGR."""

    index: int
    grey: np.ndarray
    bgr: np.ndarray


def natural_key(name: str) -> tuple:
    """Sort key that orders the digit runs of a file name by value: ``f2.png`` before ``f10.png``.

    Frame folders written by most tools number their files without zero padding; a plain
    lexicographic sort would put frame 10 between frames 1 and 2.
    """
    return tuple(int(part) if part.isdigit() else part.lower()
                 for part in re.split(r"(\d+)", name))


def _folder_files(path: Path) -> list[Path]:
    files = [p for p in path.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES and p.is_file()]
    return sorted(files, key=lambda p: natural_key(p.name))


def _to_bgr8(img: np.ndarray) -> np.ndarray:
    if img.dtype != np.uint8:  # 16-bit PNG/TIFF: keep the range, reduce to 8 bit for colour
        scale = 255.0 / float(np.iinfo(img.dtype).max) if img.dtype.kind in "ui" else 255.0
        img = np.clip(img.astype(np.float32) * scale, 0, 255).astype(np.uint8)
    if img.ndim == 2:
        img = cv2.cvtColor(img, cv2.COLOR_GRAY2BGR)
    elif img.shape[2] == 4:
        img = cv2.cvtColor(img, cv2.COLOR_BGRA2BGR)
    return img


def grey_from_bgr(bgr: np.ndarray) -> np.ndarray:
    """Y of YUV (BT.601) of a BGR uint8 image, as float32 in [0, 1], shape (H, W)."""
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2YUV)[..., 0].astype(np.float32) * np.float32(1 / 255)


def probe_video(path: str | os.PathLike, *, fps: float | None = None) -> VideoInfo:
    """Open a video file or frame folder, count its decodable frames and read its size and fps.

    Raises
    ------
    InputError
        Missing, unreadable, empty or zero-frame input (the message names the file).
    """
    path = Path(path)
    if not path.exists():
        raise InputError(f"{path}: no such file or folder")
    if path.is_dir():
        files = _folder_files(path)
        if not files:
            raise InputError(f"{path}: folder holds no frames ({', '.join(IMAGE_SUFFIXES)})")
        first = cv2.imread(str(files[0]), cv2.IMREAD_UNCHANGED)
        if first is None:
            raise InputError(f"{files[0]}: cannot decode image")
        if fps is None:
            log.warning("%s: a frame folder has no frame rate; using %.0f fps (set scene.fps)",
                        path, DEFAULT_FOLDER_FPS)
        return VideoInfo(path, "folder", float(fps or DEFAULT_FOLDER_FPS), len(files),
                         int(first.shape[0]), int(first.shape[1]))
    if path.stat().st_size == 0:
        raise InputError(f"{path}: empty file, not a video")
    cap = cv2.VideoCapture(str(path))
    try:
        if not cap.isOpened():
            raise InputError(f"{path}: cannot open as a video (not a container FFmpeg reads, "
                             f"or corrupt)")
        ok, first = cap.read()
        if not ok or first is None:
            raise InputError(f"{path}: no frame could be decoded (corrupt or zero-frame video)")
        n = 1
        while cap.grab():  # count by decoding: header frame counts are often wrong
            n += 1
        container_fps = cap.get(cv2.CAP_PROP_FPS)
    finally:
        cap.release()
    if fps is None:
        if not np.isfinite(container_fps) or container_fps <= 0 or container_fps > 1000:
            raise InputError(f"{path}: the container states no usable frame rate "
                             f"({container_fps}); set scene.fps")
        fps = float(container_fps)
    return VideoInfo(path, "container", float(fps), n, int(first.shape[0]), int(first.shape[1]))


def iter_frames(path: str | os.PathLike, start: int = 0, stop: int | None = None
                ) -> Iterator[Frame]:
    """Decode frames ``start <= k < stop`` one at a time.

    Parameters
    ----------
    path : path-like
        Video file or frame folder.
    start, stop : int
        Frame range, 0-based, ``stop`` exclusive (None: to the end).

    Yields
    ------
    Frame
    """
    path = Path(path)
    if path.is_dir():
        files = _folder_files(path)[start:stop]
        shape = None
        for k, f in enumerate(files, start):
            img = cv2.imread(str(f), cv2.IMREAD_UNCHANGED)
            if img is None:
                raise InputError(f"{f}: cannot decode image")
            bgr = _to_bgr8(img)
            if shape is None:
                shape = bgr.shape
            elif bgr.shape != shape:
                raise InputError(f"{f}: frame is {bgr.shape[1]}x{bgr.shape[0]}, earlier frames "
                                 f"are {shape[1]}x{shape[0]}")
            yield Frame(k, grey_from_bgr(bgr), bgr)
        return
    cap = cv2.VideoCapture(str(path))
    if not cap.isOpened():
        raise InputError(f"{path}: cannot open as a video")
    try:
        k = 0
        while k < start:  # grab() skips without converting; seeking is unreliable in many codecs
            if not cap.grab():
                return
            k += 1
        while stop is None or k < stop:
            ok, bgr = cap.read()
            if not ok or bgr is None:
                return
            yield Frame(k, grey_from_bgr(bgr), bgr)
            k += 1
    finally:
        cap.release()


def frame_range(info: VideoInfo, start: int, stop: int | None) -> tuple[int, int]:
    """Clip a requested range to the frames the input holds; error when nothing is left."""
    stop = info.n_frames if stop is None else min(stop, info.n_frames)
    if start >= stop:
        raise InputError(f"{info.path}: frame range {start}:{stop} is empty (the input holds "
                         f"{info.n_frames} frames)")
    return start, stop


class VideoWriter:
    """Write BGR uint8 frames to a video file atomically (temporary name, renamed on close).

    The codec follows the suffix (:data:`WRITE_CODECS`): MPEG-4 Part 2 for mp4/mov, Motion
    JPEG for avi, FFV1 (lossless) for mkv. Use as a context manager.
    """

    def __init__(self, path: str | os.PathLike, fps: float, size: tuple[int, int]) -> None:
        self.path = Path(path)
        suffix = self.path.suffix.lower()
        if suffix not in WRITE_CODECS:
            raise InputError(f"{self.path}: cannot write video with suffix '{suffix}' "
                             f"(use {', '.join(WRITE_CODECS)})")
        self.tmp = self.path.with_name(f".{self.path.stem}.{os.getpid()}.tmp{suffix}")
        self.size = size  # (cols, rows)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._w = cv2.VideoWriter(str(self.tmp), cv2.VideoWriter_fourcc(*WRITE_CODECS[suffix]),
                                  float(fps), size, True)
        if not self._w.isOpened():
            raise InputError(f"{self.path}: OpenCV could not open a video writer")

    def write(self, bgr: np.ndarray) -> None:
        if bgr.ndim == 2:
            bgr = cv2.cvtColor(bgr, cv2.COLOR_GRAY2BGR)
        if (bgr.shape[1], bgr.shape[0]) != self.size:
            raise ValueError(f"frame size {bgr.shape[1]}x{bgr.shape[0]} != {self.size}")
        self._w.write(np.ascontiguousarray(bgr, dtype=np.uint8))

    def __enter__(self) -> "VideoWriter":
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        self._w.release()
        if exc_type is None:
            os.replace(self.tmp, self.path)
        else:
            self.tmp.unlink(missing_ok=True)


def write_video(path: str | os.PathLike, frames: Iterable[np.ndarray], fps: float) -> Path:
    """Encode an iterable of BGR (or grey) uint8 frames; returns the path written."""
    it = iter(frames)
    first = next(it)
    with VideoWriter(path, fps, (first.shape[1], first.shape[0])) as w:
        w.write(first)
        for f in it:
            w.write(f)
    return Path(path)


def side_by_side(panels: list[np.ndarray | None], height: int, *, missing_aspect: float
                 ) -> np.ndarray:
    """Panels (BGR or grey uint8, any size) scaled to ``height`` rows and put side by side.

    A missing panel (None) is drawn as a dark-grey frame ``missing_aspect`` (width / height)
    wide, so that every frame of a video has the same size.
    """
    out = []
    aspect = missing_aspect
    for p in panels:
        if p is None:
            out.append(np.full((height, int(round(height * aspect)), 3), 40, np.uint8))
            continue
        if p.ndim == 2:
            p = cv2.cvtColor(p, cv2.COLOR_GRAY2BGR)
        wid = max(1, int(round(p.shape[1] * height / p.shape[0])))
        out.append(cv2.resize(p, (wid, height), interpolation=cv2.INTER_AREA
                              if p.shape[0] > height else cv2.INTER_LINEAR))
    img = np.concatenate(out, axis=1)
    # even sizes: the MPEG-4 encoder wants them
    return np.ascontiguousarray(img[:, : img.shape[1] // 2 * 2])
