"""Parquet result tables with provenance in the file's metadata; atomic writes; cache lookup by hash.

A table lives at <results>/<experiment>/<hash>.parquet. Its schema metadata key b"accplat" holds JSON:
the resolved config, its hash, the package version, the code version, the git commit, timings, and the
environment it was computed in (`environment()`: Python and library versions, platform, CPU).
"""

from __future__ import annotations

import fcntl
import functools
import hashlib
import json
import os
import platform
import subprocess
import tempfile
from importlib import metadata
from pathlib import Path

from typing import TYPE_CHECKING

from . import __version__
from .errors import OutputError, os_reason

if TYPE_CHECKING:  # pandas and pyarrow are imported where a table is read or written: `status` needs neither
    import pandas as pd

META_KEY = b"accplat"
PACKAGE_DIR = Path(__file__).resolve().parent
# Modules whose source decides the numbers of every table: the kernel, its elementary functions and its wrappers,
# the laws, the linear analysis, the config. Presentation (views/, recording.py, figures' labels) and
# orchestration (experiments.py, executors.py, cli.py) are not among them. A table's key adds its own kind's module
# and the kind modules that one imports (`kind_modules`), so adding a kind, or editing another, leaves it as it is.
CORE_MODULES = ("kernel.py", "elementary.py", "random.py", "simulate.py", "leaders.py", "road.py", "stability.py",
                "config.py", "params.py", "parameter.py", "search.py", "ensemble.py",
                *sorted(f"laws/{p.name}" for p in (PACKAGE_DIR / "laws").glob("*.py")))
# Numeric modules outside the core that only some kinds use: a kind whose modules import one (`from .. import name`,
# `from ..name import`), directly or through another of them, has it in its key, the others do not (an edit of the
# calibration leaves the paper's tables). A folder stands for every module of that package: the trace readers decide
# what a fit sees, and data.py the content hash a fit's key holds.
KIND_NUMERIC = ("calibrate.py", "data.py", "traces", "transfer.py", "replay.py", "closed_ring.py")


def numeric_files(entry: str, package_dir: Path | None = None) -> tuple[str, ...]:
    """The files of a KIND_NUMERIC entry: the module itself, or a package's modules in name order."""
    if entry.endswith(".py"):
        return (entry,)
    return tuple(sorted(f"{entry}/{p.name}" for p in ((package_dir or PACKAGE_DIR) / entry).glob("*.py")))


NUMERIC_MODULES = CORE_MODULES + tuple(f for m in KIND_NUMERIC for f in numeric_files(m)) + tuple(
    sorted(f"kinds/{p.name}" for p in (PACKAGE_DIR / "kinds").glob("*.py")))


def package_modules(folder: str, name: str, package_dir: Path | None = None) -> tuple[str, ...]:
    """Module `name` of the subpackage `folder` (kinds, views), that package's registry, and every module of it that
    one imports (`from .name import`, `from . import name`), transitively: the code of that folder a result of
    kind `name` depends on."""
    import re

    root = (package_dir or PACKAGE_DIR) / folder
    todo, seen = [name, "__init__"], set()
    while todo:
        name = todo.pop()
        if name in seen or not (root / f"{name}.py").is_file():
            continue
        seen.add(name)
        text = (root / f"{name}.py").read_text(encoding="utf-8")
        todo += re.findall(r"^from \.(\w+) import", text, re.M)
        for group in re.findall(r"^from \. import ([\w, ]+)", text, re.M):
            todo += [n.strip() for n in group.split(",")]
    return tuple(sorted(f"{folder}/{n}.py" for n in seen))


def kind_modules(kind: str, package_dir: Path | None = None) -> tuple[str, ...]:
    """The kind's module, the registry, and every kind module it imports, transitively, with the KIND_NUMERIC
    modules they import, and those these import: the code beyond the core a table of that kind depends on."""
    import re

    root = package_dir or PACKAGE_DIR
    own = package_modules("kinds", kind, package_dir)
    texts = [(root / n).read_text(encoding="utf-8") for n in own if (root / n).is_file()]
    extra: list[str] = []
    while True:
        found = [m for m in KIND_NUMERIC if m not in extra and any(
            re.search(rf"^\s*from \.+{m.removesuffix('.py')}\b[\w.]* import|^\s*from \.+ import .*\b"
                      rf"{m.removesuffix('.py')}\b", t, re.M) for t in texts)]
        if not found:
            break
        extra += found
        texts = [(root / f).read_text(encoding="utf-8") for m in found for f in numeric_files(m, package_dir)]
    return own + tuple(f for m in KIND_NUMERIC if m in extra for f in numeric_files(m, package_dir))


_DIGESTS: dict = {}


def sources_digest(names: tuple[str, ...], prefix: bytes = b"") -> str:
    """sha256 of `prefix` and the named package files' bytes, in order; computed once per process for the same
    files (each file's size and modification time key the cached value)."""
    paths = [PACKAGE_DIR / n for n in names]
    stamp = (prefix, str(PACKAGE_DIR), tuple((n, p.stat().st_size, p.stat().st_mtime_ns) for n, p in zip(names, paths)))
    if stamp not in _DIGESTS:
        h = hashlib.sha256(prefix)
        for p in paths:
            h.update(p.read_bytes())
        _DIGESTS[stamp] = h.hexdigest()
    return _DIGESTS[stamp]


def code_version(kind: str | None = None) -> str:
    """accplat's version plus a hash of the source the numbers depend on: the core modules and, for a kind, its own
    kind modules (`kind_modules`); without a kind, every kind (`accplat --version`)."""
    names = CORE_MODULES + (kind_modules(kind) if kind else tuple(n for n in NUMERIC_MODULES
                                                                  if n.startswith("kinds/")))
    return f"{__version__}+{sources_digest(names, __version__.encode())[:12]}"


def git_commit() -> str | None:
    """The repository's HEAD commit (with "-dirty" for uncommitted edits), or None outside a git checkout."""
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


# The distributions whose versions can move the numbers or the files (recorded, never part of the cache key).
ENVIRONMENT_PACKAGES = ("numpy", "numba", "llvmlite", "pandas", "pyarrow", "rerun-sdk")


def cpu_model() -> str:
    """The CPU's model name (Linux: /proc/cpuinfo), else what `platform` knows, else "unknown"."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.lower().startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def _dist_version(name: str) -> str | None:
    """The installed version of distribution `name`, or None where it is not installed."""
    try:
        return metadata.version(name)
    except metadata.PackageNotFoundError:
        return None


@functools.cache
def environment() -> dict:
    """What a result was computed with: Python, the numeric and I/O libraries, the platform and the CPU.

    Stored in every table's metadata and in the manifest so that a number can be traced to its environment
    months later; not part of the cache key (the lock file pins these; see the README, "Environment").
    """
    env = dict(python=platform.python_version(), platform=platform.platform(), cpu_model=cpu_model(),
               cpu_count=os.cpu_count())
    env.update({name.replace("-", "_"): _dist_version(name) for name in ENVIRONMENT_PACKAGES})
    return env


def table_path(results_dir: Path, name: str, config_hash: str) -> Path:
    """Where the table of config `config_hash` of experiment `name` lives."""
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


def _umask() -> int:
    """The process's umask, read without changing it where Linux shows it (/proc/self/status); elsewhere
    set and restored at once."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("Umask:"):
                return int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def atomic_write_bytes(path: Path, write) -> None:
    """Call write(tmp_path), then rename into place: a reader never sees a partial file under `path`.

    The temp file sits in the same directory (same file system, so the rename is atomic) and is locked for
    the whole write, which lets `clean_stale_temps` tell a dead writer's leftovers from a live one's. Two
    writers of the same target each use their own temp file; the last rename wins and both are whole.
    The file gets the mode a plain open() would give it (0666 less the umask), not mkstemp's 0600.
    Any OSError (no permission, a full disk, a file-size limit, a parent that is a file) becomes an
    OutputError naming `path` (or the directory that could not be made) and the reason; the temp file is
    removed and whatever was under `path` before stays as it was.
    """
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise OutputError(e.filename or path.parent, f"cannot create directory: {os_reason(e)}") from e
    clean_stale_temps(path.parent)
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=TMP_SUFFIX, dir=path.parent)
    except OSError as e:
        raise OutputError(path, f"cannot write: {os_reason(e)}") from e
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        write(Path(tmp))
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, path)
    except BaseException as e:
        Path(tmp).unlink(missing_ok=True)
        if isinstance(e, OSError):
            raise OutputError(path, f"cannot write: {os_reason(e)}") from e
        raise
    finally:
        os.close(fd)


def write_table(path: Path, table: pd.DataFrame, meta: dict) -> None:
    """Write `table` to `path` (atomically) with `meta` and the data's checksum in the schema metadata; stamp it as
    verified (`stamp`), with the metadata as it reads back."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    meta = dict(meta, data_sha256=data_sha256(table))
    arrow = pa.Table.from_pandas(table, preserve_index=False)
    arrow = arrow.replace_schema_metadata({**(arrow.schema.metadata or {}),
                                           META_KEY: json.dumps(meta, sort_keys=True).encode()})
    atomic_write_bytes(path, lambda tmp: pq.write_table(arrow, tmp))
    set_stamp(path, meta=json.loads(json.dumps(meta, sort_keys=True)))


def read_meta(path: Path) -> dict:
    """The provenance metadata of a stored table (reads the schema only)."""
    import pyarrow.parquet as pq

    schema = pq.read_schema(path)
    return json.loads(schema.metadata[META_KEY])


def stored_meta(path: Path) -> dict:
    """A stored table's metadata: from its stamp where the file is the one stamped, else read (`read_meta`)."""
    s = stamp(path)
    return s["meta"] if s is not None and isinstance(s.get("meta"), dict) else read_meta(path)


def file_sha256(path: Path) -> str:
    """sha256 of a file's bytes: from its stamp (`sha256`) where the file is the one stamped, else computed."""
    s = stamp(path)
    if s is not None and isinstance(s.get("sha256"), str):
        return s["sha256"]
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def read_table(path: Path) -> tuple[pd.DataFrame, dict]:
    """A stored table and its provenance metadata."""
    import pyarrow.parquet as pq

    arrow = pq.read_table(path)
    return arrow.to_pandas(), json.loads(arrow.schema.metadata[META_KEY])


def data_sha256(table: pd.DataFrame) -> str:
    """sha256 of the table's data and schema (Arrow IPC, without the provenance metadata): equal for equal
    results, whatever the run's timings."""
    import pyarrow as pa

    arrow = pa.Table.from_pandas(table, preserve_index=False).replace_schema_metadata(None)
    sink = pa.BufferOutputStream()
    with pa.ipc.new_stream(sink, arrow.schema) as writer:
        writer.write_table(arrow)
    return hashlib.sha256(sink.getvalue().to_pybytes()).hexdigest()


def _meta_problem(meta: dict, config_hash: str, config: dict | None) -> str | None:
    """Why a stored table's metadata is not that of this hash (and config), or None."""
    if meta.get("hash") != config_hash:
        return "stored hash differs"
    stored = {k: (meta.get("config") or {}).get(k) for k in (config or {})}  # the keys asked about only
    if config is not None and json.dumps(stored, sort_keys=True) != json.dumps(config, sort_keys=True):
        return "stored config does not match its hash"
    return None


def check_stored(path: Path, config_hash: str, config: dict | None = None) -> tuple[str | None, tuple | None]:
    """(None, (table, meta)) if `path` is a usable cache hit for this hash (and config); else (why not, in a few
    words, None). The table is read once, for the check and for whoever uses it.

    Usable: it reads back whole, its stored hash is the one asked for, its stored config (when given: the keys
    given, e.g. the numeric part) is the one asked for, and its data hash matches the one stored at write time.
    """
    if not path.is_file():
        return "missing", None
    try:
        table, meta = read_table(path)
    except Exception as e:  # noqa: BLE001 - any unreadable file is a miss, recomputed and replaced
        return f"unreadable ({type(e).__name__})", None
    problem = _meta_problem(meta, config_hash, config)
    if problem:
        return problem, None
    if meta.get("data_sha256") not in (None, data_sha256(table)):
        return "data does not match its stored checksum", None
    return None, (table, meta)


def check_stamped(path: Path, config_hash: str, config: dict | None = None,
                  remember: bool = True) -> tuple[str | None, dict | None, tuple | None]:
    """`check_stored`, trusting the stamp of a table verified (or written) here before and unchanged since: then
    only the stamp's metadata is checked and nothing is read. Returns (None, meta, (table, meta) or None when
    the table was not read) for a usable cache hit, else (why not, None, None). A table that had to be read and
    passed is stamped when `remember` (a read-only caller, `accplat status`, passes False and writes nothing)."""
    s = stamp(path)
    if s is not None and isinstance(s.get("meta"), dict):
        problem = _meta_problem(s["meta"], config_hash, config)
        return (problem, None, None) if problem else (None, s["meta"], None)
    problem, read = check_stored(path, config_hash, config)
    if problem:
        return problem, None, None
    if remember:
        try:
            set_stamp(path, meta=read[1])
        except OutputError:  # a folder we may read but not write: verified all the same, and again next time
            pass
    return None, read[1], read


def check_cached(path: Path, config_hash: str, config: dict | None = None) -> str | None:
    """None if `path` is a usable cache hit for this hash (and config); else why not (`check_stored`)."""
    return check_stored(path, config_hash, config)[0]


def cached(path: Path, config_hash: str, config: dict | None = None) -> bool:
    """Whether `path` is a usable cache hit (see `check_cached`)."""
    return check_cached(path, config_hash, config) is None


# Stamps: what is known of a file written or verified here (a table's checked metadata, the key a figure or a
# recording was made under), kept in one small JSON file per folder and trusted only while the file is the very
# one it was recorded for: the same inode, size and modification time (an atomic rewrite is a new inode). A lost
# or foreign stamp only costs a re-check or a redraw, never a wrong answer: two writers racing on the stamps file
# can drop each other's entries (the last rename wins), and an entry whose file changed is ignored.
STAMPS = ".stamps.json"


def _file_id(path: Path) -> list[int]:
    """(inode, size, modification time in ns) of `path`."""
    st = os.stat(path)
    return [st.st_ino, st.st_size, st.st_mtime_ns]


def _read_stamps(folder: Path) -> dict:
    """The stamps file of `folder` ({} where there is none, or it does not read)."""
    try:
        stamps = json.loads((folder / STAMPS).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return {}
    return stamps if isinstance(stamps, dict) else {}


def stamp(path: Path) -> dict | None:
    """What was recorded for `path` (`set_stamp`), if the file is still the one it was recorded for; else None."""
    path = Path(path)
    entry = _read_stamps(path.parent).get(path.name)
    try:
        return entry if isinstance(entry, dict) and entry.get("file") == _file_id(path) else None
    except OSError:
        return None


def set_stamp(path: Path, **info) -> None:
    """Record `info` (JSON values) for `path` as it is now, merged into what is recorded for the same file
    (entries of files that are gone, or changed, are dropped)."""
    path = Path(path)
    folder, fid = path.parent, _file_id(path)
    stamps = {}
    for name, entry in _read_stamps(folder).items():
        try:
            if isinstance(entry, dict) and entry.get("file") == _file_id(folder / name):
                stamps[name] = entry
        except OSError:
            continue
    stamps[path.name] = {**(stamps.get(path.name) or {}), **info, "file": fid}
    text = json.dumps(stamps, sort_keys=True)
    atomic_write_bytes(folder / STAMPS, lambda tmp: tmp.write_text(text, encoding="utf-8"))


def latest(results_dir: Path, name: str) -> Path | None:
    """The most recently written table of an experiment."""
    tables = sorted((results_dir / name).glob("*.parquet"), key=lambda p: p.stat().st_mtime)
    return tables[-1] if tables else None
