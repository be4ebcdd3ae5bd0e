"""Fig. 11: the region of (dx, dv) of vehicle 1 with no collision and a recovered platoon, per variant, by
bisection along rays from the origin in the plane scaled by (x_scale, v_scale)."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from .. import ensemble, search
from ..config import ConfigError, Experiment, Model, Perturbation, integer, number, numbers
from .common import Ensemble, Progress, check_members, deterministic, no_progress, unsafe

if TYPE_CHECKING:  # pandas is imported where a table is built: resolving a config never loads it
    import pandas as pd


@dataclass(frozen=True)
class Sweep(Ensemble):
    """Fig. 11: the region of (dx, dv) of vehicle 1 with no collision and a recovered platoon, per variant,
    by bisection along rays from the origin in the plane scaled by (x_scale, v_scale)."""

    rays: int = integer(72, ge=4, le=10000)
    x_scale: float = number(20.0, gt=0.0, le=1e4, doc="dx [m] that counts as one unit along a ray")
    v_scale: float = number(10.0, gt=0.0, le=1e4, doc="dv [m/s] that counts as one unit along a ray")
    r_max: float = number(3.0, gt=0.0, le=100.0, doc="largest radius searched (scaled units)")
    scan_points: int = integer(12, ge=2, le=1000, doc="coarse scan points per ray before bisection")
    resolution: float = number(0.005, gt=0.0, le=10.0, doc="bisection resolution of the radius (scaled units)")
    recover_tol: float = number(0.01, gt=0.0, le=100.0, doc="stable motion: final |v - v0| below this [m/s]")
    variant_tau: tuple = numbers((0.0, 0.3), ge=0.0, le=100.0)
    variant_td: tuple = numbers((0.0, 0.3), ge=0.0, le=100.0)
    variant_xi: tuple = numbers((0.0, 0.75), ge=-0.99, le=100.0)


def check(exp: Experiment) -> None:
    """One (tau, td, xi) per variant."""
    sw: Sweep = exp.sweep
    if not len(sw.variant_tau) == len(sw.variant_td) == len(sw.variant_xi):
        raise ConfigError("sweep.variant_tau, variant_td, variant_xi: must have the same length")
    check_members(exp)


def corners(exp: Experiment) -> list[dict]:
    """Each variant, as a general model."""
    sw: Sweep = exp.sweep
    return [dict(model="general", tau=t, td=d, xi=x) for t, d, x in zip(sw.variant_tau, sw.variant_td, sw.variant_xi)]


def planned_runs(exp: Experiment) -> int:
    """Per variant and ray: the scan, and the halvings of one scan step of the longest ray."""
    sw: Sweep = exp.sweep
    steps = search.bisection_steps(sw.r_max / sw.scan_points, sw.resolution) + 1
    return len(sw.variant_tau) * sw.rays * (sw.scan_points + steps) * (sw.members + (sw.members > 1))


def variants(exp: Experiment) -> list[Model]:
    """The experiment's model with each variant's tau, t_d, xi (the general model)."""
    sw: Sweep = exp.sweep
    return [dataclasses.replace(exp.model, model="general", tau=float(t), td=float(d), xi=float(x))
            for t, d, x in zip(sw.variant_tau, sw.variant_td, sw.variant_xi)]


def run(exp: Experiment, progress: Progress = no_progress) -> tuple[pd.DataFrame, dict]:
    """Per variant and ray, the largest perturbation (dx, dv) of vehicle 1 from which the platoon recovers
    (final speeds within recover_tol of v0) without a collision. Scan, then bisect the radius. With members, the
    noiseless region and the quantiles of the members' own radii (r_safe_q05 ...) per variant and ray."""
    sw: Sweep = exp.sweep
    if sw.members > 1:  # the noiseless region, and every member's own boundary on every ray beside it
        table, info = _region(deterministic(exp), progress)
        members, m_info = _region(exp, progress, sw.members)
        r = ensemble.quantile_columns("r_safe", members["r_safe"].to_numpy().reshape(len(table), sw.members))
        for name, col in {"members": sw.members, **r}.items():
            table[name] = col
        return table, dict(info, kernel_runs=info["kernel_runs"] + m_info["kernel_runs"], members=sw.members)
    return _region(exp, progress)


def _region(exp: Experiment, progress: Progress, members: int = 1) -> tuple[pd.DataFrame, dict]:
    """`run`'s region, for every member of every (variant, ray) line: line (variant, ray) * members + member."""
    import pandas as pd
    from .. import executors, simulate  # the numba kernel: loaded when a run starts

    sw: Sweep = exp.sweep
    v0 = exp.leader.v0
    _, a_lead = simulate.leader(exp)
    angles = 2 * np.pi * np.arange(sw.rays) / sw.rays
    ux, uv = np.cos(angles) * sw.x_scale, np.sin(angles) * sw.v_scale
    # a ray may not start vehicle 1 below speed 0
    r_lim = np.where(uv < 0, np.minimum(sw.r_max, v0 / np.maximum(-uv, 1e-300)), sw.r_max)
    models = variants(exp)
    V, A = np.meshgrid(np.arange(len(models)), np.arange(sw.rays), indexing="ij")
    V, A = np.repeat(V.ravel(), members), np.repeat(A.ravel(), members)
    M = np.tile(np.arange(members), len(models) * sw.rays)

    def bad(variant, ray, r, member) -> np.ndarray:
        """Whether each (variant, ray, radius, member) collides, diverges or does not recover."""
        ps = [simulate.platoon(exp, models[v], Perturbation(vehicle=1, dx=float(rr * ux[a]), dv=float(rr * uv[a])),
                               member=int(m)) for v, a, rr, m in zip(variant, ray, r, member)]
        res = executors.run_batch(ps, a_lead, exp.numerics, stop_at_collision=True)
        unrecovered = np.abs(res["final_speed"] - v0).max(axis=1) > sw.recover_tol
        return unsafe(res) | unrecovered

    frac = np.linspace(0, 1, sw.scan_points + 1)[1:]
    radii = r_lim[A][:, None] * frac[None, :]
    scan = bad(np.repeat(V, frac.size), np.repeat(A, frac.size), radii.ravel(),
               np.repeat(M, frac.size)).reshape(radii.shape)
    runs = scan.size
    progress(1, 2)
    j, monotone = search.first_failure(scan)
    has = j >= 0
    monotone &= has  # a ray with no failure up to r_lim has no boundary to be monotone about
    j = np.where(has, j, frac.size - 1)
    lines = np.arange(radii.shape[0])
    # the origin (no perturbation) is the safe end of a ray that fails at its first scan point
    lo = np.where(has, np.where(j > 0, radii[lines, np.maximum(j - 1, 0)], 0.0), radii[:, -1])
    hi = np.where(has, radii[lines, j], np.nan)
    lo, hi, bisect_runs = search.bisect(lo, hi, lambda act, mid: bad(V[act], A[act], mid, M[act]),
                                        resolution=sw.resolution)
    runs += bisect_runs
    progress(2, 2)
    r = np.where(has, (lo + hi) / 2, lo)
    table = pd.DataFrame({
        "variant": V,
        "tau": [models[v].tau for v in V], "td": [models[v].td for v in V], "xi": [models[v].xi for v in V],
        "angle": angles[A], "r_safe": lo, "r_unsafe": hi, "status": np.where(has, "boundary", "beyond_search"),
        "monotone": monotone, "dx": r * ux[A], "dv": r * uv[A],
    })
    return table, dict(kernel_runs=int(runs), resolution=sw.resolution)
