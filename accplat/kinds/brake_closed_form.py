"""Fig. 3: the leader brakes to a stop; at k = k_min(alpha), vehicle 1's H(t0) and v(t0) from the closed forms
(Eqs. 4.15, corrected 4.17, 4.24) beside the kernel's."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING


from .. import stability
from ..config import Experiment, integer, number
from .common import Progress, axis, no_progress

if TYPE_CHECKING:  # pandas is imported where a table is built: resolving a config never loads it
    import pandas as pd


@dataclass(frozen=True)
class Sweep:
    """Fig. 3: alpha grid at k = k_min(alpha), closed forms beside the kernel."""

    alpha_start: float = number(0.1, gt=0.0, le=1000.0)
    alpha_stop: float = number(4.0, gt=0.0, le=1000.0)
    alpha_num: int = integer(40, ge=1, le=10000)


def check(exp: Experiment) -> None:
    """Nothing across fields beyond the corners."""


def corners(exp: Experiment) -> list[dict]:
    """Both ends of the alpha range, each at its k_min (Eq. 4.25)."""
    sw: Sweep = exp.sweep
    h = exp.model.h
    return [dict(alpha=a, k=max(1 / h - a / 2, 2 * math.sqrt(a / h) - a)) for a in (sw.alpha_start, sw.alpha_stop)]


def planned_runs(exp: Experiment) -> int:
    """One run to t0 and one to the end per alpha."""
    return 2 * exp.sweep.alpha_num


def run(exp: Experiment, progress: Progress = no_progress) -> tuple[pd.DataFrame, dict]:
    """At k = k_min(alpha), vehicle 1's H(t0) and v(t0) from Eqs. 4.15/4.17 and from the kernel."""
    import pandas as pd
    from .. import executors, simulate  # the numba kernel: loaded when a run starts

    sw: Sweep = exp.sweep
    m, lead = exp.model, exp.leader
    alphas = axis(sw.alpha_start, sw.alpha_stop, sw.alpha_num)
    kmin = stability.k_min(alphas, m.h)
    cf = stability.brake_closed_form(alphas, kmin, m.h, m.a_max, lead.v0)
    t0 = lead.v0 / m.a_max
    models = [dataclasses.replace(m, alpha=float(a), k=float(k)) for a, k in zip(alphas, kmin)]
    platoons = [simulate.platoon(exp, mm) for mm in models]
    # Up to t0 exactly: the kernel's state after t0/dt steps is H(t0), v(t0).
    short = dataclasses.replace(exp.numerics, duration=t0)
    _, a_to_t0 = simulate.leader(dataclasses.replace(exp, numerics=short))
    at_t0 = executors.run_batch(platoons, a_to_t0, short)
    progress(1, 2)
    _, a_lead = simulate.leader(exp)
    full = executors.run_batch(platoons, a_lead, exp.numerics)
    progress(2, 2)
    table = pd.DataFrame({
        "alpha": alphas, "k_min": kmin, "t0": cf["t0"],
        "H_t0_closed": cf["H_t0"], "v_t0_closed": cf["v_t0"], "v_t0_eq417": cf["v_t0_eq417"],
        "v_bound_closed": cf["v_bound"], "omega_real": cf["omega_real"],
        "H_t0_sim": at_t0["final_headway"][:, 0], "v_t0_sim": at_t0["final_speed"][:, 0],
        "peak_abs_a_1_before_t0": at_t0["peak_abs_a"][:, 0],
        "no_collision_predicted": cf["v_t0"] < cf["v_bound"],
        "vehicle1_collided_sim": full["min_headway"][:, 0] <= exp.numerics.collision_threshold,
        "vehicle1_min_headway_sim": full["min_headway"][:, 0],
        "platoon_collided_sim": full["collided"],
    })
    return table, dict(kernel_runs=2 * alphas.size)
