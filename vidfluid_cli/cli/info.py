"""``vidfluid info FILE.h5``: stage, provenance, datasets and shapes of a stage file."""
from __future__ import annotations

import json
from pathlib import Path

import click

from ..store import summarize

_PROVENANCE = ("vidfluid_stage", "schema_version", "vidfluid_version", "complete", "fps",
               "meters_per_pixel", "rows", "cols")


def _fmt(value) -> str:
    if isinstance(value, float):
        return f"{value:.6g}"
    if isinstance(value, (list, tuple)) or hasattr(value, "tolist"):
        return "[" + ", ".join(_fmt(v) for v in (value.tolist() if hasattr(value, "tolist")
                                                  else value)) + "]"
    return str(value)


def _plain(o):
    """JSON for what a hand-written file may hold (numpy arrays and scalars, anything else)."""
    return o.tolist() if hasattr(o, "tolist") else str(o)


def _quality_lines(attrs: dict) -> list[str]:
    """The quality figure of RECON.h5 and the plausibility of VELOCITY.h5, when the file has them
    (docs/footage.md)."""
    out = []
    if "quality_correlation_mean" in attrs:
        out.append(f"  quality            shading explained r = "
                   f"{_fmt(attrs['quality_correlation_mean'])} (worst frame "
                   f"{_fmt(attrs.get('quality_correlation_min'))}), rms "
                   f"{_fmt(attrs.get('quality_rms_mean'))} of contrast "
                   f"{_fmt(attrs.get('quality_contrast_mean'))} (intensity units; per frame: "
                   f"quality_correlation, quality_rms)")
    if "froude_p99_max" in attrs:
        n = attrs.get("implausible_frames", 0)
        verdict = "plausible" if not n else f"implausible in {_fmt(n)} frames (see implausible)"
        out.append(f"  plausibility       {verdict}: Froude number <= "
                   f"{_fmt(attrs['froude_p99_max'])}, mass-balance residual <= "
                   f"{_fmt(attrs.get('mass_residual_max'))}")
    return out


@click.command()
@click.argument("file", type=click.Path(path_type=Path))
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object instead of text.")
def info(file: Path, as_json: bool) -> None:
    """Print the stage, provenance, attributes, datasets and solids of FILE.h5."""
    s = summarize(file)
    attrs = s["attrs"]
    if as_json:
        click.echo(json.dumps({"attrs": attrs, "datasets": {k: {"shape": v[0], "dtype": v[1]}
                                                            for k, v in s["datasets"].items()},
                               "groups": s["groups"]}, default=_plain, indent=1))
        return
    click.echo(f"{file}")
    click.echo(f"  stage      {attrs.get('vidfluid_stage', '(not a vidfluid stage file)')}")
    for k in _PROVENANCE[1:]:
        if k in attrs:
            click.echo(f"  {k:<18} {_fmt(attrs[k])}")
    for k in ("params", "inputs"):
        if k in attrs:
            try:
                obj = json.loads(attrs[k])
            except (TypeError, ValueError):
                obj = attrs[k]
            if k == "inputs" and isinstance(obj, dict) and all(isinstance(d, dict)
                                                                 for d in obj.values()):
                for role, d in obj.items():
                    click.echo(f"  input {role:<12} {d.get('path')}  "
                               f"{str(d.get('digest', ''))[:19]}")
            else:  # whatever a hand-written file holds there (an array, a number) still prints
                click.echo(f"  {k:<18} {json.dumps(obj, sort_keys=True, default=_plain)}")
    for line in _quality_lines(attrs):
        click.echo(line)
    other = {k: v for k, v in attrs.items() if k not in _PROVENANCE + ("params", "inputs")}
    if other:
        click.echo("  attributes")
        for k, v in other.items():
            click.echo(f"    {k:<20} {_fmt(v)}")
    click.echo("  datasets")
    solids = {}
    for name, (shape, dtype) in s["datasets"].items():
        if name.startswith("solids/"):
            solids.setdefault(name.split("/")[1], []).append((name, shape, dtype))
            continue
        click.echo(f"    {name:<20} {'x'.join(map(str, shape)) or 'scalar':<22} {dtype}")
    if solids:
        click.echo("  solids")
        for solid, rows in solids.items():
            ga = s["groups"].get(f"solids/{solid}", {})
            desc = ", ".join(f"{k}={_fmt(v)}" for k, v in ga.items())
            click.echo(f"    {solid}  {desc}")
            for name, shape, dtype in rows:
                click.echo(f"      {name.split('/', 2)[2]:<18} {'x'.join(map(str, shape)):<22} "
                           f"{dtype}")
