"""Surfaces and rendering (method.md §8): particles to a field, marching cubes, solid meshes,
and a headless software rasteriser. Pure functions on arrays; the ``mesh`` stage orchestrates."""
