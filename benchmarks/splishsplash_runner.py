"""Run SPlisHSPlasH's WCSPH on a block of still water: ``python splishsplash_runner.py N STEPS``.

Optional benchmark peer for ``bench_sph`` (needs ``pip install pysplishsplash`` in the Python
that runs it, and ``LD_PRELOAD=/lib/x86_64-linux-gnu/libGLdispatch.so.0``, see method.md).
Same scene as vidfluid's: a cube of N particles of radius 0.005 m (spacing 0.01 m, support
0.02 m) in a box twice as tall, Akinci 2012 walls, fixed step (cflMethod 0). Prints one JSON line.
"""
from __future__ import annotations

import json
import sys
import tempfile
import time
from pathlib import Path

CUBE_OBJ = """v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nv 0 0 1\nv 1 0 1\nv 1 1 1\nv 0 1 1
f 1 3 2\nf 1 4 3\nf 5 6 7\nf 5 7 8\nf 1 2 6\nf 1 6 5\nf 2 3 7\nf 2 7 6\nf 3 4 8\nf 3 8 7
f 4 1 5\nf 4 5 8
"""


def main() -> None:
    n, steps = int(sys.argv[1]), int(sys.argv[2])
    import pysplishsplash as sph

    r = 0.005
    side = max(round(n ** (1 / 3)), 4) * 2 * r
    dt = 2e-4
    tmp = Path(tempfile.mkdtemp())
    (tmp / "box.obj").write_text(CUBE_OBJ)
    scene = {
        "Configuration": {"particleRadius": r, "simulationMethod": 0, "timeStepSize": dt,
                          "cflMethod": 0, "stopAt": dt * (steps + 0.5),
                          "gravitation": [0, 0, -9.81], "boundaryHandlingMethod": 0,
                          "enableVTKExport": False, "enablePartioExport": False,
                          "enableRigidBodyExport": False, "enableStateExport": False,
                          "numberOfStepsPerRenderUpdate": 1, "pause": False},
        "Materials": [{"id": "Fluid", "viscosity": 0.01, "viscosityMethod": 1,
                       "stiffness": 50000, "exponent": 7}],
        "RigidBodies": [{"geometryFile": str(tmp / "box.obj"), "translation": [0, 0, 0],
                         "scale": [side, side, 1.5 * side], "isDynamic": False,
                         "isWall": True, "mapInvert": True, "mapThickness": 0.0,
                         "mapResolution": [20, 20, 20], "samplingMode": 1}],
        "FluidBlocks": [{"denseMode": 0, "start": [0, 0, 0], "end": [side, side, side]}],
    }
    (tmp / "scene.json").write_text(json.dumps(scene))
    base = sph.Exec.SimulatorBase()
    base.init(useGui=False, sceneFile=str(tmp / "scene.json"), outputDir=str(tmp / "out"))
    base.initSimulation()
    sim = sph.Simulation.getCurrent()
    count = sim.getFluidModel(0).numActiveParticles()
    t0 = time.perf_counter()
    base.runSimulation()
    sec = time.perf_counter() - t0
    done = round(sph.TimeManager.getCurrent().getTime() / dt)
    base.cleanup()
    print(json.dumps({"particles": count, "steps": done, "seconds": sec,
                      "particle_steps_per_s": count * done / sec}))


if __name__ == "__main__":
    main()
