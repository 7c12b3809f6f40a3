"""Shared fixtures: tiny synthetic clips (generated, never committed) and a CLI runner."""
from __future__ import annotations

import numpy as np
import pytest
from click.testing import CliRunner

from vidfluid_cli.cli.main import cli
from vidfluid_cli.synthetic import make_clip


@pytest.fixture(scope="session")
def tiny_waves(tmp_path_factory):
    """A 40x32, 6-frame lossless wave clip with its truth."""
    return make_clip(tmp_path_factory.mktemp("tiny_waves"), "waves", rows=32, cols=40, frames=6,
                     container="mkv")


@pytest.fixture(scope="session")
def small_waves(tmp_path_factory):
    """A 96x80, 8-frame lossless wave clip (slant 45 deg) with its truth."""
    return make_clip(tmp_path_factory.mktemp("small_waves"), "waves", rows=80, cols=96, frames=8,
                     container="mkv")


@pytest.fixture
def runner():
    return CliRunner()


@pytest.fixture
def invoke(runner):
    """Run ``vidfluid ARGS`` in-process; returns the click Result."""
    def _invoke(*args, **kwargs):
        return runner.invoke(cli, [str(a) for a in args], catch_exceptions=False, **kwargs)
    return _invoke


def assert_one_line_error(result, *needles, code=2):
    """The contract's error form: exit status, one line on stderr naming the problem."""
    assert result.exit_code == code, (result.exit_code, result.output)
    err = result.stderr.strip()
    assert err.startswith("vidfluid: error:"), err
    assert "Traceback" not in err
    for n in needles:
        assert n in err, (n, err)


def rng(seed=0):
    return np.random.default_rng(seed)


@pytest.fixture(scope="session")
def stage_files(tmp_path_factory):
    """RECON/VELOCITY/VOLUME/SIM.h5 of a 16x12, 4-frame clip, made by the CLI in a subprocess.

    For the hostile-input tests (tests/test_fuzz_inputs.py, tests/test_interrupted.py), which
    copy and mutate them; returns ``{"clip": path, stage: path}``, ``"dir"`` and ``"seconds"``
    (``{stage: wall seconds of its command}``).
    """
    from _hostile import run_cli
    d = tmp_path_factory.mktemp("stage_files")
    clip = make_clip(d / "clip", "waves", rows=12, cols=16, frames=4, container="mkv")
    clip_file = next(clip.glob("clip.*")) if clip.is_dir() else clip
    out = {"clip": clip_file, "dir": d, "seconds": {}}
    steps = [("reconstruct", clip_file, "RECON.h5"), ("velocity", "RECON.h5", "VELOCITY.h5"),
             ("volumize", "VELOCITY.h5", "VOLUME.h5"), ("simulate", "VOLUME.h5", "SIM.h5")]
    for cmd, src, dst in steps:
        extra = ["--light-tilt", "30", "--light-slant", "45"] if cmd == "reconstruct" else []
        res = run_cli([cmd, src, "-o", dst, *extra], d)
        assert res.rc == 0, res.stderr
        out[cmd] = d / dst
        out["seconds"][cmd] = res.seconds
    return out


@pytest.fixture(scope="session")
def demo_chain(tmp_path_factory):
    """`make demo` cut to its first 4 frames: the built-in clip (``synth --preset demo``) run
    through ``simulate`` with configs/demo.yaml by the CLI, in-process (the mesh, USD and
    Blender tests). Returns ``{"dir", "config", "clip", "SIM.h5"}``."""
    from pathlib import Path
    root = Path(__file__).resolve().parents[1]
    d = tmp_path_factory.mktemp("demo_chain")
    run = CliRunner()
    res = run.invoke(cli, ["synth", str(d / "clip"), "--kind", "waves", "--preset", "demo",
                           "--frames", "4"], catch_exceptions=False)
    assert res.exit_code == 0, res.output
    config = root / "configs" / "demo.yaml"
    res = run.invoke(cli, ["run", str(config), "--input", str(d / "clip" / "clip.mkv"),
                           "--workdir", str(d / "work"), "--to", "simulate"],
                     catch_exceptions=False)
    assert res.exit_code == 0, res.output
    return {"dir": d, "config": config, "clip": d / "clip" / "clip.mkv",
            "SIM.h5": d / "work" / "SIM.h5"}
