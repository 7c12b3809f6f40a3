"""Render the mesh stage's PLY files through a headless Blender (Cycles on the CPU).

Why a subprocess and PLY: Blender's Python (``bpy``) exists only inside Blender, and Debian's
Blender 3.4 build has neither USD nor Alembic import, while the PLY importer is in every build;
the mesh stage already writes one PLY per object per frame, so Blender reads exactly the meshes
the user gets. One Blender process renders all frames (its start-up, about a second, is paid
once); :mod:`vidfluid_cli.io.blender_render_script` is the script it runs.
"""
from __future__ import annotations

import collections
import json
import logging
import os
import shutil
import subprocess
import time
from pathlib import Path
from typing import Any, Callable, Mapping

from ..errors import ConfigError, RunFailure

log = logging.getLogger(__name__)

#: the script Blender runs (a file of this package, shipped with it)
SCRIPT = Path(__file__).with_name("blender_render_script.py")
#: the prefix of the script's progress lines on stdout
TAG = "vidfluid-blender:"
JOB = ".blender_job.json"


def find_blender(executable: str = "blender") -> str:
    """The Blender executable's path, or a one-line :class:`ConfigError` (exit 2).

    Parameters
    ----------
    executable : str
        A name looked up on the PATH, or a path (``mesh.blender``).
    """
    found = shutil.which(executable)
    if found is None:
        raise ConfigError(f"mesh.renderer = blender: no Blender executable '{executable}' found "
                          f"(on the PATH or as a path); install Blender (Debian: apt-get "
                          f"install blender) or set mesh.blender, or use --renderer preview")
    return found


def render_frames(blender: str, folder: Path, job: Mapping[str, Any], *,
                  on_frame: Callable[[int, float], None] | None = None) -> dict[int, float]:
    """Run Blender on ``job`` (see the script's docstring) in ``folder``.

    Parameters
    ----------
    blender : str
        Executable (:func:`find_blender`).
    folder : Path
        The folder the job's paths are relative to; the job file is written there and removed.
    job : mapping
        Frames (PLY files, output PNG), camera, size, samples, colours, sun direction.
    on_frame : callable, optional
        Called with (frame index, seconds) after each frame.

    Returns
    -------
    dict
        Seconds per rendered frame (Blender's own clock: import + render + write).

    Raises
    ------
    RunFailure
        Blender exited non-zero or rendered fewer frames than asked (exit 1), with the last
        lines of its output.
    """
    folder = Path(folder)
    job_path = folder / JOB
    job_path.write_text(json.dumps(job))
    cmd = [blender, "-b", "--factory-startup", "-noaudio", "--python-exit-code", "1",
           "--python", str(SCRIPT), "--", str(job_path)]
    log.debug("running %s", " ".join(cmd))
    # Blender writes its own configuration on exit; keep it out of the user's home (and make
    # a read-only home harmless)
    env = dict(os.environ, BLENDER_USER_CONFIG=str(folder / ".blender_config"),
               BLENDER_USER_SCRIPTS=str(folder / ".blender_scripts"))
    tail: collections.deque[str] = collections.deque(maxlen=12)
    seconds: dict[int, float] = {}
    t0 = time.perf_counter()
    try:
        with subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                              errors="replace", env=env, cwd=folder) as proc:
            assert proc.stdout is not None
            for line in proc.stdout:
                line = line.rstrip()
                if line:
                    tail.append(line)
                if line.startswith(TAG):
                    parts = line[len(TAG):].split()
                    if len(parts) == 3 and parts[0] == "frame":
                        seconds[int(parts[1])] = float(parts[2])
                        if on_frame is not None:
                            on_frame(int(parts[1]), float(parts[2]))
                    else:
                        log.info("blender: %s", line[len(TAG):].strip())
            rc = proc.wait()
    finally:
        job_path.unlink(missing_ok=True)
        for d in (".blender_config", ".blender_scripts"):
            shutil.rmtree(folder / d, ignore_errors=True)
    log.debug("blender ran %.1f s", time.perf_counter() - t0)
    if rc != 0 or len(seconds) != len(job["frames"]):
        for line in tail:
            log.debug("blender: %s", line)
        last = _reason(list(tail))
        raise RunFailure(f"blender ({blender}) exited with status {rc} after rendering "
                         f"{len(seconds)} of {len(job['frames'])} frames: {last}")
    return seconds


def _reason(lines: list[str]) -> str:
    """The line of Blender's output that says why it failed: the Python exception when there is
    one (Blender's own "Error: script failed" line follows it and says nothing), else the last
    line."""
    for line in reversed(lines):
        head = line.split(":", 1)[0].strip()
        if head.endswith(("Error", "Exception")) and head.isidentifier() and head != "Error":
            return line.strip()
    return lines[-1].strip() if lines else "no output"
