"""The paper's statement behind each figure, checked on the stored table: {claim, holds, evidence}; and for the
experiments beyond the paper (ext01 ...), our finding, checked the same way.

Keyed by the shipped experiment names; a user's own experiment gets no verdict (None). These read tables
only (no simulation) and feed results/manifest.json, the README's reproduction table and the per-figure smoke
tests (tests/smoke), which assert that each claim holds, so a figure's assertion is written once, here.
Each check gets the typed Experiment, the table and its metadata (for what the run reported: resolution,
critical speeds).
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from . import ensemble, stability
from .config import Experiment


def _fig02(e: Experiment, t: pd.DataFrame, meta: dict) -> dict:
    """Fig. 2: the boundary lies above the string-stability line; the 10th vehicle stays below a_max above it."""
    h = e.model.h
    practical = t["alpha"] >= 0.5
    above_line = bool((t["k_collision"][practical] > 1 / h - t["alpha"][practical] / 2).all())
    peak = t["last_vehicle_peak_abs_a_at_safe"]
    below = int((peak < e.model.a_max - 1e-9).sum())
    return dict(claim="collisions occur above the string-stability line alpha + 2k = 2/h; above the boundary the "
                      "10th vehicle stays below a_max",
                holds=above_line and below == len(t),
                evidence=f"boundary above the line for every alpha >= 0.5: {above_line}; 10th vehicle below a_max "
                         f"just above the boundary in {below} of {len(t)} columns")


def _fig03(e: Experiment, t: pd.DataFrame, meta: dict) -> dict:
    """Fig. 3: Eq. 4.24 at k = k_min predicts no collision exactly for alpha > 1/h, and the kernel agrees."""
    above, below = t["alpha"] > 1 + 1e-9, t["alpha"] < 1 - 1e-9
    pred = bool(t["no_collision_predicted"][above].all() and not t["no_collision_predicted"][below].any())
    sim = bool(t["vehicle1_collided_sim"][below].all() and not t["vehicle1_collided_sim"][above].any())
    err = float(np.abs(t["H_t0_sim"] - t["H_t0_closed"])[t["alpha"] >= 1].max())
    return dict(claim="no collision after t0 only for alpha > 1/h (Eq. 4.24 at k = k_min)", holds=pred and sim,
                evidence=f"Eq. 4.24 holds exactly for alpha > 1: {pred}; kernel agrees: {sim}; "
                         f"max |H_sim - Eq. 4.15| for alpha >= 1: {err:.2g} m")


def _fig04(e: Experiment, t: pd.DataFrame, meta: dict) -> dict:
    """Fig. 4: for alpha > 1/h the collision boundary is k_min(alpha) (Eq. 4.25) to the resolution."""
    h = e.model.h
    ok = (t["status"] == "boundary") & (t["alpha"] * h > 1)
    dev = float(np.abs(t["boundary"] - stability.k_min(t["alpha"], h))[ok].max())
    low = t[(t["alpha"] * h < 1) & (t["status"] == "boundary")]
    return dict(claim="no collisions if k > k_min(alpha) and alpha > 1/h (Eq. 4.25)",
                holds=dev <= meta["resolution"],
                evidence=f"alpha > 1: max |boundary - k_min| = {dev:.4f}; alpha < 1: no collision for k >= "
                         f"{low['k_safe'].max() if len(low) else float('nan'):.3f} (the paper has none there)")


def _map_region(t: pd.DataFrame, value: float, pname: str = "xi") -> pd.Series:
    """Per (tau, td) cell of one panel: string stable and collision-free."""
    sub = t[np.isclose(t[pname], value)].set_index(["tau", "td"])
    return sub["string_stable"] & ~sub["collided"]


def _fig05(e: Experiment, t: pd.DataFrame, meta: dict) -> dict:
    """Fig. 5: at t_d = 0.3 s, xi = 0.75 collides for small tau but is stable and collision-free somewhere."""
    row = t[np.isclose(t["xi"], 0.75)].sort_values("tau")
    small = bool(row["collided"].iloc[0])
    some = bool((row["string_stable"] & ~row["collided"]).any())
    return dict(claim="xi = 0.75 collides for small tau (t_d = 0.3 s)", holds=small and some,
                evidence=f"collides at tau = 0: {small}; stable and collision-free somewhere: {some}; "
                         f"collision_threshold = {e.numerics.collision_threshold:g} m")


def _fig06(e: Experiment, t: pd.DataFrame, meta: dict) -> dict:
    """Fig. 6: at t_d = 0, no xi row is stable and collision-free over the whole stable tau range."""
    span = t[t["tau"] <= t["tau"][t["string_stable"]].max()]
    ok = (span["string_stable"] & ~span["collided"]).groupby(span["xi"]).all()
    return dict(claim="no single xi avoids collisions for all tau (t_d = 0)", holds=not ok.any(),
                evidence=f"xi rows collision-free and stable over the whole tau range: {int(ok.sum())}")


def _fig07(e: Experiment, t: pd.DataFrame, meta: dict) -> dict:
    """Fig. 7: the xi = 0.75 region is small and does not overlap the xi = 0 one."""
    r75 = _map_region(t, 0.75)
    overlap0 = int((r75 & _map_region(t, 0.0)).sum())
    return dict(claim="the xi = 0.75 stable collision-free region is small and closed; no overlap with xi = 0",
                holds=0 < r75.sum() < 0.1 * r75.size and overlap0 == 0,
                evidence=f"xi = 0.75 region: {int(r75.sum())} of {r75.size} cells; overlap with xi = 0: {overlap0}")


def _fig08(e: Experiment, t: pd.DataFrame, meta: dict, others: dict) -> dict:
    """Fig. 8: the xi = 0.75 region behind the square-wave leader is larger than behind the braking one (Fig. 7's
    table, from `others`); open (holds None) where Fig. 7's table is not given."""
    sizes = {xi: int(_map_region(t, xi).sum()) for xi in (0.75, 0.5, 0.25, 0.0)}
    ref = others.get("fig07")
    braking = None if ref is None else int(_map_region(ref[0], 0.75).sum())
    return dict(claim="square-wave leader: the xi = 0.75 region is larger than with braking (Fig. 7)",
                holds=None if braking is None else sizes[0.75] > braking,
                evidence=f"stable collision-free cells per xi: {sizes}"
                         + (" (compare with Fig. 7 in the README)" if braking is None
                            else f"; xi = 0.75 behind the braking leader (Fig. 7): {braking}"))


def _fig09(e: Experiment, t: pd.DataFrame, meta: dict) -> dict:
    """Fig. 9: vehicles 1 and 2 reach a_max, the rest do not; the critical v_1 is just above 24 m/s."""
    s = t.groupby("vehicle").first()
    ok = bool(s.loc[1, "reaches_a_max"] and s.loc[2, "reaches_a_max"] and not s.loc[3:, "reaches_a_max"].any())
    above = meta.get("critical_v1_above")
    return dict(claim="vehicles 1, 2 reach a_max, 3, 4, ... only approach it; 24 m/s is almost, but not quite, "
                      "extreme enough to collide", holds=ok and above is not None and 24 < above < 25,
                evidence=f"peak |a| of 1-3: {s.loc[1:3, 'peak_abs_a'].round(6).tolist()}; critical v_1: "
                         f"{above} m/s above, {meta.get('critical_v1_below')} m/s below")


def _fig10(e: Experiment, t: pd.DataFrame, meta: dict) -> dict:
    """Fig. 10: the perturbation shrinks from vehicle 2 on."""
    s = t.groupby("vehicle").first()["max_abs_dv"]
    tail = s.loc[2:]
    return dict(claim="the perturbation's size decreases as n grows", holds=bool((np.diff(tail) < 0).all()),
                evidence="max |v - 20| at n = 1, 2, 5, 10, 25: "
                         f"{[round(float(s.loc[n]), 3) for n in (1, 2, 5, 10, 25)]}")


def _fig11(e: Experiment, t: pd.DataFrame, meta: dict) -> dict:
    """Fig. 11: the instantaneous-response region has the larger area."""
    def area(sub):
        """The shoelace area of one variant's closed boundary."""
        sub = sub.sort_values("angle")
        x, y = sub["dx"].to_numpy(), sub["dv"].to_numpy()
        return 0.5 * abs(np.dot(x, np.roll(y, 1)) - np.dot(y, np.roll(x, 1)))

    areas = {int(v): area(sub) for v, sub in t.groupby("variant")}
    return dict(claim="the region for instantaneous response is somewhat larger than for tau = t_d = 0.3, xi = 0.75",
                holds=areas.get(0, 0) > areas.get(1, 0),
                evidence=f"areas in the dx-dv plane [m * m/s]: {', '.join(f'{a:.0f}' for a in areas.values())}")


def _band_above_line(e: Experiment, t: pd.DataFrame) -> pd.Series:
    """Per column, the height of the collision band above the string-stability line alpha + 2k = 2(1 + xi)/h
    (0 where the boundary lies below it): k_collision - k_line, the highest colliding k over the line."""
    line = (2 * (1 + e.model.xi) / e.model.h - t["alpha"]) / 2
    return np.maximum(t["k_collision"].fillna(-np.inf) - line, 0.0)


def _area(t: pd.DataFrame, height: pd.Series) -> float:
    """The area under a per-column height (trapezoids over alpha)."""
    x, y = t["alpha"].to_numpy(), height.to_numpy()
    return float(np.sum((y[1:] + y[:-1]) / 2 * np.diff(x)))


def _collision_tops(e: Experiment, t: pd.DataFrame, family: str) -> pd.DataFrame:
    """The highest colliding k per (column, member); one scan step below the scan where the member has no
    collision in the column."""
    return t.pivot(index="alpha", columns=family, values="k_collision").fillna(e.sweep.row_min - e.sweep.scan_step)


def _ext01_square(e: Experiment, t: pd.DataFrame, meta: dict) -> dict:
    """ext01a: raising b_max never makes a safe (alpha, k) collide, and the band above the string line is the
    symmetric limit's alone."""
    tops = _collision_tops(e, t, "b_max")
    sym = e.model.a_max
    rises = int(sum((tops[b] > tops[sym] + meta["resolution"]).sum() for b in tops.columns if b != sym))
    bands = {b: _area(sub, _band_above_line(e, sub)) for b, sub in t.groupby("b_max")}
    cols = {b: int((sub["status"] != "no_collision").sum()) for b, sub in t.groupby("b_max")}
    first = {b: int(sub.loc[sub["first_collision_vehicle"] > 0, "first_collision_vehicle"].mode().iloc[0])
             for b, sub in t.groupby("b_max") if (sub["first_collision_vehicle"] > 0).any()}
    only_sym = all(area == 0.0 for b, area in bands.items() if b != sym) and bands[sym] > 0
    return dict(claim="(beyond the paper) no part of the alpha-k plane is safe only because of the symmetric limit: "
                      "a larger braking limit never adds a collision, and the band of collisions above the "
                      "string-stability line exists only while b_max = a_max",
                holds=rises == 0 and only_sym,
                evidence=f"columns where a larger b_max collides higher: {rises}; area of the band above the line "
                         f"[1/s^2] per b_max: {', '.join(f'{b:g}: {a:.3f}' for b, a in bands.items())}; columns with "
                         f"collisions: {', '.join(f'{b:g}: {c}' for b, c in cols.items())} of {len(tops)}; most "
                         f"common first colliding vehicle: {', '.join(f'{b:g}: {v}' for b, v in first.items())}")


def _ext01_brake(e: Experiment, t: pd.DataFrame, meta: dict) -> dict:
    """ext01b: behind a leader braking to a stop the boundary does not move with b_max."""
    tops = _collision_tops(e, t, "b_max")
    sym = e.model.a_max
    moved = float(max((tops[b] - tops[sym]).abs().max() for b in tops.columns))
    return dict(claim="(beyond the paper) behind a leader braking to a stop the no-collision boundary (Fig. 4) "
                      "does not depend on the braking limit: Eq. 4.25's region is not due to the symmetric limit",
                holds=moved <= meta["resolution"],
                evidence=f"largest shift of the boundary over b_max = {', '.join(f'{b:g}' for b in tops.columns)}: "
                         f"{moved:.4f} (resolution {meta['resolution']:g}); first colliding vehicle at the "
                         f"boundary: {sorted(set(t.loc[t['first_collision_vehicle'] > 0, 'first_collision_vehicle']))}")


def _ext02(e: Experiment, t: pd.DataFrame, meta: dict) -> dict:
    """ext02: the band above the string-stability line stays the same from N = 10 to 100; below the line the
    boundary climbs with N."""
    bands = {int(n): _area(sub, _band_above_line(e, sub)) for n, sub in t.groupby("vehicles")}
    tops = _collision_tops(e, t, "vehicles")
    above = (t.groupby("alpha")["k_collision"].min() > (2 * (1 + e.model.xi) / e.model.h - tops.index) / 2)
    ref = 10 if 10 in tops.columns else tops.columns[0]
    spread = float((tops.loc[above, [n for n in tops.columns if n >= ref]].max(axis=1)
                    - tops.loc[above, [n for n in tops.columns if n >= ref]].min(axis=1)).max())
    low = tops.index[~above]
    first = {int(n): sub.set_index("alpha")["first_collision_vehicle"] for n, sub in t.groupby("vehicles")}
    return dict(claim="(beyond the paper) the band of collisions above the string-stability line stays: from N = 10 "
                      "to 100 followers its boundary does not move, and the first vehicle to collide there is vehicle "
                      "1 (or one near the front); only below the line does the boundary rise with N, where the last "
                      "vehicles collide first",
                holds=spread <= meta["resolution"],
                evidence=f"band area above the line per N: {', '.join(f'{n}: {a:.4f}' for n, a in bands.items())}; "
                         f"largest spread of the boundary over N >= {ref} where it lies above the line: {spread:.4f}; "
                         f"first colliding vehicle at alpha = {tops.index.max():g}: "
                         f"{', '.join(str(int(f.iloc[-1])) for f in first.values())}; at alpha = {low.min():g} (below "
                         f"the line): {', '.join(str(int(f.loc[low.min()])) for f in first.values())} for N = "
                         f"{', '.join(str(n) for n in first)}; boundary there: "
                         f"{', '.join(f'{v:.3f}' for v in tops.loc[low.min()])}")


def _ext03(e: Experiment, t: pd.DataFrame, meta: dict) -> dict:
    """ext03: one sluggish vehicle turns safe cells into collisions, and it is the one that collides."""
    from .views.collision_map import only_mixed

    sw = e.sweep
    u, m = t[t["variant"] == "uniform"], t[t["variant"] == "mixed"]
    extra = only_mixed(t, sw.x, sw.y)
    key = m.set_index([sw.x, sw.y])
    who = key.loc[list(zip(extra[sw.x], extra[sw.y])), "collision_vehicle"].value_counts() if len(extra) else {}
    stable_extra = int(key.loc[list(zip(extra[sw.x], extra[sw.y])), "internally_stable"].sum()) if len(extra) else 0
    truck = ", ".join(f"vehicle {o.first}" + (f"-{o.last}" if o.last > o.first else "") + ": " +
                      ", ".join(f"{k} = {v:g}" if isinstance(v, float) else f"{k} = {v}" for k, v in o.values)
                      for o in e.vehicles)
    return dict(claim=f"(beyond the paper) one sluggish vehicle ({truck}) makes platoons collide that are safe when "
                      "every vehicle is instantaneous, and it is the sluggish vehicle that collides",
                holds=len(extra) > 0 and int(dict(who).get(e.vehicles[0].first, 0)) > len(extra) / 2,
                evidence=f"colliding cells: uniform {int(u['unsafe'].sum())}, mixed {int(m['unsafe'].sum())} of "
                         f"{len(m)}; safe only in the uniform platoon: {len(extra)} (of them the first to collide is "
                         f"vehicle {', '.join(f'{int(v)}: {int(c)}' for v, c in dict(who).items())} times); "
                         f"cells where every vehicle's loop is internally stable: {int(m['internally_stable'].sum())} "
                         f"(mixed), {int(u['internally_stable'].sum())} (uniform); {stable_extra} of the "
                         f"{len(extra)} lie where the sluggish vehicle's loop is internally stable")


CLAIMS = {f"fig{n:02d}": f for n, f in zip(range(2, 12), (_fig02, _fig03, _fig04, _fig05, _fig06, _fig07, _fig08,
                                                          _fig09, _fig10, _fig11))}
CLAIMS.update(ext01_square=_ext01_square, ext01_brake=_ext01_brake, ext02=_ext02, ext03=_ext03)



def _collision_area(e: Experiment, tops: pd.DataFrame) -> dict:
    """Per member, the area of the alpha-k region below its collision curve (trapezoids over alpha) [1/s^2]."""
    height = np.maximum(tops - e.sweep.row_min, 0.0)
    x = tops.index.to_numpy()
    return {v: float(np.sum((height[v].to_numpy()[1:] + height[v].to_numpy()[:-1]) / 2 * np.diff(x)))
            for v in tops.columns}


def _string_lines(e: Experiment, t: pd.DataFrame, family: str) -> dict:
    """Per member, the string-stability line over the table's alpha columns on the sweep's scan grid of k
    (stability.string_line; NaN: no k on the grid is string stable)."""
    import dataclasses

    sw = e.sweep
    rows = np.arange(sw.row_min, sw.row_max + sw.scan_step / 2, sw.scan_step)
    cols = np.sort(t["alpha"].unique())
    return {v: stability.string_line(dataclasses.replace(e.model, **{family: float(v)}), "alpha", cols, "k", rows,
                                     e.leader.v0) for v in sorted(t[family].unique())}


def _ext04_kappa(e: Experiment, t: pd.DataFrame, meta: dict) -> dict:
    """ext04a: feed-forward of the predecessor's acceleration shrinks the collision region, but linear string
    stability everywhere (kappa = 1) does not remove it."""
    tops = _collision_tops(e, t, "kappa")
    areas = _collision_area(e, tops)
    lines = _string_lines(e, t, "kappa")
    kappas = sorted(areas)
    shrinks = all(areas[a] > areas[b] for a, b in zip(kappas, kappas[1:]))
    top = kappas[-1]
    stable_everywhere = bool(np.all(lines[top] == e.sweep.row_min))
    above = {v: int(((tops[v] > lines[v] + e.sweep.scan_step) & np.isfinite(lines[v])).sum()) for v in kappas}
    colliding = {v: int((tops[v] >= e.sweep.row_min).sum()) for v in kappas}
    return dict(claim="(beyond the paper) cooperative ACC's feed-forward shrinks the collision region as kappa grows "
                      f"but does not remove it: at kappa = {top:g} every (alpha, k) is linearly string stable and "
                      "platoons still collide",
                holds=shrinks and stable_everywhere and colliding[top] > 0,
                evidence=f"collision area [1/s^2] per kappa: {', '.join(f'{v:g}: {a:.3f}' for v, a in areas.items())}; "
                         f"columns with a collision: {', '.join(f'{v:g}: {c}' for v, c in colliding.items())} of "
                         f"{len(tops)}; of them above the member's string-stability line: "
                         f"{', '.join(f'{v:g}: {c}' for v, c in above.items())}; highest colliding k: "
                         f"{', '.join(f'{v:g}: {tops[v].max():.3f}' for v in kappas)}")


def _ext04_theta(e: Experiment, t: pd.DataFrame, meta: dict) -> dict:
    """ext04b: a communication delay takes kappa = 1's linear string stability away everywhere, yet the collision
    region shrinks as theta grows."""
    tops = _collision_tops(e, t, "theta")
    areas = _collision_area(e, tops)
    lines = _string_lines(e, t, "theta")
    thetas = sorted(areas)
    delayed = [v for v in thetas if v > 0]
    lost = all(bool(np.all(np.isnan(lines[v]))) for v in delayed)
    shrinks = all(areas[a] >= areas[b] for a, b in zip(thetas, thetas[1:]))
    return dict(claim="(beyond the paper) with kappa = 1, any communication delay theta > 0 makes every (alpha, k) "
                      "string unstable in the linear analysis, yet the region of collisions shrinks as theta grows",
                holds=lost and shrinks and areas[thetas[-1]] < areas[thetas[0]],
                evidence="collision area [1/s^2] per theta [s]: "
                         f"{', '.join(f'{v:g}: {a:.3f}' for v, a in areas.items())}; "
                         "columns with a string-stable k on the grid per theta: "
                         f"{', '.join(f'{v:g}: {int(np.isfinite(lines[v]).sum())}' for v in thetas)} of {len(tops)}; "
                         f"highest colliding k: {', '.join(f'{v:g}: {tops[v].max():.3f}' for v in thetas)}")


def _ext05(e: Experiment, t: pd.DataFrame, meta: dict) -> dict:
    """ext05: what of Fig. 9's perturbation reaches the last vehicle, against the share of ACC vehicles."""
    t = t.sort_values("acc_share")
    ranges = dict(zip(t["acc_share"], t["last_speed_range"]))
    peaks = dict(zip(t["acc_share"], t["last_peak_abs_a"]))
    smallest = dict(zip(t["acc_share"], t["min_headway"]))
    grows = bool(np.all(np.diff(t["last_speed_range"].to_numpy()) > 0))
    return dict(claim="(beyond the paper) in this platoon the human drivers (IDM) damp Fig. 9's perturbation more than "
                      "Davis's ACC vehicles with the paper's limits: the speed oscillation reaching the last vehicle "
                      "grows with the share of ACC vehicles, and no vehicle collides",
                holds=grows and not t["collided"].any(),
                evidence="last vehicle's speed range [m/s] per ACC share: "
                         f"{', '.join(f'{s:.0%}: {r:.3f}' for s, r in ranges.items())}; its peak |a| [m/s^2]: "
                         f"{', '.join(f'{s:.0%}: {a:.3f}' for s, a in peaks.items())}; smallest headway in the "
                         f"platoon [m]: {', '.join(f'{s:.0%}: {h:.2f}' for s, h in smallest.items())}; "
                         f"collisions: {int(t['collided'].sum())}")


CLAIMS.update(ext04_kappa=_ext04_kappa, ext04_theta=_ext04_theta, ext05=_ext05)

RING_NEAR_LINE = 0.03  # 1/s: ext06 compares signs only this far from a ring's critical a_ov, where the decaying
# modes no longer hide the slowest one within the run (docs/ring-analysis.md)


def _ext06(e: Experiment, t: pd.DataFrame, meta: dict) -> dict:
    """ext06: each ring's critical a_ov is Bando's; the measured growth has the linear sign away from it."""
    import dataclasses

    from .road import ring_flow

    spacing = e.road.length / e.model.vehicles
    closed, agree, sides, parts = [], [], [], []
    for n, s in t.groupby("vehicles"):
        model = dataclasses.replace(e.model, vehicles=int(n))
        _, v = ring_flow([model] * int(n), spacing * int(n), model.D)
        bando = float(stability.bando_critical_sensitivity(model, float(v[0]), int(n)))
        found = float(s["ring_critical"].iloc[0])
        closed.append(abs(found - bando) <= 1e-6 * bando)
        far = s[(np.abs(s["a_ov"] - bando) >= RING_NEAR_LINE) & (s["outcome"] != "collision")]
        same = np.sign(far["measured_growth"]) == np.sign(bando - far["a_ov"])
        agree.append(bool(same.all()))
        sides.append(bool((far["a_ov"] < bando).any() and (far["a_ov"] > bando).any()))
        parts.append(f"N = {n}: critical a_ov {found:.4f} (Bando {bando:.4f}), measured sign right in "
                     f"{int(same.sum())} of {len(far)} cells, {int((s['outcome'] == 'collision').sum())} collide")
    return dict(claim="(beyond the paper) on the ring the uniform flow turns unstable at Bando's a_ov = V'(H_e) "
                      "(1 + cos 2 pi/N), and a 0.5 m disturbance grows below it and dies out above it",
                holds=all(closed) and all(agree) and all(sides),
                evidence="; ".join(parts) + f" (signs compared {RING_NEAR_LINE} 1/s or more from the line)")


def _ext07_ovm(e: Experiment, t: pd.DataFrame, meta: dict) -> dict:
    """ext07a: the calibrated OVM at Sugiyama's density is linearly unstable and its wave ends in a collision."""
    return dict(claim="(beyond the paper) with Helbing and Tilch's V and a_ov = 0.85/s, Sugiyama's circuit flows at "
                      "only a few km/h, its uniform flow is unstable, and the wave grows into a collision",
                holds=bool(meta["linear_growth"] > 0 and meta["collided"]),
                evidence=f"uniform flow {meta['flow_speed'] * 3.6:.1f} km/h at {meta['flow_headway']:.2f} m; linear "
                         f"growth rate {meta['linear_growth']:+.4f} 1/s; collision at t = "
                         f"{meta['collision_time'] or float('nan'):.1f} s (vehicle {meta['collision_vehicle']}); "
                         f"smallest headway {meta['min_headway']:.3g} m")


SUGIYAMA_WAVE_KMH = 20.0  # the backward speed Sugiyama et al. (2008) report for their jam


def _ext07_idm(e: Experiment, t: pd.DataFrame, meta: dict) -> dict:
    """ext07b: the IDM drivers form a collision-free jam travelling backwards, slower than Sugiyama's."""
    c = meta["wave_speed_kmh"]
    return dict(claim="(beyond the paper) IDM drivers with the published highway parameters form a stop-and-go "
                      "jam on Sugiyama's circuit without a collision; it travels backwards, but slower than the "
                      f"about {SUGIYAMA_WAVE_KMH:g} km/h Sugiyama et al. report",
                holds=bool(meta["jam"] and not meta["collided"] and c is not None and -SUGIYAMA_WAVE_KMH < c < 0),
                evidence=f"uniform flow {meta['flow_speed'] * 3.6:.1f} km/h, linear growth rate "
                         f"{meta['linear_growth']:+.4f} 1/s; over the last {e.sweep.window:g} s: wave speed "
                         f"{c if c is not None else float('nan'):+.1f} km/h, a vehicle's period "
                         f"{meta['period_s'] or float('nan'):.0f} s, {meta['stops']} stops, speeds "
                         f"{meta['min_speed_window']:.2f} to {meta['max_speed_window']:.2f} m/s, smallest headway "
                         f"{meta['min_headway']:.2f} m")


def _ring_classes(t: pd.DataFrame) -> dict:
    """Counts of a ring map's outcomes against the ring's linear verdict."""
    stable = t["linear_growth"] < 0
    out = {o: t["outcome"] == o for o in ("decays", "stop_and_go", "collision")}
    return dict(stable=int(stable.sum()), unstable=int((~stable).sum()),
                stable_decays=int((stable & out["decays"]).sum()), unstable_decays=int((~stable & out["decays"]).sum()),
                stable_collides=int((stable & out["collision"]).sum()),
                unstable_collides=int((~stable & out["collision"]).sum()),
                unstable_cycles=int((~stable & out["stop_and_go"]).sum()), collisions=int(out["collision"].sum()))


def _ext08(e: Experiment, t: pd.DataFrame, meta: dict) -> dict:
    """ext08: one ACC vehicle holding a long headway dissipates the wave where the mixed ring is linearly stable."""
    c = _ring_classes(t)
    decays = t["outcome"] == "decays"
    return dict(claim="(beyond the paper) one ACC vehicle (h = 8 s) among 21 IDM drivers dissipates their wave "
                      "wherever the mixed ring's uniform flow is linearly stable (at least 90 % of those cells), "
                      "never where it is not, and nothing collides",
                holds=c["unstable_decays"] == 0 and c["collisions"] == 0 and c["stable"] > 0
                and c["stable_decays"] >= 0.9 * c["stable"],
                evidence=f"linearly stable cells {c['stable']}, of them dying out {c['stable_decays']}; linearly "
                         f"unstable {c['unstable']}, of them dying out {c['unstable_decays']}; collisions "
                         f"{c['collisions']}; the humans' final speed spread: at most "
                         f"{t['speed_spread_end'][decays].max():.2g} m/s where the wave dies out, up to "
                         f"{t['speed_spread_end'][~decays].max():.2f} m/s elsewhere; smallest headway "
                         f"{t['min_headway'].min():.2f} m")


def _ext09(e: Experiment, t: pd.DataFrame, meta: dict) -> dict:
    """ext09: on an ACC ring the limits turn most of the linearly unstable region into collisions."""
    c = _ring_classes(t)
    return dict(claim="(beyond the paper) on a ring of 20 Davis vehicles with a_max = 1 m/s^2 every linearly stable "
                      "cell recovers without a collision, while most (at least 80 %) of the linearly unstable ones "
                      "collide: the limits hold a collision-free stop-and-go cycle only in a thin band at the line",
                holds=c["stable_decays"] == c["stable"] and c["stable_collides"] == 0 and c["unstable"] > 0
                and c["unstable_collides"] >= 0.8 * c["unstable"],
                evidence=f"linearly stable cells {c['stable']}, recovering {c['stable_decays']}; linearly unstable "
                         f"{c['unstable']}: {c['unstable_collides']} collide, {c['unstable_cycles']} hold a "
                         f"stop-and-go cycle, {c['unstable_decays']} recover within the run; the ring's line "
                         "against the open chain's: "
                         f"{int((t['chain_string_stable'] != (t['linear_growth'] < 0)).sum())} cells differ")


CLAIMS.update(ext06=_ext06, ext07_ovm=_ext07_ovm, ext07_idm=_ext07_idm, ext08=_ext08, ext09=_ext09)


# Claims that compare with another experiment: name -> the experiments whose stored (table, meta) they read.
REFERENCES = {"fig08": ("fig07",)}


# --- ext10-ext13: noise and ensembles (docs/results.md) -----------------------------------------------------


def _ext10(e: Experiment, t: pd.DataFrame, meta: dict) -> dict:
    """ext10: radar noise moves Fig. 2's collision boundary up (more collisions above the string line): at every
    alpha >= 0.5 with a deterministic boundary, even the members' 5 % boundary lies above it (or every member
    collides up to row_max), and the shift grows with alpha."""
    cols = t[(t["alpha"] >= 0.5) & (t["status"] == "boundary")]
    q05 = ensemble.member_boundary(cols, "q05", e.sweep.row_max)
    above = bool((q05 > cols["k_safe"]).all()) and len(cols) > 0
    shift = ensemble.member_boundary(cols, "q50", e.sweep.row_max) - cols["boundary"].to_numpy()
    grows = bool(len(shift) > 1 and shift[-1] > shift[0])
    return dict(claim="radar noise moves the collision boundary up: above the noiseless one for at least 95 % of "
                      "the members (their 5 % quantile), the more the larger alpha",
                holds=above and grows,
                evidence=f"{int((q05 > cols['k_safe']).sum())} of {len(cols)} columns (alpha >= 0.5) with the 5 % "
                         f"boundary above the noiseless one; median shift in k from {shift[0]:+.3f} at alpha = "
                         f"{cols['alpha'].iloc[0]:g} to {shift[-1]:+.3f} at alpha = {cols['alpha'].iloc[-1]:g}; "
                         f"members colliding up to k = {e.sweep.row_max:g}: "
                         f"{t['members_colliding_to_row_max'].tolist()}" if len(cols) else "no column to compare")


def _loss_areas(e: Experiment, t: pd.DataFrame) -> dict[float, float]:
    """Per loss: the area [1/s^2] under the members' median collision boundary (a column without a collision adds
    nothing), the trapezoid rule over the columns."""
    out = {}
    for loss, sub in t.groupby("loss", sort=True):
        top = np.nan_to_num(ensemble.member_boundary(sub, "q50", e.sweep.row_max), nan=e.sweep.row_min)
        x = sub[e.sweep.column].to_numpy()
        out[float(loss)] = float(np.sum((top[1:] + top[:-1]) / 2 * np.diff(x)) - e.sweep.row_min * (x[-1] - x[0]))
    return out


def _ext11_hold(e: Experiment, t: pd.DataFrame, meta: dict) -> dict:
    """ext11h: holding the last message keeps cacc's collision region within 25 % of the perfect link's up to 80 %
    loss; only a dead link (loss 1: Davis's law) gives up the feed-forward's gain."""
    a = _loss_areas(e, t)
    kept = all(a[x] <= 1.25 * a[0.0] for x in a if x < 1.0)
    return dict(claim="(beyond the paper) holding the last message: cacc keeps its safe region up to 80 % loss; "
                      "only a dead link is plain ACC",
                holds=bool(kept and a[1.0] > 2 * a[0.0]),
                evidence="collision area [1/s^2] per loss: " + ", ".join(f"{x:g}: {v:.3f}" for x, v in a.items()))


def _ext11_degrade(e: Experiment, t: pd.DataFrame, meta: dict) -> dict:
    """ext11d: falling back to plain ACC at each lost message costs more than the link is worth: from 20 % loss
    the collision region is at least plain ACC's (loss 1: Davis's law, kappa = 0)."""
    a = _loss_areas(e, t)
    worse = [x for x in a if 0.0 < x < 1.0 and a[x] >= a[1.0]]
    first = min((x for x in a if x > 0.0 and a[x] >= 0.9 * a[1.0]), default=None)
    return dict(claim="(beyond the paper) degrading to plain ACC on each lost message: from 20 % loss the "
                      "collision region is as large as plain ACC's or larger",
                holds=bool(a[1.0] > 2 * a[0.0] and all(a[x] >= a[1.0] for x in a if 0.2 <= x < 1.0)),
                evidence="collision area [1/s^2] per loss: " + ", ".join(f"{x:g}: {v:.3f}" for x, v in a.items())
                         + f"; at least plain ACC's at loss {worse}; CACC's gain 90 % gone from loss {first}")


def _ext12(e: Experiment, t: pd.DataFrame, meta: dict) -> dict:
    """ext12: behind a constant-speed leader, noisy IDM drivers' speed standard deviation grows along the platoon,
    concavely (the first half of the platoon adds more than the second), as Jiang et al. measured; Davis's ACC law
    holds it within 20 % of its 5th vehicle's all the way down. Differences are judged against 2 standard errors."""
    idm, other = (t[t["law"] == law].set_index("vehicle") for law in (e.model.law, e.sweep.compare_law))
    n = len(idm)
    s, se = idm["speed_std"], idm["speed_std_se"]
    mid = (n + 1) // 2
    first, second = s[mid] - s[1], s[n] - s[mid]
    grows = first + second > 2 * np.hypot(se[1], se[n])
    concave = first - second > 2 * np.sqrt(se[1] ** 2 + 4 * se[mid] ** 2 + se[n] ** 2)
    b = float(np.polyfit(np.log(idm.index.to_numpy(float)), np.log(s.to_numpy()), 1)[0])
    flat = bool(other["speed_std"].iloc[-1] < 1.2 * other["speed_std"].iloc[min(4, len(other) - 1)])
    return dict(claim=f"noisy {e.model.law} drivers: the speed standard deviation grows along the platoon, concavely "
                      f"(Jiang et al. 2014); {e.sweep.compare_law}: it levels off within a few vehicles",
                holds=bool(grows and concave and flat),
                evidence=f"{e.model.law}: {s[1]:.3f} m/s (vehicle 1), {s[mid]:.3f} ({mid}), {s[n]:.3f} ({n}); the "
                         f"first half adds {first:.3f}, the second {second:.3f}; power-law exponent {b:.2f} "
                         f"(< 1: concave); {e.sweep.compare_law}: {other['speed_std'].iloc[0]:.3f}, vehicle 5 "
                         f"{other['speed_std'].iloc[min(4, len(other) - 1)]:.3f}, last "
                         f"{other['speed_std'].iloc[-1]:.3f} m/s")


def _jam_onset(e: Experiment, t: pd.DataFrame) -> float:
    """The first time the speeds around the ring spread by more than the jam threshold (NaN if never)."""
    spread = t.groupby("t")["v"].agg(lambda s: s.max() - s.min())
    late = spread.to_numpy() > e.sweep.jam_speed_spread
    return float(spread.index[np.argmax(late)]) if late.any() else float("nan")


def _ext13(e: Experiment, t: pd.DataFrame, meta: dict, others: dict) -> dict:
    """ext13: from the exactly uniform flow, noise alone forms Sugiyama's jam, sooner than ext07b's kick does, and it
    travels backwards within 25 % of the kicked jam's speed; open (holds None) where ext07b's table is not given."""
    onset, wave = _jam_onset(e, t), meta["wave_speed_kmh"]
    jammed = bool(meta["jam"] and not meta["collided"] and wave is not None and wave < 0)
    ref = others.get("ext07_idm")
    if ref is None:
        holds, versus = None, " (compare with ext07b in the README)"
    else:
        kicked, ref_wave = _jam_onset(config_of(ref[1]), ref[0]), ref[1]["wave_speed_kmh"]
        holds = jammed and onset < kicked and abs(wave - ref_wave) < 0.25 * abs(ref_wave)
        versus = f"; ext07b (kicked): spread from t = {kicked:g} s, wave {ref_wave:+.1f} km/h"
    return dict(claim="noise alone jams the uniform flow: sooner than a kick does, with a backward wave of the "
                      "kicked jam's speed", holds=holds,
                evidence=f"jam without collision: {jammed}; speeds spread by more than {e.sweep.jam_speed_spread:g} "
                         f"m/s from t = {onset:g} s; wave {wave if wave is not None else float('nan'):+.1f} km/h, "
                         f"{meta['stops']} stops in the last {e.sweep.window:g} s" + versus)


def config_of(meta: dict) -> Experiment:
    """The typed experiment of a stored table's metadata."""
    from .config import from_dict

    return from_dict(meta["config"])


CLAIMS.update(ext10=_ext10, ext11_hold=_ext11_hold, ext11_degrade=_ext11_degrade, ext12=_ext12,
              ext13=_ext13)
REFERENCES["ext13"] = ("ext07_idm",)


# --- ext14-ext15: one controlled vehicle dissipating the jam (docs/results.md) -----------------------------------

STERN_STD_REDUCTION = 0.8  # Stern et al. (2018): the speed standard deviation fell by about 80 % once the AV engaged
ABOUT = 0.1  # "about": within 10 percentage points
JAMMED_STD = 0.5  # [m/s]: the ring counts as jammed before t_on where its mean speed std exceeds this


def _throughput_step(e: Experiment) -> float:
    """The throughput's resolution [veh/h]: one vehicle more or less past the point in the window."""
    return 3600.0 / e.sweep.window


def dampening_evidence(meta: dict) -> str:
    """Before -> after, the readings a wave-dampening study reports."""
    b, a = (lambda k: meta[f"before_{k}"]), (lambda k: meta[f"after_{k}"])
    return (f"speed std {b('speed_std'):.2f} -> {a('speed_std'):.2f} m/s ({meta['speed_std_reduction']:.0%} less), "
            f"braking events {b('braking_events_per_vehicle_hour'):.1f} -> {a('braking_events_per_vehicle_hour'):.1f} "
            f"per vehicle-h, mean speed {b('mean_speed'):.2f} -> {a('mean_speed'):.2f} m/s, throughput "
            f"{b('throughput_veh_h'):.0f} -> {a('throughput_veh_h'):.0f} veh/h, positive work "
            f"{b('positive_work_j_kg_km'):.0f} -> {a('positive_work_j_kg_km'):.0f} J/(kg km)")


def _stern_controller(e: Experiment, meta: dict, controller: str) -> dict:
    """ext14a, ext14c: one of Stern et al.'s controllers engaging in the formed jam: their ~80 % cut of the speed
    standard deviation, braking events (nearly) gone, throughput kept."""
    if meta["collided"] or "before_speed_std" not in meta:
        return dict(claim=f"a {controller} dissipates the jam", holds=False,
                    evidence=f"collision at t = {meta['collision_time']} s: no readings")
    jammed = meta["before_speed_std"] > JAMMED_STD
    cut = meta["speed_std_reduction"]
    braking = meta["after_braking_events_per_vehicle_hour"] <= 0.1 * meta["before_braking_events_per_vehicle_hour"]
    flow = meta["after_throughput_veh_h"] >= meta["before_throughput_veh_h"] - _throughput_step(e)
    return dict(claim=f"(after Stern et al. 2018) one {controller} engaging in the formed jam cuts the ring's speed "
                      f"standard deviation by about {STERN_STD_REDUCTION:.0%}, as in their field experiment, nearly "
                      "ends the braking events and keeps the throughput",
                holds=bool(jammed and abs(cut - STERN_STD_REDUCTION) <= ABOUT and braking and flow),
                evidence=f"jammed before t_on (speed std > {JAMMED_STD:g} m/s): {jammed}; " + dampening_evidence(meta)
                         + f" (throughput resolution {_throughput_step(e):.0f} veh/h)")


def _ext14_follower_stopper(e: Experiment, t: pd.DataFrame, meta: dict) -> dict:
    """ext14a: the FollowerStopper."""
    return _stern_controller(e, meta, "FollowerStopper")


def _ext14_pi_saturation(e: Experiment, t: pd.DataFrame, meta: dict) -> dict:
    """ext14c: the PI controller with saturation."""
    return _stern_controller(e, meta, "PI controller with saturation")


STERN_CONTROLLERS = {"ext14_follower_stopper": "FollowerStopper", "ext14_pi_saturation": "PI with saturation"}


def _ext14_davis(e: Experiment, t: pd.DataFrame, meta: dict, others: dict) -> dict:
    """ext14b: ext08's Davis vehicle damps the same jam too, by less than either of Stern et al.'s controllers
    from the same state; open without their tables."""
    if meta["collided"] or "before_speed_std" not in meta:
        return dict(claim="Davis's vehicle damps the jam", holds=False, evidence="collision: no readings")
    cut = meta["speed_std_reduction"]
    damps = meta["before_speed_std"] > JAMMED_STD and cut > 0.3
    if any(others.get(name) is None for name in STERN_CONTROLLERS):
        holds, versus = None, " (compare with ext14a and ext14c in the README)"
    else:
        refs = {label: others[name][1] for name, label in STERN_CONTROLLERS.items()}
        same_start = all(r["before_speed_std"] == meta["before_speed_std"] for r in refs.values())
        holds = damps and same_start and all(cut < r["speed_std_reduction"] for r in refs.values())
        versus = f"; from the same state at t_on ({same_start}): " + ", ".join(
            f"{label} {r['speed_std_reduction']:.0%} less" for label, r in refs.items())
    return dict(claim="ext08's Davis vehicle (h = 8 s) also damps the jam, by more than 30 % but less than either of "
                      "Stern et al.'s controllers", holds=holds, evidence=dampening_evidence(meta) + versus)


def _ext15(e: Experiment, t: pd.DataFrame, meta: dict) -> dict:
    """ext15: each controlled vehicle more lowers the last window's speed std; any count beats the humans alone by
    the FollowerStopper's margin and none loses throughput against them."""
    t = t.sort_values("controlled")
    humans = t[t["controlled"] == 0].iloc[0]
    with_av = t[t["controlled"] > 0]
    falling = bool(np.all(np.diff(t["after_speed_std"].to_numpy()) < 0))
    cut = 1.0 - with_av["after_speed_std"] / humans["after_speed_std"]
    flow = bool((with_av["after_throughput_veh_h"] >= humans["after_throughput_veh_h"] - _throughput_step(e)).all())
    parts = ", ".join(f"{int(r.controlled)}: {r.after_speed_std:.2f} m/s, {r.after_throughput_veh_h:.0f} veh/h"
                      for r in t.itertuples())
    return dict(claim="(after Stern et al. 2018) every controlled vehicle more lowers the ring's speed standard "
                      "deviation; any number of them cuts it by at least 80 % against the humans alone, at no "
                      "cost in throughput",
                holds=bool(not t["collided"].any() and falling and (cut >= STERN_STD_REDUCTION).all() and flow),
                evidence=f"last window, by number of controlled vehicles: {parts}; cut against 0: "
                         + ", ".join(f"{c:.0%}" for c in cut))


CLAIMS.update(ext14_follower_stopper=_ext14_follower_stopper, ext14_pi_saturation=_ext14_pi_saturation,
              ext14_davis=_ext14_davis, ext15=_ext15)
REFERENCES["ext14_davis"] = tuple(STERN_CONTROLLERS)


def verdict(name: str, exp: Experiment, table: pd.DataFrame, meta: dict, others: dict | None = None) -> dict | None:
    """The claim behind a shipped figure, checked on its table; None for an experiment that is not one.
    `others` maps experiment names to their stored (table, meta), for the claims in REFERENCES (without the
    table a claim compares with, its verdict is open: holds None)."""
    if name not in CLAIMS:
        return None
    if name in REFERENCES:
        out = CLAIMS[name](exp, table, meta, {r: (others or {}).get(r) for r in REFERENCES[name]})
    else:
        out = CLAIMS[name](exp, table, meta)
    return dict(out, holds=None if out["holds"] is None else bool(out["holds"]))


# --- ext16-ext17: calibration (docs/calibration.md) --------------------------------------------------------------

# ext16's synthetic trace (examples/ext16_trace.py makes it from these): the followers' IDM parameters and the
# measurement noise of each position [m] and speed [m/s].
EXT16_TRUTH = dict(a_idm=1.2, b_idm=1.8, T=1.3, s0=2.5, v0=28.0, delta=4.0)
EXT16_SIGMA_POSITION, EXT16_SIGMA_SPEED = 0.1, 0.05
EXT16_RECOVERED = 0.01  # the IDM fit's parameters within this share of the truth
EXT16_MISFIT = 5.0  # a misspecified law's gap RMSE is more than this many times the noise floor
EXT16_OTHERS = {"ext16_davis": "davis", "ext16_cacc": "cacc", "ext16_ovm": "ovm"}


def _gap_noise_floor() -> float:
    """The RMSE of the gap a perfect fit leaves: two positions' independent noise, sqrt(2) sigma [m]."""
    return float(np.sqrt(2.0) * EXT16_SIGMA_POSITION)


def _ext16_idm(e: Experiment, t: pd.DataFrame, meta: dict, others: dict) -> dict:
    """ext16 (idm): the law that made the trace recovers its parameters, fits down to the noise floor, and fits the
    held-back part better than every misspecified law; open without their tables."""
    truth = {n: EXT16_TRUTH[n] for n in meta["parameters"]}
    errors = {n: meta["parameters"][n] / truth[n] - 1.0 for n in truth}
    recovered = all(abs(x) <= EXT16_RECOVERED for x in errors.values())
    floor = _gap_noise_floor()
    at_floor = meta["rmse_gap"] <= 1.05 * floor
    mine = meta["validation"]["rmse_gap"]
    evidence = (", ".join(f"{n} {meta['parameters'][n]:.4g} (truth {truth[n]:g}, {errors[n]:+.2%})" for n in truth)
                + f"; RMSE gap {meta['rmse_gap']:.3f} m against the noise floor {floor:.3f} m; validation "
                  f"{mine:.3f} m")
    if any(others.get(name) is None for name in EXT16_OTHERS):
        holds, versus = None, " (compare with the other ext16 fits in the README)"
    else:
        theirs = {law: others[name][1]["validation"]["rmse_gap"] for name, law in EXT16_OTHERS.items()}
        holds = recovered and at_floor and all(mine < v for v in theirs.values())
        versus = "; the others' validation: " + ", ".join(f"{law} {v:.2f} m" for law, v in theirs.items())
    return dict(claim=f"fitted to its own synthetic trace, IDM recovers every fitted parameter within "
                      f"{EXT16_RECOVERED:.0%}, fits down to the measurement noise, and predicts the held-back 30 % "
                      "better than davis, cacc and ovm", holds=holds, evidence=evidence + versus)


def _ext16_misfit(e: Experiment, t: pd.DataFrame, meta: dict) -> dict:
    """ext16 (davis, cacc, ovm): a law that did not make the trace cannot fit it to the noise."""
    floor = _gap_noise_floor()
    ratio = meta["rmse_gap"] / floor
    return dict(claim=f"{e.model.law} cannot reproduce the IDM trace: its best gap RMSE exceeds {EXT16_MISFIT:g} "
                      "times the measurement noise",
                holds=bool(ratio > EXT16_MISFIT),
                evidence=", ".join(f"{n} = {v:.4g}" for n, v in meta["parameters"].items())
                + f"; RMSE gap {meta['rmse_gap']:.2f} m = {ratio:.1f} x the noise floor {floor:.3f} m; validation "
                  f"{meta['validation']['rmse_gap']:.2f} m")


def _ext17(e: Experiment, t: pd.DataFrame, meta: dict) -> dict:
    """ext17: parameters within the searched ranges bring IDM's wave to Sugiyama's speed."""
    got = (meta.get("readings") or {}).get("wave_speed_kmh")
    inside = all(lo <= meta["parameters"][n] <= hi for n, (lo, hi) in meta["bounds"].items())
    fitted = ", ".join(f"{n} = {v:.3g}" for n, v in meta["parameters"].items())
    return dict(claim=f"within the searched ranges IDM's jam travels backwards at Sugiyama et al.'s "
                      f"{SUGIYAMA_WAVE_KMH:g} km/h (within {meta['tolerance']:g} km/h)",
                holds=bool(meta["reached"] and inside and meta["targets"]["wave_speed_kmh"] == -SUGIYAMA_WAVE_KMH),
                evidence=(f"{fitted}: wave speed {got:+.2f} km/h" if got is not None else f"{fitted}: no wave")
                + f"; the ring's uniform flow {meta['ring']['flow_speed'] * 3.6:.1f} km/h")


CLAIMS.update(ext16_idm=_ext16_idm, ext16_davis=_ext16_misfit, ext16_cacc=_ext16_misfit, ext16_ovm=_ext16_misfit,
              ext17=_ext17)
REFERENCES["ext16_idm"] = tuple(EXT16_OTHERS)


# --- ext18-ext20: measured platoons (docs/platoons.md) -----------------------------------------------------------


def _verdicts(cars: list[dict]) -> dict:
    """How many cars' best-ranked fits the data find string stable, unstable, or leave undetermined."""
    words = [{True: "stable", False: "unstable"}.get(c["string_stable"], str(c["string_stable"])) for c in cars]
    return {w: words.count(w) for w in ("stable", "unstable", "undetermined", "None") if words.count(w)}


def _ext18(e: Experiment, t: pd.DataFrame, meta: dict) -> dict:
    """ext18: the field's findings that commercial ACC is string unstable (Gunter et al. 2021, seven of seven cars)
    and amplifies below 0.5 Hz (Li et al., from empirical transfer functions), tested car by car: by the fits the
    data decide, and by each car's empirical transfer from its recorded leader; open where neither decides."""
    counts = _verdicts(meta["cars"])
    data = [str((c.get("data") or {}).get("amplifies", "undetermined")).lower() for c in meta["cars"]]
    decided = counts.get("stable", 0) + counts.get("unstable", 0) + data.count("true") + data.count("false")
    stable = counts.get("stable", 0) + data.count("false")
    each = "; ".join(f"car {c['number']} {c['label']}: {c['law']} {c['string_stable']} (peak gain "
                     f"{c['peak_gain']:.3f}), data {d}" for c, d in zip(meta["cars"], data))
    return dict(claim="commercial ACC cars are string unstable (Gunter et al. 2021) and amplify below 0.5 Hz (Li et "
                      "al.): no car is found stable, by its fit where the data decide it or by its empirical transfer",
                holds=None if decided == 0 else stable == 0,
                evidence=f"fits: {', '.join(f'{n} {w}' for w, n in counts.items())}; data: {data.count('true')} "
                         f"amplify, {data.count('false')} attenuate, {data.count('undetermined')} undetermined, of "
                         f"{len(meta['cars'])} cars (laws ranked by the {meta['ranked_by']}): {each}")


# ext19: the recorded speed oscillation grows along the platoon at least this much (the README's part12 finding:
# the target car within 8.1-8.2 m/s, the 11th car over 4.8-15.6 m/s), and the replay of the fitted platoon keeps at
# least this share of that growth (last car's RMS deviation over the first follower's).
EXT19_GROWTH = 5.0
EXT19_REPLAYED = 0.5


def _ext19(e: Experiment, t: pd.DataFrame, meta: dict) -> dict:
    """ext19: the wave grows inside the platoon, and the fitted platoon, replayed behind the recorded first car,
    grows it too."""
    o = meta["oscillation"]
    recorded = o["recorded_rms"][-1] / o["recorded_rms"][1]
    replayed = o["replayed_rms"][-1] / o["replayed_rms"][1]
    linear = o["predicted_rms"][-1] / o["predicted_rms"][1]
    return dict(claim=f"the speed oscillation grows along the platoon (last over first follower >= "
                      f"{EXT19_GROWTH:g}), and the replayed fits keep at least {EXT19_REPLAYED:.0%} of that growth",
                holds=bool(recorded >= EXT19_GROWTH and replayed >= EXT19_REPLAYED * recorded),
                evidence=f"RMS speed deviation car {o['numbers'][1]} -> {o['numbers'][-1]}: recorded "
                         f"{o['recorded_rms'][1]:.3f} -> {o['recorded_rms'][-1]:.3f} m/s (x{recorded:.2f}), replayed "
                         f"{o['replayed_rms'][1]:.3f} -> {o['replayed_rms'][-1]:.3f} (x{replayed:.2f}), product of "
                         f"the fitted |G| at {o['dominant_hz']:.3g} Hz x{linear:.2f}; the leader's "
                         f"{o['recorded_rms'][0]:.3f} m/s; replay from t = {meta['replay']['t_start']:g} s")


# ext20: a closed ring of the fitted drivers makes the recorded wave where its mean speed is within this share of
# the recording's and its speed standard deviation within this share (both over the same time).
EXT20_MEAN = 0.10
EXT20_STD = 0.5


def _ext20(e: Experiment, t: pd.DataFrame, meta: dict) -> dict:
    """ext20: the humans fitted one by one, put back on the closed ring (without the controller, with or without
    noise), make the recorded wave: some ring's mean speed and speed spread both near the recording's."""
    rec = meta["rings"][0]["recording"]
    humans = [r for r in meta["rings"] if r["setting"] == meta["rings"][0]["setting"]]

    def near(r):
        got = r["closed_ring"]
        return (r["collisions"] == 0 and abs(got["mean_speed"] / rec["mean_speed"] - 1) <= EXT20_MEAN
                and abs(got["speed_std"] / rec["speed_std"] - 1) <= EXT20_STD)

    def said(r):
        got, se = r["closed_ring"], r["closed_ring_se"] or {}
        def plus(k):
            """The ensemble's standard error, where the ring is noisy."""
            return f" +- {se[k]:.2f}" if se.get(k) is not None else ""

        return (f"{r['setting']}, noise {r['sigma_a']:g}: mean {got['mean_speed']:.2f}{plus('mean_speed')} m/s, std "
                f"{got['speed_std']:.2f}{plus('speed_std')} m/s, {r['collisions']} collided")

    return dict(claim=f"the drivers fitted one by one make the recorded wave on the closed ring: mean speed within "
                      f"{EXT20_MEAN:.0%} and speed spread within {EXT20_STD:.0%} of the recording's",
                holds=any(near(r) for r in humans),
                evidence=f"recorded mean {rec['mean_speed']:.2f} m/s, std {rec['speed_std']:.2f} m/s over "
                         f"{meta['duration']:.0f} s from t = {meta['start']:g} s; "
                         + "; ".join(said(r) for r in meta["rings"]))


CLAIMS.update(ext18_short=_ext18, ext18_medium=_ext18, ext18_long=_ext18, ext19=_ext19, ext20=_ext20)
