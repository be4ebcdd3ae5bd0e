"""The orchestration: experiment name -> config -> (cached) table -> figure, recording, manifest.

Experiments are data: experiments/<name>.toml. Its `kind` picks the kind module (accplat.kinds.KINDS), which
computes the table, and the view module (accplat.views.VIEWS), which draws and records it.
"""

from __future__ import annotations

import dataclasses
import json
import math
import time
from dataclasses import dataclass
from pathlib import Path

from . import __version__, catalog, store
from . import config
from .config import ConfigError, Experiment, config_hash, load, NAME_RE


def experiments_dir() -> Path:
    """The folder `available()` lists: $ACCPLAT_EXPERIMENTS, else ./experiments, else the shipped experiments
    (accplat.catalog: in a clone, the repository's experiments/)."""
    return catalog.primary_dir()


def available(directory: Path | None = None) -> list[str]:
    """The experiment names in `directory` (default: `experiments_dir()`, so `accplat reproduce` runs one folder:
    the user's where there is one, else the paper's). A file whose name is not a valid experiment name, or two
    that differ only in case, is an error rather than something silently skipped."""
    return catalog.names_in(directory or experiments_dir())


def reproduce_order(names: list[str]) -> list[str]:
    """The order `accplat reproduce` (and so the manifest) takes: the paper's figures (fig*) first, then the
    experiments beyond the paper (ext*), then any others, by name within each group."""
    return sorted(names, key=lambda n: (0 if n.startswith("fig") else 1 if n.startswith("ext") else 2, n))


def load_experiment(name: str, overrides: list[str] = (), directory: Path | None = None) -> Experiment:
    """The validated experiment `name` from `directory`, or by default from the catalog (a user file before a
    shipped one of the same name). A leader trace path is relative to the experiment file's folder."""
    if directory is None:
        return load(catalog.find(name).path, name, overrides)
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
    recorded: bool = False  # whether the recording was written by this run (else it was current, or not asked for)
    stored: "Stored | None" = None  # the handle on the table, holding its one read


class Stored:
    """The stored result of one experiment's config, the one place that goes from a config to its table: the hash,
    the paths (table, recording, figure), whether it is current and why not (checked once), and the table and
    metadata (read once, by that check or on demand). `run`, `plot`, the manifest, `accplat status` and the API
    use it, so `reproduce` reads each table once."""

    def __init__(self, exp: Experiment, results_dir: Path, remember: bool = True):
        """The handle on `exp`'s table under `results_dir` (nothing is read yet). With `remember`, a table verified
        by reading it is stamped, so that the next check trusts the stamp (`store.check_stamped`)."""
        self.exp, self.results_dir, self.remember = exp, Path(results_dir), remember
        self.hash = key(exp)
        self.path = store.table_path(self.results_dir, exp.name, self.hash)
        self._checked, self._problem, self._meta, self._read = False, None, None, None

    @property
    def recording(self) -> Path:
        """Where the recording of this table goes."""
        return recording_path(self.path)

    @property
    def figure(self) -> Path:
        """Where the experiment's figure goes."""
        return figure_path(self.results_dir, self.exp.name)

    def problem(self) -> str | None:
        """None when the stored table is current (reads back, hash, config, data checksum: checked by reading it,
        or trusted from its stamp where it has not changed since); else why not."""
        if not self._checked:
            self._problem, self._meta, self._read = store.check_stamped(self.path, self.hash, _config_json(self.exp),
                                                                        self.remember)
            self._checked = True
        return self._problem

    @property
    def current(self) -> bool:
        """Whether a usable table of this config is stored."""
        return self.problem() is None

    @property
    def meta(self) -> dict:
        """The stored table's metadata (from its stamp, or read), without reading its data where it is known."""
        if self.problem() is None and self._meta is not None:
            return self._meta
        return self.read()[1]

    def read(self) -> tuple:
        """(table, meta) of the stored table, read once."""
        if self._read is None:
            self._read = store.read_table(self.path)
        return self._read

    def written(self, table, meta: dict) -> None:
        """The table just written under this handle's path: current, and its contents known."""
        self._checked, self._problem, self._meta, self._read = True, None, meta, (table, meta)


def output_key(exp: Experiment, output: str) -> str:
    """The key a figure ("figure") or recording ("recording") of `exp` is made under: the table's hash (its numbers
    and the code they depend on), the experiment as resolved (its title and caption included: presentation is
    not in the table's hash but is in its figure), and the source of the code that draws or records it: the
    kind's view module and the view modules it imports, and for a recording `recording.py`."""
    names = store.package_modules("views", exp.kind) + (("recording.py",) if output == "recording" else ())
    given = json.dumps(dict(output=output, hash=key(exp), experiment=exp.to_dict()), sort_keys=True)
    return store.sources_digest(names, given.encode())


def output_current(path: Path, output_key_: str) -> bool:
    """Whether the file at `path` was made under this key (its stamp) and has not changed since."""
    s = store.stamp(path)
    return s is not None and s.get("key") == output_key_


def recording_path(table: Path) -> Path:
    """The recording beside a table: same name, .rrd."""
    return table.with_suffix(".rrd")


RECORDED_VEHICLE_ROWS = 360_000  # per recording: ~18 MB


# An ensemble's recording: its first run's speed band over this many members (at most), and this many members
# (member 0 included) as runs of their own
BAND_MEMBERS, SHOWN_MEMBERS = 50, 3


def recorded_runs(exp: Experiment, table, every: int = 10, known: dict | None = None,
                  meta: dict | None = None) -> tuple[list, dict | None]:
    """The runs the kind's view records (accplat.recording.Run: the full trajectory every `every`-th step, its
    label, its parameters and its first collision, from the kernel), and the map behind the figure. `known` maps
    a run's label to a trajectory already computed at this `every`, which is then not simulated again."""
    import dataclasses

    import numpy as np

    from . import recording, simulate
    from .recording import Run
    from .views import VIEWS

    spec = VIEWS[exp.kind].record(exp, table, meta or {})
    known = {**(spec.trajectories or {}), **(known or {})}
    runs = spec.runs or [("base parameters", exp.model, exp.perturbation)]  # no boundary to straddle
    _, a_lead = simulate.leader(exp)
    # A recording holds about 50 bytes per vehicle and recorded row; keep the largest under ~20 MB by recording
    # long or many platoons at a coarser step (ext02's 100-vehicle runs: every 40th step).
    # Trajectories passed in (`known`, e.g. simulate --rrd-every) keep the step they were recorded at.
    vehicle_steps = sum(model.vehicles for _, model, *_ in runs) * a_lead.size
    if getattr(exp.sweep, "members", 1) > 1:  # the first run's other members shown, and its band (half a run)
        vehicle_steps += (min(exp.sweep.members, SHOWN_MEMBERS) - 0.5) * runs[0][1].vehicles * a_lead.size
    every = spec.every or every
    if not known:
        every = max(every, math.ceil(vehicle_steps / RECORDED_VEHICLE_ROWS))
    out = []
    for label, model, pert, *vehicles in runs:
        pert = pert or exp.perturbation
        variant = dataclasses.replace(exp, vehicles=vehicles[0]) if vehicles else exp  # a run's own overrides
        traj = (known or {}).get(label) or simulate.run_trajectory(simulate.platoon(variant, model, pert), a_lead,
                                                                    exp.numerics, every=every, D=exp.model.D)
        overridden = {"vehicles": "; ".join(o.text() for o in variant.vehicles)} if variant.vehicles else {}
        in_use = config.used_params(model.law, [dict(o.values).get("law", model.law) for o in variant.vehicles])
        ring = exp.road.length if exp.road.kind == "ring" else 0.0  # a ring has no leader; vehicle 1 follows N
        road = ({"ring length [m]": ring, "vehicles on the ring": model.vehicles} if ring else
                {"leader": exp.leader.profile, "v0": exp.leader.v0})
        params = {**{k: v for k, v in dataclasses.asdict(model).items() if k in in_use}, **overridden, **road,
                  "perturbed vehicle": pert.vehicle, "dx": pert.dx, "dv": pert.dv, "dt": exp.numerics.dt,
                  "recorded every": f"{every * exp.numerics.dt:g} s",
                  "collision threshold": exp.numerics.collision_threshold}
        members = getattr(exp.sweep, "members", 1)
        band, extra = None, []
        if members > 1 and not out:  # an ensemble: the first run's members, a few of them as runs of their own
            trajs = [simulate.run_trajectory(simulate.platoon(variant, model, pert, member=m), a_lead, exp.numerics,
                                             every=every, D=exp.model.D) for m in range(min(members, BAND_MEMBERS))]
            speeds = np.array([tr["v"] for tr in trajs])
            band = dict(q05=np.quantile(speeds, 0.05, axis=0), q95=np.quantile(speeds, 0.95, axis=0),
                        members=len(trajs))
            extra = [(f"{label} (member {m})", tr, m) for m, tr in enumerate(trajs[1:SHOWN_MEMBERS], start=1)]
        for text, tr, m in [(label, traj, 0), *extra]:
            out.append(Run(text, tr, {**params, "ensemble member": m} if members > 1 else params,
                           recording.kernel_collision(tr), a_max=model.a_max, D=exp.model.D,
                           saturation=spec.saturation, ring_length=ring, band=band if tr is traj else None))
    return out, spec.points


def write_recording(exp: Experiment, table, path: Path, h: str, every: int = 10, known: dict | None = None,
                    meta: dict | None = None) -> Path:
    """The Rerun recording of a table (in memory, its metadata `meta`): the runs that matter for this figure, and
    its map."""
    from . import recording

    runs, pts = recorded_runs(exp, table, every, known, meta)
    return recording.write_recording(path, runs, name=exp.name, config=exp.to_dict(), config_hash=h, map_points=pts)


def _config_json(exp: Experiment) -> dict:
    """The numeric part of the resolved config (what the hash covers: no name, title or caption) as it reads back
    from a table's metadata (JSON types: lists, not tuples). A stored table is checked against it, so an edited
    title or caption still finds its table."""
    return json.loads(json.dumps(exp.numeric_dict()))


def key(exp: Experiment) -> str:
    """The experiment's cache key: its config hash under the current code version."""
    return config_hash(exp, store.code_version(exp.kind))


# Work above this many vehicle-steps (several minutes on a 2-core machine) needs an explicit --yes.
WORK_LIMIT = 2e10


def planned_vehicle_steps(exp: Experiment) -> int:
    """The work an experiment plans (kernel runs x vehicles x steps), before it starts."""
    from .kinds import KINDS

    return KINDS[exp.kind].planned_runs(exp) * exp.model.vehicles * round(exp.numerics.duration / exp.numerics.dt)


def check_work(exp: Experiment, yes: bool, members: int = 1) -> None:
    """Refuse (ConfigError) work above WORK_LIMIT unless `yes` (for `members` copies of the experiment's work: an
    ensemble of one platoon, as `accplat simulate --members` runs)."""
    from .kinds import KINDS

    work = planned_vehicle_steps(exp) * members
    if work > WORK_LIMIT and not yes:
        raise ConfigError(f"{exp.name}: about {KINDS[exp.kind].planned_runs(exp) * members} kernel runs ({work:.2g} "
                          "vehicle-steps) exceeds the "
                          f"limit of {WORK_LIMIT:.0e} without --yes (at ~2e8 vehicle-steps/s: "
                          f"~{work / 2e8 / 60:.0f} min)")


def run(exp: Experiment, results_dir: Path, force: bool = False, progress=None, record: bool = True,
        yes: bool = False, scheduler: str | None = None) -> RunResult:
    """Compute (or reuse) the table of this config; write its Rerun recording beside it if `record`.
    Refuses (ConfigError) a sweep larger than WORK_LIMIT unless `yes`. With `scheduler` (a dask.distributed
    address, or 'local' for a LocalCluster here) the kernel batches run on that cluster; the table is the
    same, bit for bit."""
    from .kinds import KINDS  # numba compiles on first use: keep it out of `accplat --help`

    handle = Stored(exp, results_dir)
    h, path = handle.hash, handle.path
    problem = handle.problem()
    note = None if problem in (None, "missing") else f"stored table {path.name} {problem}: recomputing"
    if not force and problem is None:
        meta, rrd = handle.meta, handle.recording
        recorded = record and not output_current(rrd, output_key(exp, "recording"))
        if recorded:
            _record(exp, handle)
        return RunResult(path, h, True, meta["timings"]["wall_s"], meta.get("kernel_runs"),
                         rrd if rrd.is_file() else None, stored=handle, recorded=recorded)
    check_work(exp, yes)
    start = time.perf_counter()
    kwargs = {"progress": progress} if progress else {}
    if scheduler:
        from .executors import DaskExecutor, dask_cluster, use

        with dask_cluster(scheduler) as client, use(DaskExecutor(client)):
            table, info = KINDS[exp.kind].run(exp, **kwargs)
        info = dict(info, scheduler=scheduler)
    else:
        table, info = KINDS[exp.kind].run(exp, **kwargs)
    wall = time.perf_counter() - start
    meta = dict(config=exp.to_dict(), hash=h, package_version=__version__, code_version=store.code_version(exp.kind),
                git_commit=store.git_commit(), timings=dict(wall_s=wall, finished_unix=time.time()),
                environment=store.environment(), **info)
    store.write_table(path, table, meta)
    handle.written(*store.read_table(path))  # as stored (the metadata gains its data checksum on the way)
    rrd = _record(exp, handle) if record else None
    return RunResult(path, h, False, wall, info.get("kernel_runs"), rrd, note, stored=handle, recorded=record)


def _record(exp: Experiment, handle: Stored) -> Path:
    """Write the recording of the handle's table and stamp it with its key (`output_key`)."""
    import hashlib

    table, meta = handle.read()
    rrd = write_recording(exp, table, handle.recording, handle.hash, meta=meta)
    store.set_stamp(rrd, key=output_key(exp, "recording"), sha256=hashlib.sha256(rrd.read_bytes()).hexdigest())
    return rrd


def manifest_entry(exp: Experiment, result: RunResult, figure: Path | None) -> dict:
    """One experiment's line in results/manifest.json: where its outputs are, their checksums, its claim. The claim's
    verdict and the table's file checksum are kept in the table's stamp under a key of the table's hash, the hashes
    of the tables the claim compares with and the source of `claims.py`, and reused while that key holds."""
    from .claims import REFERENCES

    results_dir = result.path.parent.parent
    handle = result.stored or Stored(exp, results_dir)
    others = {ref: Stored(load_experiment(ref), results_dir) for ref in REFERENCES.get(exp.name, ())}
    others = {ref: other for ref, other in others.items() if other.current}  # where they are current
    claim_key = store.sources_digest(("claims.py",), json.dumps(
        [result.hash, {ref: other.hash for ref, other in others.items()}], sort_keys=True).encode())
    known = (store.stamp(result.path) or {}).get("entry") or {}
    if known.get("key") != claim_key:
        from .claims import verdict

        table, meta = handle.read()
        known = dict(key=claim_key, table_sha256=store.file_sha256(result.path),
                     claim=verdict(exp.name, exp, table, meta, {ref: o.read() for ref, o in others.items()}))
        store.set_stamp(result.path, entry=known)
    meta = handle.meta
    return dict(name=exp.name, title=exp.title, kind=exp.kind, hash=result.hash, table=str(result.path),
                table_sha256=known["table_sha256"], data_sha256=meta["data_sha256"],
                recording=str(result.recording) if result.recording else None,
                figure=str(figure) if figure else None, wall_s=meta["timings"]["wall_s"],
                kernel_runs=meta.get("kernel_runs"), claim=known["claim"],
                environment=meta.get("environment"))  # the table's own (None for tables from before it was stored)


def needs_data_entry(name: str, missing: config.NeedsData) -> dict:
    """The manifest's line of an experiment whose measured file is not in the data directory: no table, its claim
    open, the evidence the command that fetches the data."""
    return dict(name=name, title=catalog_title(name), kind=None, hash=None, table=None, table_sha256=None,
                data_sha256=None, recording=None, figure=None, wall_s=None, kernel_runs=None,
                needs_data=missing.dataset, claim=dict(claim="(measured data: not in the data directory here)",
                                                       holds=None, evidence=str(missing)))


def catalog_title(name: str) -> str:
    """An experiment file's title, read without resolving it (its trace may not be here)."""
    import tomllib

    try:
        return str(tomllib.loads(catalog.find(name).path.read_text(encoding="utf-8")).get("title", ""))
    except (OSError, ValueError):
        return ""


def write_manifest(results_dir: Path, entries: list[dict]) -> Path:
    """results/manifest.json, written atomically."""
    path = results_dir / "manifest.json"
    text = json.dumps({"experiments": entries, "environment": store.environment()}, indent=2, sort_keys=True)
    store.atomic_write_bytes(path, lambda tmp: tmp.write_text(text))
    return path


def figure_path(results_dir: Path, name: str) -> Path:
    """Where an experiment's figure goes."""
    return results_dir / "figures" / f"{name}.png"


def has_figure(exp: Experiment) -> bool:
    """Whether the experiment's kind draws a figure (a `single` run's table is the result)."""
    from .views import VIEWS

    return VIEWS[exp.kind].draw is not None


def plot(exp: Experiment, results_dir: Path, stored: Stored | None = None, force: bool = True) -> tuple[Path, bool]:
    """Draw the figure from the stored table of this exact config; never runs a simulation. The view gets the
    typed Experiment rebuilt from the table's metadata, so it draws what was computed (with the experiment's
    current title and caption). Without `force`, a figure already drawn under the same key (`output_key`: the
    table, the experiment, the view's source) is left as it is. Returns (the figure's path, whether it was
    drawn)."""
    from .config import from_dict
    from .views import VIEWS

    if not has_figure(exp):
        raise ConfigError(f"{exp.name}: experiments of kind {exp.kind!r} have no figure (their table is the result)")
    handle = stored or Stored(exp, results_dir)
    if not handle.current:
        raise ConfigError(f"no stored table for {exp.name} with this config (hash {handle.hash}); "
                          f"run `accplat run {exp.name}` first")
    out, figure_key = figure_path(results_dir, exp.name), output_key(exp, "figure")
    if not force and output_current(out, figure_key):
        return out, False
    table, meta = handle.read()
    # the numbers as computed, the presentation (title, caption) as the experiment file has it now
    shown = dataclasses.replace(from_dict(meta["config"]), name=exp.name, title=exp.title, caption=exp.caption)
    VIEWS[exp.kind].draw(shown, table, meta, out)
    store.set_stamp(out, key=figure_key)
    return out, True
