"""Sweeps over parameter grids: each kernel call is one batch of independent runs across the cores.

A collision boundary is found per column in two stages: a coarse scan of the row axis (one batch for all
columns), then bisection of the bracket between the highest colliding scan point and the scan point above
it (one batch per halving, all columns together), until the bracket is narrower than the resolution. The
scan also tells whether the verdict is monotone along the column (collisions below, none above); where it
is not, the table says so, and the boundary reported is still the highest collision on the scan.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Callable

import numpy as np
import pandas as pd

from . import executors, simulate, stability
from .config import (BoundarySweep, ClosedFormSweep, Experiment, MapSweep, Perturbation, PerturbationSweep,
                     RegionSweep, legal_value)

Progress = Callable[[int, int], None]  # (runs done, runs planned)


def _noop(done: int, total: int) -> None:
    pass


def axis(start: float, stop: float, num: int) -> np.ndarray:
    return np.linspace(start, stop, num)


def scan_rows(sw: BoundarySweep) -> np.ndarray:
    n = int(math.floor((sw.row_max - sw.row_min) / sw.scan_step + 1e-9)) + 1
    return sw.row_min + sw.scan_step * np.arange(n)


def _run_models(exp: Experiment, values: dict[str, np.ndarray], a_lead: np.ndarray, stop_at_collision: bool) -> dict:
    """One batch: run i is the experiment's model with parameter p set to values[p][i]."""
    n = len(next(iter(values.values())))
    models = [dataclasses.replace(exp.model, **{p: float(v[i]) for p, v in values.items()}) for i in range(n)]
    return executors.run_batch([simulate.platoon(exp, m) for m in models], a_lead, exp.numerics,
                               stop_at_collision=stop_at_collision)


def _verdicts(exp: Experiment, sw: BoundarySweep, cols: np.ndarray, rows: np.ndarray, a_lead: np.ndarray,
              stop_at_collision: bool = True) -> dict:
    """Run one batch: run i has column value cols[i] and row value rows[i]."""
    return _run_models(exp, {sw.column: cols, sw.row: rows}, a_lead, stop_at_collision)


def bisection_steps(sw: BoundarySweep) -> int:
    return max(0, math.ceil(math.log2(sw.scan_step / sw.resolution) - 1e-12))


def collision_boundary(exp: Experiment, progress: Progress = _noop) -> tuple[pd.DataFrame, dict]:
    """Per column: the highest row value with a collision and the lowest one above it without."""
    sw: BoundarySweep = exp.sweep
    dt = exp.numerics.dt
    cols = _snap(sw.column, axis(sw.column_start, sw.column_stop, sw.column_num), dt)
    rows = _snap(sw.row, scan_rows(sw), dt)
    _, a_lead = simulate.leader(exp)
    n_bisect = bisection_steps(sw)
    total = cols.size * rows.size + cols.size * (n_bisect + 1)
    cc, rr = np.meshgrid(cols, rows, indexing="ij")
    scan = _verdicts(exp, sw, cc.ravel(), rr.ravel(), a_lead)
    unsafe = (scan["collided"] | scan["diverged"]).reshape(cc.shape)
    diverged = scan["diverged"].reshape(cc.shape)
    done = cc.size
    progress(done, total)

    any_unsafe = unsafe.any(axis=1)
    top = np.where(any_unsafe, rows.size - 1 - np.argmax(unsafe[:, ::-1], axis=1), -1)
    monotone = np.array([bool(unsafe[j, : top[j] + 1].all()) for j in range(cols.size)])
    bracketed = any_unsafe & (top < rows.size - 1)
    lo = np.where(bracketed, rows[np.clip(top, 0, rows.size - 1)], np.nan)
    hi = np.where(bracketed, rows[np.clip(top + 1, 0, rows.size - 1)], np.nan)
    active = np.flatnonzero(bracketed)
    for _ in range(n_bisect):
        if active.size:
            mid = _snap(sw.row, (lo[active] + hi[active]) / 2, dt)
            res = _verdicts(exp, sw, cols[active], mid, a_lead)
            bad = res["collided"] | res["diverged"]
            lo[active] = np.where(bad, mid, lo[active])
            hi[active] = np.where(bad, hi[active], mid)
        done += cols.size
        progress(done, total)
    # The first safe value above the boundary, run to the end: how hard does the last vehicle accelerate?
    peak_last = np.full(cols.size, np.nan)
    min_h = np.full(cols.size, np.nan)
    if active.size:
        res = _verdicts(exp, sw, cols[active], hi[active], a_lead, stop_at_collision=False)
        peak_last[active] = res["peak_abs_a"][:, -1]
        min_h[active] = res["min_headway"].min(axis=1)
    progress(total, total)
    status = np.where(~any_unsafe, "no_collision", np.where(bracketed, "boundary", "collides_to_row_max"))
    table = pd.DataFrame({
        sw.column: cols,
        f"{sw.row}_collision": lo,  # highest row value found to collide
        f"{sw.row}_safe": hi,  # lowest row value above it found safe
        "boundary": (lo + hi) / 2,
        "status": status,
        "monotone": monotone,
        "scan_collisions": unsafe.sum(axis=1),
        "scan_diverged": diverged.sum(axis=1),
        "scan_points": np.full(cols.size, rows.size),
        "last_vehicle_peak_abs_a_at_safe": peak_last,
        "min_headway_at_safe": min_h,
    })
    info = dict(kernel_runs=int(cc.size + active.size * (n_bisect + 1)), resolution=sw.resolution,
                scan_step=sw.scan_step, bisection_steps=n_bisect)
    return table, info


def brake_closed_form(exp: Experiment, progress: Progress = _noop) -> tuple[pd.DataFrame, dict]:
    """Fig. 3: at k = k_min(alpha), vehicle 1's H(t0) and v(t0) from Eqs. 4.15/4.17 and from the kernel."""
    sw: ClosedFormSweep = exp.sweep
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


def _snap(param: str, values, dt: float) -> np.ndarray:
    """Swept values as the kernel takes them (config.legal_value): a delay on the dt grid, a lag 0 or >= dt."""
    return np.array([legal_value(param, float(v), dt) for v in np.atleast_1d(values)])


def stability_map(exp: Experiment, progress: Progress = _noop) -> tuple[pd.DataFrame, dict]:
    """Per panel, an x-y map: linear string stability and oscillation class (accplat.stability.analyse) and
    the kernel's collision verdict in every cell; per x column, the smallest y with a collision (among
    string-stable cells if `boundary_in_stable`), bisected between that cell and the safe cell below it."""
    sw: MapSweep = exp.sweep
    m, dt = exp.model, exp.numerics.dt
    xs = _snap(sw.x, axis(sw.x_start, sw.x_stop, sw.x_num), dt)
    ys = _snap(sw.y, axis(sw.y_start, sw.y_stop, sw.y_num), dt)
    panels = _snap(sw.panel, np.array(sw.panel_values + sw.outline, dtype=float), dt) if sw.panel else \
        np.array(sw.panel_values + sw.outline, dtype=float)
    P, X, Y = np.meshgrid(panels, xs, ys, indexing="ij")  # (panels, x, y)
    base = {name: np.full(P.shape, float(getattr(m, name))) for name in ("alpha", "k", "tau", "td", "xi")}
    base[sw.x], base[sw.y] = X, Y
    if sw.panel:
        base[sw.panel] = P
    lin = stability.analyse(base["alpha"], base["k"], m.h, base["tau"], base["td"], base["xi"])
    _, a_lead = simulate.leader(exp)

    def batch(values: dict[str, np.ndarray], stop: bool) -> dict:
        return _run_models(exp, values, a_lead, stop)

    n_bisect = max(0, math.ceil(math.log2((ys[1] - ys[0]) / max(sw.boundary_resolution, dt if sw.y == "td" else 0))
                                - 1e-12))
    total = P.size + P.shape[0] * P.shape[1] * n_bisect
    # A cell stops at its first collision. With a threshold <= 0, a cell that never reaches it runs to the
    # end, so its minimum headway also gives the verdict for any threshold between it and 0 (the figure's
    # H <= 0 contour); for a collided cell `min_headway` is the minimum up to the collision.
    cells = batch({name: v.ravel() for name, v in base.items()}, stop=exp.numerics.collision_threshold <= 0)
    done = P.size
    progress(done, total)
    collided = (cells["collided"] | cells["diverged"]).reshape(P.shape)
    eligible = collided & (lin["string_stable"] if sw.boundary_in_stable else True)  # (panels, x, y)
    has = eligible.any(axis=2)
    j = np.where(has, np.argmax(eligible, axis=2), 0)  # first eligible collision along y
    pi, xi_ = np.meshgrid(np.arange(P.shape[0]), np.arange(P.shape[1]), indexing="ij")
    below_safe = has & (j > 0) & ~collided[pi, xi_, np.maximum(j - 1, 0)]
    lo = np.where(below_safe, ys[np.maximum(j - 1, 0)], np.nan)
    hi = np.where(has, ys[j], np.nan)
    candidates = lin["string_stable"] if sw.boundary_in_stable else np.ones(P.shape, dtype=bool)
    # Monotone: every candidate cell at or above the first collision collides too.
    monotone = np.ones(P.shape[:2], dtype=bool)
    for a, b in zip(*np.nonzero(has)):
        above = slice(j[a, b], None)
        monotone[a, b] = bool(collided[a, b, above][candidates[a, b, above]].all())
    active = np.flatnonzero(below_safe.ravel())
    lo_f, hi_f = lo.ravel(), hi.ravel()
    bisect_runs = 0
    for _ in range(n_bisect):
        if active.size:
            mid = _snap(sw.y, (lo_f[active] + hi_f[active]) / 2, dt)
            keep = (mid > lo_f[active] + 1e-12) & (mid < hi_f[active] - 1e-12)
            act = active[keep]
            if act.size:
                vals = {name: v[:, :, 0].ravel()[act] for name, v in base.items()}
                vals[sw.y] = mid[keep]
                res = batch(vals, stop=True)
                bad = res["collided"] | res["diverged"]
                lo_f[act] = np.where(bad, lo_f[act], mid[keep])
                hi_f[act] = np.where(bad, mid[keep], hi_f[act])
                bisect_runs += act.size
        done += P.shape[0] * P.shape[1]
        progress(done, total)
    status = np.where(~has, "no_collision", np.where(below_safe, "boundary",
                      np.where(j == 0, "collides_from_y_start", "below_is_unstable_and_collides")))
    pname = sw.panel or "panel"
    rep = lambda a: np.repeat(a.reshape(P.shape[0], P.shape[1], 1), P.shape[2], axis=2).ravel()  # noqa: E731
    table = pd.DataFrame({
        pname: P.ravel(), sw.x: X.ravel(), sw.y: Y.ravel(),
        "outline_panel": np.isin(P, np.array(sw.outline, dtype=float)).ravel(),
        **{name: lin[name].ravel() for name in ("string_stable", "internally_stable", "low_frequency_stable",
                                                 "peak_gain", "resonant_peak", "oscillatory")},
        "collided": cells["collided"], "diverged": cells["diverged"],
        "min_headway": cells["min_headway"].min(axis=1),
        "boundary_safe": rep(lo_f), "boundary_collision": rep(hi_f),
        "boundary_status": rep(status), "boundary_monotone": rep(monotone),
    })
    info = dict(kernel_runs=int(P.size + bisect_runs), cells=int(P.size), bisection_steps=n_bisect,
                resolution=float(sw.boundary_resolution))
    return table, info


def _critical_dv(exp: Experiment, sign: float, dv_max: float, resolution: float) -> tuple[float, int]:
    """Smallest |dv| of vehicle 1 (in direction `sign`) with a collision: scan, then bisect. NaN if none."""
    _, a_lead = simulate.leader(exp)
    limit = dv_max if sign > 0 else min(dv_max, exp.leader.v0)  # v1 = v0 + dv >= 0

    def collides(dvs):
        ps = [simulate.platoon(exp, perturbation=dataclasses.replace(exp.perturbation, vehicle=1, dv=sign * float(d)))
              for d in dvs]
        res = executors.run_batch(ps, a_lead, exp.numerics, stop_at_collision=True)
        return res["collided"] | res["diverged"]

    scan = np.linspace(0.0, limit, 21)
    bad = collides(scan)
    runs = scan.size
    if not bad.any():
        return float("nan"), runs
    j = int(np.argmax(bad))
    if j == 0:
        return 0.0, runs
    lo, hi = scan[j - 1], scan[j]
    while hi - lo > resolution:
        mid = (lo + hi) / 2
        runs += 1
        if collides([mid])[0]:
            hi = mid
        else:
            lo = mid
    return float(hi), runs


def perturbation(exp: Experiment, progress: Progress = _noop) -> tuple[pd.DataFrame, dict]:
    """Sec. 6 (Figs. 9-10): the time series of one perturbed platoon (every `every`-th step, long format),
    per-vehicle peak |a| (from every step), and the critical dv of vehicle 1 above and below v0."""
    sw: PerturbationSweep = exp.sweep
    m = exp.model
    _, a_lead = simulate.leader(exp)
    p = simulate.platoon(exp)
    tr = simulate.run_trajectory(p, a_lead, exp.numerics, every=sw.every, D=m.D)
    full = executors.run_batch([p], a_lead, exp.numerics)
    progress(1, 3)
    T, N = tr["v"].shape
    v0 = exp.leader.v0
    peak = full["peak_abs_a"][0]
    table = pd.DataFrame({
        "t": np.repeat(tr["t"], N), "vehicle": np.tile(np.arange(1, N + 1), T),
        "v": tr["v"].ravel(), "a": tr["a"].ravel(), "H": tr["H"].ravel(),
        "peak_abs_a": np.tile(peak, T),
        "reaches_a_max": np.tile(peak >= m.a_max * (1 - 1e-9), T),
        "max_abs_dv": np.tile(np.abs(np.concatenate([tr["v"], full["min_speed"], full["max_speed"]]) - v0).max(axis=0), T),
    })
    up, runs_up = _critical_dv(exp, +1.0, sw.critical_dv_max, sw.critical_resolution)
    progress(2, 3)
    down, runs_down = _critical_dv(exp, -1.0, sw.critical_dv_max, sw.critical_resolution)
    progress(3, 3)
    info = dict(kernel_runs=2 + runs_up + runs_down, collided=bool(full["collided"][0]),
                critical_v1_above=v0 + up if up == up else None, critical_v1_below=v0 - down if down == down else None,
                critical_resolution=sw.critical_resolution)
    return table, info


def _variants(exp: Experiment, sw: RegionSweep) -> list:
    return [dataclasses.replace(exp.model, model="general", tau=float(t), td=float(d), xi=float(x))
            for t, d, x in zip(sw.variant_tau, sw.variant_td, sw.variant_xi)]


def perturbation_region(exp: Experiment, progress: Progress = _noop) -> tuple[pd.DataFrame, dict]:
    """Fig. 11: per variant and ray, the largest perturbation (dx, dv) of vehicle 1 from which the platoon
    recovers (final speeds within recover_tol of v0) without a collision. Scan, then bisect the radius."""
    sw: RegionSweep = exp.sweep
    v0 = exp.leader.v0
    _, a_lead = simulate.leader(exp)
    angles = 2 * np.pi * np.arange(sw.rays) / sw.rays
    ux, uv = np.cos(angles) * sw.x_scale, np.sin(angles) * sw.v_scale
    # a ray may not start vehicle 1 below speed 0
    r_lim = np.where(uv < 0, np.minimum(sw.r_max, v0 / np.maximum(-uv, 1e-300)), sw.r_max)
    models = _variants(exp, sw)
    V, A = np.meshgrid(np.arange(len(models)), np.arange(sw.rays), indexing="ij")
    V, A = V.ravel(), A.ravel()

    def bad(variant, ray, r) -> np.ndarray:
        ps = [simulate.platoon(exp, models[v], Perturbation(vehicle=1, dx=float(rr * ux[a]), dv=float(rr * uv[a])))
              for v, a, rr in zip(variant, ray, r)]
        res = executors.run_batch(ps, a_lead, exp.numerics, stop_at_collision=True)
        unrecovered = np.abs(res["final_speed"] - v0).max(axis=1) > sw.recover_tol
        return res["collided"] | res["diverged"] | unrecovered

    frac = np.linspace(0, 1, sw.scan_points + 1)[1:]
    radii = r_lim[A][:, None] * frac[None, :]
    scan = bad(np.repeat(V, frac.size), np.repeat(A, frac.size), radii.ravel()).reshape(radii.shape)
    runs = scan.size
    progress(1, 2)
    has = scan.any(axis=1)
    j = np.where(has, np.argmax(scan, axis=1), frac.size - 1)
    monotone = np.array([bool(scan[i, j[i]:].all()) for i in range(scan.shape[0])])
    rows_ = np.arange(radii.shape[0])
    lo = np.where(has, np.where(j > 0, radii[rows_, np.maximum(j - 1, 0)], 0.0), radii[:, -1])
    hi = np.where(has, radii[np.arange(radii.shape[0]), j], np.nan)
    active = np.flatnonzero(has)
    while active.size and np.max(hi[active] - lo[active]) > sw.resolution:
        mid = (lo[active] + hi[active]) / 2
        b = bad(V[active], A[active], mid)
        runs += active.size
        hi[active] = np.where(b, mid, hi[active])
        lo[active] = np.where(b, lo[active], mid)
        active = active[(hi[active] - lo[active]) > sw.resolution]
    progress(2, 2)
    r = np.where(has, (lo + hi) / 2, lo)
    table = pd.DataFrame({
        "variant": V, "tau": [models[v].tau for v in V], "td": [models[v].td for v in V], "xi": [models[v].xi for v in V],
        "angle": angles[A], "r_safe": lo, "r_unsafe": hi, "status": np.where(has, "boundary", "beyond_search"),
        "monotone": monotone, "dx": r * ux[A], "dv": r * uv[A],
    })
    return table, dict(kernel_runs=int(runs), resolution=sw.resolution)


def single(exp: Experiment, progress: Progress = _noop) -> tuple[pd.DataFrame, dict]:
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


def planned_runs(exp: Experiment) -> int:
    """An upper estimate of the kernel runs an experiment takes (before it starts)."""
    sw = exp.sweep
    if isinstance(sw, BoundarySweep):
        return sw.column_num * (scan_rows(sw).size + bisection_steps(sw) + 1)
    if isinstance(sw, ClosedFormSweep):
        return 2 * sw.alpha_num
    if isinstance(sw, MapSweep):
        panels = len(sw.panel_values) + len(sw.outline)
        steps = max(1, math.ceil(math.log2(max((sw.y_stop - sw.y_start) / (sw.y_num - 1), 1e-12)
                                           / sw.boundary_resolution)))
        return panels * sw.x_num * (sw.y_num + steps)
    if isinstance(sw, PerturbationSweep):
        return 2 + 2 * (21 + math.ceil(math.log2(sw.critical_dv_max / 20 / sw.critical_resolution) + 1))
    if isinstance(sw, RegionSweep):
        steps = math.ceil(math.log2(sw.r_max / sw.scan_points / sw.resolution) + 1)
        return len(sw.variant_tau) * sw.rays * (sw.scan_points + steps)
    return 1


def planned_vehicle_steps(exp: Experiment) -> int:
    return planned_runs(exp) * exp.model.vehicles * round(exp.numerics.duration / exp.numerics.dt)


# --- What each kind records (Rerun): the runs that matter, and the map behind the figure -----------------

RecordSpec = tuple[list[tuple[str, object, object]], dict | None]  # [(label, model, perturbation)], map points


def _spread(n: int, k: int = 3) -> list[int]:
    return sorted(set(np.linspace(0, n - 1, min(k, n)).round().astype(int).tolist())) if n else []


def _record_collision_boundary(exp: Experiment, table: pd.DataFrame) -> RecordSpec:
    sw: BoundarySweep = exp.sweep
    ok = table[table["status"] == "boundary"].reset_index(drop=True)
    runs = []
    for i in _spread(len(ok)):
        row = ok.iloc[i]
        for side, col in (("collision", f"{sw.row}_collision"), ("safe", f"{sw.row}_safe")):
            values = {sw.column: float(row[sw.column]), sw.row: float(row[col])}
            label = ",".join(f"{k}={v:.4f}" for k, v in values.items()) + f" ({side})"
            runs.append((label, dataclasses.replace(exp.model, **values), None))
    pts = dict(x=np.r_[ok[sw.column], ok[sw.column]], y=np.r_[ok[f"{sw.row}_collision"], ok[f"{sw.row}_safe"]],
               verdict=np.r_[np.ones(len(ok), bool), np.zeros(len(ok), bool)], x_label=sw.column, y_label=sw.row,
               classes=[f"lowest {sw.row} found safe", f"highest {sw.row} found to collide"])
    return runs, pts


def _record_brake_closed_form(exp: Experiment, table: pd.DataFrame) -> RecordSpec:
    runs = []
    for target in (0.5, 1.0, 2.0):
        row = table.iloc[int(np.argmin(np.abs(table["alpha"] - target)))]
        runs.append((f"alpha={row['alpha']:.3f},k=k_min={row['k_min']:.4f}",
                     dataclasses.replace(exp.model, alpha=float(row["alpha"]), k=float(row["k_min"])), None))
    return runs, None


def _record_stability_map(exp: Experiment, table: pd.DataFrame) -> RecordSpec:
    sw: MapSweep = exp.sweep
    pname = sw.panel or "panel"
    first = table[np.isclose(table[pname], sw.panel_values[0])]
    cols = first.groupby(sw.x).first().reset_index()
    ok = cols[cols["boundary_status"] == "boundary"].reset_index(drop=True)
    runs = []
    for i in _spread(len(ok)):
        row = ok.iloc[i]
        for side, col in (("safe", "boundary_safe"), ("collision", "boundary_collision")):
            values = {sw.x: float(row[sw.x]), sw.y: float(row[col])}
            if sw.panel:
                values[sw.panel] = float(sw.panel_values[0])
            runs.append((",".join(f"{k}={v:.4f}" for k, v in values.items()) + f" ({side})",
                         dataclasses.replace(exp.model, **values), None))
    # 0: string stable, no collision; 1: collision; 2: no collision but not string stable
    verdict = np.where(first["collided"], 1, np.where(first["string_stable"], 0, 2))
    pts = dict(x=first[sw.x].to_numpy(), y=first[sw.y].to_numpy(), verdict=verdict, x_label=sw.x, y_label=sw.y,
               classes=["string stable, no collision", "collision", "not string stable, no collision"])
    return runs, pts


def _record_perturbation(exp: Experiment, table: pd.DataFrame) -> RecordSpec:
    p = exp.perturbation
    return [(f"vehicle {p.vehicle}: dx={p.dx:g} m, dv={p.dv:g} m/s", exp.model, p)], None


def _record_perturbation_region(exp: Experiment, table: pd.DataFrame) -> RecordSpec:
    sw: RegionSweep = exp.sweep
    models = _variants(exp, sw)
    runs = []
    for v, sub in table.groupby("variant"):
        for target in (0.0, np.pi / 2):
            row = sub.iloc[int(np.argmin(np.abs(sub["angle"] - target)))]
            if row["status"] != "boundary":
                continue
            scale = np.array([np.cos(row["angle"]) * sw.x_scale, np.sin(row["angle"]) * sw.v_scale])
            for side, r in (("inside", row["r_safe"]), ("outside", row["r_unsafe"])):
                dx, dv = r * scale
                m = models[int(v)]
                runs.append((f"tau={m.tau:g},td={m.td:g},xi={m.xi:g}: dx={dx:.3f},dv={dv:.3f} ({side})", m,
                             Perturbation(vehicle=1, dx=float(dx), dv=float(dv))))
    pts = dict(x=table["dx"].to_numpy(), y=table["dv"].to_numpy(), verdict=table["variant"].to_numpy(),
               x_label="dx", y_label="dv",
               classes=[f"region edge, tau={m.tau:g}, td={m.td:g}, xi={m.xi:g}" for m in models])
    return runs, pts


def _record_single(exp: Experiment, table: pd.DataFrame) -> RecordSpec:
    return [("run", exp.model, exp.perturbation)], None


RECORDS = {"collision_boundary": _record_collision_boundary, "brake_closed_form": _record_brake_closed_form,
           "stability_map": _record_stability_map, "perturbation": _record_perturbation,
           "perturbation_region": _record_perturbation_region, "single": _record_single}


def recorded_trajectories(exp: Experiment, table: pd.DataFrame, every: int = 10) -> tuple[list, dict | None]:
    """The runs a kind records (accplat.recording.Run: full trajectory every `every`-th step, label, the
    run's parameters and its first collision), and the map behind the figure."""
    from .recording import Run, first_collision

    spec, pts = RECORDS[exp.kind](exp, table)
    if not spec:  # no boundary to straddle: record the experiment's base parameters
        spec = [("base parameters", exp.model, exp.perturbation)]
    _, a_lead = simulate.leader(exp)
    if isinstance(exp.sweep, PerturbationSweep):
        every = exp.sweep.every
    out = []
    for label, model, pert in spec:
        pert = pert or exp.perturbation
        traj = simulate.run_trajectory(simulate.platoon(exp, model, pert), a_lead, exp.numerics, every=every,
                                       D=exp.model.D)
        params = {**dataclasses.asdict(model), "leader": exp.leader.profile, "v0": exp.leader.v0,
                  "perturbed vehicle": pert.vehicle, "dx": pert.dx, "dv": pert.dv, "dt": exp.numerics.dt,
                  "recorded every": f"{every * exp.numerics.dt:g} s",
                  "collision threshold": exp.numerics.collision_threshold}
        # the first collision on the recorded samples (exact to within `every` steps)
        out.append(Run(label, traj, params, first_collision(traj, exp.numerics.collision_threshold),
                       a_max=model.a_max, D=exp.model.D, saturation=exp.kind in SATURATION_KINDS))
    return out, pts


# Figures about the acceleration limit being reached (Fig. 3: vehicle 1 braking at -a_max; Fig. 9: vehicles 1
# and 2 reaching a_max): their recordings log the moments a vehicle saturates.
SATURATION_KINDS = ("brake_closed_form", "perturbation")


RUNNERS = {"single": single, "stability_map": stability_map, "perturbation": perturbation,
           "perturbation_region": perturbation_region, "collision_boundary": collision_boundary, "brake_closed_form": brake_closed_form}
