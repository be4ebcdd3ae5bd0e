"""A collision boundary per column (Figs. 2 and 4): scan the row axis, then bisect the highest bracket.

The coarse scan of the row axis is one batch for all columns; then the bracket between the highest colliding
scan point and the scan point above it is halved (one batch per halving, all columns together) to the
resolution. The scan also tells whether the verdict is monotone along the column (collisions below, none
above); where it is not, the table says so, and the boundary reported is still the highest collision on the scan.

With `members` M > 1 (noise: accplat.ensemble) every member is a deterministic system of its own (common random
numbers), so each column's boundary is bisected for every member at once, and the table gives, beside the
deterministic boundary (the experiment without noise), the members' boundaries' quantiles.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from .. import ensemble, params, search
from ..config import ConfigError, Experiment, box_corners, choice, integer, number
from .common import Ensemble, Progress, axis, check_members, deterministic, no_progress, run_models, snap, unsafe

if TYPE_CHECKING:  # pandas is imported where a table is built: resolving a config never loads it
    import pandas as pd


@dataclass(frozen=True)
class Sweep(Ensemble):
    """A collision boundary per column: scan the row axis, then bisect the highest collision/safe bracket."""

    column: str = choice("alpha", choices=params.SWEEPABLE, doc="swept parameter, one column each")
    column_start: float = number(0.1, ge=-100.0, le=1000.0)
    column_stop: float = number(4.0, ge=-100.0, le=1000.0)
    column_num: int = integer(40, ge=1, le=10000)
    row: str = choice("k", choices=params.SWEEPABLE, doc="parameter searched for the boundary")
    row_min: float = number(0.0, ge=-100.0, le=1000.0)
    row_max: float = number(2.0, ge=-100.0, le=1000.0)
    scan_step: float = number(0.05, gt=0.0, le=100.0, doc="coarse scan step along the row axis")
    resolution: float = number(0.005, gt=0.0, le=100.0, doc="bisection stops when the bracket is this small")


def check(exp: Experiment) -> None:
    """Row range non-empty, row and column different, resolution finer than the scan."""
    sw: Sweep = exp.sweep
    if sw.row_max <= sw.row_min:
        raise ConfigError(f"sweep.row_max = {sw.row_max!r}: allowed > sweep.row_min = {sw.row_min!r}")
    if sw.row == sw.column:
        raise ConfigError(f"sweep.row = {sw.row!r}: must differ from sweep.column")
    if sw.resolution > sw.scan_step:
        raise ConfigError(f"sweep.resolution = {sw.resolution!r}: allowed <= sweep.scan_step")
    check_members(exp)


def corners(exp: Experiment) -> list[dict]:
    """The corners of the column range times the row range."""
    sw: Sweep = exp.sweep
    return box_corners({sw.column: (sw.column_start, sw.column_stop), sw.row: (sw.row_min, sw.row_max)})


def scan_rows(sw: Sweep) -> np.ndarray:
    """The coarse scan of the row axis."""
    return search.scan_points(sw.row_min, sw.row_max, sw.scan_step)


def planned_runs(exp: Experiment) -> int:
    """Scan, every halving, and the final run to the end at the safe value, per column and member (and the
    deterministic boundary beside an ensemble)."""
    sw: Sweep = exp.sweep
    lines = sw.column_num * (sw.members + (sw.members > 1))
    return lines * (scan_rows(sw).size + search.bisection_steps(sw.scan_step, sw.resolution) + 1)


def run(exp: Experiment, progress: Progress = no_progress) -> tuple[pd.DataFrame, dict]:
    """Per column: the highest row value with a collision and the lowest one above it without; with members, the
    deterministic boundary and the quantiles of the members' boundaries."""
    sw: Sweep = exp.sweep
    if sw.members == 1:
        return _boundaries(exp, progress)
    import pandas as pd

    clean = deterministic(exp)
    lines = sw.column_num * sw.members
    total = planned_runs(exp)
    table, info = _boundaries(clean, lambda done, _: progress(done, total))
    first = planned_runs(clean)
    members, m_info = _boundaries(exp, lambda done, _: progress(first + done, total), sw.members)
    boundary = members["boundary"].to_numpy().reshape(sw.column_num, sw.members)
    status = members["status"].to_numpy().reshape(sw.column_num, sw.members)
    table = pd.DataFrame({
        **{name: table[name] for name in table},
        "members": sw.members,
        **ensemble.quantile_columns("boundary", boundary),
        "members_with_boundary": (status == "boundary").sum(axis=1),
        "members_without_collision": (status == "no_collision").sum(axis=1),
        "members_colliding_to_row_max": (status == "collides_to_row_max").sum(axis=1),
        "members_not_monotone": (~members["monotone"].to_numpy().reshape(sw.column_num, sw.members)).sum(axis=1),
    })
    info = dict(info, kernel_runs=info["kernel_runs"] + m_info["kernel_runs"], members=sw.members, lines=lines)
    return table, info


def _boundaries(exp: Experiment, progress: Progress, members: int = 1) -> tuple[pd.DataFrame, dict]:
    """The boundary of every column (and of every member of it, column by column: row c * members + m)."""
    import pandas as pd
    from .. import simulate  # the numba kernel: loaded when a run starts

    sw: Sweep = exp.sweep
    dt = exp.numerics.dt
    cols = np.repeat(snap(sw.column, axis(sw.column_start, sw.column_stop, sw.column_num), dt), members)
    member = np.tile(np.arange(members), sw.column_num)
    rows = snap(sw.row, scan_rows(sw), dt)
    _, a_lead = simulate.leader(exp)
    n_bisect = search.bisection_steps(sw.scan_step, sw.resolution)
    total = cols.size * rows.size + cols.size * (n_bisect + 1)

    def batch(lines, row_values, stop=True):
        """One batch: run i is line lines[i] (its column value and member) at row value row_values[i]."""
        return run_models(exp, {sw.column: cols[lines], sw.row: row_values}, a_lead, stop, member[lines])

    cc, rr = np.meshgrid(np.arange(cols.size), rows, indexing="ij")
    scan = batch(cc.ravel(), rr.ravel())
    bad = unsafe(scan).reshape(cc.shape)
    diverged = scan["diverged"].reshape(cc.shape)
    done = [cc.size]
    progress(done[0], total)

    # Searching down from row_max: the first failure is the highest collision; monotone = collisions all the
    # way down from it.
    j_rev, monotone = search.first_failure(bad[:, ::-1])
    any_bad = j_rev >= 0
    top = np.where(any_bad, rows.size - 1 - j_rev, -1)
    bracketed = any_bad & (top < rows.size - 1)
    collide = np.where(bracketed, rows[np.clip(top, 0, rows.size - 1)], np.nan)
    safe = np.where(bracketed, rows[np.clip(top + 1, 0, rows.size - 1)], np.nan)

    def step_done():
        """Progress after one halving of every bracket."""
        done[0] += cols.size
        progress(done[0], total)

    safe, collide, _ = search.bisect(
        safe, collide, lambda lines, mid: unsafe(batch(lines, mid)), steps=n_bisect,
        snap=(lambda v: snap(sw.row, v, dt)) if sw.row in ("td", "tau") else None, on_step=step_done)
    active = np.flatnonzero(bracketed)
    # The first safe value above the boundary, run to the end: how hard does the last vehicle accelerate?
    peak_last = np.full(cols.size, np.nan)
    min_h = np.full(cols.size, np.nan)
    if active.size:
        res = batch(active, safe[active], stop=False)
        peak_last[active] = res["peak_abs_a"][:, -1]
        min_h[active] = res["min_headway"].min(axis=1)
    progress(total, total)
    status = np.where(~any_bad, "no_collision", np.where(bracketed, "boundary", "collides_to_row_max"))
    table = pd.DataFrame({
        sw.column: cols,
        f"{sw.row}_collision": collide,  # highest row value found to collide
        f"{sw.row}_safe": safe,  # lowest row value above it found safe
        "boundary": (collide + safe) / 2,
        "status": status,
        "monotone": monotone,
        "scan_collisions": bad.sum(axis=1),
        "scan_diverged": diverged.sum(axis=1),
        "scan_points": np.full(cols.size, rows.size),
        "last_vehicle_peak_abs_a_at_safe": peak_last,
        "min_headway_at_safe": min_h,
    })
    info = dict(kernel_runs=int(cc.size + active.size * (n_bisect + 1)), resolution=sw.resolution,
                scan_step=sw.scan_step, bisection_steps=n_bisect)
    return table, info
