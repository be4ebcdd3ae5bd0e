"""ext15: the price of the AV. A ring of human drivers (the platoon's law) where, for each count n in the sweep, n
vehicles spread evenly round the ring (vehicles 1, 1 + N/n, 1 + 2N/n, ..., rounded down) are the controlled vehicle
of the experiment's one [[vehicles]] table (`index = 1`, its template, with its engage_at); n = 0 is the ring of
humans alone. Per count, one ring run, and its wave-dampening readings (accplat.road.dampening) over the window
before the controllers engage and over the last window (accplat.kinds.ring).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import TYPE_CHECKING

from .. import road
from ..config import ConfigError, Experiment, Vehicles, integer, number, numbers
from .common import Progress, check_placements, no_progress

if TYPE_CHECKING:  # pandas is imported where a table is built: resolving a config never loads it
    import pandas as pd

ROADS = ("ring",)


@dataclass(frozen=True)
class Sweep:
    """The numbers of controlled vehicles, and the rows and windows of ring's readings."""

    counts: tuple = numbers((0.0, 1.0, 2.0, 4.0), ge=0.0, le=100000.0,
                            doc="how many controlled vehicles, spread evenly round the ring; 0: humans only")
    every: int = integer(50, ge=1, le=100000, doc="read the readings off every n-th step")
    window: float = number(200.0, gt=0.0, le=1e6, doc="the windows before t_on and at the end [s]")


def check(exp: Experiment) -> None:
    """One [[vehicles]] table for vehicle 1 that engages (the template); whole, distinct counts up to the ring's
    vehicles; a window before t_on."""
    if (len(exp.vehicles) != 1 or (exp.vehicles[0].first, exp.vehicles[0].last) != (1, 1)
            or exp.vehicles[0].engage_at <= 0.0):
        raise ConfigError("vehicles: an av_count experiment has exactly one [[vehicles]] table, index = 1 with "
                          "engage_at > 0, the controlled vehicle that the sweep places round the ring")
    check_placements(exp, "counts", "none")
    sw: Sweep = exp.sweep
    if sw.window > exp.vehicles[0].engage_at:
        raise ConfigError(f"sweep.window = {sw.window!r} is out of range: allowed <= vehicles[0].engage_at = "
                          f"{exp.vehicles[0].engage_at!r} s")


def corners(exp: Experiment) -> list[dict]:
    """The model is not swept (the template is checked as every [[vehicles]] table is)."""
    return []


def planned_runs(exp: Experiment) -> int:
    """One run per count."""
    return len(exp.sweep.counts)


def positions(n_vehicles: int, count: int) -> list[int]:
    """The 1-based vehicles of `count` controlled ones spread evenly round a ring of n_vehicles (vehicle 1 first)."""
    return [1 + (j * n_vehicles) // count for j in range(count)]


def placed(exp: Experiment, count: int) -> tuple[Vehicles, ...]:
    """The [[vehicles]] overrides of `count` controlled vehicles: the template at `positions`."""
    values = exp.vehicles[0].values
    return tuple(Vehicles(i, i, values) for i in positions(exp.model.vehicles, count))


def run(exp: Experiment, progress: Progress = no_progress) -> tuple[pd.DataFrame, dict]:
    """One ring run per count, with its readings before and after the controllers engage."""
    import pandas as pd
    from .. import simulate  # the numba kernel: loaded when a run starts

    sw: Sweep = exp.sweep
    _, a_lead = simulate.leader(exp)
    t_on = exp.vehicles[0].engage_at
    rows = []
    for j, count in enumerate(int(c) for c in sw.counts):
        variant = dataclasses.replace(exp, vehicles=placed(exp, count))
        tr = simulate.run_trajectory(simulate.platoon(variant), a_lead, exp.numerics, every=sw.every,
                                     D=exp.model.D, stop_at_collision=True)
        t = tr["t"]
        row = dict(controlled=count, collided=bool(tr["collided"]), min_headway=float(tr["min_headway"].min()))
        if not tr["collided"]:
            windows = (("before", (t >= t_on - sw.window) & (t < t_on)), ("after", t >= t[-1] - sw.window))
            for name, keep in windows:
                got = road.dampening(t[keep], tr["x"][keep], tr["v"][keep], tr["a"][keep], exp.road.length)
                row.update({f"{name}_{key}": value for key, value in got.items()})
        rows.append(row)
        progress(j + 1, len(sw.counts))
    table = pd.DataFrame(rows)
    return table, dict(kernel_runs=len(rows), engage_at=t_on)
