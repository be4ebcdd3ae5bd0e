"""Figs. 2 and 4: the collision region and its bisected boundary in the column-row plane."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from .. import ensemble, stability
from ..config import Experiment
from .common import Recorded, finish, label, new_figure, spread

if TYPE_CHECKING:  # pandas and matplotlib are imported where a figure is drawn
    import pandas as pd


def draw(exp: Experiment, table: pd.DataFrame, meta: dict, out: Path) -> None:
    """Collision / no-collision bands, the boundary squares, and (alpha-k plane) the string-stability line and,
    behind a braking leader, k_min(alpha) (Eq. 4.25)."""
    sw, model = exp.sweep, exp.model
    col, row = sw.column, sw.row
    fig, ax = new_figure()
    x = table[col].to_numpy()
    b = table["boundary"].to_numpy()
    status = table["status"].to_numpy()
    lo, hi = sw.row_min, sw.row_max
    top = np.where(status == "collides_to_row_max", hi, np.where(status == "no_collision", lo, b))
    ax.fill_between(x, lo, top, color="#f4b6b6", step=None, label="collision (H ≤ threshold)")
    ax.fill_between(x, top, hi, color="0.85", label="no collision")
    ok = status == "boundary"
    if "boundary_q50" in table:  # an ensemble: its members' boundaries (a member colliding to row_max counts there)
        top_q = {q: ensemble.member_boundary(table, q, hi) for q in ("q05", "q50", "q95")}
        ax.fill_between(x, top_q["q05"], top_q["q95"], color="tab:orange", alpha=0.35, lw=0,
                        label=f"members' boundaries, 5-95 % ({int(table['members'].iloc[0])} members)")
        ax.plot(x, top_q["q50"], "-o", color="tab:orange", ms=3, lw=1.2, label="members' median boundary")
    label_b = "deterministic boundary (no noise)" if "boundary_q50" in table else "simulated boundary"
    ax.plot(x[ok], b[ok], "s", color="tab:red", ms=4, label=f"{label_b} (±{sw.resolution / 2:g} in {row})")
    if (col, row) == ("alpha", "k"):
        alpha = np.linspace(x.min(), x.max(), 400)
        ax.plot(alpha, (2 * (1 + model.xi) / model.h - alpha) / 2, color="tab:blue", lw=1.5,
                label=r"string stability $\alpha + 2k = 2(1+\xi)/h$")
        if exp.leader.profile == "brake-to-stop":
            ax.plot(alpha, stability.k_min(alpha, model.h), color="k", lw=1.5, label=r"$k_{min}(\alpha)$")
    ax.set_xlim(x.min(), x.max())
    ax.set_ylim(lo, hi)
    ax.set_xlabel(label(col))
    ax.set_ylabel(label(row))
    ax.legend(fontsize=7, loc="upper right")
    nonmono = int((~table["monotone"]).sum())
    note = (f"Boundary: scan step {sw.scan_step:g}, bisected to {sw.resolution:g}; "
            f"{meta.get('kernel_runs', '?')} kernel runs; {nonmono} column(s) non-monotone.")
    finish(fig, ax, exp, meta, out, note)


def record(exp: Experiment, table: pd.DataFrame, meta: dict) -> Recorded:
    """Both sides of the boundary at up to three columns; the map of collision and safe points."""
    sw = exp.sweep
    ok = table[table["status"] == "boundary"].reset_index(drop=True)
    runs = []
    for i in spread(len(ok)):
        row = ok.iloc[i]
        for side, col in (("collision", f"{sw.row}_collision"), ("safe", f"{sw.row}_safe")):
            values = {sw.column: float(row[sw.column]), sw.row: float(row[col])}
            text = ",".join(f"{k}={v:.4f}" for k, v in values.items()) + f" ({side})"
            runs.append((text, dataclasses.replace(exp.model, **values), None))
    pts = dict(x=np.r_[ok[sw.column], ok[sw.column]], y=np.r_[ok[f"{sw.row}_collision"], ok[f"{sw.row}_safe"]],
               verdict=np.r_[np.ones(len(ok), bool), np.zeros(len(ok), bool)], x_label=sw.column, y_label=sw.row,
               classes=[f"lowest {sw.row} found safe", f"highest {sw.row} found to collide"])
    return Recorded(runs, pts)
