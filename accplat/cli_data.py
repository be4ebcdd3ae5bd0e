"""`accplat data ...`: the measured datasets' catalogue and the data directory (accplat.data, docs/data.md)."""

from __future__ import annotations

import functools
import json
from pathlib import Path
from typing import Annotated, Optional

import typer

app = typer.Typer(help="Measured datasets: list the catalogue and what the data directory holds, fetch them.",
                  no_args_is_help=True, add_completion=False, pretty_exceptions_enable=False, rich_markup_mode=None)

DataDir = Annotated[Optional[Path], typer.Option(
    "--data-dir", help="The data directory (default: $ACCPLAT_DATA, else the user cache folder accplat/data).")]


def _fail(message: str, code: int) -> None:
    """One error line on stderr, then exit with `code` (as accplat.cli.fail, which this module cannot import at
    load time: cli.py imports this module while it is itself loading)."""
    typer.echo(f"error: {message}", err=True)
    raise typer.Exit(code)


def _errors(fn):
    """The house style of accplat.cli.user_errors: a user mistake (ConfigError) -> one line, exit 2; a failed
    download or another OS failure (URL or path, reason) -> one line, exit 1; Ctrl-C -> one line, exit 130."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        """Run the command, turning its errors into one line."""
        from .config import ConfigError
        from .data import FetchError
        from .errors import describe

        try:
            return fn(*args, **kwargs)
        except ConfigError as e:
            _fail(str(e), 2)
        except FetchError as e:
            _fail(str(e), 1)
        except OSError as e:
            _fail(describe(e), 1)
        except KeyboardInterrupt:
            _fail("interrupted; every file fetched is whole and checked, nothing partial was kept", 130)

    return wrapper


@app.command("list")
@_errors
def list_(as_json: Annotated[bool, typer.Option("--json", help="One JSON document on stdout.")] = False,
          data_dir: DataDir = None):
    """Each catalogued dataset: its origin (repo@commit), licence, citation, and per file whether the data
    directory holds it (present), lacks it (missing) or holds a copy whose content hash differs (corrupt)."""
    from . import data

    root = data.data_dir(data_dir)
    report = data.status(root)
    datasets = []
    for name, meta in data.CATALOGUE.items():
        rows = {row["name"]: row for row in report[name]}
        datasets.append({
            "name": name, "title": meta["title"], "origin": meta["origin"], "licence": meta["licence"],
            "citation": meta["citation"], "folder": str(root / name),
            "files": [{**entry, "url": data.file_url(name, entry), "state": rows[entry["name"]]["state"],
                       "path": None if rows[entry["name"]]["path"] is None else str(rows[entry["name"]]["path"])}
                      for entry in meta["files"]]})
    if as_json:
        typer.echo(json.dumps({"data_dir": str(root), "datasets": datasets}, indent=2))
        return
    typer.echo(f"data directory: {root}")
    for ds in datasets:
        states = [f["state"] for f in ds["files"]]
        summary = ", ".join(f"{states.count(s)} {s}" for s in (data.PRESENT, data.MISSING, data.CORRUPT)
                            if states.count(s))
        typer.echo(f"\n{ds['name']}: {ds['title']} ({summary})")
        typer.echo(f"  origin:   {ds['origin']['repo']}@{ds['origin']['commit']} {ds['origin']['path']}")
        typer.echo(f"  licence:  {ds['licence']}")
        typer.echo(f"  citation: {ds['citation']}")
        for f in ds["files"]:
            typer.echo(f"  {f['state']:<8} {f['name']}")
        if data.PRESENT not in states or len(set(states)) > 1:
            typer.echo(f"  fetch:    accplat data fetch {ds['name']}")


@app.command()
@_errors
def fetch(name: Annotated[str, typer.Argument(help="The dataset (see `accplat data list`).")],
          data_dir: DataDir = None,
          base_url: Annotated[Optional[str], typer.Option(
              "--base-url", hidden=True, help="Download from here instead of the origin's host (tests).")] = None):
    """Download a dataset's files from its origin's pinned commit into <data-dir>/NAME/: each checked against the
    catalogue's sha256 before it takes its final name (atomic); files already there and correct are skipped."""
    from . import data

    data.dataset_entry(name)  # an unknown name is refused before anything is created
    root = data.data_dir(data_dir)
    done = data.fetch(name, root, base_url=base_url)
    fetched = sum(1 for _, new in done if new)
    typer.echo(f"{name}: {len(done)} files in {root / name} ({fetched} fetched, {len(done) - fetched} already there)")
