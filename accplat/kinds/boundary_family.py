"""A family of collision boundaries (ext01, ext02, ext04): the collision_boundary search of Figs. 2 and 4, repeated
for each value of one more parameter (the braking limit b_max, the platoon's length, or cacc's feed-forward gain
kappa or delay theta), plus which vehicle collides first just below each boundary.

Each member is exactly a collision_boundary experiment (same scan, same bisection, same table columns), run on
the experiment with the family parameter set; the table stacks the members with the family value as a column
and adds, per column, the first colliding vehicle and its collision time at the highest colliding row value.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from ..config import ConfigError, Experiment, choice, numbers
from . import collision_boundary
from .common import Progress, no_progress, run_models, snap, stack

if TYPE_CHECKING:  # pandas is imported where a table is built: resolving a config never loads it
    import pandas as pd

FAMILIES = ("b_max", "vehicles", "kappa", "theta", "loss")  # model fields a family may vary (kappa, theta: law cacc),
COMM_FAMILIES = ("loss",)  # and [comm] fields (loss: the link's, ext11)


@dataclass(frozen=True)
class Sweep(collision_boundary.Sweep):
    """collision_boundary's keys, plus the parameter that differs between members and its values."""

    family: str = choice("b_max", choices=FAMILIES, doc="model field that differs between the boundaries")
    family_values: tuple = numbers((1.0, 2.0), ge=0.0, le=100000.0, doc="its value for each boundary")


def member(exp: Experiment, value: float) -> Experiment:
    """The collision_boundary experiment of one family value."""
    sw: Sweep = exp.sweep
    inner = collision_boundary.Sweep(**{f.name: getattr(sw, f.name)
                                        for f in dataclasses.fields(collision_boundary.Sweep)})
    value = int(value) if sw.family == "vehicles" else float(value)
    if sw.family in COMM_FAMILIES:
        return dataclasses.replace(exp, kind="collision_boundary", sweep=inner,
                                   comm=dataclasses.replace(exp.comm, **{sw.family: value}))
    return dataclasses.replace(exp, kind="collision_boundary", sweep=inner,
                               model=dataclasses.replace(exp.model, **{sw.family: value}))


def family_value(m: Experiment, family: str) -> float:
    """A member's value of the family parameter."""
    return getattr(m.comm if family in COMM_FAMILIES else m.model, family)


def check(exp: Experiment) -> None:
    """collision_boundary's checks; distinct family values; whole platoon lengths that hold every override."""
    sw: Sweep = exp.sweep
    if sw.family in COMM_FAMILIES:  # the family's own values may be what makes the members differ
        from .common import check_members

        if sw.family == "loss" and max(sw.family_values) > 1.0:
            raise ConfigError(f"sweep.family_values = {list(sw.family_values)}: a loss is a probability, allowed "
                              ">= 0 and <= 1")
        check_members(member(exp, max(sw.family_values)))
        collision_boundary.check(dataclasses.replace(exp, sweep=dataclasses.replace(exp.sweep, members=1)))
    else:
        collision_boundary.check(exp)
    if len(set(sw.family_values)) != len(sw.family_values):
        raise ConfigError(f"sweep.family_values = {list(sw.family_values)}: values must differ")
    if sw.family == "vehicles":
        last = max((o.last for o in exp.vehicles), default=1)
        for v in sw.family_values:
            if v != int(v) or not last <= v <= 100000:
                raise ConfigError(f"sweep.family_values = {v!r}: platoon lengths are whole numbers from {last} "
                                  "(the last overridden vehicle) to 100000")
    elif sw.family == "b_max" and (min(sw.family_values) <= 0.0 or max(sw.family_values) > 100.0):
        raise ConfigError(f"sweep.family_values = {list(sw.family_values)}: allowed > 0 and <= 100 for b_max")


def corners(exp: Experiment) -> list[dict]:
    """collision_boundary's corners at each family value."""
    sw: Sweep = exp.sweep
    value = (lambda v: int(v)) if sw.family == "vehicles" else float
    if sw.family in COMM_FAMILIES:  # not a model field: the corners of the one plane
        return collision_boundary.corners(exp)
    return [dict(c, **{sw.family: value(v)}) for v in sw.family_values for c in collision_boundary.corners(exp)]


def planned_runs(exp: Experiment) -> int:
    """Each member's runs plus one run per column, counted in platoons of the experiment's length (a member
    of twice the length counts twice), so the work limit sees the vehicle-steps."""
    sw: Sweep = exp.sweep
    total = 0.0
    for v in sw.family_values:
        scale = v / exp.model.vehicles if sw.family == "vehicles" else 1.0
        total += scale * (collision_boundary.planned_runs(member(exp, v)) + sw.column_num)
    return int(np.ceil(total))


def run(exp: Experiment, progress: Progress = no_progress) -> tuple[pd.DataFrame, dict]:
    """Per family value: the collision_boundary table, and at each column's highest collision the first vehicle
    to collide and when."""
    from .. import simulate  # the numba kernel: loaded when a run starts

    sw: Sweep = exp.sweep
    planned = [collision_boundary.planned_runs(member(exp, v)) + sw.column_num for v in sw.family_values]
    total, done = sum(planned), 0
    tables, runs = [], 0
    for value, n_planned in zip(sw.family_values, planned):
        m = member(exp, value)
        table, info = collision_boundary.run(m, lambda d, t, base=done: progress(base + d, total))
        _, a_lead = simulate.leader(m)
        hit = np.flatnonzero(np.isfinite(table[f"{sw.row}_collision"].to_numpy()))
        vehicle = np.zeros(len(table), dtype=np.int64)
        when = np.full(len(table), np.nan)
        if hit.size:
            res = run_models(m, {sw.column: table[sw.column].to_numpy()[hit],
                                 sw.row: snap(sw.row, table[f"{sw.row}_collision"].to_numpy()[hit], exp.numerics.dt)},
                             a_lead, stop_at_collision=True)
            vehicle[hit], when[hit] = res["collision_vehicle"], res["collision_time"]
        table.insert(0, sw.family, family_value(m, sw.family))
        table["first_collision_vehicle"] = vehicle  # at the highest colliding row value; 0: no collision there
        table["first_collision_time"] = when
        tables.append(table)
        runs += info["kernel_runs"] + hit.size
        done += n_planned
        progress(done, total)
    info = dict(kernel_runs=int(runs), resolution=sw.resolution, scan_step=sw.scan_step,
                bisection_steps=info["bisection_steps"], family=sw.family)
    return stack(tables), info
