"""`accplat status`: which stored results are current, from the results directory alone.

For every experiment file, the table its config would have today (resolved, hashed with today's code version,
`experiments.key`) is looked up under results/<name>/:

    current  that table is stored and passes `store.check_stamped`: it reads back, with its hash, config and data
             checksum, checked by reading it or, for a table verified (or written) here and unchanged since, from
             its stamp (`store.stamp`), without reading it again
    stale    it is not stored, but older tables of the experiment are: what changed since the newest of them
             (config keys, or the code version) is listed
    missing  no table of the experiment is stored
    corrupt  the table is stored but fails its checks
    invalid  the experiment file itself does not load (the reason is given)
    needs data  the experiment reads a measured file that the data directory does not hold (the command that
             fetches it is given); nothing can be current until it is fetched

For a current table it also says whether its figure (results/figures/<name>.png) and its recording
(<hash>.rrd beside the table) are missing, current (made from this table by today's view code:
`experiments.output_key`) or stale. Nothing is written and no kernel runs: only files are read.
"""

from __future__ import annotations

import json
from pathlib import Path

from . import experiments, store
from .config import ConfigError, NeedsData

PRESENTATION = ("name", "title", "caption")  # in the stored config, not in the hash (config.numeric_dict)


def _flatten(d: dict, prefix: str = "") -> dict:
    """{"model": {"alpha": 1}} -> {"model.alpha": 1}: config keys as the user writes them in --set."""
    out = {}
    for key, value in d.items():
        if isinstance(value, dict):
            out.update(_flatten(value, f"{prefix}{key}."))
        else:
            out[f"{prefix}{key}"] = value
    return out


def config_changes(old: dict, new: dict) -> list[str]:
    """The numeric config keys whose values differ between two stored-form configs, as "key: old -> new"."""
    a = _flatten({k: v for k, v in old.items() if k not in PRESENTATION})
    b = _flatten({k: v for k, v in new.items() if k not in PRESENTATION})
    changes = []
    for key in sorted(set(a) | set(b)):
        if key not in a:
            changes.append(f"{key}: (absent) -> {json.dumps(b[key])}")
        elif key not in b:
            changes.append(f"{key}: {json.dumps(a[key])} -> (absent)")
        elif a[key] != b[key]:
            changes.append(f"{key}: {json.dumps(a[key])} -> {json.dumps(b[key])}")
    return changes


def _newest_readable(tables: list[Path]) -> tuple[Path, dict] | None:
    """The most recently finished table among `tables` whose metadata reads back, with that metadata."""
    found = []
    for path in tables:
        try:
            meta = store.read_meta(path)
        except Exception:  # noqa: BLE001 - an unreadable old table says nothing about what changed
            continue
        finished = (meta.get("timings") or {}).get("finished_unix") or path.stat().st_mtime
        found.append((finished, path.name, path, meta))
    if not found:
        return None
    _, _, path, meta = max(found, key=lambda f: (f[0], f[1]))
    return path, meta


def what_changed(old_meta: dict, config: dict, code_version: str) -> list[str]:
    """Why an older table is not today's: its config keys that differ, and the code version if it moved."""
    old = {k: v for k, v in (old_meta.get("config") or {}).items() if k in config}  # the numeric keys, as hashed
    changes = [f"config {c}" for c in config_changes(old, config)]
    if old_meta.get("code_version") != code_version:
        changes.append(f"code version: {old_meta.get('code_version')} -> {code_version}")
    return changes or ["the hash differs, with the same config and code version (a different hashing scheme?)"]


def output_state(output: Path, key: str) -> str:
    """'missing', 'current' (made under `key`: `experiments.output_key`, and unchanged since) or 'stale' (made from
    another table or by other view code, or changed since) for a file derived from a table."""
    if not output.is_file():
        return "missing"
    return "current" if experiments.output_current(output, key) else "stale"


def experiment_status(name: str, results_dir: Path, directory: Path | None = None) -> dict:
    """The status record of one experiment file (see the module docstring); reads files only."""
    record = dict(name=name, state=None, table=None, detail=None, changes=[], figure=None, recording=None)
    try:
        exp = experiments.load_experiment(name, directory=directory)
    except NeedsData as e:
        return dict(record, state="needs data", detail=str(e))
    except ConfigError as e:
        return dict(record, state="invalid", detail=str(e))
    handle = experiments.Stored(exp, results_dir, remember=False)
    path, config = handle.path, experiments._config_json(exp)
    problem = handle.problem()
    record["table"] = str(path)
    if problem is None:
        record.update(state="current",
                      recording=output_state(handle.recording, experiments.output_key(exp, "recording")))
        if experiments.has_figure(exp):
            record["figure"] = output_state(handle.figure, experiments.output_key(exp, "figure"))
        return record
    if problem != "missing":
        return dict(record, state="corrupt", detail=problem)
    folder = results_dir / name
    older = sorted(p for p in folder.glob("*.parquet") if p != path) if folder.is_dir() else []
    if not older:
        return dict(record, state="missing")
    newest = _newest_readable(older)
    if newest is None:
        return dict(record, state="stale", detail=f"{len(older)} older table(s), none readable")
    old_path, old_meta = newest
    return dict(record, state="stale", detail=f"newest stored table: {old_path}",
                changes=what_changed(old_meta, config, store.code_version(exp.kind)))


def up_to_date(record: dict) -> bool:
    """Current table, and its figure and recording (where it has them) present and not older than it."""
    return record["state"] == "current" and all(record[k] in (None, "current") for k in ("figure", "recording"))


def status(results_dir: Path, directory: Path | None = None) -> list[dict]:
    """The status records of every experiment file, in name order."""
    return [experiment_status(name, results_dir, directory) for name in experiments.available(directory)]


def format_status(records: list[dict]) -> str:
    """The human-readable report: one line per experiment, then an indented line per change or stale output."""
    lines = []
    for r in records:
        head = f"{r['name']:12s} {r['state']:8s}"
        if r["state"] in ("corrupt", "invalid", "stale", "needs data") and r["detail"]:
            head += f" {r['detail']}"
        lines.append(head.rstrip())
        lines.extend(f"{'':12s}   changed: {c}" for c in r["changes"])
        lines.extend(f"{'':12s}   {k}: {r[k]}" for k in ("figure", "recording") if r[k] not in (None, "current"))
    ok = sum(up_to_date(r) for r in records)
    lines.append(f"{ok} of {len(records)} experiments current" + ("" if ok == len(records) else
                                                                  "; `accplat reproduce` brings the rest up to date"))
    return "\n".join(lines)
