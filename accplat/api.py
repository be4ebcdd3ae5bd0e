"""The Python API, for notebooks and scripts: the CLI's `run`, `simulate` and `stability` as functions that
return data (pandas DataFrames, dicts) instead of printing it.

    import accplat
    from accplat import api

    res = accplat.run("fig03")                        # a Result: .table, .meta, .path, .hash, .cache_hit
    res = accplat.run("fig03", sweep__alpha_num=8)    # an override: --set sweep.alpha_num=8
    res = accplat.load("fig03")                       # the stored table of the current config, never runs
    traj = api.simulate(alpha=0.5, k=0.5)             # a Trajectory: .table (tidy time series), .summary()
    api.stability(alpha=2.0, k=1.0, h=1.0)            # the linear analysis, a dict

Overrides are keyword arguments `section__key=value` (a double underscore where the CLI writes a dot), with
Python values: `model__vehicles=20` is `--set model.vehicles=20`, `leader__profile="steady"` is
`--set leader.profile=steady`; `title`, `caption` and `vehicles` (the [[vehicles]] list of a mixed platoon,
as dicts) are top-level keys. A dict with dotted keys goes in with `**api.dotted({"model.vehicles": 20})`.
Each value is written as a TOML literal and goes through `accplat.config.apply_overrides`, so it is validated
exactly as `--set` is.

A mistake (an unknown experiment or key, a value out of range, no stored table for `load`) raises
`accplat.config.ConfigError` whose message is the CLI's one-line error, raised from here so that the traceback
stops at the API function rather than in the validator.

`accplat.simulate` and `accplat.stability` are the package's numeric modules, so these two functions are
`accplat.api.simulate` and `accplat.api.stability`; `run`, `load`, `Result`, `Trajectory` and `ConfigError` are
also at `accplat.*`. Importing this module loads neither numba nor matplotlib; each function imports what it
needs when called.
"""

from __future__ import annotations

import functools
import json
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .calibrate import REPORT as CALIBRATION_REPORT  # noqa: F401  (accplat calibrate --json's keys)
from .config import ConfigError, Experiment, Leader, Numerics  # standard library and NumPy: no numba, no matplotlib

__all__ = ["Calibration", "ConfigError", "Result", "Trajectory", "calibrate", "dotted", "load", "run", "simulate",
           "stability"]

# The top-level keys an override may set without a section (config.apply_overrides).
TOP_LEVEL_KEYS = ("title", "caption", "vehicles")


def _one_line_errors(fn):
    """Re-raise a ConfigError from the internals as a fresh one from here: the same one-line message, without
    the chain and the frames of the validator under it."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        """Call the API function; a ConfigError leaves it with only its message."""
        try:
            return fn(*args, **kwargs)
        except ConfigError as e:
            message = str(e)
        raise ConfigError(message) from None

    return wrapper


# ---------------------------------------------------------------------------------------------- overrides


def _toml_literal(value: Any, where: str) -> str:
    """A Python value as the TOML literal that `--set` would read back to it."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        return repr(value)
    if isinstance(value, (str, Path)):
        return json.dumps(str(value))  # a TOML basic string: JSON's escapes are TOML's
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_toml_literal(v, where) for v in value) + "]"
    if isinstance(value, dict):
        return "{" + ", ".join(f"{k} = {_toml_literal(v, where)}" for k, v in value.items()) + "}"
    if hasattr(value, "item") and callable(value.item):  # a NumPy scalar
        return _toml_literal(value.item(), where)
    raise ConfigError(f"{where} = {value!r}: a value must be a number, true/false, a string, a list or a dict")


def dotted(overrides: dict[str, Any]) -> dict[str, Any]:
    """`{"model.vehicles": 20}` as keyword overrides `{"model__vehicles": 20}`: `run("fig03", **dotted(d))`."""
    return {key.replace(".", "__"): value for key, value in overrides.items()}


def set_options(overrides: dict[str, Any]) -> list[str]:
    """Keyword overrides (`model__vehicles=20`) as the CLI's `--set` texts (`model.vehicles=20`)."""
    out = []
    for key, value in overrides.items():
        path = key.split("__")
        if not all(path) or (len(path) == 1 and key not in TOP_LEVEL_KEYS):
            raise ConfigError(f"{key}={value!r}: an override is section__key=value (e.g. model__vehicles=20, "
                              f"the CLI's --set model.vehicles=20) or one of {', '.join(TOP_LEVEL_KEYS)}")
        dotted_key = ".".join(path)
        out.append(f"{dotted_key}={_toml_literal(value, dotted_key)}")
    return out


# ---------------------------------------------------------------------------------------------- run and load


@dataclass(frozen=True, eq=False)
class Result:
    """A stored experiment result: its table, its provenance metadata (config, hash, code version, timings,
    environment; `accplat show`), where it lies, and whether this call reused it (a cache hit)."""

    name: str
    table: Any  # pandas.DataFrame
    meta: dict
    path: Path
    hash: str
    cache_hit: bool
    recording: Path | None = None

    def __repr__(self) -> str:
        """One line: not the whole table."""
        rows, cols = self.table.shape
        return (f"Result(name={self.name!r}, hash={self.hash!r}, cache_hit={self.cache_hit}, "
                f"table={rows} rows x {cols} columns, path={str(self.path)!r})")


def _results_dir(results_dir: str | os.PathLike | None) -> Path:
    """The results folder: the one given, else $ACCPLAT_RESULTS, else ./results (the CLI's default); refused as
    the CLI refuses it where it could never be a folder."""
    path = Path(results_dir if results_dir is not None else os.environ.get("ACCPLAT_RESULTS", "results"))
    if path.exists() and not path.is_dir():
        raise ConfigError(f"results_dir {path}: exists and is not a directory")
    blocker = next((p for p in path.absolute().parents if p.exists() and not p.is_dir()), None)
    if blocker is not None:
        raise ConfigError(f"results_dir {path}: cannot be created, {blocker} is not a directory")
    return path


@_one_line_errors
def run(name: str, *, results_dir: str | os.PathLike | None = None, force: bool = False, record: bool = True,
        yes: bool = False, **overrides: Any) -> Result:
    """Run an experiment as `accplat run NAME --set ...` does and return its stored result.

    `name`: a shipped experiment (fig02, ...) or the user's (./experiments or $ACCPLAT_EXPERIMENTS).
    `overrides`: `section__key=value` (module docstring). `results_dir`: default $ACCPLAT_RESULTS, else
    ./results. The same config again is a cache hit that runs nothing (`Result.cache_hit`); `force` recomputes.
    `record`: also write the Rerun recording beside the table (as the CLI does). `yes`: allow a sweep above
    the work limit.
    """
    from . import experiments

    exp = experiments.load_experiment(name, set_options(overrides))
    result = experiments.run(exp, _results_dir(results_dir), force=force, record=record, yes=yes)
    table, meta = result.stored.read()
    return Result(name, table, meta, result.path, result.hash, result.cache_hit, result.recording)


@_one_line_errors
def load(name: str, *, results_dir: str | os.PathLike | None = None, **overrides: Any) -> Result:
    """The stored result of an experiment's current config (with `overrides`, as in `run`), without running
    anything: a ConfigError if it is not stored yet, or no longer matches (stale code, corrupt file)."""
    from . import experiments

    exp = experiments.load_experiment(name, set_options(overrides))
    folder = _results_dir(results_dir)
    handle = experiments.Stored(exp, folder)
    h, path = handle.hash, handle.path
    problem = handle.problem()
    if problem is not None:
        how = f"accplat.run({name!r}{''.join(f', {k}={v!r}' for k, v in overrides.items())})"
        raise ConfigError(f"no stored table for {name} with this config (hash {h}) under {folder}: {problem}; "
                          f"run {how} or `accplat run {name}` first")
    table, meta = handle.read()
    rrd = handle.recording
    return Result(name, table, meta, path, h, True, rrd if rrd.is_file() else None)


# ---------------------------------------------------------------------------------------------- simulate


@dataclass(frozen=True, eq=False)
class Trajectory:
    """One platoon's run (`api.simulate`).

    `table`: the tidy time series, one row per vehicle per recorded step, columns time [s], vehicle (0 = the
    leader, 1 = the first follower, ...), position [m] (the leader starts at 0), speed [m/s], acceleration
    [m/s^2] (the leader's: what it applies over the next step), headway [m] (NaN for the leader).
    `per_vehicle`: the run's per-vehicle summary (the table `accplat simulate` prints: min_headway,
    min_headway_time, peak_abs_a, min_speed, max_speed, final_speed, final_headway; followers only), taken at
    every step whatever `every` was. `collided`, `collision_time`, `collision_vehicle` and `diverged`: the
    first collision (H <= numerics.collision_threshold), or None. As `accplat simulate`, the run stops at its
    first collision (`stopped_at_collision`) unless it was asked to run on (`after_collision=True`). On a ring,
    `ring` holds what `accplat simulate --ring --json` adds (headway and speed spread at the end, jam, wave speed,
    period, jams, stops, window_s); None on the open road.
    """

    table: Any  # pandas.DataFrame
    per_vehicle: Any  # pandas.DataFrame
    collided: bool
    diverged: bool
    collision_time: float | None
    collision_vehicle: int | None
    min_headway: float
    config: dict = field(repr=False)  # the resolved `single` experiment (Experiment.to_dict())
    hash: str = ""  # its cache key, as an experiment file of the same config would have
    stopped_at_collision: bool = False  # the run stopped at its first collision (the default)
    ring: dict | None = None  # a ring run's readings (accplat.kinds.ring.simulate_readings), else None
    oscillation: dict = field(default_factory=dict)  # speed_std_per_vehicle, headway_std_per_vehicle (second half)
    members: Any = None  # with members > 1: one row per ensemble member (pandas.DataFrame), else None
    ensemble: dict = field(default_factory=dict)  # with members > 1: members, collision_probability (+ _low, _high)

    def summary(self) -> dict:
        """What `accplat simulate --json` prints, as a dict."""
        pv = self.per_vehicle
        return dict(collided=self.collided, diverged=self.diverged, collision_time=self.collision_time,
                    collision_vehicle=self.collision_vehicle, min_headway=self.min_headway,
                    min_headway_per_vehicle=pv["min_headway"].tolist(),
                    peak_abs_acceleration=pv["peak_abs_a"].tolist(),
                    min_speed=pv["min_speed"].tolist(), max_speed=pv["max_speed"].tolist(),
                    stopped_at_collision=self.stopped_at_collision, **self.oscillation, **self.ensemble,
                    **(dict(road="ring", ring_length=self.config["road"]["length"], **self.ring) if self.ring else {}))

    def __repr__(self) -> str:
        """One line: the outcome and the size, not the series."""
        crash = (f"collision at t={self.collision_time:.2f} s in vehicle {self.collision_vehicle}"
                 if self.collided else "no collision")
        return (f"Trajectory({crash}, diverged={self.diverged}, min_headway={self.min_headway:.4g}, "
                f"table={len(self.table)} rows)")


def _simulate_raw(law, vehicles, duration, leader, model, v0, period, trace, perturb_vehicle, perturb_dx,
                  perturb_dv, per_vehicle, options) -> dict:
    """The raw `single` config `accplat simulate` builds from its options, with each keyword of `options` put in
    its section: a [numerics] field there, section__key where it says, anything else in [model] (where
    resolve checks it against the law)."""
    import dataclasses

    from .config import Perturbation

    raw = dict(kind="single", model=dict(law=law, vehicles=vehicles),
               leader=dict(profile=leader, v0=v0, period=period, trace=trace),
               numerics=dict(duration=duration),
               perturbation=dict(vehicle=perturb_vehicle, dx=perturb_dx, dv=perturb_dv))
    if model is not None:
        raw["model"]["model"] = model
    if per_vehicle is not None:
        raw["vehicles"] = [dict(v) for v in per_vehicle]
    numerics = {f.name for f in dataclasses.fields(Numerics)}
    perturbation = {f.name for f in dataclasses.fields(Perturbation)}
    for key, value in options.items():
        if "__" in key:  # section__key, as in `run`
            section, _, name = key.partition("__")
            if section not in ("model", "leader", "numerics", "perturbation", "noise", "comm") or not name or \
                    "__" in name:
                raise ConfigError(f"{key}: unknown keyword; section__key takes a section of model, leader, "
                                  "numerics, perturbation, noise, comm")
            raw.setdefault(section, {})[name] = value
        elif key in numerics:
            raw["numerics"][key] = value
        elif key in perturbation:
            raise ConfigError(f"{key}: give the perturbation as perturb_{key}=...")
        else:
            raw["model"][key] = value  # a law's or the actuator's parameter; resolve names the allowed ones
    return raw


@_one_line_errors
def simulate(law: str = "davis", vehicles: int = 10, duration: float = Numerics.duration,
             leader: str = "square-wave", *, model: str | None = None, v0: float = Leader.v0,
             period: float = Leader.period, trace: str = "",
             perturb_vehicle: int = 1, perturb_dx: float = 0.0, perturb_dv: float = 0.0,
             per_vehicle: list[dict] | None = None, every: int = 10, yes: bool = False,
             after_collision: bool = False, ring: float | None = None, members: int = 1,
             **model_and_numerics: Any) -> Trajectory:
    """One platoon, as `accplat simulate` runs it: the same `single` config, validation and work limit.

    `law`, `vehicles` (followers), `duration` [s], `leader` (square-wave, brake-to-stop, steady, csv with
    `trace` a CSV path), `v0` (the leader's and the platoon's initial speed), `period` (square wave) and the
    perturbation of one follower (`perturb_vehicle`, `perturb_dx`, `perturb_dv`) are the CLI's options.
    `model_and_numerics`: any model parameter of the law or the actuator (alpha=0.5, k=0.5, h, a_max, b_max,
    tau, td, xi, T for idm, ...) and any [numerics] field (dt, update_order, speed_floor, collision_threshold,
    delay_history, delay_rounding); `section__key=value` reaches any other (model__v0 is idm's desired speed).
    `model`: simple or general; by default general as soon as any vehicle has tau, td or xi. `per_vehicle`: the
    [[vehicles]] list of a mixed platoon, e.g. [{"index": 3, "tau": 0.5}]. `every`: record every n-th step
    (the summaries cover every step). `yes`: allow a run above the work limit. As `accplat simulate`, the run
    stops at the first collision (its last row is the collision step; the summaries cover the run up to it);
    `after_collision=True` runs on, vehicles passing through each other. `ring`: a ring road of that
    circumference [m] instead of the open road (`accplat simulate --ring`): `vehicles` on the circuit, vehicle 1
    following vehicle N, no leader (its arguments must keep their defaults); the table's positions are then
    around the ring, in [0, ring), and it has no leader's rows. Noise: noise__sigma_a=0.1, noise__seed=3, ...
    (docs/model.md); `members` > 1 also runs that many ensemble members (the table is member 0's) and returns
    their outcomes in `.members` and the collision probability with its Wilson interval in `.ensemble`. The
    oscillation's standard deviations (`.oscillation`) are over the second half of the rows, every `every` steps.
    """
    import numpy as np
    import pandas as pd

    from . import config, experiments, simulate as sim
    from .kinds import KINDS

    if isinstance(every, bool) or not isinstance(every, int) or every < 1:
        raise ConfigError(f"every = {every!r}: allowed an integer >= 1")
    if isinstance(members, bool) or not isinstance(members, int) or members < 1:
        raise ConfigError(f"members = {members!r}: allowed an integer >= 1")
    raw = _simulate_raw(law, vehicles, duration, leader, model, v0, period, trace, perturb_vehicle, perturb_dx,
                        perturb_dv, per_vehicle, model_and_numerics)
    if ring is not None:  # the leader's arguments, or leader__key, must be left at their defaults
        defaults = dict(profile="square-wave", v0=Leader.v0, period=Leader.period, trace="")
        given = [k for k, value in raw["leader"].items() if defaults.get(k, object()) != value]
        if given:
            raise ConfigError(f"{given[0]}: a ring has no leader (ring = {ring!r}); leave the leader's arguments out")
        raw.pop("leader")
        raw["road"] = dict(kind="ring", length=ring)
    raw = config.apply_overrides(raw, [])  # a deep copy, as the CLI's raw goes through it
    if model is None and "model" not in raw["model"]:  # the CLI's rule: general with any lag, delay or feedback
        tables = [raw["model"], *(v for v in raw.get("vehicles", []) if isinstance(v, dict))]
        lagged = any(t.get(key) not in (None, 0, 0.0) for t in tables for key in ("tau", "td", "xi"))
        raw["model"]["model"] = "general" if lagged else "simple"
    exp = config.resolve(raw, "simulate", base_dir=Path.cwd())
    experiments.check_work(exp, yes, members)
    single = KINDS["single"]
    members_table, ensemble = single.ensemble(exp, members, not after_collision) if members > 1 else (None, {})
    traj = single.trajectory(exp, every=every, stop_at_collision=not after_collision)
    per_vehicle_table, info = single.summary(exp, traj)

    t, H, v, a, x = traj["t"], traj["H"], traj["v"], traj["a"], traj["x"]
    rows, n = H.shape
    _, a_lead = sim.leader(exp)
    steps = np.rint(t / exp.numerics.dt).astype(np.int64)  # the last row of a stopped run: the collision step
    lead_a = np.where(steps < a_lead.size, a_lead[np.minimum(steps, a_lead.size - 1)], 0.0)
    if exp.road.kind == "ring":  # no leader: vehicles 1..N only
        series = pd.DataFrame({"time": np.repeat(t, n), "vehicle": np.tile(np.arange(1, n + 1), rows),
                               "position": x.ravel(), "speed": v.ravel(), "acceleration": a.ravel(),
                               "headway": H.ravel()})
    else:
        series = pd.DataFrame({
            "time": np.repeat(t, n + 1),
            "vehicle": np.tile(np.arange(n + 1), rows),
            "position": np.column_stack([traj["x_lead"], x]).ravel(),
            "speed": np.column_stack([traj["v_lead"], v]).ravel(),
            "acceleration": np.column_stack([lead_a, a]).ravel(),
            "headway": np.column_stack([np.full(rows, np.nan), H]).ravel(),
        })
    readings = None
    if exp.road.kind == "ring":
        from .kinds import ring as ring_kind

        readings = ring_kind.simulate_readings(exp, traj)
    return Trajectory(series, per_vehicle_table, info["collided"], info["diverged"], info["collision_time"],
                      info["collision_vehicle"], float(per_vehicle_table["min_headway"].min()), exp.to_dict(),
                      experiments.key(exp), bool(info["collided"] and not after_collision), readings,
                      single.oscillation(traj), members_table, ensemble)


# ---------------------------------------------------------------------------------------------- stability


@_one_line_errors
def stability(alpha: float | None = None, k: float | None = None, h: float | None = None, *, tau: float = 0.0,
              td: float = 0.0, xi: float = 0.0, law: str = "davis", v: float = Leader.v0,
              **law_params: float) -> dict:
    """The linear analysis of one follower's loop G(s) (accplat.stability; `accplat stability --json` for
    davis): string_stable, internally_stable, low_frequency_stable (bools), peak_gain, peak_frequency [rad/s]
    (floats), unstable_roots (an int), and for davis with td = 0 tau_max_at_td0 (the largest lag that keeps it
    string stable; None where there is none).

    Davis's alpha, k, h default to the CLI's 2, 1, 1; another `law` takes its own parameters as keywords
    (`law="idm", T=1.2`) and is linearised at the equilibrium of speed `v` [m/s] (davis's G does not depend
    on it). Values are validated as the config validates them.
    """
    from . import stability as st
    from .config import Model, build_section, check_law_keys

    given = {key: val for key, val in dict(alpha=alpha, k=k, h=h).items() if val is not None}
    if law == "davis":
        given = {**dict(alpha=2.0, k=1.0, h=1.0), **given}  # the CLI's defaults
    values = dict(law=law, **given, **law_params, tau=tau, td=td, xi=xi)
    model = build_section(Model, "model", values)
    check_law_keys("model", model.law, values)
    if not (isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) and v >= 0):
        raise ConfigError(f"v = {v!r}: allowed a finite speed >= 0 [m/s]")
    r = st.analyse_model(model, {}, float(v))
    out = dict(string_stable=bool(r["string_stable"]), internally_stable=bool(r["internally_stable"]),
               low_frequency_stable=bool(r["low_frequency_stable"]), peak_gain=float(r["peak_gain"]),
               peak_frequency=float(r["peak_omega"]), unstable_roots=int(r["unstable_roots"]))
    if law == "davis" and td == 0:
        tm = float(st.tau_max(model.alpha, model.k, model.h, model.xi))
        out["tau_max_at_td0"] = None if tm != tm else tm
    return out


# ---------------------------------------------------------------------------------------------- calibrate


@dataclass(frozen=True, eq=False)
class Calibration:
    """A stored calibration (kind `calibration`, `accplat calibrate`): `report` is what `--json` prints (the
    fitted `parameters`, `rmse_gap` [m], `rmse_speed` [m/s], `uncertainty`, `validation`, `string_stable`,
    `peak_gain`, `evaluations`, `seconds`, ...; on a ring the `readings`, `distance` and `reached`); `table` the
    measured and fitted series (on a ring the best run's time series); `path`, `hash`, `cache_hit`, `recording` as
    a Result's."""

    report: dict
    table: Any  # pandas.DataFrame
    path: Path
    hash: str
    cache_hit: bool
    recording: Path | None
    config: dict = field(repr=False)

    def __repr__(self) -> str:
        """One line: the parameters and the fit's error (a platoon fit: its cars and laws)."""
        r = self.report
        if "cars" in r:
            return (f"Calibration({len(r['cars'])} cars by {', '.join(r['laws'])}; hash={self.hash!r}, "
                    f"cache_hit={self.cache_hit})")
        fitted = ", ".join(f"{k}={v:.4g}" for k, v in r["parameters"].items())
        error = (f"rmse_gap={r['rmse_gap']:.4g} m" if "rmse_gap" in r else
                 f"distance={r['distance']}, reached={r['reached']}")
        return f"Calibration({fitted}; {error}; hash={self.hash!r}, cache_hit={self.cache_hit})"


def _pairs_text(value: Any, where: str) -> str:
    """A dict ({"alpha": (0.1, 2)} or {"wave_speed_kmh": -20}) or its text ("alpha=0.1:2") as the text."""
    if value is None:
        return ""
    if isinstance(value, str):
        return value
    if isinstance(value, dict):
        return ",".join(f"{k}={':'.join(map(repr, map(float, v))) if isinstance(v, (list, tuple)) else v}"
                        for k, v in value.items())
    raise ConfigError(f"{where} = {value!r}: allowed a dict or NAME=VALUE text")


def calibration_config(trace: str | os.PathLike | None, law: str, fit: str | list[str], *, bounds: Any = None,
                       objective: str = "gap", follower: int | str = 0, validate: float = 0.0, columns: Any = None,
                       seed: int = 0, ring: float | None = None, vehicles: int | None = None, target: Any = None,
                       options: dict[str, Any] | None = None) -> dict:
    """The raw `calibration` config that `accplat calibrate` and `calibrate` run (arguments as `calibrate`'s).
    A trace fit's model.vehicles is the trace's fitted followers and its numerics.duration the trace's span unless
    given; a ring fit starts from the uniform flow with vehicle 1 set back 0.5 m (ext07's perturbation) and runs
    900 s unless given."""
    import dataclasses

    from . import calibrate as cal
    from .kinds.platoon_fit import Sweep  # a calibration's settings and a platoon fit's

    fit_text = fit if isinstance(fit, str) else ",".join(fit)
    sweep = dict(fit=fit_text, bounds=_pairs_text(bounds, "bounds"), objective=objective, follower=follower,
                 validate=validate, columns=_pairs_text(columns, "columns"), seed=seed,
                 target=_pairs_text(target, "target"))
    raw: dict = dict(kind="calibration", model=dict(law=law), numerics={}, sweep=sweep)
    sweep_keys = {f.name for f in dataclasses.fields(Sweep)}
    numerics = {f.name for f in dataclasses.fields(Numerics)}
    for key, value in (options or {}).items():
        if "__" in key:
            section, _, name = key.partition("__")
            if section not in ("model", "numerics", "perturbation", "sweep") or not name or "__" in name:
                raise ConfigError(f"{key}: unknown keyword; section__key takes a section of model, numerics, "
                                  "perturbation, sweep")
            raw.setdefault(section, {})[name] = value
        elif key in sweep_keys:
            sweep[key] = value
        elif key in numerics:
            raw["numerics"][key] = value
        else:
            raw["model"][key] = value
    if ring is not None:
        if trace is not None:
            raise ConfigError("trace: a ring calibration fits ring readings (target), not a trace; leave one out")
        raw["road"] = dict(kind="ring", length=ring)
        raw["model"].setdefault("vehicles", 22 if vehicles is None else vehicles)
        raw.setdefault("perturbation", {}).setdefault("dx", -0.5)
        raw["numerics"].setdefault("duration", 900.0)
        return raw
    if trace is None:
        raise ConfigError("trace: give the measured trace to fit (CSV or Parquet), or ring=LENGTH for a ring fit")
    if vehicles is not None:
        raise ConfigError("vehicles: a trace fit simulates the trace's followers; vehicles is for a ring")
    sweep["trace"] = str(trace)
    cars, follower = every_car(follower, law)
    sweep["follower"] = follower
    if cars is not None:  # each car on its own, by each law (accplat.kinds.platoon_fit)
        raw["kind"] = "platoon_fit"
        raw["model"]["law"] = law.split(",")[0].strip()
        raw["model"].setdefault("vehicles", 1)
        sweep.update(follower=0, laws=law, cars=sweep.get("cars", cars) if cars == "all" else cars)
    from . import traces
    from .kinds.calibration import read_options

    defaults = Sweep()
    tr = cal.read_trace(Path(trace), read_options(dataclasses.replace(
        defaults, **{k: sweep[k] for k in ("format", "columns", "circumference") if k in sweep})))
    span = traces.parse_span(str(sweep.get("span", "")))
    if span is not None:
        tr = tr.span(*span)
    if cars is None:
        raw["model"].setdefault("vehicles", int(cal.fitted_vehicles(tr, follower).size))
    # the whole span: a fit ends at its last stretch
    raw["numerics"].setdefault("duration", float(tr.time[-1] - tr.time[0]))
    return raw


def report_keys(exp: Experiment) -> tuple[str, ...]:
    """What `accplat calibrate --json` prints of a stored fit: a one-car or shared fit's report, or a platoon's
    (each car on its own)."""
    from .kinds import platoon_fit

    return platoon_fit.REPORT if exp.kind == "platoon_fit" else CALIBRATION_REPORT


def every_car(follower: Any, law: str) -> tuple[str | None, int]:
    """Which cars a calibration fits each on its own: 'all', or one car's number, when `follower` is 'all' or
    several laws (`law` 'a,b') are ranked for one car; None for a one-law fit of follower 0 (the shared set) or
    n. With it, `follower` as an integer (0 for 'all')."""
    if isinstance(follower, str):
        if follower.strip() == "all":
            return "all", 0
        try:
            follower = int(follower.strip())
        except ValueError:
            raise ConfigError(f"follower = {follower!r}: allowed 'all' or an integer >= 0") from None
    if isinstance(follower, bool) or not isinstance(follower, int) or follower < 0:
        raise ConfigError(f"follower = {follower!r}: allowed 'all' (each car on its own) or an integer >= 0 (0: the "
                          "platoon, one shared set)")
    if "," not in law:
        return None, follower
    if follower == 0:
        raise ConfigError(f"law = {law!r}: several laws are ranked per car; fit them with follower = 'all' or one "
                          "car's number")
    return str(follower), follower


@_one_line_errors
def calibrate(trace: str | os.PathLike | None = None, *, law: str = "davis", fit: str | list[str] = "",
              bounds: Any = None, objective: str = "gap", follower: int | str = 0, validate: float = 0.0,
              columns: Any = None, seed: int = 0, ring: float | None = None, vehicles: int | None = None,
              target: Any = None, results_dir: str | os.PathLike | None = None, force: bool = False,
              record: bool = True, yes: bool = False, **options: Any) -> Calibration:
    """Fit `law`'s parameters `fit` (["alpha", "k", "h"] or "alpha,k,h") to a measured trace, as `accplat
    calibrate TRACE` does, and store the fit as a `calibration` table (results_dir/calibrate/<hash>.parquet, the
    trace's sha256 in its config): the same fit again is a cache hit.

    `trace`: CSV or Parquet, columns time, vehicle (0 = the leader), position, speed (`columns`: {"speed":
    "Speed1"} where they are named otherwise). `bounds`: {"alpha": (0.1, 3)} (default: each parameter's declared
    fit range). `objective`: gap, speed or mixed. `follower`: 0 fits every follower with one parameter set behind
    the recorded leader, n fits vehicle n behind the recorded vehicle n - 1. `validate`: the share of the trace
    held back at its end. `seed`: the search's and the bootstrap's. A ring fit instead: `ring` (the circumference
    [m]), `vehicles`, and `target` ({"wave_speed_kmh": -20}). `options`: the search's settings (popsize, maxiter,
    tol, polish, bootstrap, segment, tolerance, every, window), any [numerics] field, any model parameter (D,
    a_max, ...), or section__key. Errors are ConfigErrors with the CLI's one-line message.
    """
    from . import config, experiments

    raw = calibration_config(trace, law, fit, bounds=bounds, objective=objective, follower=follower,
                             validate=validate, columns=columns, seed=seed, ring=ring, vehicles=vehicles,
                             target=target, options=options)
    exp = config.resolve(config.apply_overrides(raw, []), "calibrate", base_dir=Path.cwd())
    result = experiments.run(exp, _results_dir(results_dir), force=force, record=record, yes=yes)
    table, meta = result.stored.read()
    report = {k: meta[k] for k in report_keys(exp) if k in meta}
    return Calibration(report, table, result.path, result.hash, result.cache_hit, result.recording, exp.to_dict())
