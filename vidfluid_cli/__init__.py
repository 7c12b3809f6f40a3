"""vidfluid: one video of water in, a re-simulated 3D fluid that new solids can interact with out.

The pipeline is a chain of stages, each reading and writing an HDF5 stage file
(see ``docs/contract.md``): reconstruct -> velocity -> volumize -> simulate -> mesh.
"""
from importlib.metadata import PackageNotFoundError, version as _version

try:
    __version__ = _version("vidfluid")
except PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0.1.0"

__all__ = ["__version__"]
