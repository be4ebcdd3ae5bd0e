"""A collision map of a mixed platoon beside the uniform one (ext03): every cell of an x-y grid run to the end
(or its first collision), for the experiment's platoon with its `[[vehicles]]` overrides ("mixed") and without
them ("uniform"), with the linear analysis of each cell (accplat.stability: every vehicle's loop internally
stable, and sup |prod G_n(i omega)|, the gain with which a disturbance of the leader reaches the last vehicle).
With `members` M > 1 (noise: accplat.ensemble) each cell is also run for every member: the share that collides, with
its Wilson 95 % interval, and the quantiles of the smallest headway and of the peak |a|, beside the deterministic
cell (the experiment without noise).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from .. import ensemble, stability
from ..config import ConfigError, Experiment, box_corners, flag
from .common import (AlphaKGrid, Ensemble, Progress, axis, check_members, deterministic, no_progress, run_models, snap,
                     stack, unsafe)

if TYPE_CHECKING:  # pandas is imported where a table is built: resolving a config never loads it
    import pandas as pd


@dataclass(frozen=True)
class Sweep(Ensemble, AlphaKGrid):
    """An x-y grid of cells, each run once per variant."""

    uniform: bool = flag(True, doc="also map the uniform platoon (the experiment without its [[vehicles]] overrides)")


def check(exp: Experiment) -> None:
    """Distinct axes, non-empty ranges, and an override to compare (or only the uniform platoon's map)."""
    sw: Sweep = exp.sweep
    if sw.x == sw.y:
        raise ConfigError(f"sweep.y = {sw.y!r}: must differ from sweep.x")
    if sw.x_stop <= sw.x_start or sw.y_stop <= sw.y_start:
        raise ConfigError("sweep.x_stop / sweep.y_stop: allowed > x_start / y_start")
    check_members(exp)
    laws = {exp.model.law, *(dict(o.values).get("law", exp.model.law) for o in exp.vehicles)}
    if laws != {"davis"}:  # the cascade's gain (stability.cascade_peak_gain) is written for Davis's law
        raise ConfigError(f"model.law = {exp.model.law!r}: a collision_map's linear analysis is Davis's; every "
                          "vehicle's law must be davis")


def corners(exp: Experiment) -> list[dict]:
    """The corners of the grid (config checks every overridden vehicle there too)."""
    sw: Sweep = exp.sweep
    return box_corners({sw.x: (sw.x_start, sw.x_stop), sw.y: (sw.y_start, sw.y_stop)})


def variants(exp: Experiment) -> list[tuple[str, Experiment]]:
    """The platoons mapped: the mixed one (as given) and, if asked, the uniform one (overrides dropped)."""
    out = [("mixed", exp)] if exp.vehicles else []
    if exp.sweep.uniform or not exp.vehicles:
        out.insert(0, ("uniform", dataclasses.replace(exp, vehicles=())))
    return out


def planned_runs(exp: Experiment) -> int:
    """Every cell, once per variant and member (and once more for the deterministic cell of an ensemble)."""
    m = exp.sweep.members
    return exp.sweep.x_num * exp.sweep.y_num * len(variants(exp)) * (m + (m > 1))


def linear(exp: Experiment, xs: np.ndarray, ys: np.ndarray) -> dict:
    """Per cell: every vehicle's loop internally stable, and sup |prod G_n| (the vehicle types of the platoon:
    the platoon's own model and one per override, each with its count)."""
    sw: Sweep = exp.sweep
    m = exp.model
    types = [{}] + [dict(o.values) for o in exp.vehicles]
    counts = np.array([m.vehicles - sum(o.last - o.first + 1 for o in exp.vehicles)]
                      + [o.last - o.first + 1 for o in exp.vehicles], dtype=float)
    keep = counts > 0
    cols = {}
    for name in ("alpha", "k", "h", "tau", "td", "xi"):
        base = xs if name == sw.x else ys if name == sw.y else np.full(xs.size, getattr(m, name))
        cols[name] = np.array([np.full(xs.size, t[name]) if name in t else base for t in types])[keep]
    each = stability.analyse(*(cols[n] for n in ("alpha", "k", "h", "tau", "td", "xi")))
    peak, omega = stability.cascade_peak_gain(*(cols[n] for n in ("alpha", "k", "h", "tau", "td", "xi")), counts[keep])
    return dict(internally_stable=each["internally_stable"].all(axis=0), gain_to_last=peak, omega_to_last=omega)


def run(exp: Experiment, progress: Progress = no_progress) -> tuple[pd.DataFrame, dict]:
    """Every cell of every variant: collided (or diverged), the first colliding vehicle and time, the smallest
    headway, and the cell's linear analysis."""
    import pandas as pd
    from .. import simulate  # the numba kernel: loaded when a run starts

    sw: Sweep = exp.sweep
    dt = exp.numerics.dt
    xx, yy = np.meshgrid(snap(sw.x, axis(sw.x_start, sw.x_stop, sw.x_num), dt),
                         snap(sw.y, axis(sw.y_start, sw.y_stop, sw.y_num), dt), indexing="ij")
    xs, ys = xx.ravel(), yy.ravel()
    _, a_lead = simulate.leader(exp)
    tables = []
    runs = planned_runs(exp)
    m = sw.members
    per_variant = xs.size * (m + (m > 1))
    for i, (name, variant) in enumerate(variants(exp)):
        res = run_models(deterministic(variant) if m > 1 else variant, {sw.x: xs, sw.y: ys}, a_lead,
                         stop_at_collision=True)
        columns = {
            "variant": name, sw.x: xs, sw.y: ys,
            "collided": res["collided"], "diverged": res["diverged"], "unsafe": unsafe(res),
            "collision_vehicle": res["collision_vehicle"], "collision_time": res["collision_time"],
            "min_headway": res["min_headway"].min(axis=1),  # up to the first collision
            **linear(variant, xs, ys)}
        if m > 1:  # every member of every cell, cell by cell
            ens = run_models(variant, {sw.x: np.repeat(xs, m), sw.y: np.repeat(ys, m)}, a_lead, stop_at_collision=True,
                             members=np.tile(np.arange(m), xs.size))
            per_cell = lambda a: a.reshape(xs.size, m)  # noqa: E731
            columns.update(members=m, **ensemble.probability_columns(per_cell(unsafe(ens))),
                           **ensemble.quantile_columns("min_headway", per_cell(ens["min_headway"].min(axis=1))),
                           **ensemble.quantile_columns("peak_abs_a", per_cell(ens["peak_abs_a"].max(axis=1))))
        tables.append(pd.DataFrame(columns))
        progress((i + 1) * per_variant, runs)
    return stack(tables), dict(kernel_runs=int(runs), cells=int(xs.size), members=m)
