"""The closed ring from fitted drivers (docs/closed-ring.md): each recorded driver of a ring trace (the Arizona
ring, ARED), fitted behind its recorded leader, is put back on the closed ring with its own fitted model and run
from the recorded positions and speeds at a stated time; the run's mean speed, speed standard deviation and wave
speed are compared with the recording's over the same time window.

The fits come in the fit file that `accplat calibrate TRACE --follower all --json` writes (FIT.json: one entry per
car with the fitted `model`; accplat.ring_fits builds it); `car_entry` and `fits_document` write that format from a
shared `accplat.api.calibrate` result, `read_fits` reads it. The ring is the kernel's (accplat.simulate: a mixed
platoon of per-vehicle parameter rows on a ring of the trace's circumference), the readings those of the ring kind
(accplat.kinds.ring.readings: the wave speed from road.wave_speed), applied alike to the recording and to the run.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import tempfile
from pathlib import Path
from types import SimpleNamespace

import numpy as np

from . import road
from .config import (Comm, ConfigError, Model, Noise, Numerics, Road, build_section, check_model, check_timing,
                     with_b_max)

# The default start of the closed ring [s of the recording]. ARED experiment A starts from rest: the 5 s mean speed
# climbs to 2.9 m/s by t = 35 s and then stays at 2.9-3.1 m/s, and the start-up's spread of speeds (0.8-1.1 m/s
# between 10 and 40 s, 5 s windows) falls to 0.4-0.6 m/s by t = 55 s (the wave's later growth, from about 150 s,
# is the experiment's own); 60 s starts after it, with 356 s of record left to compare (docs/closed-ring.md).
DEFAULT_START = 60.0
# Noisy closed rings are an ensemble of this many members (common random numbers: member m of every setting sees
# the same draws, accplat.random): 10 give the ensemble means a standard error of about a third of a member's spread.
NOISE_MEMBERS = 10
SHARINGS = ("per_driver", "shared")
READINGS = ("mean_speed", "speed_std", "wave_speed_kmh")
# The further readings of the ring kind reported beside READINGS (accplat.kinds.ring.readings).
RING_READINGS = ("period_s", "stops_per_vehicle_per_min", "speed_range_window", "min_speed_window",
                 "max_speed_window")


# ---------------------------------------------------------------------------------------------- the fit file

# The fits of the study (docs/closed-ring.md): per law, the parameters fitted and the search ranges where they
# differ from the declared fit ranges. IDM: delta stays at Treiber et al.'s 4 (the free-road exponent, which
# speeds below 7 m/s do not identify); T from 0.1 s and v0 from 1 m/s, since on the 260 m ring at 3 m/s fits
# against the declared ranges (T from 0.3 s, v0 from 5 m/s) end at both lower bounds. OVM and linear_acc: every
# parameter of the law, over its declared fit range.
FITS = {"idm": ("a_idm,b_idm,T,s0,v0", {"T": (0.1, 3.0), "v0": (1.0, 30.0)}),
        "ovm": ("a_ov,V1,V2,C1,C2", None),
        "linear_acc": ("k1,k2,eta,h", None)}
# The fits' update time [s]: the record's sampling interval (ARED: 30 Hz), so that every step ends on a sample;
# the drivers respond over a second or more (30 steps), and a third of the steps of the default 0.01 s make the
# 63 fits of the study affordable on two cores. The closed ring runs at the fits' numerics.
FIT_DT = 1.0 / 30.0
# The study's search (docs/calibration.md, "The search"): differential evolution with 6 members per parameter (the
# default 15) for at most 40 generations (100), then the polish, and 50 bootstrap replicates (200). On the shared
# two cores of this project a default search of one ARED car took 2 to 3 minutes, and a shared fit (19 cars per run)
# far longer: the default would not fit the study's 63 fits into an afternoon. The polish (L-BFGS-B from the best
# member) is what settles the optimum; the ranges stay as declared.
FIT_SEARCH = dict(popsize=6, maxiter=40, bootstrap=50)


def fitted_model(config: dict, report: dict) -> dict:
    """The fitted model of a calibration (its stored config and report), as FIT.json's `model`: the platoon fit's
    (accplat.kinds.platoon_fit.fitted_model: the fitted parameters and any limit raised for the fit)."""
    from .config import from_dict
    from .kinds import platoon_fit

    return platoon_fit.fitted_model(from_dict(config), report)


def _verdict_fields(report: dict) -> dict:
    """A calibration report's fields that FIT.json keeps per fit."""
    return dict(rmse_gap=report.get("rmse_gap"), rmse_speed=report.get("rmse_speed"),
                validation=report.get("validation"), string_stable=report.get("string_stable"),
                string_agreement=report.get("string_agreement"), peak_gain=report.get("peak_gain"),
                mean_speed=report.get("mean_speed"))


def car_entry(calibration, number: int, label: str, leader: int | None) -> dict:
    """One car of FIT.json from an `accplat.api.calibrate` result (its `config` and `report`): the car's file number,
    label and leader, its law, fitted model and parameters, the fit's errors and verdict, and its numerics. A shared
    fit (follower 0) gives each car of the platoon the same entry but for number, label and leader."""
    report, config = calibration.report, calibration.config
    model = fitted_model(config, report)
    fit = dict(law=model["law"], rank=1, model=model, parameters=dict(report["parameters"]), **_verdict_fields(report))
    return dict(number=int(number), label=label, leader=None if leader is None else int(leader), law=model["law"],
                model=model, parameters=dict(report["parameters"]), **_verdict_fields(report),
                numerics=dict(config["numerics"]), fits=[fit])


def fits_document(trace, cars: list[dict], laws: list[str], seconds: float = 0.0, left_out: list | None = None) -> dict:
    """FIT.json's document for `trace`'s cars (`car_entry`s)."""
    return dict(trace=trace.path, trace_sha256=trace.sha256, format=trace.format, laws=list(laws),
                ranked_by="rmse_gap", seconds=float(seconds), cars=cars, left_out=list(left_out or []))


def write_json(path: Path | str, document: dict) -> None:
    """Write `document` as JSON to `path` atomically: a temporary file in its folder, renamed over it."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w") as f:
            json.dump(document, f, indent=1)
            f.write("\n")
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def read_fits(path: Path | str, trace) -> tuple[list[Model], Numerics, dict]:
    """The fitted models of FIT.json at `path` for `trace`'s vehicles in the trace's order, the numerics they were
    fitted at (with the trace's vehicles: one set, else ConfigError), and the document. ConfigError, one line: no
    such file, not JSON, no `cars`, a trace vehicle without a car, a car's model that config refuses."""
    path = Path(path)
    where = f"--fit {path}"
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise ConfigError(f"{where}: file not found (the fit file `accplat calibrate TRACE --follower all --json` "
                          "writes)") from None
    except IsADirectoryError:
        raise ConfigError(f"{where}: a folder, not a fit file") from None
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as e:
        raise ConfigError(f"{where}: not JSON ({e.msg} at line {e.lineno})") from None
    models, num = fitted_models(doc, trace, where)
    return models, num, doc


def fitted_models(doc: dict, trace, where: str) -> tuple[list[Model], Numerics]:
    """The fitted models of a fit document (FIT.json's, or a platoon fit's report) for `trace`'s vehicles in the
    trace's order, and the numerics they were fitted at; ConfigError, one line, naming `where`."""
    cars = doc.get("cars") if isinstance(doc, dict) else None
    if not isinstance(cars, list) or not cars:
        raise ConfigError(f"{where}: no `cars` list; a fit file holds one fitted car per vehicle of the trace")
    by_number = {}
    for k, car in enumerate(cars):
        if not isinstance(car, dict) or not isinstance(car.get("number"), int) or not isinstance(car.get("model"),
                                                                                                  dict):
            raise ConfigError(f"{where}: cars[{k}] needs an integer `number` and a `model` table")
        by_number[car["number"]] = car
    missing = [n for n in trace.numbers if n not in by_number]
    if missing:
        raise ConfigError(f"{where}: no fitted car for vehicle(s) {', '.join(map(str, missing))} of {trace.path}; "
                          f"the closed ring needs every one of its {len(trace.numbers)} vehicles")
    models, numerics = [], set()
    for n in trace.numbers:
        car = by_number[n]
        values = {k: v for k, v in car["model"].items() if k != "vehicles"}
        model = with_b_max(build_section(Model, f"cars[number={n}].model", values))
        models.append(model)
        numerics.add(json.dumps(car.get("numerics") or {}, sort_keys=True))
    if len(numerics) > 1:
        raise ConfigError(f"{where}: the cars were fitted at different numerics; the closed ring runs one")
    num = build_section(Numerics, "numerics", json.loads(numerics.pop()))
    for model in models:
        check_model(model, num)
    return models, num


def sharing(models: list[Model]) -> str:
    """'shared' where every vehicle has one model, else 'per_driver'."""
    return "shared" if all(m == models[0] for m in models) else "per_driver"


def law_name(models: list[Model]) -> str:
    """The vehicles' law, or 'mixed'."""
    names = {m.law for m in models}
    return names.pop() if len(names) == 1 else "mixed"


# ---------------------------------------------------------------------------------------------- the ring


def ring_order(trace) -> list[int]:
    """The trace's columns in the kernel's ring order: the first vehicle, then the vehicle that follows it, and so
    on; the first follows the last (ConfigError, one line, where the trace is no closed ring of all its vehicles)."""
    if trace.road != "ring" or not trace.circumference:
        raise ConfigError(f"trace {trace.path}: not a ring (road {trace.road!r}); the closed ring needs a ring trace "
                          "(e.g. the Arizona ring, ARED)")
    n = len(trace.vehicles)
    follower = {trace.ahead_index(i): i for i in range(n)}
    order = [0]
    while len(order) < n:
        nxt = follower.get(order[-1])
        if nxt is None or nxt in order:
            break
        order.append(nxt)
    if len(order) != n or trace.ahead_index(order[0]) != order[-1]:
        raise ConfigError(f"trace {trace.path}: its vehicles do not close one ring (each following the next)")
    return order


def complete_rows(trace) -> np.ndarray:
    """The samples where every vehicle's speed, gap and position are recorded."""
    gap = trace.following_gap(Model().D)
    return np.flatnonzero(~(np.isnan(trace.speed).any(axis=1) | np.isnan(gap).any(axis=1)
                            | np.isnan(trace.position).any(axis=1)))


def window(trace, start: float | None, duration: float | None) -> tuple[int, int]:
    """The recorded samples [first, last] of the comparison: from the first complete sample at or after `start`
    (default DEFAULT_START) for `duration` seconds (default: to the last complete sample). ConfigError, one line,
    where the window leaves the record or holds an incomplete sample."""
    rows = complete_rows(trace)
    if rows.size < 2:
        raise ConfigError(f"trace {trace.path}: fewer than two samples with every vehicle recorded")
    t = trace.time
    t_first, t_last = float(t[rows[0]]), float(t[rows[-1]])
    start = DEFAULT_START if start is None else float(start)
    if not (math.isfinite(start) and t_first <= start < t_last):
        raise ConfigError(f"--start = {start!r} is out of range: allowed {t_first:g} <= start < {t_last:g} s (the "
                          "record's samples with every vehicle)")
    first = int(rows[np.searchsorted(t[rows], start - 1e-9 * max(1.0, abs(start)))])
    end = t_last if duration is None else float(t[first]) + float(duration)
    if duration is not None and not (math.isfinite(duration) and duration > 0):
        raise ConfigError(f"--duration = {duration!r} is out of range: allowed > 0 s")
    if end > t_last + 1e-9 * max(1.0, t_last):
        raise ConfigError(f"--duration = {duration!r} is out of range: allowed <= {t_last - float(t[first]):g} s (the "
                          f"record ends at {t_last:g} s)")
    last = int(np.searchsorted(t, end + 1e-9 * max(1.0, end), side="right") - 1)
    if not np.isin(np.arange(first, last + 1), rows).all():
        raise ConfigError(f"trace {trace.path}: a vehicle is not recorded somewhere between {t[first]:g} and "
                          f"{t[last]:g} s; choose --start and --duration within the complete samples")
    return first, last


def recorded(trace, first: int, last: int) -> dict:
    """The recording over samples first..last in ring order: t, x (around the ring, in [0, L)), v, H."""
    order = ring_order(trace)
    rows = slice(first, last + 1)
    gap = trace.following_gap(Model().D)
    return dict(t=np.asarray(trace.time[rows]), x=np.mod(trace.position[rows][:, order], trace.circumference),
                v=np.asarray(trace.speed[rows][:, order]), H=np.asarray(gap[rows][:, order]), collided=False)


def platoon(trace, models: list[Model], num: Numerics, first: int, noise: Noise = Noise(), member: int = 0):
    """The kernel's ring platoon from the recorded state at sample `first`: each vehicle in ring order with its own
    model's parameter row (`models` in the trace's order), its recorded gap and speed, at rest in acceleration."""
    from . import simulate

    order = ring_order(trace)
    gap = trace.following_gap(Model().D)
    rows = np.array([simulate.param_row(models[c], num, noise, Comm(), member) for c in order])
    delays = np.array([check_timing(models[c].tau, models[c].td, num.dt, num.delay_rounding) for c in order],
                      dtype=np.int64)
    H0 = np.array(gap[first, order], dtype=np.float64)
    v0 = np.array(trace.speed[first, order], dtype=np.float64)
    return simulate.Platoon(rows[0], int(delays[0]), H0, v0, np.zeros(H0.size), 0.0, rows, delays,
                            float(trace.circumference))


def every_steps(trace, num: Numerics) -> int:
    """The run's recording interval in steps: the trace's sampling interval to the nearest whole step."""
    return max(1, int(round(trace.dt / num.dt)))


def run(trace, models: list[Model], num: Numerics, first: int, last: int, noise: Noise = Noise(),
        member: int = 0) -> dict:
    """The closed ring from sample `first` for as long as the recording's window: t (the recording's seconds), x
    around the ring in the recording's frame (each vehicle's own length, from the trace), v, H, and whether and
    when it collided (it stops there)."""
    from . import simulate

    p = platoon(trace, models, num, first, noise, member)
    duration = float(trace.time[last] - trace.time[first])
    steps = int(round(duration / num.dt))
    every = every_steps(trace, num)
    D = Model().D
    tr = simulate.run_trajectory(p, np.zeros(steps), num, every=every, D=D, stop_at_collision=True)
    order = ring_order(trace)
    lengths = np.array([trace.vehicles[c].length if trace.vehicles[c].length is not None else D for c in order])
    # The kernel places vehicle n at x_1 - sum_{k=2..n} (H_k + D); its leader's own length in place of D, and the
    # recorded frame (vehicle 1 where the recording has it at the start).
    shift = np.r_[0.0, np.cumsum(D - lengths[:-1])] + float(trace.position[first, order[0]])
    x = np.mod(tr["x"] + shift, trace.circumference)
    return dict(t=float(trace.time[first]) + tr["t"], x=x, v=tr["v"], H=tr["H"], a=tr["a"],
                collided=bool(tr["collided"]),
                collision_time=None if not tr["collided"] else float(trace.time[first] + tr["collision_time"]),
                collision_vehicle=(trace.vehicles[order[int(tr["collision_vehicle"]) - 1]].number
                                   if tr["collided"] else None))


def readings(rows: dict, length: float) -> dict:
    """What the comparison reads off rows (t, x, v, H; `collided`): the mean speed [m/s] and the speed standard
    deviation [m/s] over every vehicle and row (population), the latter also over the second half of the rows'
    time alone, each vehicle's own standard deviation
    (road.speed_std) and their range, and the ring kind's readings over all the rows (accplat.kinds.ring.readings:
    the wave speed [km/h], NaN-free None where no jam or a collision)."""
    from .kinds import ring as ring_kind

    t, v = rows["t"] - rows["t"][0], rows["v"]
    exp = SimpleNamespace(sweep=ring_kind.Sweep(window=float(t[-1])), vehicles=(), road=Road(kind="ring",
                                                                                             length=length))
    ring = ring_kind.readings(exp, dict(t=t, x=rows["x"], v=v, H=rows["H"], collided=rows["collided"])) \
        if t[-1] > 0 else {}
    per_vehicle = road.speed_std(v)
    late = v[t >= 0.5 * t[-1]]  # whether a wave persists or the start's disturbance dies out
    out = dict(mean_speed=float(v.mean()), speed_std=float(v.std()), speed_std_second_half=float(late.std()),
               speed_std_per_vehicle=[float(s) for s in per_vehicle],
               speed_std_vehicle_min=float(per_vehicle.min()), speed_std_vehicle_max=float(per_vehicle.max()),
               wave_speed_kmh=ring.get("wave_speed_kmh"), seconds=float(t[-1]))
    out.update({k: ring.get(k) for k in RING_READINGS})
    return out


def ensemble(members: list[dict]) -> tuple[dict, dict]:
    """The mean and standard error over the members that did not collide of each number reading (None where no
    member has it; the standard error None with fewer than two)."""
    mean, se = {}, {}
    for key in (*READINGS, "speed_std_second_half", "speed_std_vehicle_min", "speed_std_vehicle_max",
                *RING_READINGS):
        values = np.array([m[key] for m in members if not m["collided"] and m[key] is not None], dtype=float)
        mean[key] = float(values.mean()) if values.size else None
        se[key] = float(values.std(ddof=1) / math.sqrt(values.size)) if values.size >= 2 else None
    return mean, se


def closed_ring(trace, models: list[Model], num: Numerics, start: float | None = None,
                duration: float | None = None, sigma_a: float = 0.0, seed: int = 0,
                members: int = NOISE_MEMBERS) -> dict:
    """The comparison (docs/closed-ring.md): the recording's readings and the closed ring's over the same window,
    noiseless, or with acceleration noise sigma_a [m/s^1.5] (noise.sigma_a: a Wiener process on each vehicle's
    acceleration) as an ensemble of `members` members of `seed`, the mean and standard error over the members
    that did not collide. ConfigError, one line, for a bad start, duration, noise, seed or member count."""
    if not (isinstance(sigma_a, (int, float)) and math.isfinite(sigma_a) and sigma_a >= 0):
        raise ConfigError(f"--noise = {sigma_a!r} is out of range: allowed >= 0 m/s^1.5 (0: no noise)")
    noise = build_section(Noise, "noise", dict(sigma_a=float(sigma_a), seed=seed))
    if not (isinstance(members, int) and members >= 1):
        raise ConfigError(f"--members = {members!r} is out of range: allowed an integer >= 1")
    if len(models) != len(trace.vehicles):
        raise ConfigError(f"{len(models)} models for {len(trace.vehicles)} vehicles")
    first, last = window(trace, start, duration)
    num = dataclasses.replace(num, duration=float(trace.time[last] - trace.time[first]))
    L = float(trace.circumference)
    rec = readings(recorded(trace, first, last), L)
    count = members if noise.on else 1
    runs = []
    for m in range(count):
        got = run(trace, models, num, first, last, noise, m)
        r = readings(got, L)
        r.update(member=m, collided=got["collided"], collision_time=got["collision_time"],
                 collision_vehicle=got["collision_vehicle"])
        runs.append(r)
    mean, se = ensemble(runs)
    return dict(trace=trace.path, start=float(trace.time[first]), duration=float(trace.time[last] - trace.time[first]),
                circumference=L, vehicles=len(models), law=law_name(models), sharing=sharing(models),
                numerics=dict(dt=num.dt, update_order=num.update_order, every=every_steps(trace, num)),
                noise=dict(sigma_a=noise.sigma_a, seed=noise.seed, members=count),
                recording=rec, closed_ring=mean, closed_ring_se=se if count > 1 else None,
                collisions=sum(r["collided"] for r in runs), members=runs)
