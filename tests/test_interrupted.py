"""Interrupted everywhere (issue 18 item 4): a kill at any moment loses nothing it may not.

Two tests:

* every stage and ``vidfluid run`` as a user runs them, SIGKILLed at seeded random moments
  between 0.1 and 1.1 times the uninterrupted run time: the output path holds nothing or a
  complete output (simulate: a complete SIM.h5, or none and its progress in the sidecar
  ``SIM.h5.partial/``); the rerun (``--resume`` for simulate, plain ``vidfluid run``) leaves no
  temporary and no sidecar and gives datasets equal to an uninterrupted run's (every PLY byte for
  ``mesh``). ``make test`` kills each :data:`ROUNDS` times; ``VIDFLUID_KILL_ROUNDS=10`` is the
  long variant.
* simulate's writer (``store/simpartial.py``) killed just before each of its durable steps in
  turn (every rename and folder removal, ``os._exit`` in a forked child: no cleanup runs, as
  under SIGKILL), with a solid in the scene: each leaves a state that ``--resume`` continues
  from its last complete frame to the uninterrupted result, bit for bit.
"""
from __future__ import annotations

import contextlib
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import h5py
import numpy as np
import pytest
import yaml

from vidfluid_cli.config import load_config
from vidfluid_cli.errors import OutputExistsError
from vidfluid_cli.scenarios.volumes import lattice_block, write_volume, write_volume_frames
from vidfluid_cli.stages import simulate as simulate_stage
from vidfluid_cli.store import open_stage, simpartial
from vidfluid_cli.store.simpartial import partial_path, progress

from _hostile import leftovers, run_cli, same_datasets

ROUNDS = int(os.environ.get("VIDFLUID_KILL_ROUNDS", "1"))

#: stage -> (input key in stage_files, output name, extra options)
STAGES = {"reconstruct": ("clip", "RECON.h5", ["--light-tilt", "30", "--light-slant", "45"]),
          "velocity": ("reconstruct", "VELOCITY.h5", []),
          "volumize": ("velocity", "VOLUME.h5", []),
          "simulate": ("volumize", "SIM.h5", []),
          "mesh": ("simulate", "mesh", ["--no-render"])}
#: The outputs `vidfluid run` writes in its work folder, in order, and their stages.
RUN_OUTPUTS = (("RECON.h5", "reconstruct"), ("VELOCITY.h5", "velocity"),
               ("VOLUME.h5", "volumize"), ("SIM.h5", "simulate"), ("mesh", "mesh"))
RUN_CONFIG = """\
input: {{path: {clip}}}
workdir: {work}
scene: {{light_tilt_deg: 30.0, light_slant_deg: 45.0}}
mesh: {{render: false}}
"""


def _start(args, cwd: Path) -> subprocess.Popen:
    env = dict(os.environ, NUMBA_NUM_THREADS="1", OMP_NUM_THREADS="1")
    return subprocess.Popen([sys.executable, "-m", "vidfluid_cli.cli", "-qq",
                             *[str(a) for a in args]], cwd=cwd, env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            stdin=subprocess.DEVNULL)


def _state_after_kill(out: Path, stage: str) -> str:
    """What a kill left at ``out``: ``nothing``, ``complete``, or (simulate) ``partial N``.

    Fails on anything else: an incomplete or unreadable file at the output path, an incomplete
    mesh folder, an unreadable simulate sidecar.
    """
    side = partial_path(out)
    if stage == "simulate" and side.exists():
        assert side.is_dir(), side
        done = progress(out)  # None: killed before its header was renamed in
        assert done is not None or not (side / "header.h5").exists(), side
        if not out.exists():
            return f"partial {done or 0}"
    if not out.exists():
        return "nothing"
    if stage == "mesh":
        manifest = json.loads((out / "manifest.json").read_text())
        assert manifest["complete"] is True
        return "complete"
    with h5py.File(out, "r") as f:  # never damaged: every file is renamed in whole
        assert bool(f.attrs["complete"]), f"{out} incomplete after a kill"
    return "complete"


def _same_output(a: Path, b: Path, stage: str) -> None:
    if stage == "mesh":
        names = sorted(p.name for p in a.glob("*.ply"))
        assert names and names == sorted(p.name for p in b.glob("*.ply"))
        for n in names:
            assert (a / n).read_bytes() == (b / n).read_bytes(), n
    else:
        with open_stage(a, stage):  # complete and valid
            pass
        same_datasets(a, b)


def _remove(out: Path) -> None:
    shutil.rmtree(out) if out.is_dir() else out.unlink()


def _kill_at(args, cwd: Path, seconds: float, started=lambda: True) -> bool:
    """Start ``vidfluid ARGS``, wait until ``started()`` (polled), then ``seconds`` more, and
    SIGKILL it; returns whether it was still running then."""
    p = _start(args, cwd)
    deadline = time.monotonic() + 300
    while not started() and p.poll() is None and time.monotonic() < deadline:
        time.sleep(0.01)
    time.sleep(seconds)
    running = p.poll() is None
    p.send_signal(signal.SIGKILL)
    p.wait()
    return running


@pytest.fixture(scope="module")
def references(stage_files, tmp_path_factory):
    """The uninterrupted outputs and wall seconds of every stage: those of ``stage_files`` (made
    by the CLI with the options of :data:`STAGES`) and the mesh of its SIM.h5."""
    mesh = tmp_path_factory.mktemp("ref_mesh") / "mesh"
    res = run_cli(["mesh", stage_files["simulate"], "-o", mesh, "--no-render"], mesh.parent)
    assert res.rc == 0, res.stderr
    refs = {s: (Path(stage_files[s]), stage_files["seconds"][s]) for s in STAGES if s != "mesh"}
    refs["mesh"] = (mesh, res.seconds)
    return refs


@pytest.mark.parametrize("stage", list(STAGES))
def test_killed_stage_reruns_to_the_same_result(stage_files, references, stage, tmp_path):
    src_key, out_name, extra = STAGES[stage]
    src = Path(stage_files[src_key])
    ref, full = references[stage]
    rng = np.random.default_rng(18 + list(STAGES).index(stage))
    out = tmp_path / out_name
    for _ in range(ROUNDS):
        _kill_at([stage, src, "-o", out, *extra], tmp_path, float(rng.uniform(0.3, 1.1)) * full)
        seen = _state_after_kill(out, stage)
        # a user reruns it; simulate with --resume (which starts afresh when nothing is done)
        again = ["--resume"] if stage == "simulate" else []
        res = run_cli([stage, src, "-o", out, *extra, *again], tmp_path)
        assert res.rc == 0, (seen, res.stderr)
        assert leftovers(out) == [], (seen, leftovers(out))
        _same_output(out, ref, stage)
        print(f"{stage}: the kill left {seen}")  # shown with -s (the long variant's record)
        _remove(out)  # the next round starts from nothing: every round a fresh write


def test_killed_run_reruns_to_the_same_result(stage_files, references, tmp_path):
    """`vidfluid run` killed in a random stage of its chain, at a random moment of it (after
    the stage's input is in place, within half its time as a command of its own); the plain
    rerun finishes it, with the outputs of the stages run one by one."""
    work = tmp_path / "work"
    (tmp_path / "work.yaml").write_text(RUN_CONFIG.format(clip=stage_files["clip"], work=work))
    rng = np.random.default_rng(1800)
    for _ in range(ROUNDS):
        i = int(rng.integers(len(RUN_OUTPUTS)))
        before = work / RUN_OUTPUTS[i - 1][0] if i else None
        delay = float(rng.uniform(0.0, 0.5)) * references[RUN_OUTPUTS[i][1]][1]
        # the reference time is the stage as a command of its own, start-up and imports
        # included; inside the chain the stage can be shorter than the draw (mesh of a small
        # SIM.h5 on a busy machine): then the same round again, the delay halved
        for _attempt in range(5):
            if _kill_at(["run", tmp_path / "work.yaml"], tmp_path, delay,
                        started=lambda: before is None or before.exists()):
                break
            shutil.rmtree(work, ignore_errors=True)
            delay *= 0.5
        else:
            pytest.fail(f"the run ended before the kill in {RUN_OUTPUTS[i][1]}, five times")
        seen = [_state_after_kill(work / o, s) for o, s in RUN_OUTPUTS if work.exists()]
        res = run_cli(["run", tmp_path / "work.yaml"], tmp_path)
        assert res.rc == 0, (seen, res.stderr)
        stray = [p.name for p in work.iterdir()
                 if p.name.startswith(".") or p.name.endswith(simpartial.SUFFIX)]
        assert stray == [], (seen, stray)
        for o, s in RUN_OUTPUTS:
            _same_output(work / o, references[s][0], s)
        print(f"run killed in {RUN_OUTPUTS[i][1]} after {delay:.2f} s: it left "
              f"{dict(zip([o for o, _ in RUN_OUTPUTS], seen))}")
        shutil.rmtree(work)


# --------------------------------------------------------------------------- every step
S, R = 0.01, 0.005
FRAMES = 2


@pytest.fixture(scope="module")
def floating_ball(tmp_path_factory):
    """A 10x5x3-particle pool and a free wooden ball above it: VOLUME.h5 and scene.yaml."""
    d = tmp_path_factory.mktemp("ball")
    water = lattice_block([0, 0, 0], [0.1, 0.06, 0.03], S)
    vol = write_volume(d / "VOLUME.h5", water, np.zeros_like(water), particle_radius=R,
                       domain_min=np.zeros(3), domain_max=[0.1, 0.06, 0.12], fps=50.0)
    scene = d / "scene.yaml"
    scene.write_text(yaml.safe_dump({"solids": [dict(name="ball", shape="sphere", radius=0.012,
                                                     center=[0.05, 0.03, 0.06], density=500)]}))
    return vol, scene


@pytest.fixture(scope="module")
def still_pool(tmp_path_factory):
    """The same pool as three video frames and no solid (simulate copies them by reference,
    docs/region.md): VOLUME.h5 and no scene."""
    d = tmp_path_factory.mktemp("pool")
    water = lattice_block([0, 0, 0], [0.1, 0.06, 0.03], S)
    frames = [dict(position=water + [0.0, 0.0, 0.001 * k], velocity=np.full_like(water, 0.01 * k))
              for k in range(FRAMES + 1)]
    vol = write_volume_frames(d / "VOLUME.h5", frames, particle_radius=R,
                              domain_min=np.zeros(3), domain_max=[0.1, 0.06, 0.12], fps=50.0)
    return vol, None


@contextlib.contextmanager
def _steps(die_at: int | None = None):
    """Count the durable steps of store/simpartial.py (its ``os.replace`` and ``shutil.rmtree``
    calls); with ``die_at``, end the process at once (``os._exit``, no cleanup) before that one.
    Yields a one-element list holding the count."""
    count = [0]
    real_replace, real_rmtree = os.replace, shutil.rmtree

    def step(fn):
        def wrapped(*args, **kwargs):
            if sys._getframe(1).f_globals.get("__name__") == simpartial.__name__:
                count[0] += 1
                if count[0] == die_at:
                    os._exit(137)
            return fn(*args, **kwargs)
        return wrapped

    os.replace, shutil.rmtree = step(real_replace), step(real_rmtree)
    try:
        yield count
    finally:
        os.replace, shutil.rmtree = real_replace, real_rmtree


def _simulate(vol, scene, out, **kw):
    return simulate_stage.run(vol, out, load_config(None), frames=FRAMES, scene_path=scene,
                              progress=False, **kw)


@pytest.mark.parametrize("scene_fixture", ["floating_ball", "still_pool"])
def test_simulate_killed_before_each_durable_step_resumes_bit_identical(scene_fixture, request,
                                                                          tmp_path):
    """With a solid (every frame's rows and state in the sidecar) and without one (every frame
    a reference to VOLUME.h5's rows, its frame and state files one hard-linked file)."""
    vol, scene = request.getfixturevalue(scene_fixture)
    ref = tmp_path / "ref" / "SIM.h5"
    with _steps() as count:
        ran = _simulate(vol, scene, ref)
    n_steps = count[0]
    if scene is None:  # the copy: a frame file per frame (its state a hard link), SIM.h5
        assert "the video's particles copied" in ran.summary, ran.summary
        assert n_steps >= (FRAMES + 1) + 2
    else:  # header, a frame and its state per frame, SIM.h5
        assert n_steps >= 2 * (FRAMES + 1) + 2
    outcomes = []
    for n in range(1, n_steps + 1):
        out = tmp_path / f"die{n:02d}" / "SIM.h5"
        out.parent.mkdir()
        pid = os.fork()
        if pid == 0:  # the child: a simulate that dies before step n
            code = 0
            try:
                with _steps(die_at=n):
                    _simulate(vol, scene, out)
            except BaseException:
                code = 1
            os._exit(code)
        _, status = os.waitpid(pid, 0)
        assert os.waitstatus_to_exitcode(status) == 137, n
        seen = _state_after_kill(out, "simulate")
        done = progress(out) if partial_path(out).exists() else None
        outcomes.append(seen)
        if done and seen != "complete":  # frames kept: a plain rerun refuses to redo them
            with pytest.raises(OutputExistsError, match="--resume"):
                _simulate(vol, scene, out)
        res = _simulate(vol, scene, out, resume=True)
        if seen == "complete":
            assert res.skipped, n
        else:
            assert res.extra["resumed_from"] == (done or 0), (n, seen)
        same_datasets(out, ref)
        with h5py.File(out) as a, h5py.File(ref) as b:  # and the same root attributes
            assert {k: str(v) for k, v in a.attrs.items()} == \
                   {k: str(v) for k, v in b.attrs.items()}, n
        assert leftovers(out) == [], (n, leftovers(out))
    # every kind of moment was hit: before any frame, mid-way, and after SIM.h5 was in place
    assert "partial 0" in outcomes and f"partial {FRAMES + 1}" in outcomes
    assert any(o.startswith("partial") and 0 < int(o.split()[1]) <= FRAMES for o in outcomes)
    assert outcomes[-1] == "complete", outcomes


# --------------------------------------------------------------------------- dfsph
def test_dfsph_run_killed_or_extended_resumes_bit_identical(floating_ball, tmp_path):
    """``simulate.solver: dfsph`` carries warm starts between sub-steps (the divergence solve's
    kappa_v, the gamma_i its pressure was read with, the last step): they are in the resume
    slot (``solver/``), so a run killed after frame 1 and resumed, and a finished 1-frame run
    extended with --resume, both equal the uninterrupted run bit for bit."""
    vol, scene = floating_ball
    cfg = load_config(None, {"simulate.solver": "dfsph"})

    def sim(out, frames=FRAMES, **kw):
        return simulate_stage.run(vol, out, cfg, frames=frames, scene_path=scene,
                                  progress=False, **kw)

    ref = tmp_path / "ref" / "SIM.h5"
    sim(ref)
    with h5py.File(ref) as f:  # the contract's addition: the solver's own state per slot
        kv = f[f"resume/slot{FRAMES % 2}/solver/kappa_v"][()]
        assert len(kv) == f["frame_offsets"][-1] - f["frame_offsets"][-2] and np.any(kv)
    # killed before frame 2 is written (the header, then per frame one file holding the frame
    # and its small state, store.simpartial.ONE_FILE_STATE_BYTES: step 4)
    out = tmp_path / "killed" / "SIM.h5"
    out.parent.mkdir()
    pid = os.fork()
    if pid == 0:
        code = 0
        try:
            with _steps(die_at=FRAMES + 2):
                sim(out)
        except BaseException:
            code = 1
        os._exit(code)
    _, status = os.waitpid(pid, 0)
    assert os.waitstatus_to_exitcode(status) == 137
    assert progress(out) == FRAMES
    res = sim(out, resume=True)
    assert res.extra["resumed_from"] == FRAMES
    same_datasets(out, ref)
    # a finished shorter run extended: its SIM.h5's resume slot, not the sidecar's
    ext = tmp_path / "extended" / "SIM.h5"
    ext.parent.mkdir()
    sim(ext, frames=FRAMES - 1)
    res = sim(ext, resume=True)
    assert res.extra["resumed_from"] == FRAMES
    same_datasets(ext, ref)
