"""One platoon, no sweep: the table is its per-vehicle summary (what `accplat simulate` runs)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

from .. import executors, simulate
from ..config import Experiment
from .common import Progress, no_progress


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


def run(exp: Experiment, progress: Progress = no_progress) -> tuple[pd.DataFrame, dict]:
    """One platoon: per-vehicle summary (vehicle 1 first)."""
    _, a_lead = simulate.leader(exp)
    res = executors.run_batch([simulate.platoon(exp)], a_lead, exp.numerics)
    progress(1, 1)
    table = pd.DataFrame({"vehicle": np.arange(1, exp.model.vehicles + 1),
                          **{name: res[name][0] for name in simulate.BATCH_FIELDS}})
    info = dict(kernel_runs=1, collided=bool(res["collided"][0]), diverged=bool(res["diverged"][0]),
                collision_time=None if np.isnan(res["collision_time"][0]) else float(res["collision_time"][0]),
                collision_vehicle=int(res["collision_vehicle"][0]) or None)
    return table, info
