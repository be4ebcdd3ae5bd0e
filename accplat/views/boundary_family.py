"""ext01, ext02: a family of collision boundaries in one plane, one curve per value of the family parameter."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from .. import ensemble, stability
from ..config import Experiment
from ..kinds.boundary_family import COMM_FAMILIES
from .common import Recorded, finish, label, new_figure

if TYPE_CHECKING:  # pandas and matplotlib are imported where a figure is drawn
    import pandas as pd

COLOURS = ("tab:red", "tab:orange", "tab:green", "tab:blue", "tab:purple", "tab:brown")
NAMES = {"b_max": "b_max = {:g} m/s²", "vehicles": "N = {:g}", "kappa": "κ = {:g}", "theta": "θ = {:g} s",
         "loss": "loss = {:g}"}
PER_MEMBER_LINE = ("kappa", "theta")  # families whose members have their own string-stability line


def draw(exp: Experiment, table: pd.DataFrame, meta: dict, out: Path) -> None:
    """Each member's boundary (collisions below it), the string-stability line and, behind a braking leader,
    k_min (Eq. 4.25)."""
    sw, model = exp.sweep, exp.model
    col, row = sw.column, sw.row
    fig, ax = new_figure()
    for i, (value, sub) in enumerate(table.groupby(sw.family, sort=True)):
        x, b, status = sub[col].to_numpy(), sub["boundary"].to_numpy(), sub["status"].to_numpy()
        # a column with no collision has no point: the curve ends where the member's collisions end
        top = np.where(status == "collides_to_row_max", sw.row_max, np.where(status == "no_collision", np.nan, b))
        if "boundary_q50" in sub:  # an ensemble: its members' median boundary, and their 5-95 % band
            top = ensemble.member_boundary(sub, "q50", sw.row_max)
            ax.fill_between(x, ensemble.member_boundary(sub, "q05", sw.row_max),
                            ensemble.member_boundary(sub, "q95", sw.row_max), color=COLOURS[i % len(COLOURS)],
                            alpha=0.2, lw=0)
        ax.plot(x, top, "-s", ms=3, lw=1.2, color=COLOURS[i % len(COLOURS)], label=NAMES[sw.family].format(value))
    x = table[col].to_numpy()
    if sw.family in PER_MEMBER_LINE:  # each member's line, from its law's linear analysis on a fine grid
        for i, value in enumerate(sorted(table[sw.family].unique())):
            m = dataclasses.replace(model, **{sw.family: float(value)})
            cols = np.unique(x)
            line = stability.string_line(m, col, cols, row, np.linspace(sw.row_min, sw.row_max, 81), exp.leader.v0)
            ax.plot(cols, line, color=COLOURS[i % len(COLOURS)], lw=1, ls="--")
        ax.plot([], [], color="k", lw=1, ls="--", label="string stability (dashed, each member's colour)")
    elif (col, row) == ("alpha", "k") and model.law == "davis":  # Davis's line (cacc's: ext04's own lines)
        alpha = np.linspace(x.min(), x.max(), 400)
        ax.plot(alpha, (2 * (1 + model.xi) / model.h - alpha) / 2, color="k", lw=1, ls="--",
                label=r"string stability $\alpha + 2k = 2(1+\xi)/h$")
        if exp.leader.profile == "brake-to-stop":
            ax.plot(alpha, stability.k_min(alpha, model.h), color="k", lw=1, ls=":", label=r"$k_{min}(\alpha)$")
    ax.set_xlim(x.min(), x.max())
    ax.set_ylim(sw.row_min, sw.row_max)
    ax.set_xlabel(label(col))
    ax.set_ylabel(label(row) + " (collisions below each curve)")
    ax.legend(fontsize=7, loc="upper right")
    note = (f"Each curve: the highest {row} with a collision, scan step {sw.scan_step:g}, bisected to "
            f"{sw.resolution:g}; {meta.get('kernel_runs', '?')} kernel runs.")
    finish(fig, ax, exp, meta, out, note)


def record(exp: Experiment, table: pd.DataFrame, meta: dict) -> Recorded:
    """Per member, both sides of its boundary at the column where the members' boundaries differ most; the
    boundary points, one class per member."""
    sw = exp.sweep
    ok = table[table["status"] == "boundary"]
    spread_by_col = ok.groupby(sw.column)["boundary"].agg(lambda b: b.max() - b.min())
    runs = []
    if len(spread_by_col) and sw.family not in COMM_FAMILIES:  # a [comm] family: its runs are the members' own
        at = float(spread_by_col.idxmax())
        for value, sub in ok[np.isclose(ok[sw.column], at)].groupby(sw.family, sort=True):
            r = sub.iloc[0]
            fam = int(value) if sw.family == "vehicles" else float(value)
            for side, c in (("collision", f"{sw.row}_collision"), ("safe", f"{sw.row}_safe")):
                values = {sw.column: float(r[sw.column]), sw.row: float(r[c]), sw.family: fam}
                text = ",".join(f"{k}={v:.4g}" for k, v in values.items()) + f" ({side})"
                runs.append((text, dataclasses.replace(exp.model, **values), None))
    members = sorted(table[sw.family].unique())[:5]
    pts = ok[ok[sw.family].isin(members)]
    return Recorded(runs, dict(x=pts[sw.column].to_numpy(), y=pts["boundary"].to_numpy(),
                               verdict=np.searchsorted(members, pts[sw.family].to_numpy()), x_label=sw.column,
                               y_label=f"{sw.row} boundary", classes=[NAMES[sw.family].format(v) for v in members]))
