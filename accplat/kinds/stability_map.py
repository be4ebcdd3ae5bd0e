"""Figs. 5-8: per panel, an x-y map of linear string stability (accplat.stability.analyse) and the kernel's
collision verdict in every cell (method "grid"; "adaptive" runs a coarse grid and refines it, search.refine); per
x column, the smallest y with a collision, bisected."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from .. import ensemble, params, search, stability
from ..config import ConfigError, Experiment, box_corners, choice, flag, integer, number, numbers
from .common import Ensemble, Progress, axis, check_members, deterministic, no_progress, run_models, snap, unsafe

if TYPE_CHECKING:  # pandas is imported where a table is built: resolving a config never loads it
    import pandas as pd

LINEAR_COLUMNS = ("string_stable", "internally_stable", "low_frequency_stable", "peak_gain", "resonant_peak",
                  "oscillatory")


@dataclass(frozen=True)
class Sweep(Ensemble):
    """A 2-D map (x columns, y rows) per panel: string stability from G (every cell) and collisions from the
    kernel (every cell; with method "adaptive", the cells a refined coarse grid needs), plus per column the
    smallest y with a collision, bisected to `boundary_resolution`."""

    x: str = choice("tau", choices=params.SWEEPABLE)
    x_start: float = number(0.0, ge=-100.0, le=1000.0)
    x_stop: float = number(1.0, ge=-100.0, le=1000.0)
    x_num: int = integer(41, ge=2, le=2000)
    y: str = choice("xi", choices=params.SWEEPABLE)
    y_start: float = number(0.0, ge=-100.0, le=1000.0)
    y_stop: float = number(1.5, ge=-100.0, le=1000.0)
    y_num: int = integer(41, ge=2, le=2000)
    panel: str = choice("", choices=("", *params.SWEEPABLE),
                        doc="parameter that differs between panels ('' = one panel)")
    panel_values: tuple = numbers((0.0,), ge=-100.0, le=1000.0, doc="its value in each panel")
    outline: tuple = numbers((), ge=-100.0, le=1000.0,
                             doc="extra panel values computed for an outline drawn on every panel")
    boundary_in_stable: bool = flag(False, doc="boundary: smallest y with a collision among string-stable cells only")
    boundary_resolution: float = number(0.01, gt=0.0, le=100.0)
    method: str = choice("grid", choices=("grid", "adaptive"),
                         doc="grid: run every cell; adaptive: a coarse grid, refined where classes disagree")
    coarse_num: int = integer(11, ge=2, le=2000, doc="adaptive: points per axis of the coarse grid")


def check(exp: Experiment) -> None:
    """Distinct axes, non-empty ranges, the general model."""
    sw: Sweep = exp.sweep
    if len({sw.x, sw.y, sw.panel or sw.x}) < 2 + bool(sw.panel):
        raise ConfigError(f"sweep.x, sweep.y, sweep.panel = {sw.x!r}, {sw.y!r}, {sw.panel!r}: must differ")
    if sw.x_stop <= sw.x_start or sw.y_stop <= sw.y_start:
        raise ConfigError("sweep.x_stop / sweep.y_stop: allowed > x_start / y_start")
    if exp.model.model != "general":
        raise ConfigError("model.model: a stability_map needs model = 'general'")
    check_members(exp)
    if sw.members > 1 and sw.method != "grid":
        raise ConfigError(f"sweep.members = {sw.members}: an ensemble maps every cell; allowed with method = 'grid' "
                          "only")


def corners(exp: Experiment) -> list[dict]:
    """The corners of the x range times the y range times the range of panel (and outline) values."""
    sw: Sweep = exp.sweep
    ranges = {sw.x: (sw.x_start, sw.x_stop), sw.y: (sw.y_start, sw.y_stop)}
    if sw.panel:
        values = sw.panel_values + sw.outline
        ranges[sw.panel] = (min(values), max(values))
    return box_corners(ranges)


def _bisection_steps(exp: Experiment, y_step: float) -> int:
    """Halvings of one y grid step to the resolution; a delay cannot be resolved finer than dt."""
    sw: Sweep = exp.sweep
    return search.bisection_steps(y_step, max(sw.boundary_resolution, exp.numerics.dt if sw.y == "td" else 0))


def planned_runs(exp: Experiment) -> int:
    """Every cell, and per panel and column the halvings of one y step; with members, every member of every cell."""
    sw: Sweep = exp.sweep
    panels = len(sw.panel_values) + len(sw.outline)
    ens = panels * sw.x_num * sw.y_num * sw.members if sw.members > 1 else 0
    return ens + panels * sw.x_num * (sw.y_num + _bisection_steps(exp, (sw.y_stop - sw.y_start) / (sw.y_num - 1)))


def run(exp: Experiment, progress: Progress = no_progress) -> tuple[pd.DataFrame, dict]:
    """The map's cells, then per column the boundary: the first (string-stable, if `boundary_in_stable`) cell
    along y with a collision, bisected against the safe cell below it."""
    import pandas as pd
    from .. import simulate  # the numba kernel: loaded when a run starts

    sw: Sweep = exp.sweep
    if sw.members > 1:  # the noiseless map, then every member of every cell beside it
        table, info = run(deterministic(exp), progress)
        from .. import simulate

        _, a_lead = simulate.leader(exp)
        names = [sw.panel, sw.x, sw.y] if sw.panel else [sw.x, sw.y]
        per_run = {name: np.repeat(table[name].to_numpy(), sw.members) for name in names}
        ens = run_models(exp, per_run, a_lead, exp.numerics.collision_threshold <= 0,
                         np.tile(np.arange(sw.members), len(table)))
        cells = lambda a: a.reshape(len(table), sw.members)  # noqa: E731
        for name, col in {"members": sw.members, **ensemble.probability_columns(cells(unsafe(ens))),
                          **ensemble.quantile_columns("min_headway", cells(ens["min_headway"].min(axis=1)))}.items():
            table[name] = col
        return table, dict(info, kernel_runs=info["kernel_runs"] + len(table) * sw.members, members=sw.members)
    m, dt = exp.model, exp.numerics.dt
    xs = snap(sw.x, axis(sw.x_start, sw.x_stop, sw.x_num), dt)
    ys = snap(sw.y, axis(sw.y_start, sw.y_stop, sw.y_num), dt)
    panels = np.array(sw.panel_values + sw.outline, dtype=float)
    if sw.panel:
        panels = snap(sw.panel, panels, dt)
    P, X, Y = np.meshgrid(panels, xs, ys, indexing="ij")  # (panels, x, y)
    base = {name: np.full(P.shape, float(getattr(m, name))) for name in params.SWEEPABLE}
    base[sw.x], base[sw.y] = X, Y
    if sw.panel:
        base[sw.panel] = P
    lin = stability.analyse_model(m, base, exp.leader.v0)
    _, a_lead = simulate.leader(exp)

    n_bisect = _bisection_steps(exp, ys[1] - ys[0])
    total = P.size + P.shape[0] * P.shape[1] * n_bisect
    # A cell stops at its first collision. With a threshold <= 0, a cell that never reaches it runs to the
    # end, so its minimum headway also gives the verdict for any threshold between it and 0 (the figure's
    # H <= 0 contour); for a collided cell `min_headway` is the minimum up to the collision.
    stop = exp.numerics.collision_threshold <= 0
    if sw.method == "grid":
        cells = run_models(exp, {name: v.ravel() for name, v in base.items()}, a_lead, stop)
        done = [P.size]
    else:
        cells, done = _adaptive(exp, base, lin, a_lead, stop, progress, total), [P.size]
    progress(done[0], total)
    collided = unsafe(cells).reshape(P.shape)
    candidates = lin["string_stable"] if sw.boundary_in_stable else np.ones(P.shape, dtype=bool)
    lines = P.shape[0] * P.shape[1]
    j, monotone = search.first_failure(collided.reshape(lines, -1), candidates.reshape(lines, -1))
    has = j >= 0
    jj = np.maximum(j, 0)
    below_safe = has & (j > 0) & ~collided.reshape(lines, -1)[np.arange(lines), np.maximum(jj - 1, 0)]
    safe = np.where(below_safe, ys[np.maximum(jj - 1, 0)], np.nan)
    collide = np.where(has, ys[jj], np.nan)

    def step_done():
        """Progress after one halving of every bracket."""
        done[0] += lines
        progress(done[0], total)

    def fails(active, mid):
        """One batch of cells of the first y row, with y set to the midpoints."""
        vals = {name: v[:, :, 0].ravel()[active] for name, v in base.items()}
        vals[sw.y] = mid
        return unsafe(run_models(exp, vals, a_lead, True))

    safe, collide, bisect_runs = search.bisect(safe, collide, fails, steps=n_bisect,
                                               snap=lambda v: snap(sw.y, v, dt), on_step=step_done)
    status = np.where(~has, "no_collision", np.where(below_safe, "boundary",
                      np.where(j == 0, "collides_from_y_start", "below_is_unstable_and_collides")))
    pname = sw.panel or "panel"

    def per_cell(a):
        """A per-column value repeated over the column's cells (the table is one row per cell)."""
        return np.repeat(a.reshape(P.shape[0], P.shape[1], 1), P.shape[2], axis=2).ravel()

    table = pd.DataFrame({
        pname: P.ravel(), sw.x: X.ravel(), sw.y: Y.ravel(),
        "outline_panel": np.isin(P, np.array(sw.outline, dtype=float)).ravel(),
        **{name: lin[name].ravel() for name in LINEAR_COLUMNS},
        "collided": cells["collided"], "diverged": cells["diverged"],
        "min_headway": cells["min_headway"].min(axis=1),
        "boundary_safe": per_cell(safe), "boundary_collision": per_cell(collide),
        "boundary_status": per_cell(status), "boundary_monotone": per_cell(monotone),
    })
    info = dict(kernel_runs=int(P.size + bisect_runs), cells=int(P.size), bisection_steps=n_bisect,
                resolution=float(sw.boundary_resolution))
    if sw.method == "adaptive":  # which cells the kernel ran; the others took their block's class
        table["run"] = cells["run"]
        ran = int(cells["run"].sum())
        info.update(method="adaptive", kernel_runs=int(ran + bisect_runs), cells_run=ran,
                    cells_inferred=int(P.size - ran), coarse_step=[int(c) for c in cells["coarse"]],
                    refinement_batches=int(cells["batches"]))
    return table, info


# The linear classes the figures draw: a block of the adaptive map that any of them cuts is refined.
REFINE_ON = ("string_stable", "internally_stable", "resonant_peak")


def _adaptive(exp: Experiment, base: dict, lin: dict, a_lead, stop: bool, progress: Progress, total: int) -> dict:
    """The collision verdict of every cell of every panel by search.refine: a coarse grid of about coarse_num
    points per axis, refined where the verdicts of a block's cells disagree or a linear class changes inside it;
    the cells in between take their block's verdict. Returns run_models' arrays over every cell (a cell not run:
    not collided, not diverged, min_headway NaN), `run` (which cells ran), `coarse` (the block size per axis)
    and `batches`."""
    sw: Sweep = exp.sweep
    shape = base[sw.x].shape  # (panels, x, y)
    known = sum((np.asarray(lin[name], dtype=bool).astype(np.int64) << k) for k, name in enumerate(REFINE_ON))
    coarse = (search.coarse_step(shape[1], sw.coarse_num), search.coarse_step(shape[2], sw.coarse_num))
    n = int(np.prod(shape))
    out = dict(collided=np.zeros(n, dtype=bool), diverged=np.zeros(n, dtype=bool),
               min_headway=np.full((n, exp.model.vehicles), np.nan), run=np.zeros(n, dtype=bool), batches=0)
    done = [0]

    def classify(cells):
        """One batch of cells of any panel (flat indices): collided or diverged."""
        res = run_models(exp, {name: v.ravel()[cells] for name, v in base.items()}, a_lead, stop)
        for key in ("collided", "diverged", "min_headway"):
            out[key][cells] = res[key]
        out["run"][cells] = True
        done[0] += cells.size
        progress(done[0], total)
        return unsafe(res).astype(np.int64)

    cls, _, out["batches"] = search.refine(shape, classify, known, coarse)  # every panel's levels in one batch
    out["collided"] |= cls.ravel().astype(bool) & ~out["run"]
    out["coarse"] = coarse
    return out
