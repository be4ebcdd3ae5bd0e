"""Compare two reproductions (`accplat compare A B`): per experiment, identical data, or the same classes with the
largest float difference per column, or the cells whose class flipped.

A or B is a results folder (its manifest.json is read) or a manifest file. Classes are the table's columns that
are not floating point (booleans such as collided or string_stable, statuses, counts); the floats are compared
column by column. Two machines whose NumPy takes different SIMD code paths (a CPU with AVX-512 and one without)
can differ in the last bits of the linear analysis' floats; what matters for a figure is whether a class flips.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd

from .config import ConfigError
from .errors import describe


def _manifest(where: Path) -> dict[str, dict]:
    """The manifest's entries by experiment name, from a results folder or a manifest file."""
    path = where / "manifest.json" if where.is_dir() else where
    try:
        entries = json.loads(path.read_text(encoding="utf-8"))["experiments"]
    except OSError as e:
        raise ConfigError(f"{path}: cannot read the manifest: {describe(e)}") from None
    except (ValueError, KeyError, TypeError):
        raise ConfigError(f"{path}: not an accplat manifest (run `accplat reproduce` there)") from None
    return {e["name"]: e for e in entries}


def compare_tables(a: pd.DataFrame, b: pd.DataFrame) -> dict:
    """{verdict, float_diff: {column: max |a - b|}, flips: {column: [row indices]}} for two tables of one config."""
    if list(a.columns) != list(b.columns) or len(a) != len(b):
        return dict(verdict="different shape", float_diff={}, flips={})
    float_diff, flips = {}, {}
    for col in a.columns:
        x, y = a[col].to_numpy(), b[col].to_numpy()
        if pd.api.types.is_float_dtype(x.dtype) and pd.api.types.is_float_dtype(y.dtype):
            both_nan = np.isnan(x) & np.isnan(y)
            if (np.isnan(x) != np.isnan(y)).any():
                flips[col] = np.flatnonzero(np.isnan(x) != np.isnan(y)).tolist()
            d = np.abs(np.where(both_nan, 0.0, x - y))
            if np.nanmax(d, initial=0.0) > 0:
                float_diff[col] = float(np.nanmax(d))
        else:
            differ = np.flatnonzero(np.asarray(x != y))
            if differ.size:
                flips[col] = differ.tolist()
    verdict = "class flips" if flips else "same classes" if float_diff else "identical"
    return dict(verdict=verdict, float_diff=float_diff, flips=flips)


def compare(a: Path, b: Path) -> dict[str, dict]:
    """Per experiment in both: identical (same data checksum), or `compare_tables` of the two tables (only where
    the configs are the same: same hash)."""
    ma, mb = _manifest(Path(a)), _manifest(Path(b))
    out = {}
    for name in sorted(set(ma) & set(mb)):
        ea, eb = ma[name], mb[name]
        if ea.get("data_sha256") == eb.get("data_sha256"):
            out[name] = dict(verdict="identical", float_diff={}, flips={})
        elif ea.get("hash") != eb.get("hash"):
            out[name] = dict(verdict="different configs or code (hashes differ)", float_diff={}, flips={})
        else:
            try:
                ta, tb = pd.read_parquet(ea["table"]), pd.read_parquet(eb["table"])
            except (OSError, ValueError) as e:
                raise ConfigError(f"{name}: cannot read its tables: {e}") from None
            out[name] = compare_tables(ta, tb)
    for name in sorted(set(ma) ^ set(mb)):
        out[name] = dict(verdict=f"only in {'A' if name in ma else 'B'}", float_diff={}, flips={})
    return out


def format_report(result: dict[str, dict]) -> str:
    """One line per experiment, and the largest differences or the flipped cells."""
    lines = []
    for name, r in result.items():
        lines.append(f"{name:14s} {r['verdict']}")
        for col, d in r["float_diff"].items():
            lines.append(f"    {col}: max |difference| {d:.3g}")
        for col, rows in r["flips"].items():
            lines.append(f"    {col}: {len(rows)} cells differ (rows {', '.join(map(str, rows[:10]))}"
                         f"{', ...' if len(rows) > 10 else ''})")
    return "\n".join(lines)
