"""Parquet result tables with provenance in the file's metadata; atomic writes; cache lookup by hash.

A table lives at <results>/<experiment>/<hash>.parquet. Its schema metadata key b"accplat" holds JSON:
the resolved config, its hash, the package version, the code version, the git commit, and timings.
"""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
import tempfile
from pathlib import Path

import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from . import __version__

META_KEY = b"accplat"
PACKAGE_DIR = Path(__file__).resolve().parent
# Modules whose source decides the numbers: any edit to them changes every cache key.
NUMERIC_MODULES = ("kernel.py", "simulate.py", "leaders.py", "stability.py", "sweep.py", "config.py")


def code_version() -> str:
    h = hashlib.sha256(__version__.encode())
    for name in NUMERIC_MODULES:
        h.update((PACKAGE_DIR / name).read_bytes())
    return f"{__version__}+{h.hexdigest()[:12]}"


def git_commit() -> str | None:
    try:
        out = subprocess.run(["git", "rev-parse", "HEAD"], cwd=PACKAGE_DIR, capture_output=True, text=True,
                             timeout=5)
    except (OSError, subprocess.SubprocessError):
        return None
    if out.returncode != 0:
        return None
    dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=PACKAGE_DIR,
                           capture_output=True, text=True, timeout=5).stdout.strip()
    return out.stdout.strip() + ("-dirty" if dirty else "")


def table_path(results_dir: Path, name: str, config_hash: str) -> Path:
    return results_dir / name / f"{config_hash}.parquet"


def atomic_write_bytes(path: Path, write) -> None:
    """Call write(tmp_path), then rename into place: a reader never sees a partial file."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    try:
        write(Path(tmp))
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def write_table(path: Path, table: pd.DataFrame, meta: dict) -> None:
    arrow = pa.Table.from_pandas(table, preserve_index=False)
    arrow = arrow.replace_schema_metadata({**(arrow.schema.metadata or {}),
                                           META_KEY: json.dumps(meta, sort_keys=True).encode()})
    atomic_write_bytes(path, lambda tmp: pq.write_table(arrow, tmp))


def read_meta(path: Path) -> dict:
    schema = pq.read_schema(path)
    return json.loads(schema.metadata[META_KEY])


def read_table(path: Path) -> tuple[pd.DataFrame, dict]:
    arrow = pq.read_table(path)
    return arrow.to_pandas(), json.loads(arrow.schema.metadata[META_KEY])


def cached(path: Path, config_hash: str) -> bool:
    """A usable cache hit: the file reads back whole and its stored hash is the one asked for."""
    if not path.is_file():
        return False
    try:
        meta = read_meta(path)
        pq.read_table(path)  # a truncated file fails here, not at plot time
    except Exception:  # noqa: BLE001 - any unreadable file is a miss, recomputed and replaced
        return False
    return meta.get("hash") == config_hash


def latest(results_dir: Path, name: str) -> Path | None:
    """The most recently written table of an experiment."""
    tables = sorted((results_dir / name).glob("*.parquet"), key=lambda p: p.stat().st_mtime)
    return tables[-1] if tables else None
