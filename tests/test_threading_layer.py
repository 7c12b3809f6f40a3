"""numba's threading layer: vidfluid runs its parallel kernels on "workqueue" at two or more numba
threads and on numba's fork-safe order ("forksafe": TBB first) at one, unless told otherwise.

numba's own order takes TBB wherever a libtbb is on the library path; with oneTBB 2021.8
(Debian 12's libtbb12) every parallel launch left work behind and a launch at two threads grew
from 8 us to 1 ms after 8,000 launches, so long runs crawled (vidfluid_cli/__init__.py,
docs/performance.md "numba threading layer"). Each case runs in a fresh interpreter, since the
layer is chosen once per process at the first parallel launch, at two threads (the crawl needs
a worker thread), and launches a product kernel (``grid.cellgrid.bin_points``).
"""
from __future__ import annotations

import os
import subprocess
import sys

import pytest


def _run(code: str, **env) -> list[str]:
    e = {k: v for k, v in os.environ.items() if k != "NUMBA_THREADING_LAYER"}
    e.update({"NUMBA_NUM_THREADS": "2", **env})
    out = subprocess.run([sys.executable, "-c", code], env=e, capture_output=True, text=True,
                         timeout=120)
    assert out.returncode == 0, out.stderr
    return out.stdout.split()


def _launch_code(first: str = "") -> str:
    return f"""
import numpy as np
{first}
from vidfluid_cli.grid.cellgrid import _PARALLEL_MIN, CellGrid, bin_points
# enough points for bin_points' parallel kernel (fewer take its serial twin: no launch)
pts = np.random.default_rng(0).random((_PARALLEL_MIN + 1, 3))
bin_points(pts, CellGrid.around(pts, 0.05))
import numba
from numba.np.ufunc.parallel import _launch_threads
# what numba runs before a parallel launch (a no-op once it ran): a kernel loaded from the
# on-disk cache of a fresh clone's suite left the layer unreported ("not initialized")
_launch_threads()
print(numba.config.THREADING_LAYER, numba.threading_layer())
"""


@pytest.mark.parametrize("first", ["", "import numba"], ids=["vidfluid-first", "numba-first"])
def test_parallel_kernels_run_on_workqueue_by_default(first):
    """Whether numba or vidfluid is imported first, the first launch picks workqueue."""
    assert _run(_launch_code(first)) == ["workqueue", "workqueue"]


def test_one_thread_takes_the_fork_safe_order():
    """At one numba thread the crawl cannot happen (it needs a worker thread) and workqueue's
    launches cost 10x TBB's: numba's fork-safe order is taken (TBB where a libtbb is found)."""
    chosen, used = _run(_launch_code(), NUMBA_NUM_THREADS="1")
    assert chosen == "forksafe" and used in {"tbb", "omp", "workqueue"}


def test_a_layer_the_caller_names_is_kept():
    """NUMBA_THREADING_LAYER set by the caller stands (here "default": numba's own order)."""
    chosen, used = _run(_launch_code(), NUMBA_THREADING_LAYER="default")
    assert chosen == "default" and used in {"tbb", "omp", "workqueue"}


def test_reconstruct_frame_workers_run_beside_the_main_thread_on_workqueue(tiny_waves, tmp_path):
    """workqueue aborts the process when two threads launch parallel kernels at once: reconstruct
    with two frame workers (``reconstruct.workers: 2``) at two numba threads, as a user runs it,
    exits 0 and writes RECON.h5 (its workers run serial kernels only)."""
    clip = next(tiny_waves.glob("clip.*")) if tiny_waves.is_dir() else tiny_waves
    cfg = tmp_path / "cfg.yaml"
    cfg.write_text("reconstruct:\n  workers: 2\n")
    e = {k: v for k, v in os.environ.items() if k != "NUMBA_THREADING_LAYER"}
    e.update(NUMBA_NUM_THREADS="2")
    out = subprocess.run([sys.executable, "-m", "vidfluid_cli.cli", "-qq", "reconstruct", str(clip),
                          "-o", str(tmp_path / "RECON.h5"), "--config", str(cfg),
                          "--light-tilt", "30", "--light-slant", "45"],
                         env=e, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    assert (tmp_path / "RECON.h5").is_file()
