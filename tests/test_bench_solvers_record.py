"""benchmarks/bench_solvers.py's record: a run of one block size must not drop another size's
rows from the ``solvers`` section (issue 19 asks 30k, 97k and 300k side by side, and a 300k
round takes ~20 min, so the sizes are measured in separate invocations).

The harness writes a record of two invocations (30k in the first, 300k in the second, then a
rerun of 30k) and draws the section the way ``--append`` / ``--redraw`` do; no solver runs.
"""
from __future__ import annotations

import argparse

from benchmarks import bench_solvers as bs
from vidfluid_cli.config import SimulateConfig


def _args(**kw):
    base = dict(duration=0.1, rounds=2, candidate=None)
    return argparse.Namespace(**{**base, **kw})


def _result(n, wall, load):
    return dict(solver="wcsph", particles=n, substeps=10, wall_per_simulated_s=wall,
                iterations=0.0, iterations_divergence=0.0, rss_growth_per_particle_kb=0.5,
                load=load)


def _peer(n, wall, load):
    return dict(particles=n, steps=5, wall_per_simulated_s=wall, rss_per_particle_kb=1.0,
                load=load)


def _write_run(path, date, side, n, walls, peer_walls, load):
    run = bs.run_meta(_args(), f"cmd --sides {side}", load, date=date, commit="abc1234")
    for k, (w, p) in enumerate(zip(walls, peer_walls)):
        bs.record(run, "block", _result(n, w, load), path=path, side=side, who="wcsph", round=k)
        bs.record(run, "block", _peer(n, p, load), path=path, side=side, who="splishsplash",
                  round=k)
    return run


def _section(path, run_now=None):
    block, dam = bs.select(bs.load_record(path), [], run_now, True, None)
    return bs.write_solvers(block, dam, SimulateConfig(), None, None, False)


def test_append_keeps_the_other_sizes_and_says_which_run(tmp_path):
    rec = tmp_path / "rows.jsonl"
    _write_run(rec, "2026-12-15 19:00 UTC", 31, 29791, [60.0, 70.0], [66.0, 77.0], 0.8)
    _write_run(rec, "2026-12-15 20:00 UTC", 67, 300763, [800.0, 900.0], [2000.0, 2700.0], 2.5)
    md = _section(rec)
    assert "| 29,791 | vidfluid wcsph" in md and "| 300,763 | vidfluid wcsph" in md
    # each size's own rounds, medians and ratios (66/60, 77/70 and 2000/800, 2700/900)
    assert "60.0 (0.8), 70.0 (0.8) | **65.0**" in md
    assert "800.0 (2.5), 900.0 (2.5) | **850.0**" in md
    assert "1.10, 1.10 | **1.10**" in md and "2.50, 3.00 | **2.75**" in md
    # one provenance line per invocation, naming its sizes and its start load
    assert "- 29,791: `cmd --sides 31`" in md and "load average at the start 0.8" in md
    assert "- 300,763: `cmd --sides 67`" in md and "load average at the start 2.5" in md
    assert md.index("29,791 | vidfluid") < md.index("300,763 | vidfluid")


def test_a_rerun_of_a_size_replaces_only_that_size(tmp_path):
    rec = tmp_path / "rows.jsonl"
    _write_run(rec, "2026-12-15 19:00 UTC", 31, 29791, [60.0, 70.0], [66.0, 77.0], 0.8)
    _write_run(rec, "2026-12-15 20:00 UTC", 67, 300763, [800.0, 900.0], [2000.0, 2700.0], 2.5)
    now = _write_run(rec, "2026-12-15 21:00 UTC", 31, 29791, [50.0, 52.0], [70.0, 72.0], 1.5)
    md = _section(rec, now)
    assert "60.0 (0.8)" not in md and "50.0 (1.5), 52.0 (1.5) | **51.0**" in md
    assert "800.0 (2.5), 900.0 (2.5)" in md
    # without --append only this invocation's rows are drawn
    block, _ = bs.select(bs.load_record(rec), [31], now, False, None)
    assert sorted(block) == [31]
