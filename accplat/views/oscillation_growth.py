"""ext12: the speed standard deviation against the position in the platoon, one line per law."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

from ..config import Experiment
from .common import Recorded, finish, new_figure

if TYPE_CHECKING:  # pandas and matplotlib are imported where a figure is drawn
    import pandas as pd


def draw(exp: Experiment, table: pd.DataFrame, meta: dict, out: Path) -> None:
    """Per law: the members' mean speed standard deviation per follower, with +-2 standard errors."""
    fig, ax = new_figure()
    for law, t in table.groupby("law", sort=False):
        ax.errorbar(t["vehicle"], t["speed_std"], yerr=2 * t["speed_std_se"], marker="o", ms=3, capsize=2,
                    label=f"{law} ({int(meta.get('members', 0))} members, ±2 s.e.)")
    ax.set_xlabel("vehicle (1 = behind the leader)")
    ax.set_ylabel("speed standard deviation, second half [m/s]")
    ax.set_ylim(bottom=0)
    ax.legend(fontsize=8, loc="upper left")
    finish(fig, ax, exp, meta, out, f"{meta.get('kernel_runs', '?')} runs; {meta.get('runs_collided', 0)} collided.")


def record(exp: Experiment, table: pd.DataFrame, meta: dict) -> Recorded:
    """Member 0 of the experiment's platoon."""
    return Recorded([(exp.model.law, exp.model, None)])
