"""Helpers of the hostile-input tests (tests/test_fuzz_inputs.py, tests/test_interrupted.py).

The CLI runs in a subprocess as a user runs it, under an address-space limit (``RLIMIT_AS``)
and a wall-clock timeout, with its peak RSS measured by ``wait4``; :func:`check_outcome` asserts
the contract's rules for bad input.
"""
from __future__ import annotations

import json
import os
import resource
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import h5py
import numpy as np

from vidfluid_cli.store import open_stage

#: Address-space limit of every fuzzed command (the brief's peak-memory bound).
MEMORY_LIMIT = 2 << 30
#: Wall-clock limit of every fuzzed command, s (a tiny clip: ~1 s when all is well).
TIMEOUT = 90.0


@dataclass
class Outcome:
    rc: int
    stdout: str
    stderr: str
    seconds: float
    max_rss: int  # bytes


def _limit_memory() -> None:  # runs in the child, before exec
    resource.setrlimit(resource.RLIMIT_AS, (MEMORY_LIMIT, MEMORY_LIMIT))


def run_cli(args, cwd: Path, *, timeout: float = TIMEOUT, env: dict | None = None) -> Outcome:
    """``python -m vidfluid_cli.cli -qq ARGS`` in ``cwd`` under the memory limit and timeout."""
    cwd = Path(cwd)
    out_f, err_f = cwd / ".stdout", cwd / ".stderr"
    e = dict(os.environ, NUMBA_NUM_THREADS="1", OMP_NUM_THREADS="1")
    e.update(env or {})
    t0 = time.monotonic()
    with open(out_f, "wb") as fo, open(err_f, "wb") as fe:
        p = subprocess.Popen([sys.executable, "-m", "vidfluid_cli.cli", "-qq",
                              *[str(a) for a in args]], cwd=cwd, stdout=fo, stderr=fe,
                             stdin=subprocess.DEVNULL, env=e, preexec_fn=_limit_memory)
        while True:
            pid, status, usage = os.wait4(p.pid, os.WNOHANG)
            if pid:
                break
            if time.monotonic() - t0 > timeout:
                p.kill()
                pid, status, usage = os.wait4(p.pid, 0)
                raise AssertionError(f"timed out after {timeout} s: vidfluid {args}")
            time.sleep(0.02)
    p.returncode = os.waitstatus_to_exitcode(status)
    secs = time.monotonic() - t0
    res = Outcome(p.returncode, out_f.read_text(errors="replace"),
                  err_f.read_text(errors="replace"), secs, usage.ru_maxrss * 1024)
    out_f.unlink()
    err_f.unlink()
    return res


def leftovers(out: Path) -> list[str]:
    """Temporaries of ``out`` left beside it (``.NAME.<pid>.tmp[.h5]``, ``.old``) and simulate's
    sidecar ``NAME.partial`` (store/simpartial.py)."""
    return sorted(p.name for p in out.parent.iterdir()
                  if (p.name.startswith(f".{out.name}.") and not p.name.startswith(".std"))
                  or p.name == f"{out.name}.partial")


def check_outcome(res: Outcome, out: Path, *, names: tuple[str, ...], stage: str | None,
                  fields: tuple[str, ...] = ()) -> str:
    """The contract's rules for one command on a possibly hostile input; returns its verdict.

    Exit 0 with a valid output; or exit 2, exactly one line ``vidfluid: error: ...`` on stderr
    naming one of ``names`` (the file) and, when given, one of ``fields``, and nothing at
    ``out``; or exit 1 only for a simulation that became unstable (the contract's run failure).
    Never a traceback, an internal error, a kill, more than the memory limit or the timeout.
    """
    err = res.stderr.strip()
    ctx = f"rc={res.rc} stderr={err[-2000:]!r}"
    assert "Traceback" not in res.stderr, ctx
    assert "internal error" not in err, ctx
    assert res.rc in (0, 1, 2), ctx
    assert res.max_rss < MEMORY_LIMIT, (res.max_rss, ctx)
    assert leftovers(out) == [], (leftovers(out), ctx)
    if res.rc == 2:
        lines = err.splitlines()
        assert len(lines) == 1 and lines[0].startswith("vidfluid: error: "), ctx
        assert any(n in err for n in names), (names, ctx)
        if fields:
            assert any(f in err for f in fields), (fields, ctx)
        assert not out.exists(), ctx
        return "exit 2"
    if res.rc == 1:
        assert stage == "simulate" and "became unstable" in err, ctx
        return "exit 1 (unstable)"
    assert out.exists(), ctx
    if stage == "mesh":
        manifest = json.loads((out / "manifest.json").read_text())
        assert manifest["complete"] is True, manifest
    elif stage is not None:
        with open_stage(out, stage) as r:
            for name in ("height", "u", "v", "position", "velocity"):
                if name in r and r[name].size:
                    assert np.all(np.isfinite(r[name][()])), (name, ctx)
    return "exit 0"


def same_datasets(a: Path, b: Path, *, skip: tuple[str, ...] = ()) -> None:
    """Every dataset of HDF5 file ``a`` equals that of ``b`` (NaN equal to NaN), bar ``skip``."""
    def names(f: h5py.File) -> list[str]:
        out: list[str] = []
        f.visititems(lambda n, o: out.append(n) if isinstance(o, h5py.Dataset) else None)
        return sorted(n for n in out if not (skip and n.startswith(skip)))

    with h5py.File(a, "r") as fa, h5py.File(b, "r") as fb:
        assert names(fa) == names(fb), (names(fa), names(fb))
        for n in names(fa):
            x, y = fa[n][()], fb[n][()]
            assert x.shape == y.shape and x.dtype == y.dtype, n
            np.testing.assert_array_equal(x, y, err_msg=n)
