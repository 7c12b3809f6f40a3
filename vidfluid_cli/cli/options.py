"""Options shared by several commands, defined once (as rasterio's ``rio/options.py`` does)."""
from __future__ import annotations

from pathlib import Path

import click

config_option = click.option(
    "--config", "config_path", type=click.Path(dir_okay=False, path_type=Path), default=None,
    help="YAML config (the one `vidfluid run` takes); this command reads its own section.")
overwrite_option = click.option(
    "--overwrite", is_flag=True, default=False,
    help="Compute the output again, even when it is current (default: skip a current output, "
         "refuse any other).")


def output_option(help_text: str, *, file: bool = True):
    """``-o/--output`` for a file (or a folder when ``file`` is False)."""
    return click.option("-o", "--output", "output", required=True,
                        type=click.Path(dir_okay=not file, file_okay=file, path_type=Path),
                        help=help_text)


def input_argument(name: str):
    """A positional input path (existence is checked by the stage, with a clear message)."""
    return click.argument(name, type=click.Path(path_type=Path))
