"""Parquet result tables with provenance in the file's metadata; atomic writes; cache lookup by hash.

A table lives at <results>/<experiment>/<hash>.parquet. Its schema metadata key b"accplat" holds JSON:
the resolved config, its hash, the package version, the code version, the git commit, and timings.
"""

from __future__ import annotations

import fcntl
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
# Modules whose source decides the numbers: any edit to them changes every cache key. Presentation (views/,
# recording.py, figures' labels) and orchestration (experiments.py, executors.py, cli.py) are not among them.
NUMERIC_MODULES = ("kernel.py", "simulate.py", "leaders.py", "stability.py", "config.py", "params.py", "search.py",
                   *sorted(f"kinds/{p.name}" for p in (PACKAGE_DIR / "kinds").glob("*.py")))


def code_version() -> str:
    """The package version plus a hash of the numeric modules' source: part of every cache key."""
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


TMP_SUFFIX = ".tmp"


def clean_stale_temps(directory: Path) -> list[Path]:
    """Remove temp files left by writers that died (SIGKILL, power loss). A live writer holds an exclusive
    lock on its temp file until the rename, so a temp file whose lock can be taken is stale."""
    removed = []
    if not directory.is_dir():
        return removed
    for tmp in directory.glob(f".*{TMP_SUFFIX}"):
        try:
            fd = os.open(tmp, os.O_RDONLY)
        except OSError:
            continue
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            continue  # a live writer has it
        else:
            tmp.unlink(missing_ok=True)
            removed.append(tmp)
        finally:
            os.close(fd)
    return removed


def atomic_write_bytes(path: Path, write) -> None:
    """Call write(tmp_path), then rename into place: a reader never sees a partial file under `path`.

    The temp file sits in the same directory (same file system, so the rename is atomic) and is locked for
    the whole write, which lets `clean_stale_temps` tell a dead writer's leftovers from a live one's. Two
    writers of the same target each use their own temp file; the last rename wins and both are whole.
    """
    path.parent.mkdir(parents=True, exist_ok=True)
    clean_stale_temps(path.parent)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=TMP_SUFFIX, dir=path.parent)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        write(Path(tmp))
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    finally:
        os.close(fd)


def write_table(path: Path, table: pd.DataFrame, meta: dict) -> None:
    meta = dict(meta, data_sha256=data_sha256(table))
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


def data_sha256(table: pd.DataFrame) -> str:
    """sha256 of the table's data and schema (Arrow IPC, without the provenance metadata): equal for equal
    results, whatever the run's timings."""
    arrow = pa.Table.from_pandas(table, preserve_index=False).replace_schema_metadata(None)
    sink = pa.BufferOutputStream()
    with pa.ipc.new_stream(sink, arrow.schema) as writer:
        writer.write_table(arrow)
    return hashlib.sha256(sink.getvalue().to_pybytes()).hexdigest()


def check_cached(path: Path, config_hash: str, config: dict | None = None) -> str | None:
    """None if `path` is a usable cache hit for this hash (and config); else why not, in a few words.

    Usable: it reads back whole, its stored hash is the one asked for, its stored config (when given) is
    the one asked for, and its data hash matches the one stored at write time.
    """
    if not path.is_file():
        return "missing"
    try:
        table, meta = read_table(path)
    except Exception as e:  # noqa: BLE001 - any unreadable file is a miss, recomputed and replaced
        return f"unreadable ({type(e).__name__})"
    if meta.get("hash") != config_hash:
        return "stored hash differs"
    if config is not None and json.dumps(meta.get("config"), sort_keys=True) != json.dumps(config, sort_keys=True):
        return "stored config does not match its hash"
    if meta.get("data_sha256") not in (None, data_sha256(table)):
        return "data does not match its stored checksum"
    return None


def cached(path: Path, config_hash: str, config: dict | None = None) -> bool:
    return check_cached(path, config_hash, config) is None


def latest(results_dir: Path, name: str) -> Path | None:
    """The most recently written table of an experiment."""
    tables = sorted((results_dir / name).glob("*.parquet"), key=lambda p: p.stat().st_mtime)
    return tables[-1] if tables else None
