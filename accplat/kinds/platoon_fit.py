"""Every car of a measured platoon fitted on its own (`accplat calibrate TRACE --follower all`, docs/platoons.md):
each vehicle that can be fitted, behind its recorded leader, by each of the `laws`, with exactly the one-car fit of
the calibration kind (accplat.calibrate.TraceFit: the search, the bootstrap, the honest verdict), and per car the
laws ranked by their RMSE on the held-back part of the trace (`validate`) or, without one, on the fitted part.

The table has one row per car and law: the car (its number and label in the file, its leader), the law and its
rank, the RMSEs, the verdict on string stability and every fitted parameter (NaN where the law has no such
parameter). The info holds the report (`--json`): per car the best law's one-car report with the fitted `model`,
and every law's under `fits`; the cars that cannot be fitted under `left_out`, each with the reason.
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from .. import calibrate as cal
from ..config import ConfigError, Experiment, check_corners, check_model, choice, flag
from . import calibration
from .common import Progress, no_progress

if TYPE_CHECKING:  # pandas is imported where a table is built
    import pandas as pd

# The platoon's report (`accplat calibrate --follower all --json`), in the order it is printed.
REPORT = ("cars", "left_out", "laws", "ranked_by", "objective", "seconds", "kernel_runs", "format", "trace_sha256")
# A car's report: the one-car fit's keys (accplat.calibrate.REPORT) less those of the whole trace, which the
# platoon's report states once.
TRACE_KEYS = ("trace_sha256", "format", "followers", "targets", "readings", "distance", "reached", "tolerance")
# The table's columns beside one per fitted parameter (`p_<name>`).
COLUMNS = ("number", "label", "leader", "law", "rank", "rmse_gap", "rmse_speed", "validation_rmse_gap",
           "validation_rmse_speed", "score", "string_stable", "string_agreement", "peak_gain", "mean_speed")


@dataclass(frozen=True)
class Sweep(calibration.Sweep):
    """A calibration's settings (accplat.kinds.calibration.Sweep: `follower` stays 0 and means nothing here), the
    laws fitted to each car and which cars."""

    laws: str = choice("", doc="the laws fitted to each car, comma-separated, ranked per car ('': model.law alone)")
    cars: str = choice("all", doc="the cars fitted: all (every car that can be fitted behind its recorded leader), "
                                  "or their numbers in the file, comma-separated")
    transfer: bool = flag(False, doc="also the verdict of the data alone per car: its empirical speed transfer from "
                                     "its recorded leader (accplat.transfer, docs/transfer.md)")
    replay: bool = flag(False, doc="also the replay of the fitted platoon behind its recorded first vehicle "
                                   "(accplat.replay, docs/replay.md) and the speed oscillation along it")


given = calibration.given


def laws(exp: Experiment) -> tuple[str, ...]:
    """The laws fitted, in the order given (model.law when none are)."""
    from ..laws import LAWS

    names = tuple(filter(None, (n.strip() for n in exp.sweep.laws.split(",")))) or (exp.model.law,)
    for n in names:
        if n not in LAWS:
            raise ConfigError(f"sweep.laws: {n!r} is not a law; allowed {', '.join(LAWS)}")
    if len(set(names)) != len(names):
        raise ConfigError(f"sweep.laws = {exp.sweep.laws!r}: a law is named twice")
    return names


def car_experiment(exp: Experiment, number: int, law: str) -> Experiment:
    """The one-car calibration of vehicle `number` by `law`: the platoon's settings, the law swapped in."""
    fields = {f.name: getattr(exp.sweep, f.name) for f in dataclasses.fields(calibration.Sweep)}
    sweep = calibration.Sweep(**dict(fields, follower=number))
    return dataclasses.replace(exp, kind="calibration", sweep=sweep,
                               model=dataclasses.replace(exp.model, law=law, vehicles=1))


def ranked_by(exp: Experiment) -> str:
    """What ranks the laws of a car: the RMSE of the fit's objective quantity (gap for a mixed objective), on the
    held-back part where there is one."""
    quantity = "rmse_speed" if exp.sweep.objective == "speed" else "rmse_gap"
    return f"validation {quantity}" if exp.sweep.validate > 0 else quantity


def cars(exp: Experiment, tr=None) -> tuple[list[int], list[dict]]:
    """The numbers of the cars fitted, and those left out with why (a car asked for by number that cannot be fitted
    is an error)."""
    tr = tr or calibration.trace_of(exp)
    text = exp.sweep.cars.replace(" ", "")
    if text == "all":
        fit = [v.number for v in tr.vehicles if not tr.fittable(v.number)]
        out = [dict(number=v.number, label=v.label, why=tr.fittable(v.number)) for v in tr.vehicles
               if tr.fittable(v.number)]
        return fit, out
    try:
        asked = [int(n) for n in text.split(",") if n]
    except ValueError:
        raise ConfigError(f"sweep.cars = {exp.sweep.cars!r}: allowed 'all' or car numbers, comma-separated") from None
    if not asked:
        raise ConfigError("sweep.cars: name the cars to fit, or 'all'")
    for n in asked:
        cal.fitted_vehicles(tr, n)  # the one-car fit's own error: not in the file, or why it cannot be fitted
    return asked, []


def check(exp: Experiment) -> None:
    """The open road, a trace, follower left at 0, and every law's one-car fit valid (its names, bounds and the
    model's values at the corners of its search box)."""
    sw: Sweep = exp.sweep
    if exp.road.kind != "open":
        raise ConfigError("road.kind: fitting every car needs a measured trace on the open road")
    if sw.follower != 0:
        raise ConfigError("sweep.follower: every car is fitted on its own here; choose them with sweep.cars")
    if exp.model.vehicles != 1:
        raise ConfigError(f"model.vehicles = {exp.model.vehicles}: each car is fitted alone; set model.vehicles = 1")
    for law in laws(exp):
        one = car_experiment(exp, 1, law)
        check_model(one.model, one.numerics)
        calibration.check(one)
        check_corners(one, calibration.corners(one))


def corners(exp: Experiment) -> list[dict]:
    """The search box of the first law (config checks it; `check` checks every law's)."""
    return calibration.corners(car_experiment(exp, 1, laws(exp)[0]))


def planned_runs(exp: Experiment) -> int:
    """An upper estimate: every law's one-car fit for each vehicle the trace could hold (the trace is not read
    here)."""
    per_car = sum(calibration.planned_runs(car_experiment(exp, 1, law)) for law in laws(exp))
    return per_car * max(1, exp.model.vehicles)


def fitted_model(exp: Experiment, report: dict) -> dict:
    """A one-car fit's model as plain data (the [model] keys of its law and the actuator's): the platoon's model
    with the law swapped in, the fitted parameters and any limit raised for the fit."""
    model = dataclasses.replace(exp.model, **report["parameters"],
                                **{n: r["fit"] for n, r in (report.get("limits_raised") or {}).items()})
    d = dataclasses.replace(exp, model=model).to_dict()["model"]
    d.pop("vehicles", None)
    return d


def numerics(exp: Experiment) -> dict:
    """A fit's [numerics] as plain data, less the duration (each stretch's own): what a replay runs the car at."""
    d = exp.to_dict()["numerics"]
    d.pop("duration", None)
    return d


def score(exp: Experiment, report: dict) -> float:
    """The number that ranks a car's laws (`ranked_by`); inf where the fit's run did not finish."""
    quantity = "rmse_speed" if exp.sweep.objective == "speed" else "rmse_gap"
    value = (report.get("validation") or {}).get(quantity) if exp.sweep.validate > 0 else report.get(quantity)
    return math.inf if value is None or not math.isfinite(value) else float(value)


def fit_car(exp: Experiment, tr, number: int, names: tuple[str, ...], progress) -> tuple[list[dict], str, int]:
    """One car by each law, best first (`ranked_by`): the fits, '' or why the car cannot be fitted, the kernel
    runs. progress(law index, runs so far, planned) after every kernel batch."""
    fits, runs = [], 0
    for j, law in enumerate(names):
        one = car_experiment(exp, number, law)
        try:
            _, report = calibration.fit_report(one, lambda k, n, j=j: progress(j, k, n), tr)
        except ConfigError as e:  # no stretch long enough: the car is left out, whichever law
            if j:
                raise
            return [], str(e), 0
        runs += report.pop("kernel_runs")
        report.pop("x")
        fits.append(dict(law=law, model=fitted_model(one, report), numerics=numerics(one), score=score(exp, report),
                         **{k: v for k, v in report.items() if k not in TRACE_KEYS}))
    order = sorted(range(len(fits)), key=lambda i: (fits[i]["score"], i))
    for rank, i in enumerate(order, 1):
        fits[i]["rank"] = rank
    return [fits[i] for i in order], "", runs


# The job of the worker processes that fit cars side by side (`fit_cars`): set before the pool forks them, so that
# they inherit it, the trace included, with nothing pickled on the way.
_JOB: tuple | None = None


def _fit_in_worker(number: int) -> tuple[list[dict], str, int]:
    """Car `number`'s fits, in a worker process forked by `fit_cars`, its kernel batches on its one thread."""
    from .. import kernel

    exp, tr, names = _JOB
    with kernel.one_thread():
        return fit_car(exp, tr, number, names, lambda j, k, n: None)


def fit_cars(exp: Experiment, tr, numbers: list[int], names: tuple[str, ...], progress: Progress
             ) -> list[tuple[list[dict], str, int]]:
    """Every car's fits (`fit_car`), in the order of `numbers`. A car's fit does not depend on another's, and most
    of its time is Python (the search's bookkeeping, a generation's parameter rows) between small kernel batches,
    which holds the interpreter's lock: threads do not overlap it (measured: no faster on two than on one), worker
    processes do. So with more than one kernel thread (numba.get_num_threads()) the cars are fitted in as many
    worker processes, forked from this one (the compiled kernel inherited, not loaded again), and the report is
    the same bits as one car after another; progress by whole cars."""
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor, as_completed

    import numba

    global _JOB
    total = 1000 * len(numbers) * len(names)
    workers = min(len(numbers), numba.get_num_threads())
    if workers <= 1 or "fork" not in multiprocessing.get_all_start_methods():
        out = []
        for i, number in enumerate(numbers):
            out.append(fit_car(exp, tr, number, names, lambda j, k, n, i=i: progress(
                int(1000 * (i * len(names) + j + min(1.0, k / max(n, 1)))), total)))
        return out
    done: list = [None] * len(numbers)
    _JOB = (exp, tr, names)
    pool = ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("fork"))
    try:
        futures = {pool.submit(_fit_in_worker, number): i for i, number in enumerate(numbers)}
        for finished, future in enumerate(as_completed(futures), 1):
            done[futures[future]] = future.result()
            progress(1000 * len(names) * finished, total)  # the Ctrl-C check too
    finally:
        pool.shutdown(wait=True, cancel_futures=True)
        _JOB = None
    return done


def run(exp: Experiment, progress: Progress = no_progress) -> tuple[pd.DataFrame, dict]:
    """Fit every car by every law (`fit_cars`), rank, and tabulate (module docstring)."""
    import pandas as pd

    start = time.perf_counter()
    tr = calibration.trace_of(exp)
    numbers, left_out = cars(exp, tr)
    names = laws(exp)
    done = fit_cars(exp, tr, numbers, names, progress)
    per_car, runs = [], 0
    for number, (fits, why, n) in zip(numbers, done):
        v = tr.vehicles[tr.index(number)]
        if why:
            left_out.append(dict(number=number, label=v.label, why=why))
            continue
        runs += n
        per_car.append(dict(number=number, label=v.label, **fits[0], fits=fits))
    if not per_car:
        why = "; ".join(f"{c['number']}: {c['why']}" for c in left_out) or "no cars"
        raise ConfigError(f"trace {tr.path}: no car can be fitted ({why})")
    rows = []
    params = sorted({n for c in per_car for f in c["fits"] for n in f["parameters"]})
    for c in per_car:
        for f in c["fits"]:
            val = f.get("validation") or {}
            rows.append(dict(number=c["number"], label=c["label"], leader=f["leader"], law=f["law"], rank=f["rank"],
                             rmse_gap=f["rmse_gap"], rmse_speed=f["rmse_speed"],
                             validation_rmse_gap=val.get("rmse_gap", np.nan),
                             validation_rmse_speed=val.get("rmse_speed", np.nan), score=f["score"],
                             string_stable=str(f["string_stable"]).lower(),
                             string_agreement=np.nan if f["string_agreement"] is None else f["string_agreement"],
                             peak_gain=np.nan if f["peak_gain"] is None else f["peak_gain"],
                             mean_speed=f["mean_speed"],
                             **{f"p_{n}": f["parameters"].get(n, np.nan) for n in params}))
    table = pd.DataFrame(rows, columns=list(COLUMNS) + [f"p_{n}" for n in params])
    info = dict(trace_sha256=tr.sha256, format=tr.format, laws=list(names), ranked_by=ranked_by(exp),
                objective=exp.sweep.objective, cars=per_car, left_out=left_out)
    if exp.sweep.transfer:
        table = with_data_verdicts(table, info, tr)
    if exp.sweep.replay:
        table = with_replay(table, info, tr)
    total = 1000 * len(numbers) * len(names)
    progress(total, total)
    return table, dict(info, kernel_runs=runs, seconds=time.perf_counter() - start)


# What a car's entry keeps of the data's verdict on its pair (accplat.transfer.analyse).
DATA_KEYS = ("band_hz", "kept_hz", "gain", "gain_error", "gain_max", "amplitude_ratio", "peak_ratio", "amplifies",
             "segments", "resolution_hz", "why")


def with_data_verdicts(table: pd.DataFrame, info: dict, tr) -> pd.DataFrame:
    """Each car's verdict from the data alone (`data`: its pair's empirical transfer from its recorded leader, and
    the fitted law's |G| at the kept frequencies, `model_gain`), and the table's columns of it."""
    from .. import transfer
    from ..config import Model, build_section

    pairs = {(p["leader"], p["follower"]): p for p in transfer.analyse(tr)["pairs"]}
    info["transfer"] = transfer.thresholds()
    for car in info["cars"]:
        pair = pairs.get((car["leader"], car["number"]))
        car["data"] = None if pair is None else {k: pair.get(k) for k in DATA_KEYS}
        if car["data"] and car["data"]["kept_hz"]:
            model = build_section(Model, "model", car["model"])
            car["data"]["model_gain"] = [float(g) for g in transfer.model_gain(model, car["mean_speed"],
                                                                                car["data"]["kept_hz"])]
    data = {c["number"]: c["data"] or {} for c in info["cars"]}
    table["data_amplifies"] = [str(data[n].get("amplifies", "undetermined")).lower() for n in table["number"]]
    table["data_gain_max"] = [np.nan if data[n].get("gain_max") is None else data[n]["gain_max"]
                              for n in table["number"]]
    return table


def with_replay(table: pd.DataFrame, info: dict, tr) -> pd.DataFrame:
    """The fitted platoon (each car's best law) replayed behind its recorded first vehicle (accplat.replay), and
    the speed oscillation along it (`oscillation`); the table's columns of the replay's errors."""
    from pathlib import Path

    from .. import replay, transfer
    from ..config import Model, build_section

    got = replay.replay(tr, dict(trace_sha256=tr.sha256, cars=info["cars"]), Path("(this platoon fit)"))
    info["replay"] = got.report
    by = {v["number"]: v for v in got.report["vehicles"]}
    table["replay_rmse_speed"] = [by.get(n, {}).get("rmse_speed", np.nan) for n in table["number"]]
    table["replay_rmse_gap"] = [by.get(n, {}).get("rmse_gap", np.nan) for n in table["number"]]
    models = {c["number"]: (build_section(Model, "model", c["model"]), c["mean_speed"]) for c in info["cars"]}
    info["oscillation"] = oscillation(got.series, models, 1.0 / float(f"{tr.dt:.9g}"), transfer.F_MAX)
    return table


def oscillation(series: dict, models: dict, fs: float, f_max: float) -> dict:
    """The speed oscillation along a replayed platoon: per car (the first vehicle first) the recorded and the
    replayed root-mean-square deviation of the speed from its mean over the replay's samples; the dominant
    frequency (the peak of the last car's recorded speed spectrum, Welch, 0 < f <= f_max); and what the fitted
    laws' linear gains predict from the first follower on: its recorded deviation times the product of each later
    car's |G(2 pi f)| at that frequency and the car's mean speed."""
    from scipy.signal import welch

    from .. import transfer

    numbers = [int(n) for n in series["numbers"]]
    rec = series["speed_recorded"]
    rms = [float(np.nanstd(rec[:, i])) for i in range(rec.shape[1])]
    rep = [None] + [float(np.nanstd(series["speed_replayed"][:, i])) for i in range(rec.shape[1] - 1)]
    last = rec[:, -1][np.isfinite(rec[:, -1])]
    f, S = welch(last - last.mean(), fs=fs, nperseg=min(last.size, transfer.nperseg_of(transfer.SEGMENT, fs)))
    band = (f > 0) & (f <= f_max)
    f_star = float(f[band][np.argmax(S[band])])
    predicted = [None, rms[1]]
    for n in numbers[2:]:
        model, v = models[n]
        predicted.append(predicted[-1] * float(transfer.model_gain(model, v, [f_star])[0]))
    return dict(numbers=numbers, recorded_rms=rms, replayed_rms=rep, dominant_hz=f_star, predicted_rms=predicted)
