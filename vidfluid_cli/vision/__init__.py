"""Image-space numerics: shape from shading, light estimation, clean-up, colour remapping.

Pure functions on arrays (no I/O, no config objects); heights in pixels, slopes dimensionless.
"""
