"""One module per stage: read the input stage file, call pure functions, write the output.

Every stage module exposes ``run(input_path, output_path, cfg, *, overwrite=False, ...)`` returning
a :class:`StageResult`; the CLI commands and ``vidfluid run`` both call it. Stage code
orchestrates (files, progress, logging); the numerics live in ``vision/``, ``sph/``, ``rigid/``,
``correct/`` and ``surface/`` as pure functions.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path


@dataclass
class StageResult:
    """What a stage did: its output, whether it skipped current work, and a one-line summary."""

    output: Path
    skipped: bool = False
    seconds: float = 0.0
    summary: str = ""
    extra: dict = field(default_factory=dict)
