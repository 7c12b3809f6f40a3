"""vidfluid: one video of water in, a re-simulated 3D fluid that new solids can interact with out.

The pipeline is a chain of stages, each reading and writing an HDF5 stage file
(see ``docs/contract.md``): reconstruct -> velocity -> volumize -> simulate -> mesh.
"""
import os as _os
from importlib.metadata import PackageNotFoundError, version as _version

# FFmpeg inside OpenCV prints its own complaints about a bad file on stderr; vidfluid reports
# every input problem itself in one line (set OPENCV_FFMPEG_LOGLEVEL to see FFmpeg's again)
_os.environ.setdefault("OPENCV_FFMPEG_LOGLEVEL", "-8")

try:
    __version__ = _version("vidfluid")
except PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0.1.0"

__all__ = ["__version__"]
