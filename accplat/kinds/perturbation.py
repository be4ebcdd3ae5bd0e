"""Sec. 6 (Figs. 9-10): one perturbed platoon's time series, and the critical speed of vehicle 1 by bisection."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from .. import search
from ..config import ConfigError, Experiment, choice, integer, number, numbers
from .common import Progress, no_progress, unsafe

if TYPE_CHECKING:  # pandas is imported where a table is built: resolving a config never loads it
    import pandas as pd

CRITICAL_SCAN_POINTS = 21  # |dv| from 0 to its limit, before bisection


@dataclass(frozen=True)
class Sweep:
    """Sec. 6: one perturbed platoon's time series, and the critical speed of vehicle 1 by bisection."""

    style: str = choice("panels", choices=("panels", "offset"), doc="panels: v and a per vehicle; offset: v stacked")
    plot_vehicles: tuple = numbers((1.0, 2.0, 3.0), ge=1.0, le=100000.0, doc="vehicles drawn (1 = first follower)")
    offset: float = number(10.0, ge=0.0, le=1000.0, doc="vertical offset between stacked curves [m/s]")
    every: int = integer(5, ge=1, le=100000, doc="store every n-th step of the time series")
    critical_dv_max: float = number(20.0, gt=0.0, le=1000.0, doc="search |dv| of vehicle 1 up to this [m/s]")
    critical_resolution: float = number(0.01, gt=0.0, le=10.0, doc="bisection resolution of the critical dv [m/s]")


def check(exp: Experiment) -> None:
    """The vehicles drawn exist."""
    if max(exp.sweep.plot_vehicles) > exp.model.vehicles:
        raise ConfigError(f"sweep.plot_vehicles: allowed 1..model.vehicles = {exp.model.vehicles}")


def corners(exp: Experiment) -> list[dict]:
    """The model is not swept."""
    return []


def planned_runs(exp: Experiment) -> int:
    """The run itself, and per direction the scan and the halvings of one scan step."""
    sw: Sweep = exp.sweep
    step = sw.critical_dv_max / (CRITICAL_SCAN_POINTS - 1)
    return 1 + 2 * (CRITICAL_SCAN_POINTS + search.bisection_steps(step, sw.critical_resolution) + 1)


def _critical_dv(exp: Experiment, sign: float, dv_max: float, resolution: float) -> tuple[float, int]:
    """Smallest |dv| of vehicle 1 (in direction `sign`) with a collision: scan, then bisect. NaN if none."""
    from .. import executors, simulate  # the numba kernel: loaded when a run starts

    _, a_lead = simulate.leader(exp)
    limit = dv_max if sign > 0 else min(dv_max, exp.leader.v0)  # v1 = v0 + dv >= 0

    def collides(dvs):
        """Whether vehicle 1 perturbed by each dv (in direction `sign`) collides or diverges."""
        ps = [simulate.platoon(exp, perturbation=dataclasses.replace(exp.perturbation, vehicle=1, dv=sign * float(d)))
              for d in dvs]
        return unsafe(executors.run_batch(ps, a_lead, exp.numerics, stop_at_collision=True))

    scan = np.linspace(0.0, limit, CRITICAL_SCAN_POINTS)
    [j], _ = search.first_failure(collides(scan)[None, :])
    if j < 0:
        return float("nan"), scan.size
    if j == 0:
        return 0.0, scan.size
    _, hi, runs = search.bisect(scan[j - 1:j], scan[j:j + 1], lambda _, mid: collides(mid), resolution=resolution)
    return float(hi[0]), scan.size + runs


def run(exp: Experiment, progress: Progress = no_progress) -> tuple[pd.DataFrame, dict]:
    """The time series of one perturbed platoon (every `every`-th step, long format), per-vehicle peak |a|
    (from every step), and the critical dv of vehicle 1 above and below v0."""
    import pandas as pd
    from .. import simulate  # the numba kernel: loaded when a run starts

    sw: Sweep = exp.sweep
    m = exp.model
    _, a_lead = simulate.leader(exp)
    p = simulate.platoon(exp)
    tr = simulate.run_trajectory(p, a_lead, exp.numerics, every=sw.every, D=m.D)  # with the run's summaries
    progress(1, 3)
    T, N = tr["v"].shape
    v0 = exp.leader.v0
    peak = tr["peak_abs_a"]
    table = pd.DataFrame({
        "t": np.repeat(tr["t"], N), "vehicle": np.tile(np.arange(1, N + 1), T),
        "v": tr["v"].ravel(), "a": tr["a"].ravel(), "H": tr["H"].ravel(),
        "peak_abs_a": np.tile(peak, T),
        "reaches_a_max": np.tile(peak >= m.a_max * (1 - 1e-9), T),
        "max_abs_dv": np.tile(np.abs(np.concatenate([tr["v"], tr["min_speed"][None], tr["max_speed"][None]]) - v0)
                              .max(axis=0), T),
    })
    up, runs_up = _critical_dv(exp, +1.0, sw.critical_dv_max, sw.critical_resolution)
    progress(2, 3)
    down, runs_down = _critical_dv(exp, -1.0, sw.critical_dv_max, sw.critical_resolution)
    progress(3, 3)
    info = dict(kernel_runs=1 + runs_up + runs_down, collided=bool(tr["collided"]),
                critical_v1_above=v0 + up if up == up else None, critical_v1_below=v0 - down if down == down else None,
                critical_resolution=sw.critical_resolution)
    return table, info
