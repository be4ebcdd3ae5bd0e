"""Fig. 11: the (dx, dv) boundary of recoverable, collision-free perturbations, one curve per variant."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ..config import Experiment, Perturbation
from ..kinds.perturbation_region import variants
from .common import Recorded, finish, new_figure

if TYPE_CHECKING:  # pandas and matplotlib are imported where a figure is drawn
    import pandas as pd

COLOURS = ["tab:blue", "tab:red", "tab:green", "tab:purple"]


def draw(exp: Experiment, table: pd.DataFrame, meta: dict, out: Path) -> None:
    """One closed curve per variant through the bisected radii."""
    fig, ax = new_figure(6.0)
    for v, sub in table.groupby("variant"):
        sub = sub.sort_values("angle")
        first = sub.iloc[0]
        text = (f"tau = {first['tau']:g} s, t_d = {first['td']:g} s, xi = {first['xi']:g}"
                + (" (instantaneous)" if first["tau"] == first["td"] == 0 else ""))
        ax.plot(np.r_[sub["dx"], sub["dx"].iloc[:1]], np.r_[sub["dv"], sub["dv"].iloc[:1]], "-o", ms=2,
                color=COLOURS[int(v) % len(COLOURS)], label=text)
    ax.axhline(0, color="k", lw=0.4)
    ax.axvline(0, color="k", lw=0.4)
    ax.set_xlabel(r"$\Delta x$ of vehicle 1 [m] (> 0: moved forward, towards the leader)")
    ax.set_ylabel(r"$\Delta v$ of vehicle 1 [m/s]")
    ax.legend(fontsize=7)
    note = (f"Radius bisected to {meta.get('resolution', 0):g} (scaled units); "
            f"{meta.get('kernel_runs', '?')} kernel runs.")
    finish(fig, ax, exp, meta, out, note)


def record(exp: Experiment, table: pd.DataFrame, meta: dict) -> Recorded:
    """Per variant, just inside and just outside the boundary along the dx and dv axes; the boundary points."""
    sw = exp.sweep
    models = variants(exp)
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
    return Recorded(runs, pts)
