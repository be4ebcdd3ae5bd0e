"""A calibration (accplat.calibrate, docs/calibration.md): the model's parameters named in `fit` that best
reproduce a measured trace (`trace`) on the open road, or that bring a ring's readings closest to `target` on a
ring.

On the open road the table is the measured and the fitted series at the trace's samples (time, vehicle, gap and
speed of each, and whether the sample was held back for validation); on a ring, the time series of the best
parameters' ring run, as the `ring` kind stores it. The info holds the report (`accplat calibrate --json`): the
parameters, the RMSEs or the distance from the targets, the uncertainties, the evaluations, the seconds.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from .. import calibrate as cal, traces
from ..config import ConfigError, Experiment, box_corners, choice, integer, number
from . import ring
from .common import Progress, no_progress

if TYPE_CHECKING:  # pandas is imported where a table is built: resolving a config never loads it
    import pandas as pd

ROADS = ("open", "ring")
# A trace fit's table: per sample and vehicle (the vehicle ahead of the fitted ones first, its gap NaN), as
# measured and as fitted.
SERIES = ("position_measured", "position_fitted", "speed_measured", "speed_fitted", "gap_measured", "gap_fitted")
# The settings of a fit to a trace, which a ring fit refuses rather than ignores.
TRACE_ONLY = ("columns", "objective", "follower", "validate", "bootstrap", "segment", "polish", "format", "span",
              "min_stretch", "circumference", "limits", "keep_limits")
# The ring readings a target may name: the numbers accplat.kinds.ring.readings reports over its window.
TARGETS = ("wave_speed_kmh", "period_s", "jams", "stops", "stops_per_vehicle_per_min", "speed_range_window",
           "min_speed_window", "max_speed_window", "headway_spread_end", "speed_spread_end")


@dataclass(frozen=True)
class Sweep:
    """What is fitted, to what, and the optimiser's settings."""

    fit: str = choice("", doc="the parameters to fit, comma-separated (e.g. alpha,k,h)")
    bounds: str = choice("", doc="search ranges NAME=LO:HI, comma-separated (default: each parameter's declared "
                                 "fit range)")
    trace: str = choice("", doc="the measured trace (open road): a file or an ARED folder in any format of "
                                "accplat.traces (docs/data.md)")
    format: str = choice("", choices=("",) + traces.FORMATS, doc="the trace's format ('': detected from the file)")
    columns: str = choice("", doc="a tidy trace's column names where they differ: time=Time,speed=Speed1,...")
    span: str = choice("", doc="the part of the trace used, T0:T1 in the file's own seconds, both ends included "
                               "('': all of it)")
    min_stretch: float = number(traces.MIN_STRETCH, ge=0.0, le=1e6, doc="the shortest stretch of the trace a fit "
                                                                      "keeps [s]")
    circumference: float = number(0.0, ge=0.0, le=1e6, doc="a ring trace's circumference [m] (0: the format's "
                                                          "default, ARED 260 m)")
    objective: str = choice("gap", choices=cal.OBJECTIVES, doc="what the fit's RMSE compares: gap, speed or mixed")
    follower: int = integer(0, ge=0, le=10000, doc="the follower fitted (0: every follower, one parameter set)")
    validate: float = number(0.0, ge=0.0, le=0.9, doc="the share of the trace's time held back for validation, "
                                                      "at its end")
    target: str = choice("", doc="ring readings to reach, NAME=VALUE, comma-separated (e.g. wave_speed_kmh=-20)")
    tolerance: float = number(0.5, gt=0.0, le=1e6, doc="a ring target is reached within this distance, in its unit")
    every: int = integer(50, ge=1, le=100000, doc="ring: record every n-th step, the rows the readings read")
    window: float = number(300.0, gt=0.0, le=1e6, doc="ring: the readings' window, the last this many seconds [s]")
    seed: int = integer(0, ge=0, le=2**32 - 1, doc="the seed of the search and of the bootstrap")
    popsize: int = integer(15, ge=4, le=1000, doc="differential evolution's population per fitted parameter")
    maxiter: int = integer(100, ge=1, le=100000, doc="differential evolution's generations at most")
    tol: float = number(0.01, gt=0.0, le=1.0, doc="differential evolution's relative tolerance")
    polish: int = integer(50, ge=0, le=100000, doc="L-BFGS-B iterations of the polish at most (0: none)")
    bootstrap: int = integer(200, ge=0, le=100000, doc="bootstrap replicates of the uncertainty (0: none)")
    segment: float = number(30.0, gt=0.0, le=1e6, doc="the bootstrap's segment of the trace [s]")
    limits: str = choice("trace", choices=cal.LIMITS, doc="trace: a limit a_max or b_max that the trace's recorded "
                         "accelerations exceed is raised for the fit to RAISE_LIMIT times the recorded extreme "
                         "(not one that is fitted or in keep_limits); model: the model's limits as they are")
    keep_limits: str = choice("", doc="the limits (a_max, b_max) never raised: those given in [model], filled in "
                                      "from the config (`given`)")


def given(sw: Sweep, raw: dict) -> Sweep:
    """The sweep with keep_limits stating which of the limits the config's [model] gives: a limit set on purpose is
    the user's, not the fit's to raise."""
    road = raw.get("road") if isinstance(raw.get("road"), dict) else {}
    if road.get("kind") == "ring":  # a ring fit has no trace to raise a limit for
        return sw
    model = raw.get("model") if isinstance(raw.get("model"), dict) else {}
    listed = [n for n in sw.keep_limits.replace(" ", "").split(",") if n]
    named = [n for n in cal.LIMIT_NAMES if n in model or n in listed] + [n for n in listed if n not in cal.LIMIT_NAMES]
    return dataclasses.replace(sw, keep_limits=",".join(named))


def search_settings(sw: Sweep) -> cal.Search:
    """The optimiser's settings."""
    return cal.Search(popsize=sw.popsize, maxiter=sw.maxiter, tol=sw.tol, seed=sw.seed, polish=sw.polish)


def names(exp: Experiment) -> tuple[str, ...]:
    """The fitted parameters."""
    return cal.parse_fit(exp.sweep.fit, exp.model.law)


def bounds(exp: Experiment) -> dict[str, tuple[float, float]]:
    """Each fitted parameter's search range."""
    return cal.parse_bounds(exp.sweep.bounds, names(exp), exp.model.law)


def targets(exp: Experiment) -> dict[str, float]:
    """The ring's target readings."""
    out = {}
    for name, value in cal.parse_pairs(exp.sweep.target, "sweep.target").items():
        if name not in TARGETS:
            raise ConfigError(f"sweep.target: {name!r} is not a ring reading; allowed {', '.join(TARGETS)}")
        try:
            out[name] = float(value)
        except ValueError:
            raise ConfigError(f"sweep.target: {name}={value!r}: expected a number") from None
    return out


def read_options(sw: Sweep) -> traces.Options:
    """How the sweep's trace is read."""
    from ..traces import tidy

    columns = tuple(tidy.parse_columns(sw.columns).items()) if sw.columns else ()
    return traces.Options(sw.format, columns, sw.circumference)


def trace_of(exp: Experiment) -> traces.Trace:
    """The experiment's trace, read and checked (its `span` only)."""
    sw: Sweep = exp.sweep
    tr = cal.read_trace(sw.trace, read_options(sw))
    span = traces.parse_span(sw.span)
    return tr if span is None else tr.span(*span)


def trace(exp: Experiment) -> traces.Trace:
    """The experiment's trace (`trace_of`), with the model's vehicles those the fit simulates."""
    sw: Sweep = exp.sweep
    tr = trace_of(exp)
    n = cal.fitted_vehicles(tr, sw.follower).size
    if exp.model.vehicles != n:
        raise ConfigError(f"model.vehicles = {exp.model.vehicles}: the fit simulates {n} follower(s) of the trace "
                          f"(sweep.follower = {sw.follower}); set model.vehicles = {n}")
    return tr


def check(exp: Experiment) -> None:
    """The fitted names and bounds; on the open road a trace (config has found the file; it is read and checked
    when the fit runs, `trace_fit`, so that listing experiments never parses one), on a ring the targets and the
    ring's window."""
    sw: Sweep = exp.sweep
    bounds(exp)
    if exp.vehicles:
        raise ConfigError("vehicles: a calibration fits one parameter set for a uniform platoon; leave out "
                          "[[vehicles]]")
    if exp.road.kind == "ring":
        if sw.trace:
            raise ConfigError("sweep.trace: a ring calibration fits ring readings (sweep.target), not a trace")
        if not targets(exp):
            raise ConfigError("sweep.target: a ring calibration needs a target reading, e.g. wave_speed_kmh=-20")
        given = [f for f in TRACE_ONLY if getattr(sw, f) != getattr(Sweep, f)]
        if given:
            raise ConfigError(f"sweep.{given[0]}: a trace fit's setting; a ring calibration fits ring readings")
        if "td" in names(exp):
            raise ConfigError("fit: td is fitted by profiling its grid in a trace fit only; on a ring fix it with "
                              "--set model.td=...")
        ring.check(dataclasses.replace(exp, sweep=ring_sweep(sw)))
        return
    if sw.target:
        raise ConfigError("sweep.target: targets are ring readings; on the open road the fit is to sweep.trace")
    if not sw.trace:
        raise ConfigError("sweep.trace: the measured trace to fit (a file or an ARED folder) is required on the open "
                          "road")
    traces.parse_span(sw.span)
    unknown = [n for n in sw.keep_limits.split(",") if n and n not in cal.LIMIT_NAMES]
    if unknown:
        raise ConfigError(f"sweep.keep_limits: {unknown[0]!r} is not a limit; allowed {', '.join(cal.LIMIT_NAMES)}")


def ring_sweep(sw: Sweep) -> ring.Sweep:
    """The ring kind's settings of what is read off a ring run."""
    return ring.Sweep(every=sw.every, window=sw.window)


def corners(exp: Experiment) -> list[dict]:
    """The corners of the search box: config validates the model at each (dt against the law's fastest time)."""
    return box_corners(bounds(exp))


def planned_runs(exp: Experiment) -> int:
    """An upper estimate: the search's runs, the bootstrap's Jacobian and the reports' runs; a td profile's for each
    delay and once more for the best."""
    fitted = names(exp)
    n = len([f for f in fitted if f not in cal.PROFILED_STEPS])
    grid = len(td_values(exp)) if "td" in fitted else 1
    return (grid + 1 if grid > 1 else 1) * (search_settings(exp.sweep).planned_runs(max(n, 1)) + n + 3)


def td_values(exp: Experiment) -> list[float]:
    """The delays of a td profile (accplat.calibrate.td_grid) within td's search range."""
    lo, hi = bounds(exp)["td"]
    return cal.td_grid(lo, hi, exp.numerics.dt)


def trace_fit(exp: Experiment, progress: Progress = no_progress, td: float | None = None,
              counter: cal.Counter | None = None, tr: traces.Trace | None = None) -> cal.TraceFit:
    """The experiment's fit to its trace; with `td`, of the other parameters at that delay (a td profile's point)."""
    sw: Sweep = exp.sweep
    keep = tuple(n for n in sw.keep_limits.split(",") if n)
    fitted = tuple(n for n in names(exp) if n not in cal.PROFILED_STEPS)
    model = exp.model if td is None else dataclasses.replace(exp.model, td=td)
    return cal.TraceFit(tr or trace(exp), model, exp.numerics, fitted, {n: bounds(exp)[n] for n in fitted},
                        sw.objective, sw.follower, sw.validate, exp.numerics.duration, sw.min_stretch,
                        counter or cal.Counter(planned_runs(exp), progress), limits=sw.limits, keep_limits=keep)


def td_profile(exp: Experiment, progress: Progress = no_progress, tr: traces.Trace | None = None
               ) -> tuple[cal.TraceFit, dict]:
    """td fitted by profiling its grid: the search of the other parameters at each delay, the delay with the least
    objective kept and fitted again with the whole report (bootstrap, verdict); its report with td among the
    parameters and `td_profile` [{td, objective}]."""
    import time

    sw: Sweep = exp.sweep
    counter, tr = cal.Counter(planned_runs(exp), progress), tr or trace(exp)
    rows, start = [], time.perf_counter()
    for td in td_values(exp):
        _, info = trace_fit(exp, td=td, counter=counter, tr=tr).optimum(search_settings(sw))
        rows.append(dict(td=td, objective=info["value"]))
    best = min(rows, key=lambda r: r["objective"])["td"]
    fit = trace_fit(exp, td=best, counter=counter, tr=tr)
    report = fit.fit(search_settings(sw), sw.bootstrap, sw.segment)
    report["parameters"]["td"] = float(fit.model.td)
    report["bounds"]["td"] = list(bounds(exp)["td"])
    report["td_profile"] = rows
    report["evaluations"] = counter.runs
    report["seconds"] = time.perf_counter() - start
    return fit, report


def run(exp: Experiment, progress: Progress = no_progress) -> tuple[pd.DataFrame, dict]:
    """The fit and its table (module docstring)."""
    import pandas as pd

    sw: Sweep = exp.sweep
    if exp.road.kind == "ring":
        rexp = dataclasses.replace(exp, kind="ring", sweep=ring_sweep(sw))
        fit = cal.RingFit(rexp, names(exp), bounds(exp), targets(exp), cal.Counter(planned_runs(exp), progress))
        report, table = fit.fit(search_settings(sw), sw.tolerance)
        report["kernel_runs"] = report["evaluations"]
        progress(report["kernel_runs"], report["kernel_runs"])  # the search ends before its planned runs
        return table, report
    fit, report = fit_report(exp, progress)
    x = report.pop("x")
    got = fit.series(x)
    t, vehicles = got["time"], got["vehicles"]
    n = vehicles.size
    table = pd.DataFrame({"time": np.repeat(t, n), "vehicle": np.tile(vehicles, t.size),
                          "validation": np.repeat(got["validation"], n),
                          **{name: got[name].ravel() for name in SERIES}})
    # the samples a vehicle has (a follower without one at a time has no row then)
    table = table[~np.isnan(table["speed_measured"].to_numpy())].reset_index(drop=True)
    report["kernel_runs"] += 1
    return table, report


def fit_report(exp: Experiment, progress: Progress = no_progress, tr: traces.Trace | None = None
               ) -> tuple[cal.TraceFit, dict]:
    """A trace fit and its report (td profiled where it is fitted), `x` the fitted vector and `kernel_runs` the
    runs made."""
    if "td" in names(exp):
        fit, report = td_profile(exp, progress, tr)
    else:
        fit = trace_fit(exp, progress, tr=tr or trace(exp))
        report = fit.fit(search_settings(exp.sweep), exp.sweep.bootstrap, exp.sweep.segment)
    report["kernel_runs"] = fit.counter.runs
    progress(report["kernel_runs"], report["kernel_runs"])  # the search ends before its planned runs
    return fit, report
