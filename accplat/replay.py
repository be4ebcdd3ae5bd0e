"""A replay of a measured platoon (docs/replay.md): the platoon of a trace's first vehicle driven only by that
vehicle's recorded speed, every follower with its own fitted model (a fit file, `accplat calibrate FILE --follower
all --json`), in closed loop, compared with the recording.

Closed loop: each follower follows the SIMULATED car ahead of it, so one car's error reaches every car behind it.
The whole chain is one run of the kernel (accplat.simulate.run_trajectory with a row of parameters per vehicle,
as a mixed platoon is run), behind the first vehicle's recorded speed, linear between its samples and differenced
per step, as a fit drives its leader (accplat.calibrate.TraceFit.window). Every follower starts at `t_start`, the
first sample where every car of the chain has a recorded speed and gap > 0, from its recorded gap and speed, at
rest in acceleration; the run goes to the first vehicle's last recorded sample and stops at a collision. The
replay is compared with the recording at the trace's samples, wherever a car's speed (and, for the gap, a gap > 0)
is recorded.

For comparison each follower is also run alone behind the RECORDED car ahead of it from the same start (the open
loop, what a fit of that car sees): the difference between the two is what the errors of the cars ahead add.

Orchestration and numbers only: the kernel is accplat.simulate's, the figure is accplat.replay_plot's, the
recording accplat.replay_recording's.
"""

from __future__ import annotations

import dataclasses
import json
import math
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import traces
from .calibrate import Window, recorded_leader, sample_rows
from .config import ConfigError, Model, Numerics, build_section, check_model, check_timing

# The command that writes the fit file a replay reads, named where a replay cannot go on without it.
FIT_COMMAND = "accplat calibrate {file} --follower all --json > FIT.json"
# A car's model keys that the replay sets itself: the platoon's size is the chain's.
MODEL_IGNORED = ("vehicles",)
# Numerics keys that may differ between the cars' fits without changing a step of the replay: each fit's duration
# is its own part of the trace; a replay runs from t_start to the first vehicle's last sample.
NUMERICS_IGNORED = ("duration",)
# The closed loop's segments (`run_segments`): the followers, 0-based in the chain, whose car ahead is driven as
# recorded. Only the first follower's is: the recorded first vehicle. Every other car follows a simulated one.
CLOSED_LOOP = (0,)


@dataclass(frozen=True)
class Setup:
    """What a replay runs: the trace, its chain (columns, the first vehicle first), each follower's fit-file entry
    and model, the shared numerics, the kernel's rows, the gaps as each car's fit defined them, the start and end
    samples, and how the run's steps align with the scored samples."""

    trace: traces.Trace
    chain: list[int]
    cars: list[dict]
    models: list
    num: Numerics
    rows: np.ndarray  # (n, kernel.N_PARAMS): each follower's parameter row (accplat.simulate.param_row)
    delays: np.ndarray  # (n,): each follower's delay in steps
    gap: np.ndarray  # (samples, n): each follower's gap as its fit took it (Trace.following_gap with its D)
    first: int  # the sample of t_start
    last: int  # the first vehicle's last recorded sample
    steps: int
    samples: np.ndarray  # (K,) the trace's samples first..last
    every: int
    row: np.ndarray  # (K,) the recorded row at or before each sample (run_trajectory's rows, every `every` steps)
    w: np.ndarray  # (K,) the weight of the next row (0 on the dt grid)

    @property
    def t_start(self) -> float:
        """The replay's start, in the file's seconds."""
        return float(self.trace.time[self.first])

    @property
    def t_end(self) -> float:
        """The replay's end: the first vehicle's last recorded sample, in the file's seconds."""
        return float(self.trace.time[self.last])

    @property
    def numbers(self) -> list[int]:
        """The followers' numbers (the file's own)."""
        return [self.trace.vehicles[c].number for c in self.chain[1:]]


# ---------------------------------------------------------------------------------------------- the fit file


def read_fit(path: Path) -> dict:
    """A fit file (accplat calibrate --follower all --json), one-line errors for what is not one."""
    where = f"--fit {path}"
    try:
        text = Path(path).read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ConfigError(f"{where}: file not found") from None
    except IsADirectoryError:
        raise ConfigError(f"{where}: is a directory, not a fit file") from None
    except OSError as e:
        raise ConfigError(f"{where}: cannot read: {e.strerror or e}") from None
    except UnicodeDecodeError:
        raise ConfigError(f"{where}: not UTF-8 text (a fit file is JSON)") from None
    try:
        fit = json.loads(text)
    except json.JSONDecodeError as e:
        raise ConfigError(f"{where}: not JSON ({e.msg} at line {e.lineno}, column {e.colno}); a fit file is what "
                          f"{FIT_COMMAND.format(file='FILE')} writes") from None
    if not isinstance(fit, dict) or not isinstance(fit.get("cars"), list):
        raise ConfigError(f"{where}: no list of fitted cars (key 'cars'); a fit file is what "
                          f"{FIT_COMMAND.format(file='FILE')} writes")
    for k, car in enumerate(fit["cars"]):
        if not isinstance(car, dict) or not isinstance(car.get("number"), int) or not isinstance(car.get("model"),
                                                                                                  dict):
            raise ConfigError(f"{where}: cars[{k}] needs an integer 'number' and a 'model' table")
    return fit


def check_sha(fit: dict, trace: traces.Trace, fit_path: Path, file: str) -> None:
    """The fit must be of this file's content (its sha256, as the fit stored it)."""
    sha = fit.get("trace_sha256")
    if sha != trace.sha256:
        raise ConfigError(f"--fit {fit_path}: a fit of another file (its trace_sha256 is {str(sha)[:12]}..., this "
                          f"file's content {trace.sha256[:12]}...); fit this one: {FIT_COMMAND.format(file=file)}")


def car_model(car: dict, where: str):
    """A car's fitted model: its `model` table (its `parameters` on top), with the limits its fit raised
    (`limits_raised`, {name: {model, recorded, fit}}) where the table still holds the model's value; `vehicles`
    ignored (MODEL_IGNORED)."""
    raw = {k: v for k, v in car["model"].items() if k not in MODEL_IGNORED}
    raw.update(car.get("parameters") or {})
    for name, r in (car.get("limits_raised") or {}).items():
        if isinstance(r, dict) and "fit" in r and raw.get(name, r.get("model")) == r.get("model"):
            raw[name] = r["fit"]
    try:
        return build_section(Model, "model", raw)
    except ConfigError as e:
        raise ConfigError(f"{where}: {e}") from None


def car_numerics(car: dict, where: str) -> Numerics:
    """A car's numerics (the default where its entry has none), its duration left as the default
    (NUMERICS_IGNORED)."""
    raw = {k: v for k, v in (car.get("numerics") or {}).items() if k not in NUMERICS_IGNORED}
    try:
        return build_section(Numerics, "numerics", raw)
    except ConfigError as e:
        raise ConfigError(f"{where}: {e}") from None


# ---------------------------------------------------------------------------------------------- the set-up


def start_sample(trace: traces.Trace, chain: list[int], gap: np.ndarray) -> int:
    """The first sample where the first vehicle's speed and every follower's speed and gap (> 0) are recorded."""
    need = np.column_stack([trace.speed[:, c] for c in chain] + [gap])
    with np.errstate(invalid="ignore"):
        ok = np.all(np.isfinite(need), axis=1) & np.all(gap > 0, axis=1)
    found = np.flatnonzero(ok)
    if not found.size:
        raise ConfigError(f"trace {trace.path}: no sample where every car of the platoon (vehicles "
                          f"{', '.join(str(trace.vehicles[c].number) for c in chain)}) has a recorded speed and a "
                          "gap > 0: nothing to start a replay from")
    return int(found[0])


def setup(trace: traces.Trace, fit: dict, fit_path: Path, file: str) -> Setup:
    """The replay of `trace` with the cars of `fit` (module docstring); one-line errors for a fit of another file,
    a follower the fit lacks, cars fitted at different numerics, a chain without followers."""
    from . import simulate as sim

    check_sha(fit, trace, fit_path, file)
    chain = trace.chain()
    if len(chain) < 2:
        why = trace.fittable(trace.vehicles[1].number) if len(trace.vehicles) > 1 else "it has one vehicle"
        raise ConfigError(f"trace {trace.path}: no vehicle follows the first one in an unbroken chain ({why})")
    by_number = {car["number"]: car for car in fit["cars"]}
    cars, models, nums = [], [], []
    for k, col in enumerate(chain[1:], start=1):
        v = trace.vehicles[col]
        car = by_number.get(v.number)
        if car is None:
            raise ConfigError(f"--fit {fit_path}: vehicle {v.number} ({v.label}) of the platoon is not among its cars "
                              f"({', '.join(str(n) for n in by_number) or 'none'}); fit every follower: "
                              f"{FIT_COMMAND.format(file=file)}")
        ahead = trace.vehicles[chain[k - 1]].number
        if car.get("leader", ahead) != ahead:
            raise ConfigError(f"--fit {fit_path}: car {v.number} was fitted behind vehicle {car['leader']}, but in "
                              f"this file it follows vehicle {ahead}; fit this file: {FIT_COMMAND.format(file=file)}")
        where = f"--fit {fit_path}: car {v.number}"
        cars.append(car)
        models.append(car_model(car, where))
        nums.append(car_numerics(car, where))
    num = nums[0]
    for car, other in zip(cars[1:], nums[1:]):
        for f in dataclasses.fields(Numerics):
            a, b = getattr(num, f.name), getattr(other, f.name)
            if a != b:
                raise ConfigError(f"--fit {fit_path}: cars {cars[0]['number']} and {car['number']} were fitted at "
                                  f"numerics.{f.name} = {a!r} and {b!r}: one platoon runs at one setting; fit them "
                                  "alike")
    for car, m in zip(cars, models):
        where = f"--fit {fit_path}: car {car['number']}"
        try:
            check_model(m, num)
        except ConfigError as e:
            raise ConfigError(f"{where}: {e}") from None
    rows = np.array([sim.param_row(m, num) for m in models])
    delays = np.array([check_timing(m.tau, m.td, num.dt, "round") for m in models], dtype=np.int64)
    gaps = {}
    for m in models:
        if m.D not in gaps:
            gaps[m.D] = trace.following_gap(m.D)
    gap = np.column_stack([gaps[m.D][:, c] for m, c in zip(models, chain[1:])])
    first = start_sample(trace, chain, gap)
    recorded = np.flatnonzero(np.isfinite(trace.speed[:, chain[0]]))
    last = int(recorded[-1])
    if last <= first:
        raise ConfigError(f"trace {trace.path}: the first vehicle's record ends at t_start = "
                          f"{float(trace.time[first]):g} s: nothing to replay")
    steps, samples, every, row, w = alignment(trace.time, first, last, num.dt)
    return Setup(trace, chain, cars, models, num, rows, delays, gap, first, last, steps, samples, every, row, w)


def alignment(time_: np.ndarray, first: int, last: int, dt: float) -> tuple[int, np.ndarray, int, np.ndarray,
                                                                            np.ndarray]:
    """The steps of a run from sample `first` through sample `last`, and where each sample lies among the run's
    rows, by the fit's rule (accplat.calibrate.sample_rows): (steps, samples, every, row, w)."""
    samples = np.arange(first, last + 1)
    steps, every, row, w = sample_rows(time_[samples], float(time_[first]), dt)
    return steps, samples, every, row, w


def drive(s: Setup, col: int) -> tuple[np.ndarray, float]:
    """The recorded vehicle in column `col` as a leader from t_start, as a fit drives it
    (accplat.calibrate.recorded_leader): the per-step accelerations and its speed at t_start."""
    return recorded_leader(s.trace.time, s.trace.speed[:, col], s.t_start, s.steps, s.num.dt)


# ---------------------------------------------------------------------------------------------- the runs


def run_segments(s: Setup, cuts) -> dict:
    """The followers in segments: segment j simulates followers cuts[j] .. cuts[j + 1] - 1 (0-based in the chain's
    followers) in one kernel run behind the RECORDED car ahead of its first one, each from its recorded gap and
    speed at t_start, stopped at its first collision. CLOSED_LOOP (one segment) is the replay; every follower a
    segment of its own is the open loop. At the scored samples (K, n): gap H, speed v, acceleration a (NaN from a
    segment's collision on) and `collisions` [(time in the file's seconds, follower index)]."""
    from . import simulate as sim

    n, K = len(s.cars), s.samples.size
    H0, v0 = s.gap[s.first], s.trace.speed[s.first, s.chain[1:]]
    out = {q: np.full((K, n), np.nan) for q in ("H", "v", "a")}
    collisions = []
    bounds = list(cuts) + [n]
    for lo, hi in zip(bounds[:-1], bounds[1:]):
        a_lead, v_lead0 = drive(s, s.chain[lo])
        p = sim.Platoon(s.rows[lo], int(s.delays[lo]), H0[lo:hi].copy(), v0[lo:hi].copy(), np.zeros(hi - lo),
                        v_lead0, s.rows[lo:hi], s.delays[lo:hi])
        tr = sim.run_trajectory(p, a_lead, s.num, every=s.every, D=float(s.models[lo].D), stop_at_collision=True)
        rows = tr["rows"]
        if tr["collided"]:
            collisions.append((s.t_start + float(tr["collision_time"]), lo + int(tr["collision_vehicle"]) - 1))
            if tr["stopped"] and round(float(tr["collision_time"]) / s.num.dt) > 0:
                rows -= 1  # the last row is the state at the collision, off the rows' grid
        win = Window(a_lead, v_lead0, p.H0, p.v0, s.every, s.row, s.w, s.samples)
        valid = (s.row + (s.w > 0)) < rows
        for q in out:
            got = win.at(tr[q][:rows])
            out[q][valid, lo:hi] = got[valid]
    return dict(out, collisions=sorted(collisions))


def scores(s: Setup, got: dict) -> list[dict]:
    """Per follower: the root mean square and the largest magnitude of replayed minus recorded speed and gap, over
    the samples where both are there (a gap only where the recorded one is > 0), and how many samples that is."""
    rec_v = s.trace.speed[s.samples][:, s.chain[1:]]
    rec_H = s.gap[s.samples]
    out = []
    for i in range(len(s.cars)):
        row = {}
        with np.errstate(invalid="ignore"):
            for name, sim_q, rec_q in (("speed", got["v"][:, i], rec_v[:, i]), ("gap", got["H"][:, i], rec_H[:, i])):
                ok = np.isfinite(sim_q) & np.isfinite(rec_q) & ((rec_q > 0) if name == "gap" else True)
                e = sim_q[ok] - rec_q[ok]
                row[f"rmse_{name}"] = float(np.sqrt(np.mean(e * e))) if e.size else None
                row[f"max_abs_error_{name}"] = float(np.max(np.abs(e))) if e.size else None
                row[f"samples_{name}"] = int(e.size)
        out.append(row)
    return out


def growth(values: list[float | None]) -> dict:
    """How an error grows along the platoon: the least-squares slope of the value against the follower's place
    (1 behind the first vehicle, 2 behind that, ...; per car), and the ratio of the last follower's to the
    first's. None where there are fewer than two values, or the first is 0."""
    ok = [(k + 1, v) for k, v in enumerate(values) if v is not None and math.isfinite(v)]
    slope = float(np.polyfit(*np.array(ok).T, 1)[0]) if len(ok) >= 2 else None
    first, last = values[0], values[-1]
    ratio = float(last / first) if len(values) >= 2 and first and last is not None else None
    return dict(slope=slope, ratio_last_first=ratio)


@dataclass(frozen=True)
class Replay:
    """A replay's report (what `accplat replay --json` prints, less the output paths) and its series at the
    scored samples: time (K,), the vehicles' numbers (n + 1, the first vehicle first), recorded speed (K, n + 1)
    and gap (K, n), replayed gap, speed and acceleration (K, n), the open loop's speed (K, n)."""

    report: dict
    series: dict
    setup: Setup


def replay(trace: traces.Trace, fit: dict, fit_path: Path, file: str = "FILE") -> Replay:
    """Replay the platoon of `trace` with the cars of `fit` (module docstring)."""
    s = setup(trace, fit, fit_path, file)
    start = time.perf_counter()
    closed = run_segments(s, CLOSED_LOOP)
    opened = run_segments(s, range(len(s.cars)))
    closed_scores, open_scores = scores(s, closed), scores(s, opened)
    seconds = time.perf_counter() - start
    collision = None
    if closed["collisions"]:
        t, i = closed["collisions"][0]
        collision = dict(time=t, vehicle=s.numbers[i], label=trace.vehicles[s.chain[i + 1]].label)
    vehicles = []
    for i, (car, m) in enumerate(zip(s.cars, s.models)):
        col = s.chain[i + 1]
        own, alone = closed_scores[i], open_scores[i]
        vehicles.append(dict(
            number=s.numbers[i], label=trace.vehicles[col].label, leader=trace.vehicles[s.chain[i]].number,
            position=i + 1, law=m.law, **own,
            open_loop_rmse_speed=alone["rmse_speed"], open_loop_rmse_gap=alone["rmse_gap"],
            fit_rmse_speed=car.get("rmse_speed"), fit_rmse_gap=car.get("rmse_gap"),
            a_max=float(m.a_max), b_max=float(m.b_max if m.b_max is not None else m.a_max), tau=float(m.tau),
            td=float(m.td), xi=float(m.xi), D=float(m.D)))
    lead = trace.vehicles[s.chain[0]]
    report = dict(
        trace=trace.path, trace_sha256=trace.sha256, fit=str(fit_path), format=trace.format,
        leader=dict(number=lead.number, label=lead.label), t_start=s.t_start, t_end=s.t_end, dt=s.num.dt,
        samples=int(s.samples.size), vehicles=vehicles,
        growth={q: growth([v[q] for v in vehicles]) for q in ("rmse_speed", "rmse_gap", "open_loop_rmse_speed",
                                                              "open_loop_rmse_gap")},
        collision=collision, seconds=seconds)
    series = dict(time=trace.time[s.samples], numbers=np.array([lead.number] + s.numbers),
                  speed_recorded=trace.speed[s.samples][:, s.chain], gap_recorded=s.gap[s.samples],
                  speed_replayed=closed["v"], gap_replayed=closed["H"], accel_replayed=closed["a"],
                  speed_open_loop=opened["v"])
    return Replay(report, series, s)


def default_stem(path: Path) -> str:
    """A trace's name for its outputs: the file's name without .gz and its suffix (a folder's name as it is)."""
    name = path.name.removesuffix(".gz")
    return name if path.is_dir() else Path(name).stem
