"""vidfluid: one video of water in, a re-simulated 3D fluid that new solids can interact with out.

The pipeline is a chain of stages, each reading and writing an HDF5 stage file
(see ``docs/contract.md``): reconstruct -> velocity -> volumize -> simulate -> mesh.
"""
import os as _os
from importlib.metadata import PackageNotFoundError, version as _version

# FFmpeg inside OpenCV prints its own complaints about a bad file on stderr; vidfluid reports
# every input problem itself in one line (set OPENCV_FFMPEG_LOGLEVEL to see FFmpeg's again)
_os.environ.setdefault("OPENCV_FFMPEG_LOGLEVEL", "-8")

# numba's threading layer: "workqueue" unless the caller names one (NUMBA_THREADING_LAYER; the
# variable also reaches the stages' child processes). numba's default order takes TBB wherever a
# libtbb is on the library path, and it builds a TBB task_arena for every parallel launch: with
# oneTBB 2021.8 (Debian 12's libtbb12) each launch leaves work behind, so at two threads a tiny
# kernel's launch went from 8 us to 1 ms after 8,000 launches and 3-5 ms after 24,000, and a long
# simulate (or the test suite in one process) crawled, its two threads at 100 % in TBB's arena
# teardown (docs/performance.md "numba threading layer"). GNU OpenMP, next in numba's order,
# spin-waits: on a loaded 2-core machine two Archimedes tanks took 204 s against 31-45 s with
# workqueue. workqueue is fork-safe (the USD writer forks) but not thread-safe: vidfluid never
# launches parallel kernels from two threads at once (reconstruct's frame workers run serial
# kernels only); a second thread doing so aborts the process with numba's message.
if "NUMBA_THREADING_LAYER" not in _os.environ:
    _os.environ["NUMBA_THREADING_LAYER"] = "workqueue"
    import sys as _sys
    if "numba" in _sys.modules:  # imported before vidfluid: have it read the variable again
        _sys.modules["numba"].core.config.reload_config()

try:
    __version__ = _version("vidfluid")
except PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0.1.0"

__all__ = ["__version__"]
