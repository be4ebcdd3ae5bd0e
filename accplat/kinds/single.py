"""One platoon, no sweep: the table is its per-vehicle summary (what `accplat simulate` runs)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from ..config import Experiment
from .common import Progress, check_members, no_progress

if TYPE_CHECKING:  # pandas is imported where a table is built: resolving a config never loads it
    import pandas as pd


ROADS = ("open", "ring")  # one platoon runs on either road


@dataclass(frozen=True)
class Sweep:
    """One platoon, no sweep: the table is its per-vehicle summary."""


def check(exp: Experiment) -> None:
    """Nothing to check beyond the sections."""


def corners(exp: Experiment) -> list[dict]:
    """The model is not swept."""
    return []


def planned_runs(exp: Experiment) -> int:
    """One run."""
    return 1


def summary_every(exp: Experiment) -> int:
    """The recording step of a run whose time series is not kept: one row at t = 0 and one at the end."""
    return max(1, round(exp.numerics.duration / exp.numerics.dt))


def trajectory(exp: Experiment, every: int, stop_at_collision: bool = False) -> dict:
    """The platoon's time series every `every`-th step, with its status and per-vehicle summaries; with
    stop_at_collision, up to the first collision only (accplat.simulate.run_trajectory)."""
    from .. import simulate  # the numba kernel: loaded when a run starts

    _, a_lead = simulate.leader(exp)
    return simulate.run_trajectory(simulate.platoon(exp), a_lead, exp.numerics, every=every, D=exp.model.D,
                                   stop_at_collision=stop_at_collision)


def columns(exp: Experiment, traj: dict) -> dict:
    """The per-vehicle table's columns (vehicle 1 first), NumPy arrays, from a trajectory's summaries."""
    from .. import simulate  # the numba kernel: loaded when a run starts

    return {"vehicle": np.arange(1, exp.model.vehicles + 1), **{name: traj[name] for name in simulate.BATCH_FIELDS}}


def outcome(traj: dict) -> dict:
    """The run's outcome (whether and where it collided or diverged), from a trajectory."""
    return dict(kernel_runs=1, collided=bool(traj["collided"]), diverged=bool(traj["diverged"]),
                collision_time=None if np.isnan(traj["collision_time"]) else float(traj["collision_time"]),
                collision_vehicle=int(traj["collision_vehicle"]) or None)


def summary(exp: Experiment, traj: dict) -> tuple[pd.DataFrame, dict]:
    """The per-vehicle table (`columns`) and the run's outcome (`outcome`), from a trajectory's summaries."""
    import pandas as pd

    return pd.DataFrame(columns(exp, traj)), outcome(traj)


def run(exp: Experiment, progress: Progress = no_progress,
        stop_at_collision: bool = False) -> tuple[pd.DataFrame, dict]:
    """One platoon: per-vehicle summary (vehicle 1 first). No time series is kept (one row at t = 0 and one at the
    end), so this is the batch's run on the scalar path, the same numbers bit for bit.

    An experiment's table (`accplat run`) covers the whole run, through a collision (stop_at_collision False, as
    it always has: its data does not change); `accplat simulate` stops at the first collision unless told
    otherwise."""
    table, info = summary(exp, trajectory(exp, every=summary_every(exp), stop_at_collision=stop_at_collision))
    progress(1, 1)
    return table, info


# `accplat simulate` records its rows every this many steps where it is not told otherwise (--rrd-every): the rows
# the oscillation's standard deviations are taken over
SERIES_EVERY = 10


def oscillation(traj: dict) -> dict:
    """Each follower's standard deviation of speed and of headway over the second half of the recorded run (the
    rows with t >= t_end / 2; population standard deviation, ddof = 0): the measure of how oscillations grow down
    a platoon (Jiang et al. 2014). Sampled at the trajectory's rows."""
    t = traj["t"]
    late = t >= t[-1] / 2
    return dict(speed_std_per_vehicle=traj["v"][late].std(axis=0).tolist(),
                headway_std_per_vehicle=traj["H"][late].std(axis=0).tolist())


def ensemble(exp: Experiment, members: int, stop_at_collision: bool) -> tuple[pd.DataFrame, dict]:
    """Members 0 .. members-1 of the platoon, one batch (accplat.ensemble): a table with one row per member (its
    outcome and smallest headway) and the share of members that collided or diverged, with its Wilson 95 %
    interval."""
    import pandas as pd

    from .. import ensemble as ens, executors, simulate  # the numba kernel: loaded when a run starts

    check_members(exp, members, "members")
    _, a_lead = simulate.leader(exp)
    res = executors.run_batch([simulate.platoon(exp, member=m) for m in range(members)], a_lead, exp.numerics,
                              stop_at_collision=stop_at_collision)
    unsafe = res["collided"] | res["diverged"]
    table = pd.DataFrame({"member": np.arange(members), "collided": res["collided"], "diverged": res["diverged"],
                          "collision_time": res["collision_time"], "collision_vehicle": res["collision_vehicle"],
                          "min_headway": res["min_headway"].min(axis=1)})
    p = ens.probability_columns(unsafe[None, :])
    return table, dict(members=members, **{k: float(v[0]) for k, v in p.items()})
