"""ext05: what reaches the last vehicle of a platoon of human drivers as the share of ACC vehicles grows."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING


from ..config import Experiment
from ..kinds.acc_share import placed
from .common import Recorded, finish, new_figure

if TYPE_CHECKING:  # pandas and matplotlib are imported where a figure is drawn
    import pandas as pd


def draw(exp: Experiment, table: pd.DataFrame, meta: dict, out: Path) -> None:
    """The last vehicle's peak |a|, speed range and smallest headway (and the platoon's) against the ACC share."""
    t = table.sort_values("acc_share")
    share = 100 * t["acc_share"]
    fig, ax = new_figure()
    ax.plot(share, t["last_peak_abs_a"], "-o", color="tab:red", label="last vehicle: peak |a| [m/s²]")
    ax.plot(share, t["last_speed_range"], "-s", color="tab:blue", label="last vehicle: speed range [m/s]")
    ax.plot(share, t["last_headway_dip"], "--^", color="tab:green",
            label="last vehicle: headway dip below equilibrium [m]")
    for s, row in zip(share, t.itertuples()):
        if row.collided:
            ax.annotate(f"collision (vehicle {row.collision_vehicle})", (s, row.last_peak_abs_a), fontsize=7)
    ax.set_xlabel("share of ACC vehicles [%]")
    ax.set_ylabel("m/s², m/s, m")
    ax.set_ylim(bottom=0)
    ax.legend(fontsize=7, loc="upper left")
    finish(fig, ax, exp, meta, out, f"{meta.get('kernel_runs', '?')} kernel runs.")


def record(exp: Experiment, table: pd.DataFrame, meta: dict) -> Recorded:
    """Every spacing's run, with its own placement of the ACC vehicles."""
    runs = [(f"acc_share={row.acc_share:.2f} (every {row.spacing}th)" if row.spacing else "acc_share=0 (none)",
             exp.model, None, placed(exp, int(row.spacing))) for row in table.itertuples()]
    return Recorded(runs)
