"""vidfluid: one video of water in, a re-simulated 3D fluid that new solids can interact with out.

The pipeline is a chain of stages, each reading and writing an HDF5 stage file
(see ``docs/contract.md``): reconstruct -> velocity -> volumize -> simulate -> mesh.
"""
import os as _os
from importlib.metadata import PackageNotFoundError, version as _version

# FFmpeg inside OpenCV prints its own complaints about a bad file on stderr; vidfluid reports
# every input problem itself in one line (set OPENCV_FFMPEG_LOGLEVEL to see FFmpeg's again)
_os.environ.setdefault("OPENCV_FFMPEG_LOGLEVEL", "-8")

# numba's threading layer, unless the caller names one (NUMBA_THREADING_LAYER; the variable also
# reaches the stages' child processes): "workqueue" when numba runs more than one thread,
# numba's fork-safe order ("forksafe": TBB, a fork-safe OpenMP, else workqueue) at one.
# numba's default order takes TBB wherever a libtbb is on the library path, and it builds a TBB
# task_arena for every parallel launch: with oneTBB 2021.8 (Debian 12's libtbb12) each launch at
# two threads leaves work behind, so a tiny kernel's launch went from 8 us to 1 ms after 8,000
# launches and 3-5 ms after 24,000, and a long simulate (or the test suite in one process)
# crawled, its two threads at 100 % in TBB's arena teardown; at one thread it stays flat (2 us)
# (docs/performance.md "numba threading layer"). workqueue does not crawl but costs 14-80 us a
# launch even at one thread, where TBB and OpenMP cost 1-2 us: the active region launches ~15
# small kernels per sub-step, and a paper-scale auto run took 12.2 s on workqueue against 7.4 s
# on TBB at one thread. GNU OpenMP spin-waits (two Archimedes tanks took 204 s against 31-45 s
# with workqueue on the loaded 2-core machine) and is not fork-safe (the USD writer forks).
# workqueue is fork-safe but not thread-safe: vidfluid never launches parallel kernels from two
# threads at once (reconstruct's frame workers run serial kernels only); a second thread doing
# so aborts the process with numba's message.
if "NUMBA_THREADING_LAYER" not in _os.environ:
    try:
        _threads = int(_os.environ.get("NUMBA_NUM_THREADS", "") or (_os.cpu_count() or 1))
    except ValueError:  # numba itself reports a malformed value
        _threads = _os.cpu_count() or 1
    _os.environ["NUMBA_THREADING_LAYER"] = "workqueue" if _threads > 1 else "forksafe"
    import sys as _sys
    if "numba" in _sys.modules:  # imported before vidfluid: have it read the variable again
        _sys.modules["numba"].core.config.reload_config()

try:
    __version__ = _version("vidfluid")
except PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0.1.0"

__all__ = ["__version__"]
