"""The command-line skeleton: help, info, synth, error form."""
from __future__ import annotations

import h5py
import pytest

from conftest import assert_one_line_error
from vidfluid_cli.cli.main import COMMANDS


def test_help_lists_commands(invoke):
    r = invoke("--help")
    assert r.exit_code == 0
    for name in COMMANDS:
        assert name in r.output


@pytest.mark.parametrize("name", list(COMMANDS))
def test_every_command_has_help(invoke, name):
    r = invoke(name, "--help")
    assert r.exit_code == 0 and "Usage: " in r.output and len(r.output) > 100


def test_synth_and_info(invoke, tmp_path):
    r = invoke("synth", tmp_path / "c", "--preset", "tiny", "--kind", "waves")
    assert r.exit_code == 0, r.output
    assert r.stdout.strip() == str(tmp_path / "c")
    r = invoke("info", tmp_path / "c" / "truth.h5")
    assert r.exit_code == 0 and "height" in r.stdout and "4x32x40" in r.stdout


def test_info_on_bad_files(invoke, tmp_path):
    assert_one_line_error(invoke("info", tmp_path / "none.h5"), "none.h5", "no such file")
    (tmp_path / "t.h5").write_text("not hdf5")
    assert_one_line_error(invoke("info", tmp_path / "t.h5"), "t.h5", "not an HDF5 file")


def test_info_shows_stage_attrs(invoke, tmp_path):
    p = tmp_path / "v.h5"
    with h5py.File(p, "w") as f:
        f.attrs.update(vidfluid_stage="volumize", schema_version=1, complete=True,
                       particle_radius=0.01)
        f["position"] = [[0.0, 0, 0]]
    r = invoke("info", p)
    assert "volumize" in r.stdout and "particle_radius" in r.stdout
