"""Run SPlisHSPlasH's DFSPH on the collapsing block of ``bench_solvers``:
``python splishsplash_dfsph_runner.py SIDE DURATION`` (prints one JSON line).

Optional peer (``pip install pysplishsplash==2.19`` in another venv, import with
``LD_PRELOAD=/lib/x86_64-linux-gnu/libGLdispatch.so.0``); never a dependency. The scene is
vidfluid's: a cube of SIDE^3 particles of radius 0.005 m (spacing 0.01 m, support 0.02 m) in the
corner of a 2.5 L x 1.5 L x L tank, L = 2 SIDE spacings, Akinci 2012 walls, DFSPH with CFL
factor 0.5, step cap 5 ms, 0.05 % mean density error, divergence solve at 0.1 %, viscosity
0.01 (the Standard method; its coefficient is kinematic, m^2/s, not vidfluid's Pa s).
"""
from __future__ import annotations

import json
import sys
import tempfile
import time
from pathlib import Path

# run as a script (sys.path[0] is benchmarks/): the WCSPH runner's unit cube, the tank's walls
from splishsplash_runner import CUBE_OBJ


def main() -> None:
    side, duration = int(sys.argv[1]), float(sys.argv[2])
    import pysplishsplash as sph

    r = 0.005
    b = side * 2 * r
    tank = [2.5 * 2 * b, 1.5 * 2 * b, 2 * b]
    tmp = Path(tempfile.mkdtemp())
    (tmp / "box.obj").write_text(CUBE_OBJ)
    scene = {
        "Configuration": {"particleRadius": r, "simulationMethod": 4, "timeStepSize": 1e-3,
                          "cflMethod": 1, "cflFactor": 0.5, "cflMaxTimeStepSize": 0.005,
                          "maxIterations": 100, "maxError": 0.05, "maxIterationsV": 100,
                          "maxErrorV": 0.1, "enableDivergenceSolver": True,
                          "stopAt": duration, "gravitation": [0, 0, -9.81],
                          "boundaryHandlingMethod": 0, "enableVTKExport": False,
                          "enablePartioExport": False, "enableRigidBodyExport": False,
                          "enableStateExport": False, "numberOfStepsPerRenderUpdate": 1,
                          "pause": False},
        "Materials": [{"id": "Fluid", "viscosity": 0.01, "viscosityMethod": 1}],
        "RigidBodies": [{"geometryFile": str(tmp / "box.obj"), "translation": [0, 0, 0],
                         "scale": tank, "isDynamic": False, "isWall": True,
                         "mapInvert": True, "mapThickness": 0.0,
                         "mapResolution": [20, 20, 20], "samplingMode": 1}],
        # SPlisHSPlasH samples the walls on the wall surface: the block starts one spacing (2 r)
        # off it, as vidfluid's fluid stands one spacing off its first wall layer (measured: a
        # block at r from the walls took 923 sub-steps in 0.1 s, at 2 r 56)
        "FluidBlocks": [{"denseMode": 0, "start": [r, r, r], "end": [b + 2 * r] * 3}],
    }
    (tmp / "scene.json").write_text(json.dumps(scene))
    rss0 = _status_kb("VmRSS")
    base = sph.Exec.SimulatorBase()
    base.init(useGui=False, sceneFile=str(tmp / "scene.json"), outputDir=str(tmp / "out"))
    base.initSimulation()
    sim = sph.Simulation.getCurrent()
    count = sim.getFluidModel(0).numActiveParticles()
    tm = sph.TimeManager.getCurrent()
    steps = [0]

    def on_step(*_):
        steps[0] += 1

    # runSimulation hides the sub-steps; its per-step callback counts them (timeStepNoGUI
    # called from Python segfaulted in 2.19)
    base.setTimeStepCB(on_step)
    t0, c0 = time.perf_counter(), time.process_time()
    base.runSimulation()
    sec, cpu = time.perf_counter() - t0, time.process_time() - c0
    simulated = tm.getTime()
    base.cleanup()
    # CPU seconds beside the wall's: on a shared machine the wall time holds the others' load
    print(json.dumps({"particles": count, "steps": steps[0], "seconds": sec, "cpu_seconds": cpu,
                      "simulated": simulated, "wall_per_simulated_s": sec / simulated,
                      # peak RSS over the process's after the import, per particle (kB)
                      "rss_per_particle_kb": (_status_kb("VmHWM") - rss0) / count}))


def _status_kb(key: str) -> float:
    """A /proc/self/status memory figure (VmRSS now, VmHWM peak), kB."""
    for line in open("/proc/self/status"):
        if line.startswith(key + ":"):
            return float(line.split()[1])
    return 0.0


if __name__ == "__main__":
    main()
