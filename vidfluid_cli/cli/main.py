"""The ``vidfluid`` click group: logging, error reporting and the command registry.

Errors are one line on stderr, ``vidfluid: error: <file>: <field>: <what>``, with exit status 2
for bad usage or input and 1 for a failure while running; a traceback only with ``--debug``/``-v``.
"""
from __future__ import annotations

import importlib
import logging
import os
import sys

import click

from .. import __version__
from ..errors import VidfluidError

log = logging.getLogger("vidfluid_cli")

#: command name -> module in vidfluid_cli.cli defining a click command of that name
COMMANDS = {
    "reconstruct": "reconstruct",
    "velocity": "velocity",
    "volumize": "volumize",
    "simulate": "simulate",
    "mesh": "mesh",
    "run": "run",
    "batch": "batch",
    "synth": "synth",
    "info": "info",
}


class CliError(click.ClickException):
    """A VidfluidError as click shows it: one line, the right exit status."""

    def __init__(self, message: str, exit_code: int) -> None:
        super().__init__(message)
        self.exit_code = exit_code

    def show(self, file=None) -> None:
        click.echo(f"vidfluid: error: {one_line(self.format_message())}", err=True)


def one_line(message: str) -> str:
    """``message`` with every character that is not printable escaped (``\\n``, ``\\x1e``):
    an error quotes values from the user's files, and a newline, a record separator or a
    U+2028 among them would split the one line that scripts parse."""
    return "".join(c if c.isprintable() else repr(c)[1:-1] for c in message)


class VidfluidGroup(click.Group):
    """Loads commands lazily (so `vidfluid --help` is fast) and turns errors into one line."""

    def list_commands(self, ctx: click.Context) -> list[str]:
        return list(COMMANDS)

    def get_command(self, ctx: click.Context, name: str) -> click.Command | None:
        if name not in COMMANDS:
            return None
        module = importlib.import_module(f"{__package__}.{COMMANDS[name]}")
        return getattr(module, name.replace("-", "_"))

    def invoke(self, ctx: click.Context):
        try:
            return super().invoke(ctx)
        except VidfluidError as e:
            if ctx.obj and ctx.obj.get("debug"):
                log.exception("traceback")
            raise CliError(str(e), e.exit_code) from None
        except (click.exceptions.Exit, click.ClickException, click.Abort):
            raise
        except KeyboardInterrupt:
            raise CliError("interrupted", 130) from None
        except BrokenPipeError:  # `vidfluid info F | head`: the reader left; so do we, quietly
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, sys.stdout.fileno())
            raise click.exceptions.Exit(141) from None
        except Exception as e:  # a bug: say so in one line unless debugging
            if ctx.obj and ctx.obj.get("debug"):
                raise
            raise CliError(f"internal error: {type(e).__name__}: {e} (rerun with --debug for "
                           f"the traceback)", 1) from None


def _setup_logging(level: int) -> None:
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(logging.Formatter("vidfluid: %(message)s"))
    root = logging.getLogger("vidfluid_cli")
    root.handlers[:] = [handler]
    root.setLevel(level)
    root.propagate = False


@click.group(cls=VidfluidGroup, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="vidfluid")
@click.option("--debug", is_flag=True, help="Show tracebacks and debug messages.")
@click.option("-v", "--verbose", count=True, help="More messages on stderr (and tracebacks).")
@click.option("-q", "--quiet", count=True, help="Fewer messages on stderr (warnings and errors).")
@click.pass_context
def cli(ctx: click.Context, debug: bool, verbose: int, quiet: int) -> None:
    """Turn one video of water into a re-simulated 3D fluid that new solids can fall into.

    \b
    Stages (each reads and writes an HDF5 stage file, so a run resumes from any stage):
      reconstruct  video -> height field per frame (shape from shading)    RECON.h5
      velocity     heights -> shallow-water velocity per frame             VELOCITY.h5
      volumize     surface -> particles down to the river bed              VOLUME.h5
      simulate     SPH + rigid bodies, corrected toward the video          SIM.h5
      mesh         particles -> PLY surfaces, rendered frames and MP4      OUTDIR/
    `vidfluid run CONFIG.yaml` runs them all; `vidfluid synth` makes a test clip with its truth.
    """
    ctx.ensure_object(dict)
    ctx.obj["debug"] = debug or verbose > 0
    level = logging.DEBUG if (debug or verbose) else logging.INFO
    if quiet:
        level = logging.WARNING if quiet == 1 else logging.ERROR
    ctx.obj["quiet"] = quiet > 0
    _setup_logging(level)


def main() -> None:
    """Console entry point."""
    cli(prog_name="vidfluid")
