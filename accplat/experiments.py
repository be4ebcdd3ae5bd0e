"""The registry and the orchestration: experiment name -> config -> (cached) table -> figure.

Experiments are data: experiments/<name>.toml. Its `kind` picks the runner (accplat.sweep.RUNNERS) and the
drawing function (accplat.figures.FIGURES).
"""

from __future__ import annotations

import json
import os
import time
from dataclasses import dataclass
from pathlib import Path

from . import __version__, store
from .config import ConfigError, Experiment, config_hash, load, NAME_RE

PACKAGE_DIR = Path(__file__).resolve().parent


def experiments_dir() -> Path:
    """$ACCPLAT_EXPERIMENTS, else ./experiments, else the repository's experiments/ beside the package."""
    env = os.environ.get("ACCPLAT_EXPERIMENTS")
    if env:
        return Path(env)
    here = Path.cwd() / "experiments"
    return here if here.is_dir() else PACKAGE_DIR.parent / "experiments"


def available(directory: Path | None = None) -> list[str]:
    """The experiment names in `directory`. A file whose name is not a valid experiment name, or two that
    differ only in case, is an error rather than something silently skipped."""
    directory = directory or experiments_dir()
    names = sorted(p.stem for p in directory.glob("*.toml"))
    for name in names:
        if not NAME_RE.match(name):
            raise ConfigError(f"{directory / (name + '.toml')}: experiment names must match [a-z0-9_-]+")
    lowered = [n.lower() for n in names]
    if len(set(lowered)) != len(lowered):
        raise ConfigError(f"{directory}: two experiment files differ only in case")
    return names


def load_experiment(name: str, overrides: list[str] = (), directory: Path | None = None) -> Experiment:
    directory = directory or experiments_dir()
    if not NAME_RE.match(name):
        raise ConfigError(f"experiment name {name!r}: must match [a-z0-9_-]+")
    path = directory / f"{name}.toml"
    if not path.is_file():
        names = ", ".join(available(directory)) or "none"
        raise ConfigError(f"experiment {name!r}: unknown; available: {names}")
    return load(path, name, overrides)


@dataclass(frozen=True)
class RunResult:
    path: Path
    hash: str
    cache_hit: bool
    wall_s: float
    kernel_runs: int | None
    recording: Path | None = None
    note: str | None = None  # why a stored table was not reused, when one was there


def recording_path(table: Path) -> Path:
    return table.with_suffix(".rrd")


def write_recording(exp: Experiment, table_path: Path, h: str) -> Path:
    """The Rerun recording beside a table: the runs that matter for this figure, and its map."""
    from . import recording, sweep

    table, _ = store.read_table(table_path)
    trajectories, pts = sweep.recorded_trajectories(exp, table)
    runs = [recording.Run(label, traj) for label, traj in trajectories]
    return recording.write_recording(recording_path(table_path), runs, name=exp.name, config=exp.to_dict(),
                                     config_hash=h, map_points=pts)


def _config_json(exp: Experiment) -> dict:
    """The resolved config as it reads back from a table's metadata (JSON types: lists, not tuples)."""
    return json.loads(json.dumps(exp.to_dict()))


def key(exp: Experiment) -> str:
    return config_hash(exp, store.code_version())


# Work above this many vehicle-steps (several minutes on a 2-core machine) needs an explicit --yes.
WORK_LIMIT = 2e10


def check_work(exp: Experiment, yes: bool) -> None:
    from .sweep import planned_runs, planned_vehicle_steps

    work = planned_vehicle_steps(exp)
    if work > WORK_LIMIT and not yes:
        raise ConfigError(f"{exp.name}: about {planned_runs(exp)} kernel runs ({work:.2g} vehicle-steps) exceeds the "
                          f"limit of {WORK_LIMIT:.0e} without --yes (at ~2e8 vehicle-steps/s: "
                          f"~{work / 2e8 / 60:.0f} min)")


def run(exp: Experiment, results_dir: Path, force: bool = False, progress=None, record: bool = True,
        yes: bool = False, scheduler: str | None = None) -> RunResult:
    """Compute (or reuse) the table of this config; write its Rerun recording beside it if `record`.
    Refuses (ConfigError) a sweep larger than WORK_LIMIT unless `yes`. With `scheduler` (a dask.distributed
    address, or 'local' for a LocalCluster here) the kernel batches run on that cluster; the table is the
    same, bit for bit."""
    from .sweep import RUNNERS  # numba compiles on first use: keep it out of `accplat --help`

    h = key(exp)
    path = store.table_path(results_dir, exp.name, h)
    problem = store.check_cached(path, h, _config_json(exp))
    note = None if problem in (None, "missing") else f"stored table {path.name} {problem}: recomputing"
    if not force and problem is None:
        meta = store.read_meta(path)
        rrd = recording_path(path)
        if record and not rrd.is_file():
            write_recording(exp, path, h)
        return RunResult(path, h, True, meta["timings"]["wall_s"], meta.get("kernel_runs"),
                         rrd if rrd.is_file() else None)
    check_work(exp, yes)
    start = time.perf_counter()
    kwargs = {"progress": progress} if progress else {}
    if scheduler:
        from .executors import DaskExecutor, dask_cluster, use

        with dask_cluster(scheduler) as client, use(DaskExecutor(client)):
            table, info = RUNNERS[exp.kind](exp, **kwargs)
        info = dict(info, scheduler=scheduler)
    else:
        table, info = RUNNERS[exp.kind](exp, **kwargs)
    wall = time.perf_counter() - start
    meta = dict(config=exp.to_dict(), hash=h, package_version=__version__, code_version=store.code_version(),
                git_commit=store.git_commit(), timings=dict(wall_s=wall, finished_unix=time.time()),
                environment=store.environment(), **info)
    store.write_table(path, table, meta)
    rrd = write_recording(exp, path, h) if record else None
    return RunResult(path, h, False, wall, info.get("kernel_runs"), rrd, note)


def manifest_entry(exp: Experiment, result: RunResult, figure: Path | None) -> dict:
    import hashlib

    from .claims import verdict

    table, meta = store.read_table(result.path)
    return dict(name=exp.name, title=exp.title, kind=exp.kind, hash=result.hash, table=str(result.path),
                table_sha256=hashlib.sha256(result.path.read_bytes()).hexdigest(), data_sha256=meta["data_sha256"],
                recording=str(result.recording) if result.recording else None,
                figure=str(figure) if figure else None, wall_s=meta["timings"]["wall_s"],
                kernel_runs=meta.get("kernel_runs"), claim=verdict(exp.name, table, meta),
                environment=meta.get("environment"))  # the table's own (None for tables from before it was stored)


def write_manifest(results_dir: Path, entries: list[dict]) -> Path:
    import json

    path = results_dir / "manifest.json"
    text = json.dumps({"experiments": entries, "environment": store.environment()}, indent=2, sort_keys=True)
    store.atomic_write_bytes(path, lambda tmp: tmp.write_text(text))
    return path


def figure_path(results_dir: Path, name: str) -> Path:
    return results_dir / "figures" / f"{name}.png"


def plot(exp: Experiment, results_dir: Path) -> Path:
    """Draw the figure from the stored table of this exact config; never runs a simulation."""
    from .figures import FIGURES

    if exp.kind not in FIGURES:
        raise ConfigError(f"{exp.name}: experiments of kind {exp.kind!r} have no figure (their table is the result)")
    h = key(exp)
    path = store.table_path(results_dir, exp.name, h)
    if not store.cached(path, h, _config_json(exp)):
        raise ConfigError(f"no stored table for {exp.name} with this config (hash {h}); "
                          f"run `accplat run {exp.name}` first")
    table, meta = store.read_table(path)
    out = figure_path(results_dir, exp.name)
    FIGURES[exp.kind](table, meta, out)
    return out
