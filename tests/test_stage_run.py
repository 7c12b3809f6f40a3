"""`vidfluid run` orchestration, with stand-in stages (the real chain is tested end to end)."""
from __future__ import annotations

import pytest

from vidfluid_cli.config import load_config
from vidfluid_cli.errors import ConfigError, InputError
from vidfluid_cli.stages import StageResult
from vidfluid_cli.stages.pipeline import STAGE_NAMES, run_pipeline, summary_table


class FakeStages:
    """Stages that copy their input's text into their output, skipping when it is current."""

    def __init__(self):
        self.calls = []

    def __call__(self, name):
        def run(input_path, output_path, cfg, *, overwrite=False, resume=False):
            self.calls.append((name, resume))
            text = f"{name}({input_path.read_text() if input_path.is_file() else 'dir'})"
            if output_path.exists() and output_path.read_text() == text:
                return StageResult(output_path, skipped=True)
            output_path.write_text(text)
            return StageResult(output_path, summary=name)
        return run


@pytest.fixture
def setup(tmp_path):
    (tmp_path / "clip.mkv").write_text("video")
    (tmp_path / "c.yaml").write_text("input:\n  path: clip.mkv\nworkdir: w\n")
    return load_config(tmp_path / "c.yaml"), tmp_path


def test_runs_all_stages_in_order_then_skips(setup):
    cfg, tmp = setup
    fake = FakeStages()
    res = run_pipeline(cfg, stage_fn=fake)
    assert [n for n, _ in res] == list(STAGE_NAMES)
    assert (tmp / "w" / "mesh").read_text().startswith("mesh(simulate(volumize(")
    assert not any(r.skipped for _, r in res)
    res = run_pipeline(cfg, stage_fn=fake)
    assert all(r.skipped for _, r in res)
    assert all(resume for _, resume in fake.calls)  # an interrupted simulate resumes
    table = summary_table(res)
    assert "skipped" in table and "total" in table and "SIM.h5" in table


def test_from_to_reruns_a_part(setup):
    cfg, tmp = setup
    run_pipeline(cfg, stage_fn=FakeStages())
    fake = FakeStages()
    res = run_pipeline(cfg, start="velocity", stop="volumize", stage_fn=fake)
    assert [n for n, _ in res] == ["velocity", "volumize"]
    assert not any(r.skipped for _, r in res)          # forced, even though current
    assert fake.calls == [("velocity", False), ("volumize", False)]


def test_from_needs_the_previous_output(setup):
    cfg, tmp = setup
    with pytest.raises(InputError, match="RECON.h5"):
        run_pipeline(cfg, start="velocity", stage_fn=FakeStages())
    with pytest.raises(ConfigError, match="comes after"):
        run_pipeline(cfg, start="mesh", stop="velocity", stage_fn=FakeStages())


def test_needs_an_input(tmp_path):
    (tmp_path / "c.yaml").write_text("workdir: w\n")
    with pytest.raises(ConfigError, match="input.path"):
        run_pipeline(load_config(tmp_path / "c.yaml"), stage_fn=FakeStages())
