"""ext06, ext08, ext09: ring outcome maps against the linear lines (the ring's own and the open chain's)."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ..config import Experiment
from ..kinds.ring_map import OUTCOMES
from .common import Recorded, finish, label, new_figure

if TYPE_CHECKING:  # pandas and matplotlib are imported where a figure is drawn
    import pandas as pd

COLOURS = ("0.88", "tab:orange", "tab:red")  # decays, stop_and_go, collision
NAMES = {"decays": "disturbance dies out", "stop_and_go": "stop-and-go, no collision", "collision": "collision"}


def draw(exp: Experiment, table: pd.DataFrame, meta: dict, out: Path) -> None:
    """Two parameters: the outcome classes with the ring's linear line (growth rate 0) and the chain's string
    line; one parameter: the measured and the linear growth rate against x per ring size, with each ring's
    critical x."""
    from matplotlib.colors import ListedColormap
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    sw = exp.sweep
    fig, ax = new_figure(6.0)
    counts = ", ".join(f"{int((table['outcome'] == o).sum())} {NAMES[o]}" for o in OUTCOMES)
    if sw.y_num > 1:
        xs, ys = np.sort(table[sw.x].unique()), np.sort(table[sw.y].unique())
        grid = lambda col: table.pivot_table(index=sw.y, columns=sw.x, values=col,  # noqa: E731
                                             aggfunc="first").reindex(index=ys, columns=xs).to_numpy()
        classes = np.vectorize(OUTCOMES.index)(grid("outcome"))
        ax.pcolormesh(xs, ys, classes, cmap=ListedColormap(COLOURS), vmin=-0.5, vmax=2.5, shading="nearest")
        growth = grid("linear_growth").astype(float)
        if np.nanmin(growth) < 0 < np.nanmax(growth):
            ax.contour(xs, ys, growth, levels=[0.0], colors="tab:blue", linewidths=1.4)
        chain = grid("chain_string_stable").astype(float)
        if 0 < chain.mean() < 1:
            ax.contour(xs, ys, chain, levels=[0.5], colors="k", linestyles="--", linewidths=1.0)
        ax.set_xlim(xs.min(), xs.max())
        ax.set_ylim(ys.min(), ys.max())
        ax.set_ylabel(label(sw.y))
        handles = [Patch(color=c, label=NAMES[o]) for c, o in zip(COLOURS, OUTCOMES)]
        handles += [Line2D([], [], color="tab:blue", label=f"ring of {int(table['vehicles'].iloc[0])}: linear "
                           "growth rate 0"),
                    Line2D([], [], color="k", ls="--", label="open chain: string-stability line")]
        ax.legend(handles=handles, fontsize=7, loc="upper right", framealpha=0.9)
    else:
        for i, (n, sub) in enumerate(table.groupby("vehicles")):
            colour = f"C{i}"
            sub = sub.sort_values(sw.x)
            ax.plot(sub[sw.x], sub["linear_growth"], "-", color=colour, lw=1, label=f"N = {n}: linear")
            markers = {"decays": "o", "stop_and_go": "^", "collision": "x"}
            for o, mk in markers.items():
                s = sub[sub["outcome"] == o]
                ax.plot(s[sw.x], s["measured_growth"], mk, color=colour, ms=3.5, mfc="none",
                        label=f"N = {n}: measured, {NAMES[o]}" if len(s) else None)
            crit = sub["ring_critical"].iloc[0]
            if crit == crit:
                ax.axvline(crit, color=colour, ls=":", lw=1)
        ax.axhline(0.0, color="0.3", lw=0.6)
        ax.set_ylabel("growth rate of the disturbance [1/s]")
        ax.legend(fontsize=6, ncol=2, loc="upper right")
    ax.set_xlabel(label(sw.x))
    finish(fig, ax, exp, meta, out, f"{counts}; {meta.get('kernel_runs', '?')} kernel runs.")


def record(exp: Experiment, table: pd.DataFrame, meta: dict) -> Recorded:
    """One run of each outcome that occurs (the middle cell of each class, in table order) on the experiment's
    own ring (model.vehicles), and the map of that ring's outcomes."""
    import dataclasses

    sw = exp.sweep
    n = exp.model.vehicles  # the experiment's own ring: a recording replays its road
    first = table[table["vehicles"] == n]
    runs = []
    for o in OUTCOMES:
        cells = first[first["outcome"] == o]
        if len(cells):
            row = cells.iloc[len(cells) // 2]
            values = {sw.x: float(row[sw.x])}
            if sw.y_num > 1:
                values[sw.y] = float(row[sw.y])
            text = ",".join(f"{k}={v:.4g}" for k, v in values.items())
            runs.append((f"{o} {text} N={n}", dataclasses.replace(exp.model, **values), None))
    verdict = np.array([OUTCOMES.index(o) for o in first["outcome"]])
    points = dict(x=first[sw.x].to_numpy(), y=first[sw.y].to_numpy() if sw.y_num > 1 else first["measured_growth"]
                  .to_numpy(), verdict=verdict, x_label=sw.x, y_label=sw.y if sw.y_num > 1 else "measured growth",
                  classes=[NAMES[o] for o in OUTCOMES])
    return Recorded(runs, points)
