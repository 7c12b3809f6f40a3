"""Water scenes with exact ground truth (height, velocity, light), rendered to real encoded video.

Used by the demo, the tests and the benchmarks; ``vidfluid synth`` writes one to disk.
"""
from .waves import LinearWaves, Wave
from .shallow_water import simulate_shallow_water
from .render import ShadingParams, lambertian, render_frame
from .scenes import KINDS, make_clip, read_truth

__all__ = ["LinearWaves", "Wave", "simulate_shallow_water", "ShadingParams", "lambertian",
           "render_frame", "KINDS", "make_clip", "read_truth"]
