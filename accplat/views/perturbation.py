"""Figs. 9-10: velocity (and acceleration) against time of the chosen vehicles of one perturbed platoon."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ..config import Experiment
from .common import Recorded, new_figure, save_captioned

if TYPE_CHECKING:  # pandas and matplotlib are imported where a figure is drawn
    import pandas as pd


def draw(exp: Experiment, table: pd.DataFrame, meta: dict, out: Path) -> None:
    """`panels`: v and a of each vehicle drawn, with +-a_max; `offset`: the speeds stacked."""
    from matplotlib.figure import Figure

    sw = exp.sweep
    vehicles = [int(v) for v in sw.plot_vehicles]
    a_max = exp.model.a_max
    summary = table.groupby("vehicle").first()
    if sw.style == "panels":
        fig = Figure(figsize=(7.2, 2.3 * len(vehicles) + 1.6))
        axes = fig.subplots(len(vehicles), 1, sharex=True)
        axes = np.atleast_1d(axes)
        fig.subplots_adjust(bottom=0.2, top=0.93, left=0.1, right=0.9, hspace=0.25)
        for ax, n in zip(axes, vehicles):
            sub = table[table["vehicle"] == n]
            ax.plot(sub["t"], sub["v"], color="tab:blue")
            ax.set_ylabel("v [m/s]", color="tab:blue")
            ax2 = ax.twinx()
            ax2.plot(sub["t"], sub["a"], color="tab:red")
            ax2.axhline(a_max, color="tab:red", lw=0.5, ls=":")
            ax2.axhline(-a_max, color="tab:red", lw=0.5, ls=":")
            ax2.set_ylabel(r"a [m/s$^2$]", color="tab:red")
            reach = "reaches" if summary.loc[n, "reaches_a_max"] else "stays below"
            ax.set_title(f"vehicle {n}: peak |a| = {summary.loc[n, 'peak_abs_a']:.6f} m/s² ({reach} a_max)", fontsize=8)
        axes[-1].set_xlabel("t [s]")
    else:
        fig, ax = new_figure(6.0)
        for i, n in enumerate(vehicles):
            sub = table[table["vehicle"] == n]
            ax.plot(sub["t"], sub["v"] + i * sw.offset, label=f"vehicle {n} (+{i * sw.offset:g} m/s), "
                    f"max |v - v0| = {summary.loc[n, 'max_abs_dv']:.2f} m/s")
        ax.set_xlabel("t [s]")
        ax.set_ylabel("v [m/s], offset")
        ax.legend(fontsize=7)
    above, below = meta.get("critical_v1_above"), meta.get("critical_v1_below")
    crit = (f"Critical v_1 (first collision, bisected to {meta.get('critical_resolution', 0):g} m/s): "
            f"{above:.2f} m/s above, {below:.2f} m/s below." if above and below else "")
    fig.suptitle(exp.title, fontsize=10)
    save_captioned(fig, exp.caption + " " + crit, meta["hash"], out)


def record(exp: Experiment, table: pd.DataFrame, meta: dict) -> Recorded:
    """The perturbed run itself."""
    p = exp.perturbation
    return Recorded([(f"vehicle {p.vehicle}: dx={p.dx:g} m, dv={p.dv:g} m/s", exp.model, p)], every=exp.sweep.every,
                    saturation=True)
