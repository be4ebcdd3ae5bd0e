"""Fig. 3: vehicle 1 at t0 behind a braking leader, closed forms (Eqs. 4.15, 4.17 corrected, 4.24) and kernel."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ..config import Experiment
from .common import Recorded, finish, label, new_figure

if TYPE_CHECKING:  # pandas and matplotlib are imported where a figure is drawn
    import pandas as pd


def draw(exp: Experiment, table: pd.DataFrame, meta: dict, out: Path) -> None:
    """H(t0), v(t0) and the Eq. 4.24 bound against alpha, closed forms as lines and the kernel as markers."""
    fig, ax = new_figure()
    a = table["alpha"]
    ax.plot(a, table["H_t0_closed"], color="tab:red", label=r"$H(t_0)$, Eq. 4.15")
    ax.plot(a, table["v_t0_closed"], color="tab:green", label=r"$v(t_0)$, Eq. 4.17 corrected (README)")
    ax.plot(a, table["v_bound_closed"], color="0.5", label=r"$\alpha H(t_0)/(h\gamma)$, Eq. 4.24")
    ax.plot(a, table["k_min"], color="tab:blue", label=r"$k_{min}(\alpha)$")
    ax.plot(a, table["H_t0_sim"], "o", mfc="none", color="tab:red", ms=4, label=r"$H(t_0)$, kernel")
    ax.plot(a, table["v_t0_sim"], "^", mfc="none", color="tab:green", ms=4, label=r"$v(t_0)$, kernel")
    hit = table["vehicle1_collided_sim"].to_numpy()
    if hit.any():
        ax.plot(a[hit], np.zeros(hit.sum()), "x", color="k", ms=5, label="kernel: vehicle 1 collides")
    ax.axhline(0, color="k", lw=0.5)
    ax.set_xlabel(label("alpha"))
    ax.set_ylabel("m, m/s, 1/s")
    ax.set_xlim(a.min(), a.max())
    ax.legend(fontsize=7, loc="lower right", ncol=2)
    finish(fig, ax, exp, meta, out, "")


def record(exp: Experiment, table: pd.DataFrame, meta: dict) -> Recorded:
    """Three runs at k = k_min, near alpha = 0.5, 1 and 2."""
    runs = []
    for target in (0.5, 1.0, 2.0):
        row = table.iloc[int(np.argmin(np.abs(table["alpha"] - target)))]
        runs.append((f"alpha={row['alpha']:.3f},k=k_min={row['k_min']:.4f}",
                     dataclasses.replace(exp.model, alpha=float(row["alpha"]), k=float(row["k_min"])), None))
    return Recorded(runs, saturation=True)  # Fig. 3 is about vehicle 1 braking at -a_max
