"""One ring run (ext07): its time-space record and what a traffic scientist reads off it.

N vehicles on a ring of circumference L start in the uniform flow with the experiment's perturbation
(accplat.road) and run to the end or to their first collision. The table is the time series every `every`-th step
(t, vehicle, x around the ring, v, H, a); the info holds whether a jam formed, its speed (negative: backwards),
the stop-and-go period vehicle 1 sees and the number of jams that makes, the number of stops and the spreads, all
over the analysis window (the last `window` seconds), and the uniform flow's linear growth rate
(accplat.stability.ring_growth). Where a controlled vehicle engages its law at t_on ([[vehicles]] engage_at), the
info also holds the wave-dampening readings (accplat.road.dampening) over the window before t_on (`before_*`) and
over the last window (`after_*`), and the reduction of the mean speed standard deviation.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from .. import road
from ..config import ConfigError, Experiment, integer, number, ring_state
from .common import Progress, no_progress

if TYPE_CHECKING:  # pandas is imported where a table is built: resolving a config never loads it
    import pandas as pd

ROADS = ("ring",)
KMH = 3.6  # km/h per m/s


@dataclass(frozen=True)
class Sweep:
    """One ring run; the window and thresholds of what is read off it."""

    every: int = integer(50, ge=1, le=100000, doc="store every n-th step of the time series")
    window: float = number(200.0, gt=0.0, le=1e6, doc="analysis window: the last this many seconds [s]")
    jam_speed_spread: float = number(1.0, gt=0.0, le=100.0,
                                     doc="a jam: speeds over the window spread by more than this [m/s]")
    stop_speed: float = number(0.5, ge=0.0, le=100.0, doc="a stop: a speed falling below this [m/s]")


def engage_time(exp: Experiment) -> float | None:
    """When the first controlled vehicle engages its law ([[vehicles]] engage_at) [s]; None if none does."""
    times = [o.engage_at for o in exp.vehicles if o.engage_at > 0.0]
    return min(times) if times else None


def check(exp: Experiment) -> None:
    """The window lies within the run, with rows enough in it to fit a line; with a controller that engages, a
    window fits before it."""
    sw: Sweep = exp.sweep
    t_on = engage_time(exp)
    if t_on is not None and t_on < sw.window:
        raise ConfigError(f"sweep.window = {sw.window!r} is out of range: allowed <= the first engage_at = {t_on!r} "
                          "s, so that the window before the controller engages lies in the run")
    if sw.window > exp.numerics.duration:
        raise ConfigError(f"sweep.window = {sw.window!r} is out of range: allowed <= numerics.duration = "
                          f"{exp.numerics.duration!r}")
    if sw.window < 10 * sw.every * exp.numerics.dt:
        raise ConfigError(f"sweep.window = {sw.window!r} is out of range: allowed >= 10 rows of sweep.every "
                          f"steps ({10 * sw.every * exp.numerics.dt:g} s)")


def corners(exp: Experiment) -> list[dict]:
    """The model is not swept."""
    return []


def planned_runs(exp: Experiment) -> int:
    """One run."""
    return 1


def linear_growth(exp: Experiment, models: list, v: float) -> float:
    """The uniform flow's largest linear growth rate [1/s]: in continuous time where every vehicle allows it (no
    delay, no feed-forward delay), else of the Euler map at dt (accplat.stability.ring_growth)."""
    from .. import stability
    from ..laws import feedforward_delay

    continuous = all(m.td == 0.0 and float(feedforward_delay(m)) == 0.0 for m in models)
    return float(stability.ring_growth(models, v, None if continuous else exp.numerics.dt))


def readings(exp: Experiment, tr: dict) -> dict:
    """What the window of a ring run shows (accplat.road): jam or not, the wave's speed, period, stops, spreads."""
    sw: Sweep = exp.sweep
    t, x, v, H = tr["t"], tr["x"], tr["v"], tr["H"]
    last = t >= t[-1] - sw.window
    tw, xw, vw = t[last], x[last], v[last]
    speed_range = float(vw.max() - vw.min())
    jam = bool(speed_range > sw.jam_speed_spread) and not tr["collided"]
    out = dict(jam=jam, headway_spread_end=float(road.spread(H[-1:])[0]),
               speed_spread_end=float(road.spread(v[-1:])[0]), speed_range_window=speed_range,
               min_speed_window=float(vw.min()), max_speed_window=float(vw.max()),
               stops=road.stops(vw, sw.stop_speed), wave_speed_kmh=None, period_s=None, jams=None)
    out["stops_per_vehicle_per_min"] = out["stops"] / v.shape[1] / (tw[-1] - tw[0]) * 60.0
    t_on = engage_time(exp)
    if t_on is not None and not tr["collided"]:  # the wave-dampening readings before and after it engages
        before = (t >= t_on - sw.window) & (t < t_on)  # the row at t_on holds the engaged law's acceleration
        for name, rows in (("before", before), ("after", last)):
            got = road.dampening(t[rows], x[rows], v[rows], tr["a"][rows], exp.road.length)
            out.update({f"{name}_{key}": value for key, value in got.items()})
            out[f"{name}_speed_std_per_vehicle"] = [float(s) for s in road.speed_std(v[rows])]
        out["engage_at"] = t_on
        out["speed_std_reduction"] = 1.0 - out["after_speed_std"] / out["before_speed_std"]
    if jam:
        c = road.wave_speed(tw, xw, vw, exp.road.length)
        T = road.period(tw, vw[:, 0])
        out.update(wave_speed_kmh=c * KMH if c == c else None, period_s=T if T == T else None)
        if T == T and c == c:  # vehicle 1 meets one of the k jams a period: k (v_mean - c) T = L
            out["jams"] = exp.road.length / ((float(vw[:, 0].mean()) - c) * T)
    return out


SIMULATE_READINGS = ("headway_spread_end", "speed_spread_end", "jam", "wave_speed_kmh", "period_s", "jams", "stops")


def simulate_readings(exp: Experiment, tr: dict) -> dict:
    """What `accplat simulate --ring` and `api.simulate(ring=...)` report of a ring run (`tr`, a trajectory of
    any kind's experiment on a ring): `readings` over the last min(Sweep.window, the run) seconds (`window_s`)."""
    import dataclasses

    window = min(Sweep.window, float(tr["t"][-1]))
    if window <= 0:  # stopped in its first step: nothing to read over time
        return dict(headway_spread_end=float(road.spread(tr["H"][-1:])[0]),
                    speed_spread_end=float(road.spread(tr["v"][-1:])[0]), jam=False, wave_speed_kmh=None,
                    period_s=None, jams=None, stops=0, window_s=0.0)
    got = readings(dataclasses.replace(exp, sweep=Sweep(window=window)), tr)
    return {**{key: got[key] for key in SIMULATE_READINGS}, "window_s": window}


def run(exp: Experiment, progress: Progress = no_progress) -> tuple[pd.DataFrame, dict]:
    """The ring's time series to the end or its first collision, and its readings."""
    import pandas as pd
    from .. import simulate  # the numba kernel: loaded when a run starts
    from ..config import vehicle_models

    sw: Sweep = exp.sweep
    m = exp.model
    _, a_lead = simulate.leader(exp)
    p = simulate.platoon(exp)
    tr = simulate.run_trajectory(p, a_lead, exp.numerics, every=sw.every, D=m.D, stop_at_collision=True)
    progress(1, 1)
    T, N = tr["v"].shape
    table = pd.DataFrame({"t": np.repeat(tr["t"], N), "vehicle": np.tile(np.arange(1, N + 1), T),
                          "x": tr["x"].ravel(), "v": tr["v"].ravel(), "H": tr["H"].ravel(), "a": tr["a"].ravel()})
    models = vehicle_models(m, exp.vehicles, at_start=True)  # the uniform flow they start in
    H0, v0 = ring_state(exp, perturbation=type(exp.perturbation)())  # the uniform flow, unperturbed
    info = dict(kernel_runs=1, collided=bool(tr["collided"]),
                collision_time=None if np.isnan(tr["collision_time"]) else float(tr["collision_time"]),
                collision_vehicle=int(tr["collision_vehicle"]) or None, min_headway=float(tr["min_headway"].min()),
                flow_speed=float(v0[0]), flow_headway=float(H0.mean()),
                linear_growth=linear_growth(exp, models, float(v0[0])), **readings(exp, tr))
    return table, info
