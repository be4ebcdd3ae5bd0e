"""Headless Rerun recordings (.rrd) of platoon time series, and a reader for them.

A recording holds, for each run, one entity per quantity with all vehicles as separate series:

    runs/<label>/velocity         v   (T, N)  "vehicle 1" ... "vehicle N"
    runs/<label>/acceleration     a   (T, N)
    runs/<label>/headway          H   (T, N)
    runs/<label>/position         x   (T, N)
    runs/<label>/leader_velocity  v_lead (T,) one series, "leader"
    map                           optional Points2D of a figure's map, coloured by verdict

on one timeline "time" (a duration, seconds of simulated time). Each quantity goes in with one
`send_columns` call, never a per-step loop. `<label>` is the run's label reduced to characters an entity
path takes unescaped (see `entity_label`); the original labels are kept in the properties.

The resolved config (canonical JSON) and its hash are stored as the recording property "accplat"
(entity /__properties/accplat); `read_properties` gets them back. A default blueprint (one tab per run:
velocity, acceleration, headway plots; the map beside them when there is one) travels in the same file.

The file is written to a temp file in the target directory, checked to read back, then renamed into place
(`store.atomic_write_bytes`), so no partial .rrd ever sits under the final name.

`rerun` is imported inside the functions only: importing accplat never imports it.
"""

from __future__ import annotations

import json
import re
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .store import atomic_write_bytes

APPLICATION_ID = "accplat"
TIMELINE = "time"
PROPERTY = "accplat"  # recording property name: entity /__properties/accplat
QUANTITIES = (  # entity name, trajectory key, blueprint title
    ("velocity", "v", "velocity [m/s]"),
    ("acceleration", "a", "acceleration [m/s²]"),
    ("headway", "H", "headway [m]"),
    ("position", "x", "position [m]"),
)
PLOTTED = ("velocity", "acceleration", "headway")  # the default blueprint's plots per run
SCALARS = "Scalars:scalars"
COLLISION_RGB = (220, 40, 40)
SAFE_RGB = (150, 150, 150)


@dataclass(frozen=True)
class Run:
    label: str  # e.g. "alpha=2.00,k=0.830 (safe)"; used (sanitised) in entity paths
    traj: dict  # as returned by accplat.simulate.run_trajectory


def entity_label(label: str) -> str:
    """A run label as one entity-path part that needs no escaping: every run of characters other than
    ASCII letters, digits, '.', '-', '_' becomes one '_' ("alpha=2.00,k=0.830 (safe)" ->
    "alpha_2.00_k_0.830_safe"); leading/trailing '_' go (a leading "__" is reserved by Rerun)."""
    part = re.sub(r"[^A-Za-z0-9._-]+", "_", label).strip("_")
    return "run" if part.strip(".") == "" else part


def run_entity(label: str, quantity: str) -> str:
    return f"runs/{entity_label(label)}/{quantity}"


def _json_default(obj):
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, Path):
        return str(obj)
    raise TypeError(f"config value of type {type(obj).__name__} is not JSON serialisable")


def _time_column(t: np.ndarray):
    import rerun as rr

    # rerun's own float path truncates t * 1e9 (0.29 s -> 289999999 ns); round to the nearest ns instead.
    return rr.TimeColumn(TIMELINE, duration=np.rint(t * 1e9).astype("timedelta64[ns]"))


def _checked_runs(runs: list[Run]) -> list[tuple[Run, str, np.ndarray, int]]:
    """(run, entity label, t, N) per run, after checking shapes; labels must stay distinct once sanitised."""
    if not runs:
        raise ValueError("write_recording needs at least one run")
    out, seen = [], {}
    for run in runs:
        part = entity_label(run.label)
        if part in seen:
            raise ValueError(f"run labels {seen[part]!r} and {run.label!r} both map to entity runs/{part}")
        seen[part] = run.label
        t = np.asarray(run.traj["t"], dtype=np.float64)
        if t.ndim != 1 or t.size == 0:
            raise ValueError(f"run {run.label!r}: t must be a non-empty 1-D array, got shape {t.shape}")
        if np.any(np.diff(t) < 0):
            raise ValueError(f"run {run.label!r}: t must be non-decreasing")
        n = np.shape(run.traj["v"])[1]
        for _, key, _ in QUANTITIES:
            if np.shape(run.traj[key]) != (t.size, n):
                raise ValueError(f"run {run.label!r}: {key} has shape {np.shape(run.traj[key])}, expected "
                                 f"{(t.size, n)}")
        if np.shape(run.traj["v_lead"]) != (t.size,):
            raise ValueError(f"run {run.label!r}: v_lead has shape {np.shape(run.traj['v_lead'])}, expected "
                             f"{(t.size,)}")
        out.append((run, part, t, n))
    return out


def _map_arrays(map_points: dict) -> tuple[np.ndarray, np.ndarray, str, str]:
    x = np.asarray(map_points["x"], dtype=np.float64).ravel()
    y = np.asarray(map_points["y"], dtype=np.float64).ravel()
    verdict = np.asarray(map_points["verdict"]).ravel().astype(bool)
    if not x.size == y.size == verdict.size:
        raise ValueError(f"map_points: x, y, verdict differ in length ({x.size}, {y.size}, {verdict.size})")
    return np.column_stack([x, y]), verdict, str(map_points.get("x_label", "x")), str(map_points.get("y_label", "y"))


def blueprint(run_labels: list[str], map_points: dict | None = None):
    """The default layout: a tab per run with velocity (and the leader's), acceleration and headway plots
    stacked; the map (when given) on the left, framed on its points. Rerun's 2D view draws +y downwards
    (image convention, not configurable in 0.41), so the view's title says which way each axis runs."""
    import rerun.blueprint as rrb

    tabs = []
    for label in run_labels:
        base = f"/runs/{entity_label(label)}"
        views = []
        for quantity in PLOTTED:
            title = dict((q, title) for q, _, title in QUANTITIES)[quantity]
            contents = [f"{base}/{quantity}"] + ([f"{base}/leader_velocity"] if quantity == "velocity" else [])
            views.append(rrb.TimeSeriesView(origin=base, contents=contents, name=title))
        tabs.append(rrb.Vertical(*views, name=label))
    runs = rrb.Tabs(*tabs, name="runs")
    if map_points is not None:
        xy, _, x_label, y_label = _map_arrays(map_points)
        lo, hi = (xy.min(axis=0), xy.max(axis=0)) if xy.size else (np.zeros(2), np.ones(2))
        pad = np.where(hi > lo, 0.05 * (hi - lo), 0.5)
        bounds = rrb.VisualBounds2D(x_range=[lo[0] - pad[0], hi[0] + pad[0]], y_range=[lo[1] - pad[1], hi[1] + pad[1]])
        view = rrb.Spatial2DView(origin="/map", name=f"map: {x_label} →, {y_label} ↓", visual_bounds=bounds)
        layout = rrb.Horizontal(view, runs, column_shares=[1, 2])
    else:
        layout = runs
    return rrb.Blueprint(layout, collapse_panels=False)


def _write(tmp: Path, checked, *, name: str, config_json: str, config_hash: str, map_points: dict | None) -> None:
    import rerun as rr
    from rerun.error_utils import RerunWarning

    labels = [run.label for run, *_ in checked]
    rec = rr.RecordingStream(application_id=APPLICATION_ID, recording_id=config_hash or None)
    if not rec.is_enabled():
        raise RuntimeError("Rerun logging is disabled (RERUN=off?): no recording can be written")
    with warnings.catch_warnings():
        # rerun reports bad data as a RerunWarning and logs nothing; here that must fail the write
        warnings.simplefilter("error", category=RerunWarning)
        rec.save(tmp, default_blueprint=blueprint(labels, map_points))
        try:
            rec.send_recording_name(name)
            rec.send_property(PROPERTY, rr.AnyValues(
                name=name,
                config=config_json,
                config_hash=config_hash,
                runs=json.dumps([{"label": run.label, "entity": f"runs/{part}"} for run, part, *_ in checked]),
            ))
            for run, part, t, n in checked:
                times = [_time_column(t)]
                names = [f"vehicle {i}" for i in range(1, n + 1)]
                for quantity, key, _ in QUANTITIES:
                    entity = f"runs/{part}/{quantity}"
                    rec.log(entity, rr.SeriesLines(names=names), static=True, strict=True)
                    values = np.ascontiguousarray(run.traj[key], dtype=np.float64)
                    rec.send_columns(entity, indexes=times, columns=rr.Scalars.columns(scalars=values), strict=True)
                entity = f"runs/{part}/leader_velocity"
                rec.log(entity, rr.SeriesLines(names=["leader"]), static=True, strict=True)
                rec.send_columns(entity, indexes=times, strict=True,
                                 columns=rr.Scalars.columns(scalars=np.asarray(run.traj["v_lead"], dtype=np.float64)))
            if map_points is not None:
                xy, verdict, x_label, y_label = _map_arrays(map_points)
                colors = np.where(verdict[:, None], np.array(COLLISION_RGB, np.uint8), np.array(SAFE_RGB, np.uint8))
                hover = [f"{x_label}={px:.6g}, {y_label}={py:.6g}: {'collision' if c else 'no collision'}"
                         for (px, py), c in zip(xy, verdict)]
                rec.log("map", rr.Points2D(xy, colors=colors, labels=hover, show_labels=False,
                                           radii=rr.Radius.ui_points(4.0)), static=True, strict=True)
                rec.log("map", rr.AnyValues(x_label=x_label, y_label=y_label), static=True, strict=True)
        finally:
            rec.flush()
            rec.disconnect()  # closes the file sink: footer written, file complete


def write_recording(path: Path, runs: list[Run], *, name: str, config: dict, config_hash: str,
                    map_points: dict | None = None) -> Path:
    """Write the runs' time series (and optionally a map) to the .rrd at `path`, atomically; return `path`.

    map_points: {"x", "y": arrays, "verdict": bool array (True = collision, red; False = none, gray),
    "x_label", "y_label": axis names}.
    """
    from rerun.chunk import RrdReader

    from .errors import probe_write, reserve

    path = Path(path)
    checked = _checked_runs(runs)
    if map_points is not None:
        _map_arrays(map_points)  # fail before any file exists
    config_json = json.dumps(config, sort_keys=True, default=_json_default)
    # The file's uncompressed size: per run and sample, 4 quantities x n vehicles + the leader as float64, and
    # per entity a time (8 bytes) and a row id (16 bytes); the map's points with their hover labels; headroom.
    nbytes = sum(t.size * ((4 * n + 1) * 8 + 5 * 24) for _, _, t, n in checked) + len(config_json) + (1 << 16)
    if map_points is not None:
        nbytes += 128 * np.size(map_points["x"])

    def write(tmp: Path) -> None:
        # Rerun's file writer hangs in flush when the disk fills while it drains, and otherwise reports only
        # "File-writer thread shut down prematurely": reserve the space first, and ask the OS why on a failure.
        reserve(tmp, nbytes)
        try:
            _write(tmp, checked, name=name, config_json=config_json, config_hash=config_hash, map_points=map_points)
        except RuntimeError:
            probe_write(tmp)  # raises the OSError (ENOSPC, EFBIG, EDQUOT) behind the failure, if it was one
            raise
        # Before the rename: the file must hold a recording and its footer (the chunk manifest, written when the
        # sink closes), which `RrdReader.store()` needs. Catches a sink that failed silently or is still open.
        reader = RrdReader(tmp)
        if not reader.recordings() or len(reader.store()) == 0:
            raise RuntimeError(f"rerun wrote no complete recording to {tmp}")

    atomic_write_bytes(path, write)
    return path


def _entity(entity: str) -> str:
    return "/" + entity.strip("/")


def read_series(path: Path, entity: str) -> tuple[np.ndarray, np.ndarray]:
    """The scalar series logged at `entity` (e.g. "runs/<label>/velocity"): t (T,) in seconds and values
    (T, N), one column per series (N = 1 for leader_velocity), sorted by time."""
    from rerun.chunk import RrdReader

    entity = _entity(entity)
    ts, vs = [], []
    chunks = RrdReader(path).store().stream().filter(content=entity, is_static=False, components=SCALARS)
    for chunk in chunks:
        if chunk.entity_path != entity:
            continue
        batch = chunk.to_record_batch()
        times = batch.column(batch.schema.get_field_index(TIMELINE))
        column = batch.column(batch.schema.get_field_index(SCALARS))
        lengths = column.value_lengths().to_numpy(zero_copy_only=False)
        if column.null_count or lengths.size and np.any(lengths != lengths[0]):
            raise ValueError(f"{entity}: rows with differing numbers of scalars")
        n = int(lengths[0]) if lengths.size else 0
        ts.append(times.to_numpy(zero_copy_only=False).astype("timedelta64[ns]").astype(np.int64))
        vs.append(column.flatten().to_numpy(zero_copy_only=False).reshape(len(batch), n))
    if not ts:
        raise KeyError(f"no scalar series at {entity} in {path}")
    if len({v.shape[1] for v in vs}) != 1:
        raise ValueError(f"{entity}: chunks with differing numbers of series")
    t_ns, values = np.concatenate(ts), np.concatenate(vs)
    order = np.argsort(t_ns, kind="stable")
    return t_ns[order] / 1e9, values[order]


def _scalar(column) -> object:
    value = column.to_pylist()[0]
    return value[0] if isinstance(value, list) and len(value) == 1 else value


def read_properties(path: Path) -> dict:
    """What `write_recording` stored about the recording: name, config (dict), config_hash, runs
    ([{"label", "entity"}]), plus application_id and recording_id from the store itself."""
    from rerun.chunk import RrdReader

    reader = RrdReader(path)
    entries = reader.recordings()
    if not entries:
        raise ValueError(f"{path}: no recording in the file")
    out = {"application_id": entries[0].application_id, "recording_id": entries[0].recording_id}
    raw: dict = {}
    for chunk in reader.store().stream().filter(content=f"/__properties/{PROPERTY}", is_static=True):
        batch = chunk.to_record_batch()
        for field, column in zip(batch.schema, batch.columns):
            if (field.metadata or {}).get(b"rerun:kind") == b"data":
                raw[field.name] = _scalar(column)
    if not raw:
        raise KeyError(f"{path}: no {PROPERTY!r} recording property")
    out.update(raw)
    for key in ("config", "runs"):
        if key in out:
            out[key] = json.loads(out[key])
    return out
