"""Outcome maps on the ring (ext06, ext08, ext09): a grid over one or two parameters, each cell one ring run.

Each cell starts in the ring's uniform flow with the experiment's perturbation and runs to the end (or its first
collision). The disturbance is the largest deviation of a headway from its value in the uniform flow, max_n
|H_n - H_n^e|. A cell's outcome is one of three classes: `collision`; `decays` (the disturbance at the end is at
most `decay_fraction` of the initial one); `stop_and_go` (no collision, and the disturbance has not died out: the
limits hold the wave, or it is still growing). Beside the class, per cell: the disturbance at half time and at
the end, and from them its measured growth rate over the second half; the smallest headway; the
uniform flow's linear growth rate (accplat.stability.ring_growth: continuous time where every vehicle allows it,
else the Euler map at dt) and, for the platoon's own law, the open chain's string stability. With `vehicles`, the
grid is repeated for each ring size N at the experiment's spacing (road.length / model.vehicles per vehicle),
and every ring's critical value of x (where its linear growth rate changes sign) is found by bisection.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from .. import ensemble, road
from ..config import (ConfigError, Experiment, box_corners, integer, number, numbers, ring_state,
                      vehicle_models)
from .common import (AlphaKGrid, Ensemble, Progress, axis, check_members, deterministic, no_progress, snap, stack,
                     unsafe)
from .ring import linear_growth

if TYPE_CHECKING:  # pandas is imported where a table is built: resolving a config never loads it
    import pandas as pd

ROADS = ("ring",)
OUTCOMES = ("decays", "stop_and_go", "collision")  # the classes, in the order the views colour them


@dataclass(frozen=True)
class Sweep(Ensemble, AlphaKGrid):
    """A grid over x (and y, when y_num > 1), each cell a ring run; optionally for several ring sizes."""

    y_num: int = integer(1, ge=1, le=2000, doc="1: a one-parameter sweep over x (y keeps the model's value)")
    vehicles: tuple = numbers((), ge=2.0, le=100000.0,
                              doc="ring sizes N, each at the experiment's spacing; empty: model.vehicles only")
    decay_fraction: float = number(0.1, gt=0.0, lt=1.0,
                                   doc="decays: the final disturbance is at most this share of the initial one")


def sizes(exp: Experiment) -> list[int]:
    """The ring sizes mapped."""
    return [int(n) for n in exp.sweep.vehicles] or [exp.model.vehicles]


def ring_of(exp: Experiment, n: int) -> Experiment:
    """The experiment on a ring of n vehicles at its own spacing."""
    if n == exp.model.vehicles:
        return exp
    spacing = exp.road.length / exp.model.vehicles
    return dataclasses.replace(exp, model=dataclasses.replace(exp.model, vehicles=n),
                               road=dataclasses.replace(exp.road, length=spacing * n))


def check(exp: Experiment) -> None:
    """Distinct axes, non-empty ranges, whole ring sizes without per-vehicle overrides, a perturbation, and a
    uniform flow at every corner of every ring."""
    sw: Sweep = exp.sweep
    if sw.y_num > 1 and sw.x == sw.y:
        raise ConfigError(f"sweep.y = {sw.y!r}: must differ from sweep.x")
    if sw.x_stop <= sw.x_start or (sw.y_num > 1 and sw.y_stop <= sw.y_start):
        raise ConfigError("sweep.x_stop / sweep.y_stop: allowed > x_start / y_start")
    if any(n != int(n) for n in sw.vehicles):
        raise ConfigError(f"sweep.vehicles = {list(sw.vehicles)!r}: ring sizes are whole numbers")
    if sw.vehicles and exp.vehicles:
        raise ConfigError("sweep.vehicles: a [[vehicles]] override numbers the vehicles of one ring; map one size")
    check_members(exp)
    p = exp.perturbation
    if p.dx == 0.0 and p.dv == 0.0:
        raise ConfigError("perturbation: a ring map needs a disturbance (perturbation.dx or dv), else every cell "
                          "stays in its uniform flow")
    for n in sizes(exp):
        ring = ring_of(exp, n)
        for corner in corners(exp):
            ring_state(ring, dataclasses.replace(exp.model, vehicles=n, **corner))


def corners(exp: Experiment) -> list[dict]:
    """The corners of the grid (config checks every overridden vehicle there too)."""
    sw: Sweep = exp.sweep
    box = {sw.x: (sw.x_start, sw.x_stop)}
    if sw.y_num > 1:
        box[sw.y] = (sw.y_start, sw.y_stop)
    return box_corners(box)


def planned_runs(exp: Experiment) -> int:
    """Every cell twice (to half time and to the end), for every ring size; with members, every member of every
    cell to the end as well."""
    m = exp.sweep.members
    return (2 + (m if m > 1 else 0)) * exp.sweep.x_num * exp.sweep.y_num * len(sizes(exp))


def _cells(exp: Experiment) -> tuple[np.ndarray, np.ndarray]:
    """The grid's x and y values by cell, y fastest (y is the model's value when y_num = 1)."""
    sw: Sweep = exp.sweep
    dt = exp.numerics.dt
    xs = snap(sw.x, axis(sw.x_start, sw.x_stop, sw.x_num), dt)
    ys = snap(sw.y, axis(sw.y_start, sw.y_stop, sw.y_num), dt) if sw.y_num > 1 else np.array([getattr(exp.model,
                                                                                                       sw.y)])
    xx, yy = np.meshgrid(xs, ys, indexing="ij")
    return xx.ravel(), yy.ravel()


def _growth(ring: Experiment, model) -> float:
    """The linear growth rate of `model`'s ring (its overrides applied) in its uniform flow."""
    models = vehicle_models(model, ring.vehicles)
    _, v = ring_state(ring, model, dataclasses.replace(ring.perturbation, dx=0.0, dv=0.0))
    return linear_growth(ring, models, float(v[0]))


def critical(ring: Experiment, model, x: str, lo: float, hi: float, resolution: float = 1e-9) -> float:
    """The value of x in [lo, hi] where the ring's linear growth rate changes sign (bisection); NaN if it does
    not change sign there."""
    sign = lambda value: _growth(ring, dataclasses.replace(model, **{x: value})) > 0  # noqa: E731
    s_lo = sign(lo)
    if sign(hi) == s_lo:
        return float("nan")
    while hi - lo > resolution * max(1.0, abs(hi)):
        mid = 0.5 * (lo + hi)
        if sign(mid) == s_lo:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


def run(exp: Experiment, progress: Progress = no_progress) -> tuple[pd.DataFrame, dict]:
    """Every cell of every ring: its outcome, disturbance, measured and linear growth, and the chain's verdict."""
    import pandas as pd
    from .. import executors, simulate, stability  # the numba kernel: loaded when a run starts

    sw: Sweep = exp.sweep
    xs, ys = _cells(exp)
    total = planned_runs(exp)
    rings = []  # per ring size: its experiment, platoons, leader array, uniform-flow headways, initial disturbance
    members = sw.members
    for n in sizes(exp):
        noisy = ring_of(exp, n)
        ring = deterministic(noisy) if members > 1 else noisy  # an ensemble is drawn around the noiseless ring
        models = [dataclasses.replace(ring.model, **{sw.x: float(a), sw.y: float(b)}) for a, b in zip(xs, ys)]
        platoons = [simulate.platoon(ring, m) for m in models]
        _, a_lead = simulate.leader(ring)
        flat = [ring_state(ring, m, dataclasses.replace(ring.perturbation, dx=0.0, dv=0.0))[0] for m in models]
        H_e = np.array(flat)  # each vehicle's headway in the uniform flow
        size0 = np.abs(np.array([p.H0 for p in platoons]) - H_e).max(axis=1)
        rings.append((n, ring, models, platoons, a_lead, H_e, size0))
    # every ring to half time and to the end, all batches at once (each ring size is a small batch of its own)
    batches = []
    for _, ring, models, platoons, a_lead, _, _ in rings:
        batches += [(platoons, a_lead[:a_lead.size // 2], ring.numerics), (platoons, a_lead, ring.numerics)]
        if members > 1:  # every member of every cell, cell by cell, to the end
            noisy = ring_of(exp, int(platoons[0].H0.size))
            batches.append(([simulate.platoon(noisy, m, member=j) for m in models for j in range(members)], a_lead,
                            ring.numerics))
    done = 0

    def finished(i):
        """Progress: batch i is done."""
        nonlocal done
        done += len(batches[i][0])
        progress(done, total)

    ran = executors.run_batches(batches, stop_at_collision=True, on_done=finished)
    tables = []
    per_ring = 2 + (members > 1)
    for j, (n, ring, models, platoons, a_lead, H_e, size0) in enumerate(rings):
        mid, end = ran[per_ring * j], ran[per_ring * j + 1]
        spread = {}
        if members > 1:  # the members' outcomes: the share that collides (Wilson), and that keeps a wave
            ens = ran[per_ring * j + 2]
            cells = lambda a: a.reshape(xs.size, members)  # noqa: E731
            ens_bad = cells(unsafe(ens))
            ens_size = cells(np.abs(ens["final_headway"] - np.repeat(H_e, members, axis=0)).max(axis=1))
            waves = ~ens_bad & (ens_size > sw.decay_fraction * np.repeat(size0, members).reshape(xs.size, members))
            spread = dict(members=members, **ensemble.probability_columns(ens_bad),
                          **ensemble.probability_columns(waves, "stop_and_go"),
                          **ensemble.quantile_columns("min_headway", cells(ens["min_headway"].min(axis=1))))
        half = a_lead.size // 2
        bad = unsafe(end)
        size_mid = np.where(unsafe(mid), np.nan, np.abs(mid["final_headway"] - H_e).max(axis=1))
        size_end = np.where(bad, np.nan, np.abs(end["final_headway"] - H_e).max(axis=1))
        outcome = np.where(bad, "collision", np.where(size_end <= sw.decay_fraction * size0, "decays",
                                                      "stop_and_go"))
        with np.errstate(divide="ignore", invalid="ignore"):
            measured = np.log(size_end / size_mid) / ((a_lead.size - half) * ring.numerics.dt)
        chain = stability.analyse_model(ring.model, {sw.x: xs, sw.y: ys}, float(platoons[0].v0.mean()))
        lo, hi = float(xs.min()), float(xs.max())
        line = {float(b): critical(ring, dataclasses.replace(ring.model, **{sw.y: float(b)}), sw.x, lo, hi)
                for b in np.unique(ys)}
        tables.append(pd.DataFrame({
            "vehicles": n, "length": ring.road.length, sw.x: xs, **({sw.y: ys} if sw.y_num > 1 else {}),
            "outcome": outcome,
            "collided": end["collided"], "diverged": end["diverged"], "collision_time": end["collision_time"],
            "collision_vehicle": end["collision_vehicle"], "min_headway": end["min_headway"].min(axis=1),
            "disturbance_initial": size0, "disturbance_half": size_mid, "disturbance_end": size_end,
            "speed_spread_end": np.where(bad, np.nan, road.spread(end["final_speed"])),
            "measured_growth": measured, "linear_growth": [_growth(ring, m) for m in models],
            "ring_critical": [line[float(b)] for b in ys],  # per y: where the ring's linear growth changes sign
            "chain_string_stable": np.asarray(chain["string_stable"], dtype=bool), **spread}))
    return stack(tables), dict(kernel_runs=int(total), cells=int(xs.size * len(sizes(exp))))
