"""Encode a folder of PNG frames with the ffmpeg program: H.264 (libx264) or MPEG-4 Part 2 at a
chosen bitrate (issue 15, item 3).

OpenCV's writer (``vidfluid_cli.io.video.VideoWriter``) picks a codec by suffix and offers no
bitrate, and OpenCV wheels carry no H.264 encoder; the synthetic clips and the reconstruct
benchmark use this module to chart accuracy against codec and bitrate. Decoding stays with
OpenCV (its bundled FFmpeg reads both). Only the program is needed, not a Python binding: a
machine without it gets a one-line error, and nothing else in the package depends on it.
"""
from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path

from ..errors import InputError

#: codec name -> (ffmpeg encoder, extra arguments). yuv420p: what players and OpenCV decode;
#: x264's "medium" preset is its default, written out so that a changed default cannot move the
#: benchmark.
FFMPEG_CODECS: dict[str, tuple[str, list[str]]] = {
    "h264": ("libx264", ["-preset", "medium"]),
    "mpeg4": ("mpeg4", []),
}
#: containers that hold both codecs
FFMPEG_CONTAINERS = ("mp4", "mkv", "mov", "avi")


def ffmpeg_available() -> bool:
    """Whether the ffmpeg program is on PATH."""
    return shutil.which("ffmpeg") is not None


def ffmpeg_encode(frames_dir: str | os.PathLike, out_path: str | os.PathLike, fps: float,
                  codec: str, bitrate_kbps: float | None = None) -> Path:
    """Encode ``frames_dir/00000.png, 00001.png, ...`` into ``out_path`` (atomic rename).

    Parameters
    ----------
    frames_dir : path-like
        Folder of frames named ``%05d.png`` from 0, all the same size (even width and height:
        4:2:0 chroma).
    out_path : path-like
        Video to write; the suffix picks the container (:data:`FFMPEG_CONTAINERS`).
    fps : float
        Frame rate, 1/s.
    codec : {"h264", "mpeg4"}
    bitrate_kbps : float, optional
        Target bitrate, kbit/s (``-b:v``; single-pass average-bitrate mode). None: the encoder's
        own default (x264: CRF 23; mpeg4: 200 kbit/s).

    Returns
    -------
    Path written.
    """
    out = Path(out_path)
    if codec not in FFMPEG_CODECS:
        raise InputError(f"codec {codec!r}: expected one of {', '.join(FFMPEG_CODECS)}")
    suffix = out.suffix.lower().lstrip(".")
    if suffix not in FFMPEG_CONTAINERS:
        raise InputError(f"{out}: codec {codec} needs a {'/'.join(FFMPEG_CONTAINERS)} file")
    if bitrate_kbps is not None and not bitrate_kbps > 0:
        raise InputError(f"bitrate {bitrate_kbps} kbit/s: must be positive")
    exe = shutil.which("ffmpeg")
    if exe is None:
        raise InputError(f"codec {codec} needs the ffmpeg program, which is not on PATH "
                         f"(install it, e.g. apt-get install ffmpeg)")
    encoder, extra = FFMPEG_CODECS[codec]
    tmp = out.with_name(f".{out.stem}.{os.getpid()}.tmp{out.suffix}")
    cmd = [exe, "-nostdin", "-v", "error", "-y", "-framerate", f"{float(fps):g}",
           "-i", str(Path(frames_dir) / "%05d.png"), "-c:v", encoder, *extra,
           "-pix_fmt", "yuv420p"]
    if bitrate_kbps is not None:
        cmd += ["-b:v", f"{float(bitrate_kbps):g}k"]
    cmd.append(str(tmp))
    try:
        res = subprocess.run(cmd, capture_output=True, text=True)
        if res.returncode != 0:
            msg = (res.stderr.strip().splitlines() or ["no message"])[-1]
            raise InputError(f"{out}: ffmpeg failed to encode {codec}: {msg}")
        os.replace(tmp, out)
    finally:
        tmp.unlink(missing_ok=True)
    return out
