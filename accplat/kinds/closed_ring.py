"""The closed ring from fitted drivers (docs/closed-ring.md, ext20): every driver of a ring trace (the Arizona
ring) fitted on its own behind its recorded leader (accplat.kinds.platoon_fit), put back on the closed ring from
the recorded positions and speeds at `start` (accplat.closed_ring), without and with acceleration noise; then the
same with one driver, `controlled`, replaced by Stern et al.'s FollowerStopper. The table has one row per ring
(and one for the recording): its mean speed, speed standard deviation (over every vehicle and time, and over the
second half), wave speed and collisions; the info holds the fits (a platoon fit's report) and every ring's
comparison.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass
from typing import TYPE_CHECKING

from .. import closed_ring
from ..config import ConfigError, Experiment, Model, build_section, integer, number
from . import platoon_fit
from .common import Progress, no_progress

if TYPE_CHECKING:
    import pandas as pd

# The readings of a ring in the table (accplat.closed_ring.readings).
COLUMNS = ("mean_speed", "speed_std", "speed_std_second_half", "wave_speed_kmh")


@dataclass(frozen=True)
class Sweep(platoon_fit.Sweep):
    """A platoon fit's settings (every car by `laws`' first law; accplat.kinds.platoon_fit.Sweep) and the rings."""

    start: float = number(closed_ring.DEFAULT_START, ge=0.0, le=1e6, doc="the rings start from the recorded state "
                                                                        "at this time of the record [s]")
    duration: float = number(0.0, ge=0.0, le=1e6, doc="the rings' and the comparison's time [s] (0: to the "
                                                      "record's end)")
    sigma_a: float = number(0.3, ge=0.0, le=10.0, doc="the noisy rings' acceleration noise [m/s^1.5] "
                                                      "(noise.sigma_a; each ring also runs without)")
    ring_members: int = integer(closed_ring.NOISE_MEMBERS, ge=1, le=1000, doc="members of each noisy ring's ensemble")
    controlled: int = integer(1, ge=0, le=10000, doc="the driver replaced by a FollowerStopper (0: none)")
    U: float = number(0.0, ge=0.0, le=50.0, doc="the FollowerStopper's desired speed [m/s] (0: the recording's mean "
                                               "speed over the compared time, to 0.1 m/s, as Stern et al. set it "
                                               "by hand near the prevailing speed)")


given = platoon_fit.given


def fits(exp: Experiment) -> Experiment:
    """The platoon fit of every driver."""
    fields = {f.name: getattr(exp.sweep, f.name) for f in dataclasses.fields(platoon_fit.Sweep)}
    return dataclasses.replace(exp, kind="platoon_fit", sweep=platoon_fit.Sweep(**dict(fields, cars="all")))


def check(exp: Experiment) -> None:
    """The platoon fit's checks, one law, and a controlled driver the fit will have."""
    platoon_fit.check(fits(exp))
    if len(platoon_fit.laws(exp)) != 1:
        raise ConfigError("sweep.laws: the closed ring puts back every driver fitted by one law; name one")


def corners(exp: Experiment) -> list[dict]:
    """The fit's search box."""
    return platoon_fit.corners(fits(exp))


def planned_runs(exp: Experiment) -> int:
    """The fits' runs (the rings' few are not counted)."""
    return platoon_fit.planned_runs(fits(exp))


def rings(exp: Experiment, tr, models: list[Model], num) -> list[dict]:
    """Each ring's comparison (accplat.closed_ring.closed_ring): the fitted drivers without and with noise, then
    with the controlled driver a FollowerStopper."""
    sw: Sweep = exp.sweep
    out = []
    setups = [("fitted drivers", models)]
    if sw.controlled:
        if sw.controlled not in tr.numbers:
            raise ConfigError(f"sweep.controlled = {sw.controlled}: the trace has no vehicle {sw.controlled}; its "
                              f"vehicles are {', '.join(map(str, tr.numbers))}")
        U = sw.U
        if U == 0.0:
            U = round(closed_ring.closed_ring(tr, models, num, sw.start, sw.duration or None)["recording"]
                      ["mean_speed"], 1)
        stopper = build_section(Model, "model", dict(law="follower_stopper", U=U, a_max=models[0].a_max,
                                                     b_max=models[0].b_max, D=models[0].D))
        controlled = list(models)
        controlled[tr.index(sw.controlled)] = stopper
        setups.append((f"vehicle {sw.controlled} a FollowerStopper (U = {U:g} m/s)", controlled))
    for label, ms in setups:
        for sigma in (0.0, sw.sigma_a) if sw.sigma_a > 0 else (0.0,):
            got = closed_ring.closed_ring(tr, ms, num, sw.start, sw.duration or None, sigma, sw.seed, sw.ring_members)
            got.pop("members")
            out.append(dict(got, setting=label, sigma_a=sigma))
    return out


def run(exp: Experiment, progress: Progress = no_progress) -> tuple[pd.DataFrame, dict]:
    """The fits, the rings, the table (module docstring)."""
    import pandas as pd

    from . import calibration

    start = time.perf_counter()
    fit_table, fit_info = platoon_fit.run(fits(exp), progress)
    tr = calibration.trace_of(exp)
    if fit_info["left_out"]:
        raise ConfigError(f"trace {tr.path}: the closed ring needs every driver; not fitted: " + "; ".join(
            f"{c['number']}: {c['why']}" for c in fit_info["left_out"]))
    models, num = closed_ring.fitted_models(fit_info, tr, f"the fits of {tr.path}")
    got = rings(exp, tr, models, num)
    rows = [dict(setting="recording", sigma_a=None, collisions=0, **{k: got[0]["recording"][k] for k in COLUMNS})]
    for r in got:
        rows.append(dict(setting=r["setting"], sigma_a=r["sigma_a"], collisions=r["collisions"],
                         **{k: r["closed_ring"].get(k) for k in COLUMNS}))
    table = pd.DataFrame(rows, columns=["setting", "sigma_a", "collisions", *COLUMNS])
    info = dict(fit_info, rings=got, start=got[0]["start"], duration=got[0]["duration"],
                seconds=time.perf_counter() - start)
    return table, info
