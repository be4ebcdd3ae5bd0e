"""ext15: the ring's speed standard deviation and throughput against the number of controlled vehicles."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

from ..config import Experiment
from ..kinds.av_count import placed
from .common import Recorded, finish, new_figure

if TYPE_CHECKING:  # pandas and matplotlib are imported where a figure is drawn
    import pandas as pd


def draw(exp: Experiment, table: pd.DataFrame, meta: dict, out: Path) -> None:
    """The mean speed standard deviation (left axis) and the throughput (right axis), before t_on (dashed) and over
    the last window (solid), against the number of controlled vehicles."""
    t = table.sort_values("controlled")
    fig, ax = new_figure()
    fig.subplots_adjust(right=0.88)  # room for the right axis' label
    right = ax.twinx()
    n = t["controlled"]
    for when, style in (("before", "--"), ("after", "-")):
        label = "before t_on" if when == "before" else "last window"
        ax.plot(n, t[f"{when}_speed_std"], style + "o", color="tab:red", label=f"speed std, {label}")
        right.plot(n, t[f"{when}_throughput_veh_h"], style + "s", color="tab:blue", label=f"throughput, {label}")
    ax.set_xlabel("controlled vehicles on the ring")
    ax.set_ylabel("mean speed standard deviation [m/s]", color="tab:red")
    right.set_ylabel("throughput [vehicles/h]", color="tab:blue")
    ax.set_ylim(bottom=0)
    ax.set_xticks(list(n))
    lines = ax.get_lines() + right.get_lines()
    ax.legend(lines, [line.get_label() for line in lines], fontsize=7, loc="center right")
    finish(fig, ax, exp, meta, out, f"{meta.get('kernel_runs', '?')} kernel runs; the controllers engage at "
                                    f"t_on = {meta.get('engage_at', float('nan')):g} s.")


def record(exp: Experiment, table: pd.DataFrame, meta: dict) -> Recorded:
    """Every count's run, with its own placement of the controlled vehicles."""
    runs = [(f"controlled={int(row.controlled)}", exp.model, None, placed(exp, int(row.controlled)))
            for row in table.itertuples()]
    return Recorded(runs)
