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
