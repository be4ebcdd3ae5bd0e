"""The closed ring from fitted drivers: the recording's mean speed and speed spread beside each ring's (with its
ensemble's standard error where noisy); the recording replays the measured drivers."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ..config import Experiment
from .common import Recorded, finish

if TYPE_CHECKING:
    import pandas as pd


def draw(exp: Experiment, table: pd.DataFrame, meta: dict, out: Path) -> None:
    """Two panels of bars, one per ring (the recording first): mean speed, and the speed standard deviation over
    every vehicle and time (dark) and over the second half (light)."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(7.2, 6.4))
    mean_ax, std_ax = fig.subplots(2, 1, sharex=True)
    fig.subplots_adjust(bottom=0.36, top=0.95, left=0.11, right=0.97, hspace=0.1)
    x = np.arange(len(table))
    se = [None] + [r["closed_ring_se"] for r in meta["rings"]]
    err = np.array([[np.nan if s is None else s.get(k) or 0.0 for s in se] for k in ("mean_speed", "speed_std")])
    colors = ["0.2"] + [f"C{i % 10}" for i in range(len(table) - 1)]
    mean_ax.bar(x, table["mean_speed"], yerr=err[0], color=colors, capsize=3)
    std_ax.bar(x - 0.2, table["speed_std"], width=0.4, yerr=err[1], color=colors, capsize=3, label="all the time")
    std_ax.bar(x + 0.2, table["speed_std_second_half"], width=0.4, color=colors, alpha=0.45,
               label="second half")
    for ax, col in ((mean_ax, "mean_speed"), (std_ax, "speed_std")):
        ax.axhline(float(table[col].iloc[0]), color="0.2", lw=0.8, ls="--")
        ax.grid(alpha=0.3, axis="y")
    mean_ax.set_ylabel("mean speed [m/s]")
    std_ax.set_ylabel("speed std [m/s]")
    labels = [f"{s}" + ("" if sig is None or np.isnan(sig) else f"\nnoise {sig:g}") + (
        f"\n{int(c)} collided" if c else "") for s, sig, c in zip(table["setting"], table["sigma_a"].astype(float),
                                                                  table["collisions"])]
    std_ax.set_xticks(x, labels, fontsize=6, rotation=20, ha="right")
    std_ax.legend(fontsize=7, loc="upper left")
    finish(fig, mean_ax, exp, meta, out, _text(table, meta))


def _text(table: pd.DataFrame, meta: dict) -> str:
    """The comparison in a sentence."""
    rec = table.iloc[0]
    parts = [f"{r.setting}{'' if r.sigma_a in (None, 0) or np.isnan(r.sigma_a) else f' (noise {r.sigma_a:g})'}: "
             f"{r.mean_speed:.3g} m/s, std {r.speed_std:.3g}" for r in table.iloc[1:].itertuples()]
    return (f"From t = {meta['start']:g} s for {meta['duration']:.4g} s: recorded mean speed {rec.mean_speed:.3g} "
            f"m/s, std {rec.speed_std:.3g} m/s; " + "; ".join(parts) + ".")


def record(exp: Experiment, table: pd.DataFrame, meta: dict) -> Recorded:
    """The measured drivers, as a platoon fit's recording shows them."""
    from . import platoon_fit

    return platoon_fit.record(exp, table, meta)
