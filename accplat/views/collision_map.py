"""ext03: the collision map of the mixed platoon beside the uniform one's, with the linear verdict."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ..config import Experiment
from .common import Recorded, label, save_captioned

if TYPE_CHECKING:  # pandas and matplotlib are imported where a figure is drawn
    import pandas as pd

CLASSES = ("no collision", "collision", "collides only in the mixed platoon")
COLOURS = ("0.88", "#f4b6b6", "tab:red")


def grid(sub: pd.DataFrame, x: str, y: str, column: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One column of one variant's cells as a (y, x) grid, with the axes."""
    xs, ys = np.sort(sub[x].unique()), np.sort(sub[y].unique())
    g = sub.pivot_table(index=y, columns=x, values=column, aggfunc="first").reindex(index=ys, columns=xs)
    return xs, ys, g.to_numpy()


def only_mixed(table: pd.DataFrame, x: str, y: str) -> pd.DataFrame:
    """The cells where the uniform platoon is safe and the mixed one is not."""
    import pandas as pd

    u = table[table["variant"] == "uniform"].set_index([x, y])["unsafe"]
    m = table[table["variant"] == "mixed"].set_index([x, y])["unsafe"]
    both = pd.concat({"uniform": u, "mixed": m}, axis=1).dropna()
    return both[~both["uniform"].astype(bool) & both["mixed"].astype(bool)].reset_index()


def draw(exp: Experiment, table: pd.DataFrame, meta: dict, out: Path) -> None:
    """One panel per variant: cells by verdict (the mixed panel marks the cells only it collides in), the
    contour where every vehicle's loop stops being internally stable, and the string-stability line."""
    import pandas as pd
    from matplotlib.colors import ListedColormap
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    sw = exp.sweep
    names = [v for v in ("uniform", "mixed") if v in set(table["variant"])]
    fig = Figure(figsize=(6.2 * len(names), 5.4))
    axes = fig.subplots(1, len(names), squeeze=False)
    fig.subplots_adjust(bottom=0.3, top=0.8, left=0.07, right=0.98, wspace=0.15)
    extra = only_mixed(table, sw.x, sw.y) if len(names) == 2 else pd.DataFrame(columns=[sw.x, sw.y])
    for ax, name in zip(axes[0], names):
        sub = table[table["variant"] == name]
        xs, ys, unsafe = grid(sub, sw.x, sw.y, "unsafe")
        classes = unsafe.astype(int)
        if name == "mixed" and len(extra):
            key = set(zip(extra[sw.x], extra[sw.y]))
            for j, yv in enumerate(ys):
                for i, xv in enumerate(xs):
                    if (xv, yv) in key:
                        classes[j, i] = 2
        if "collision_probability" in sub:  # an ensemble: the members' share that collides, the noiseless edge
            _, _, prob = grid(sub, sw.x, sw.y, "collision_probability")
            mesh = ax.pcolormesh(xs, ys, prob, cmap="Reds", vmin=0.0, vmax=1.0, shading="nearest")
            fig.colorbar(mesh, ax=ax, fraction=0.05, pad=0.02).set_label(
                f"collision probability ({int(sub['members'].iloc[0])} members)", fontsize=8)
            if 0 < unsafe.astype(float).mean() < 1:
                ax.contour(xs, ys, unsafe.astype(float), levels=[0.5], colors="k", linewidths=1.0)
        else:
            ax.pcolormesh(xs, ys, classes, cmap=ListedColormap(COLOURS), vmin=-0.5, vmax=2.5, shading="nearest")
        _, _, stable = grid(sub, sw.x, sw.y, "internally_stable")
        if 0 < stable.astype(float).mean() < 1:
            ax.contour(xs, ys, stable.astype(float), levels=[0.5], colors="tab:blue", linewidths=1.2)
        if (sw.x, sw.y) == ("alpha", "k"):
            ax.plot(xs, (2 * (1 + exp.model.xi) / exp.model.h - xs) / 2, "k--", lw=1)
        ax.set_xlim(xs.min(), xs.max())
        ax.set_ylim(ys.min(), ys.max())
        ax.set_xlabel(label(sw.x))
        ax.set_ylabel(label(sw.y))
        n_unsafe = int(sub["unsafe"].sum())
        noiseless = " without noise (black: their edge)" if "collision_probability" in sub else ""
        ax.set_title(f"{name}: {n_unsafe} of {len(sub)} cells collide{noiseless}", fontsize=9)
    handles = [Patch(color=c, label=t) for c, t in zip(COLOURS, CLASSES)]
    handles += [Line2D([], [], color="tab:blue", label="edge of internal stability (every vehicle's loop)"),
                Line2D([], [], color="k", ls="--", label="uniform string-stability line")]
    fig.legend(handles=handles, loc="upper center", ncol=3, fontsize=7, bbox_to_anchor=(0.5, 0.96))
    fig.suptitle(exp.title, fontsize=10, y=0.995)
    save_captioned(fig, exp.caption + f" {len(extra)} cells collide only in the mixed platoon; "
                   f"{meta.get('kernel_runs', '?')} kernel runs.", meta["hash"], out, width=170)


def record(exp: Experiment, table: pd.DataFrame, meta: dict) -> Recorded:
    """A cell where the uniform platoon is safe and the mixed one collides (among those where every vehicle's
    loop is internally stable if there are any, the one with the largest y, then the smallest x), run both ways;
    the map of the mixed platoon's verdicts. With no such cell, the uniform and mixed runs at the grid's centre."""
    import pandas as pd

    sw = exp.sweep
    extra = only_mixed(table, sw.x, sw.y) if exp.vehicles else pd.DataFrame()
    if len(extra):
        stable = table[table["variant"] == "mixed"].set_index([sw.x, sw.y])["internally_stable"]
        extra = extra.assign(stable=stable.loc[list(zip(extra[sw.x], extra[sw.y]))].to_numpy())
        # preferably a cell where every vehicle's loop is internally stable: there the linear analysis alone
        # does not tell that the mixed platoon collides
        cell = extra.sort_values(["stable", sw.y, sw.x], ascending=[False, False, True]).iloc[0]
        values = {sw.x: float(cell[sw.x]), sw.y: float(cell[sw.y])}
        why = "(uniform safe, mixed collides)"
    else:
        values = {sw.x: (sw.x_start + sw.x_stop) / 2, sw.y: (sw.y_start + sw.y_stop) / 2}
        why = "(grid centre: no cell where only the mixed platoon collides)"
    model = dataclasses.replace(exp.model, **values)
    text = ",".join(f"{k}={v:.4g}" for k, v in values.items())
    runs = [(f"uniform {text} {why}", model, None, ())]
    if exp.vehicles:
        runs.append((f"mixed {text} {why}", model, None, exp.vehicles))
    mixed = table[table["variant"] == ("mixed" if exp.vehicles else "uniform")]
    key = set(zip(extra[sw.x], extra[sw.y])) if len(extra) else set()
    verdict = np.array([2 if (a, b) in key else int(u) for a, b, u in zip(mixed[sw.x], mixed[sw.y], mixed["unsafe"])])
    return Recorded(runs, dict(x=mixed[sw.x].to_numpy(), y=mixed[sw.y].to_numpy(), verdict=verdict, x_label=sw.x,
                               y_label=sw.y, classes=list(CLASSES)))
