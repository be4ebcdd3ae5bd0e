"""Figs. 5-8: per panel, string-stability classes from G, kernel collisions, and the bisected boundary."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ..config import Experiment
from .common import Recorded, label, save_captioned, spread

if TYPE_CHECKING:  # pandas and matplotlib are imported where a figure is drawn
    import pandas as pd


def _edges(values: np.ndarray) -> np.ndarray:
    """Cell edges around cell centres (pcolormesh with shading='flat')."""
    mid = (values[1:] + values[:-1]) / 2
    return np.concatenate([[2 * values[0] - mid[0]], mid, [2 * values[-1] - mid[-1]]])


def draw(exp: Experiment, table: pd.DataFrame, meta: dict, out: Path) -> None:
    """One panel per panel value: region classes from G, collision cells from the kernel, boundary markers."""
    from matplotlib.colors import ListedColormap
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    sw = exp.sweep
    pname, xname, yname = sw.panel or "panel", sw.x, sw.y
    threshold = exp.numerics.collision_threshold
    panels = list(sw.panel_values)
    n = len(panels)
    ncols = min(n, 2)
    nrows = (n + ncols - 1) // ncols
    fig = Figure(figsize=(6.2 * ncols if n > 1 else 7.2, 4.3 * nrows + 1.4))
    axes = fig.subplots(nrows, ncols, squeeze=False)
    fig.subplots_adjust(bottom=0.09 + 0.5 / (nrows + 1), top=0.86 if nrows == 1 else 0.9, left=0.08, right=0.98,
                        hspace=0.3, wspace=0.15)
    xs, ys = np.sort(table[xname].unique()), np.sort(table[yname].unique())

    def grid(sub: pd.DataFrame, column: str) -> np.ndarray:
        """One column of the table as a (y, x) grid."""
        g = sub.pivot_table(index=yname, columns=xname, values=column, aggfunc="first")
        return g.reindex(index=ys, columns=xs).to_numpy()

    outline = None
    if sw.outline:
        sub = table[np.isclose(table[pname], sw.outline[0])]
        outline = (grid(sub, "string_stable").astype(bool) & ~grid(sub, "collided").astype(bool)).astype(float)
    cmap = ListedColormap(["white", "0.45", "0.8"])  # stable, oscillatory, unstable
    for i, value in enumerate(panels):
        ax = axes[i // ncols][i % ncols]
        sub = table[np.isclose(table[pname], value)]
        stable = grid(sub, "string_stable").astype(bool)
        osc = grid(sub, "oscillatory").astype(bool)
        cls = np.where(~stable, 2, np.where(osc, 1, 0))
        ax.pcolormesh(_edges(xs), _edges(ys), cls, cmap=cmap, vmin=0, vmax=2, shading="flat")
        coll = grid(sub, "collided").astype(bool)
        ax.pcolormesh(_edges(xs), _edges(ys), np.where(coll, 1.0, np.nan), cmap=ListedColormap(["tab:blue"]),
                      alpha=0.45, shading="flat")
        if threshold != 0:
            literal = (grid(sub, "min_headway") <= 0).astype(float)
            ax.contour(xs, ys, literal, levels=[0.5], colors="navy", linestyles="--", linewidths=0.9)
        ax.contour(xs, ys, stable.astype(float), levels=[0.5], colors="0.3", linewidths=1.2)
        if outline is not None:
            ax.contour(xs, ys, outline, levels=[0.5], colors="tab:red", linewidths=1.6)
        cols = sub.groupby(xname).first().reset_index()
        ok = cols["boundary_status"] == "boundary"
        mid = (cols["boundary_safe"] + cols["boundary_collision"]) / 2
        ax.plot(cols[xname][ok], mid[ok], "s", color="tab:red", ms=3)
        ax.set_xlabel(label(xname))
        ax.set_ylabel(label(yname))
        if sw.panel:
            ax.set_title(f"{label(pname)} = {value:g}", fontsize=9)
    for j in range(n, nrows * ncols):
        axes[j // ncols][j % ncols].axis("off")
    handles = [Patch(color="0.8", label="string unstable"), Patch(color="0.45", label="string stable, resonant |G|"),
               Patch(color="tab:blue", alpha=0.45, label=f"collision (H <= {threshold:g} m)"),
               Line2D([], [], marker="s", ls="", color="tab:red", label="smallest collision value (bisected)")]
    if threshold != 0:
        handles.append(Line2D([], [], color="navy", ls="--", label="collision with H <= 0 (paper)"))
    if outline is not None:
        handles.append(Line2D([], [], color="tab:red", label=f"stable & collision-free, {pname} = {sw.outline[0]:g}"))
    fig.suptitle(exp.title, fontsize=10, y=0.995)
    fig.legend(handles=handles, loc="upper center", ncol=3, fontsize=7, frameon=False, bbox_to_anchor=(0.5, 0.965))
    caption = exp.caption + (f" Grid {len(xs)} x {len(ys)} per panel; boundary resolution "
                             f"{sw.boundary_resolution:g}; {meta.get('kernel_runs', '?')} kernel runs.")
    width = int(17 * fig.get_size_inches()[0])  # characters per caption line that fit the figure
    save_captioned(fig, caption, meta["hash"], out, width=width, dpi=120, y=0.005)


def record(exp: Experiment, table: pd.DataFrame, meta: dict) -> Recorded:
    """Both sides of the boundary at up to three columns of the first panel; that panel's collision map."""
    sw = exp.sweep
    pname = sw.panel or "panel"
    first = table[np.isclose(table[pname], sw.panel_values[0])]
    cols = first.groupby(sw.x).first().reset_index()
    ok = cols[cols["boundary_status"] == "boundary"].reset_index(drop=True)
    runs = []
    for i in spread(len(ok)):
        row = ok.iloc[i]
        for side, col in (("safe", "boundary_safe"), ("collision", "boundary_collision")):
            values = {sw.x: float(row[sw.x]), sw.y: float(row[col])}
            if sw.panel:
                values[sw.panel] = float(sw.panel_values[0])
            runs.append((",".join(f"{k}={v:.4f}" for k, v in values.items()) + f" ({side})",
                         dataclasses.replace(exp.model, **values), None))
    # 0: string stable, no collision; 1: collision; 2: no collision but not string stable
    verdict = np.where(first["collided"], 1, np.where(first["string_stable"], 0, 2))
    pts = dict(x=first[sw.x].to_numpy(), y=first[sw.y].to_numpy(), verdict=verdict, x_label=sw.x, y_label=sw.y,
               classes=["string stable, no collision", "collision", "not string stable, no collision"])
    return Recorded(runs, pts)
