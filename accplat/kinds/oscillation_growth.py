"""How oscillations grow down a platoon of noisy drivers (ext12, after Jiang et al. 2014): M ensemble members of the
experiment's platoon behind its leader, and of the same platoon with another law, each member's speed and headway
standard deviation per follower over the second half of its run (accplat.kinds.single.oscillation), averaged over
the members with their standard error.

Jiang, Hu, Jia, Wu, Wang, Gao, Huang, Wang: "Traffic experiment reveals the nature of car-following", PLoS ONE 9
(2014) e94351: in a 25-car platoon behind a leader at constant speed, the speed standard deviation grows along the
platoon in a concave way.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from ..config import Experiment, choice, integer
from .common import Ensemble, Progress, check_members, no_progress, stack
from .single import oscillation

if TYPE_CHECKING:  # pandas is imported where a table is built: resolving a config never loads it
    import pandas as pd


def _law_names() -> tuple[str, ...]:
    from ..laws import NAMES

    return NAMES


@dataclass(frozen=True)
class Sweep(Ensemble):
    """Members of the platoon and of the same platoon with `compare_law` (its published defaults)."""

    compare_law: str = choice("davis", choices=_law_names(), doc="the second platoon's law")
    every: int = integer(10, ge=1, le=100000, doc="the standard deviations are taken over every n-th step")


def check(exp: Experiment) -> None:
    """An ensemble needs noise (every member would be the same run otherwise)."""
    check_members(exp)


def corners(exp: Experiment) -> list[dict]:
    """The model is not swept."""
    return []


def planned_runs(exp: Experiment) -> int:
    """Every member of both platoons."""
    return 2 * exp.sweep.members


def variants(exp: Experiment) -> list[tuple[str, Experiment]]:
    """The experiment's platoon, and the same with the other law (that law's own parameters at their defaults)."""
    other = dataclasses.replace(exp, model=dataclasses.replace(exp.model, law=exp.sweep.compare_law))
    return [(exp.model.law, exp), (exp.sweep.compare_law, other)]


def se(values: np.ndarray) -> np.ndarray:
    """The standard error of the members' mean per vehicle ((members, vehicles) in); NaN for one member."""
    n = values.shape[0]
    return values.std(axis=0, ddof=1) / np.sqrt(n) if n > 1 else np.full(values.shape[1], np.nan)


def run(exp: Experiment, progress: Progress = no_progress) -> tuple[pd.DataFrame, dict]:
    """Per law and follower: the members' mean speed and headway standard deviation and its standard error."""
    import pandas as pd

    from .. import simulate  # the numba kernel: loaded when a run starts

    sw: Sweep = exp.sweep
    _, a_lead = simulate.leader(exp)
    tables, done, collided = [], 0, 0
    for name, variant in variants(exp):
        speed, headway = [], []
        for m in range(sw.members):
            traj = simulate.run_trajectory(simulate.platoon(variant, member=m), a_lead, variant.numerics,
                                           every=sw.every)
            collided += bool(traj["collided"] or traj["diverged"])
            osc = oscillation(traj)
            speed.append(osc["speed_std_per_vehicle"])
            headway.append(osc["headway_std_per_vehicle"])
            done += 1
            progress(done, planned_runs(exp))
        speed, headway = np.array(speed), np.array(headway)
        tables.append(pd.DataFrame({"law": name, "vehicle": np.arange(1, speed.shape[1] + 1),
                                    "speed_std": speed.mean(axis=0), "speed_std_se": se(speed),
                                    "headway_std": headway.mean(axis=0), "headway_std_se": se(headway)}))
    return stack(tables), dict(kernel_runs=done, members=sw.members, runs_collided=collided)
