"""`accplat data ...`: the measured datasets' catalogue and the data directory (accplat.data, docs/data.md)."""

from __future__ import annotations

import typer

app = typer.Typer(help="Measured datasets: list the catalogue and what the data directory holds, fetch them.",
                  no_args_is_help=True, add_completion=False, pretty_exceptions_enable=False, rich_markup_mode=None)
