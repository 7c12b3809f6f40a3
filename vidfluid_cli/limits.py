"""How much memory one allocation may take, derived from the machine (issue 18, docs/robustness.md).

Every allocation whose size follows a user value (a declared dataset shape, ``--radius``, a
solid's ``size``, a far-away particle that stretches a grid) is checked here *before* it is made,
so a hostile or mistaken input ends in a one-line exit-2 error that says what to change instead
of a ``MemoryError``, an OOM kill or a swapping machine.

The budget is a fraction of the smaller of the physical memory and the address-space limit of
this process (``RLIMIT_AS``, e.g. ``ulimit -v``): one allocation may take at most
:data:`BUDGET_FRACTION` of it, leaving room for the interpreter, numba and the other arrays alive
at the same time. ``VIDFLUID_MEMORY_BUDGET`` (bytes) replaces the derived value, for machines
whose memory is shared or for tests.
"""
from __future__ import annotations

import math
import os

from .errors import InputError

#: Share of the usable memory one checked allocation may take.
BUDGET_FRACTION = 0.25


def usable_memory() -> int:
    """Bytes this process can address: min(physical memory, RLIMIT_AS), at least 64 MiB."""
    try:
        phys = os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):  # not POSIX: assume a small machine
        phys = 4 << 30
    limit = phys
    try:
        import resource
        soft, _ = resource.getrlimit(resource.RLIMIT_AS)
        if soft not in (resource.RLIM_INFINITY, -1) and soft > 0:
            limit = min(limit, soft)
    except (ImportError, ValueError, OSError):
        pass
    return max(int(limit), 64 << 20)


def memory_budget() -> int:
    """Bytes one checked allocation may take (``VIDFLUID_MEMORY_BUDGET`` overrides)."""
    env = os.environ.get("VIDFLUID_MEMORY_BUDGET")
    if env:
        try:
            return max(int(float(env)), 1)
        except ValueError:
            pass
    return int(BUDGET_FRACTION * usable_memory())


def _gb(n: float) -> str:
    return f"{n / 1e9:.3g} GB"


def check_allocation(count: float, bytes_each: float, *, what: str, where: str, fix: str,
                     error: type[InputError] = InputError) -> None:
    """Refuse (exit 2) an allocation of ``count`` items of ``bytes_each`` beyond the budget.

    Parameters
    ----------
    count : float
        Items to allocate (cells, particles, pixels); a float so that overflowing products of
        user values are compared exactly enough (inf and NaN are refused).
    bytes_each : float
        Bytes per item, all arrays of that item together.
    what : str
        What is allocated, e.g. ``"the SPH neighbour grid: 3.2e9 cells of 0.02 m"``.
    where : str
        The file and field (or option) the size comes from, e.g. ``"VOLUME.h5: domain_max"``.
    fix : str
        What the user can change, e.g. ``"use a larger particle_radius or a smaller box"``.
    error : InputError subclass
        What to raise (``StageFileError`` for a stage file's declared sizes).

    Raises
    ------
    InputError
        ``where: what needs N GB, more than the B GB this machine allows (...): fix``.
    """
    need = float(count) * float(bytes_each)
    budget = memory_budget()
    if not math.isfinite(need) or need > budget:
        size = _gb(need) if math.isfinite(need) else "unbounded memory"
        raise error(f"{where}: {what} needs {size}, more than the {_gb(budget)} one allocation "
                    f"may take on this machine ({BUDGET_FRACTION:.0%} of "
                    f"{_gb(usable_memory())}; VIDFLUID_MEMORY_BUDGET overrides): {fix}")
