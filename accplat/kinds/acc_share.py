"""ext05: human drivers and ACC vehicles in one platoon. Most vehicles drive by the platoon's law (e.g. idm); for
each spacing m in the sweep, every m-th vehicle (m, 2m, ...) is the ACC vehicle described by the experiment's one
[[vehicles]] table (`index = 1`, its template: its law and parameters); m = 0 is a platoon without ACC. Per
spacing, one run behind the experiment's leader: the last vehicle's peak |a|, smallest headway and speed range
(max - min speed over the run, the oscillation that reaches it), how far its headway dips below its equilibrium
start, and the platoon's collision and smallest headway.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import TYPE_CHECKING


from ..config import ConfigError, Experiment, Vehicles, numbers
from .common import Progress, check_placements, no_progress

if TYPE_CHECKING:  # pandas is imported where a table is built: resolving a config never loads it
    import pandas as pd


@dataclass(frozen=True)
class Sweep:
    """The spacings of the ACC vehicles."""

    spacing: tuple = numbers((0.0, 5.0, 2.0, 1.0), ge=0.0, le=100000.0,
                             doc="every m-th vehicle is the ACC vehicle of the [[vehicles]] template; 0: none")


def check(exp: Experiment) -> None:
    """One [[vehicles]] table, for vehicle 1 (the template); whole, distinct spacings up to the platoon's length."""
    if len(exp.vehicles) != 1 or (exp.vehicles[0].first, exp.vehicles[0].last) != (1, 1):
        raise ConfigError("vehicles: an acc_share experiment has exactly one [[vehicles]] table, index = 1, the ACC "
                          "vehicle that the sweep places at every m-th position")
    check_placements(exp, "spacing", "no ACC")


def corners(exp: Experiment) -> list[dict]:
    """The model is not swept (the template is checked as every [[vehicles]] table is)."""
    return []


def planned_runs(exp: Experiment) -> int:
    """One run per spacing."""
    return len(exp.sweep.spacing)


def placed(exp: Experiment, m: int) -> tuple[Vehicles, ...]:
    """The [[vehicles]] overrides of spacing m: the template at vehicles m, 2m, ... (none for m = 0)."""
    values = exp.vehicles[0].values
    return tuple(Vehicles(n, n, values) for n in range(m, exp.model.vehicles + 1, m)) if m else ()


def run(exp: Experiment, progress: Progress = no_progress) -> tuple[pd.DataFrame, dict]:
    """One run per spacing, with its summaries."""
    import pandas as pd
    from .. import simulate  # the numba kernel: loaded when a run starts

    _, a_lead = simulate.leader(exp)
    n, steps = exp.model.vehicles, a_lead.size
    rows = []
    for j, m in enumerate(int(m) for m in exp.sweep.spacing):
        variant = dataclasses.replace(exp, vehicles=placed(exp, m))
        tr = simulate.run_trajectory(simulate.platoon(variant), a_lead, exp.numerics, every=steps)
        rows.append(dict(spacing=m, acc_vehicles=len(variant.vehicles), acc_share=len(variant.vehicles) / n,
                         collided=bool(tr["collided"]), collision_vehicle=int(tr["collision_vehicle"]),
                         collision_time=float(tr["collision_time"]), min_headway=float(tr["min_headway"].min()),
                         last_min_headway=float(tr["min_headway"][-1]),
                         last_headway_dip=float(tr["H"][0, -1] - tr["min_headway"][-1]),
                         last_peak_abs_a=float(tr["peak_abs_a"][-1]),
                         last_speed_range=float(tr["max_speed"][-1] - tr["min_speed"][-1]),
                         peak_abs_a=float(tr["peak_abs_a"].max())))
        progress(j + 1, len(exp.sweep.spacing))
    table = pd.DataFrame(rows)
    return table, dict(kernel_runs=len(rows))
