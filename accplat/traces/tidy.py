"""The tidy form (docs/data.md): one row per vehicle and sample, CSV (a header line; `#` comments) or Parquet,
with columns `time` [s], `vehicle` (the source's number; holes allowed; in increasing number each vehicle follows
the one before), `speed` [m/s], and `position` [m] (front bumper) and/or `gap` [m] (bumper-to-bumper, to the
vehicle ahead), and optionally `ahead`, the number of the vehicle directly ahead (empty: none; without the column
each vehicle follows the next lower number). What `accplat.api.simulate` returns and `accplat traces --to`
writes. Without a gap column a vehicle's gap follows from positions minus the model's vehicle length D
(Eq. 4.14); with one, an empty or NaN position or gap is a sample without it.
"""

from __future__ import annotations

import csv
import io
import math
from pathlib import Path

import numpy as np

from ..config import ConfigError
from . import Vehicle, build, open_text

COLUMNS = ("time", "vehicle", "position", "speed", "gap", "ahead")
REQUIRED = ("time", "vehicle", "speed")


def parse_columns(text: str) -> dict[str, str]:
    """--columns time=Time,speed=Speed1: a tidy file's column name for each of COLUMNS (default: the same)."""
    from ..calibrate import parse_pairs

    given = parse_pairs(text, "columns")
    for name in given:
        if name not in COLUMNS:
            raise ConfigError(f"columns = {text!r}: {name!r} is not a trace column; allowed {', '.join(COLUMNS)}")
    return {name: given.get(name, name) for name in COLUMNS}


def _raw(path: Path, names: dict[str, str]) -> tuple[list[str], dict[str, list]]:
    """The file's header and its columns (those of COLUMNS it has) as lists of raw values."""
    where = f"trace {path}"
    if path.suffix.lower() in (".parquet", ".pq"):
        import pyarrow.parquet as pq

        try:
            table = pq.read_table(path)
        except OSError as e:
            raise ConfigError(f"{where}: cannot read: {getattr(e, 'strerror', None) or str(e).splitlines()[0]}") \
                from None
        except Exception as e:  # pyarrow's own errors: not a Parquet file
            raise ConfigError(f"{where}: not a readable Parquet file ({str(e).splitlines()[0]})") from None
        header = table.column_names
        column = lambda i: table.column(i).to_pylist()  # noqa: E731
    else:
        rows = [r for r in csv.reader(io.StringIO(open_text(path), newline=""))
                if r and not r[0].lstrip().startswith("#")]
        if not rows:
            raise ConfigError(f"{where}: no header line and no rows")
        header = [h.strip() for h in rows[0]]
        for k, r in enumerate(rows[1:], start=1):
            if len(r) != len(header):
                raise ConfigError(f"{where}: data row {k} has {len(r)} fields, the header {len(header)}: a truncated "
                                  "or malformed row")
        column = lambda i: [row[i] for row in rows[1:]]  # noqa: E731
    missing = [n for n in REQUIRED if names[n] not in header]
    if not missing and names["position"] not in header and names["gap"] not in header:
        missing = ["position"]
    if missing:
        raise ConfigError(f"{where}: no column {names[missing[0]]!r} (the {missing[0]}); its columns are "
                          f"{', '.join(map(str, header)) or 'none'}; name it with --columns {missing[0]}=COLUMN"
                          + (" (the tidy form needs a position or a gap column)" if missing[0] == "position" else ""))
    return header, {n: column(list(header).index(names[n])) for n in COLUMNS if names[n] in header}


def _numbers(where: str, name: str, column: str, values: list, allow_missing: bool) -> np.ndarray:
    """A column as floats (NaN for an empty cell where `allow_missing`), or the one-line error naming the first data
    row that is not a finite number (NumPy parses the column in one call; only a column it refuses is gone through
    value by value, to name the row)."""
    try:
        out = np.array(values, dtype=float)
    except (TypeError, ValueError):
        out = np.array([_number(raw) for raw in values])
    bad = ~np.isfinite(out)
    if allow_missing:
        bad &= ~np.array([v is None or (isinstance(v, str) and v.strip().lower() in ("", "nan")) or
                          (isinstance(v, float) and math.isnan(v)) for v in values])
    bad = np.flatnonzero(bad)
    if bad.size:
        i = int(bad[0])
        raise ConfigError(f"{where}: column {column!r} (the {name}) at data row {i + 1} is {values[i]!r}: allowed a "
                          "finite number" + (" or an empty cell" if allow_missing else ""))
    return out


def _number(raw) -> float:
    """One raw value as a float, NaN where it is none."""
    try:
        return float(raw)
    except (TypeError, ValueError):
        return math.nan


def _ahead(where: str, column: str, number: int, values: np.ndarray, rows: np.ndarray) -> int | None:
    """A vehicle's `ahead` column: one integer on every row (or empty on every row: none ahead)."""
    given = values[np.isfinite(values)]
    if given.size == 0:
        return None
    if given.size != values.size or np.any(given != given[0]) or given[0] != round(given[0]) or given[0] == number:
        i = int(rows[np.flatnonzero(~np.isfinite(values) | (values != given[0]))[0]]) if \
            given.size != values.size or np.any(given != given[0]) else int(rows[0])
        raise ConfigError(f"{where}: column {column!r} (the vehicle ahead) at data row {i + 1}: allowed one other "
                          f"vehicle's number on every row of vehicle {number}, or empty on all of them")
    return int(given[0])


def read(path: Path, sha256: str, columns: dict[str, str] | None = None):
    """A tidy file as a trace (module docstring): each vehicle's times strictly increasing."""
    where = f"trace {path}"
    names = {n: (columns or {}).get(n, n) for n in COLUMNS}
    header, raw = _raw(path, names)
    has_gap = "gap" in raw
    got = {n: _numbers(where, n, names[n], raw[n], n == "ahead" or (has_gap and n in ("position", "gap")))
           for n in raw}
    t, veh = got["time"], got["vehicle"]
    if t.size < 2:
        raise ConfigError(f"{where}: needs at least two rows")
    if np.any(veh != np.round(veh)) or np.any(veh < 0):
        i = int(np.flatnonzero((veh != np.round(veh)) | (veh < 0))[0])
        raise ConfigError(f"{where}: column {names['vehicle']!r} at data row {i + 1} is {float(veh[i]):g}: allowed "
                          "an integer >= 0")
    ids = np.unique(veh).astype(int)
    if ids.size < 2:
        raise ConfigError(f"{where}: one vehicle ({ids[0]}); a trace needs a leader and at least one follower")
    out = []
    for k, n in enumerate(ids):
        r = np.flatnonzero(veh == n)
        back = np.flatnonzero(np.diff(t[r]) <= 0)
        if back.size:
            i = r[back[0] + 1]
            raise ConfigError(f"{where}: vehicle {n}'s time does not increase at data row {i + 1} "
                              f"({float(t[i]):g} s after {float(t[r[back[0]]]):g} s)")
        ahead = int(ids[k - 1]) if k else None
        if "ahead" in got:
            ahead = _ahead(where, names["ahead"], int(n), got["ahead"][r], r)
        c = dict(time=t[r], speed=got["speed"][r])
        for name in ("position", "gap"):
            if name in got:
                c[name] = got[name][r]
        source = "" if ahead is None else ("recorded" if has_gap and np.isfinite(c["gap"]).any() else
                                           "positions" if "position" in got else "")
        note = "" if source or ahead is None else f"vehicle {n} has no gap and no positions"
        c["vehicle"] = Vehicle(int(n), f"vehicle {n}", ahead, None, source, note)
        out.append(c)
    return build(path, sha256, "tidy", out)
