"""ext07: the time-space diagram of one ring run, coloured by speed, with what the window shows."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ..config import Experiment

from .common import Recorded, finish

if TYPE_CHECKING:  # pandas and matplotlib are imported where a figure is drawn
    import pandas as pd

ZOOM_S = 120.0  # the lower panel: the last this many seconds, where single paths can be told apart


def draw(exp: Experiment, table: pd.DataFrame, meta: dict, out: Path) -> None:
    """Every vehicle's position around the ring against time, coloured by its speed (red: slow): the whole run
    (the analysis window shaded) and, below, its last ZOOM_S seconds; the readings in the caption."""
    from matplotlib.collections import LineCollection
    from matplotlib.figure import Figure

    fig = Figure(figsize=(7.2, 8.2))
    ax, zoom = fig.subplots(2, 1, gridspec_kw=dict(height_ratios=(3, 2)))
    fig.subplots_adjust(bottom=0.2, top=0.95, left=0.11, right=0.86, hspace=0.3)
    v_top = max(float(table["v"].max()), 1e-9)
    t_end = float(table["t"].max())
    t_zoom = max(0.0, t_end - ZOOM_S)
    for axes, t_from in ((ax, 0.0), (zoom, t_zoom)):
        segments, speeds = [], []
        for _, run in table[table["t"] >= t_from].groupby("vehicle"):  # each path, cut where it wraps round
            t, x, v = run["t"].to_numpy(), run["x"].to_numpy(), run["v"].to_numpy()
            keep = np.abs(np.diff(x)) < exp.road.length / 2
            segments.append(np.stack([np.c_[t[:-1], x[:-1]], np.c_[t[1:], x[1:]]], axis=1)[keep])
            speeds.append(0.5 * (v[:-1] + v[1:])[keep])
        paths = LineCollection(np.concatenate(segments), array=np.concatenate(speeds), cmap="RdYlGn",
                               linewidths=0.6 if axes is ax else 1.0, rasterized=True)
        paths.set_clim(0.0, v_top)
        axes.add_collection(paths)
        axes.set_xlim(t_from, t_end)
        axes.set_ylim(0.0, exp.road.length)
        axes.set_xlabel("t [s]")
        axes.set_ylabel("position around the ring [m]")
    fig.colorbar(paths, cax=fig.add_axes((0.88, 0.2, 0.025, 0.75)), label="speed [m/s]")
    ax.axvspan(max(0.0, t_end - exp.sweep.window), t_end, color="0.5", alpha=0.08, lw=0)
    if meta.get("engage_at") is not None:  # the controller engages: a line, and the window before it shaded
        t_on = meta["engage_at"]
        ax.axvspan(t_on - exp.sweep.window, t_on, color="0.5", alpha=0.08, lw=0)
        ax.axvline(t_on, color="k", lw=1.2, ls="--")
        ax.text(t_on, exp.road.length * 0.98, " t_on", fontsize=8, va="top", ha="left",
                bbox=dict(facecolor="white", edgecolor="none", alpha=0.8, pad=1))
    zoom.set_title(f"the last {t_end - t_zoom:.0f} s, every vehicle's path", fontsize=8)
    finish(fig, ax, exp, meta, out, _readings_text(meta) + _dampening_text(meta))


def _dampening_text(meta: dict) -> str:
    """The readings before and after the controller engages, as the claims' evidence gives them (empty without
    one)."""
    if meta.get("engage_at") is None or "before_speed_std" not in meta:
        return ""
    from ..claims import dampening_evidence

    return f" Before t_on = {meta['engage_at']:g} s -> the last window: " + dampening_evidence(meta) + "."


def _readings_text(meta: dict) -> str:
    """The run's readings as one sentence."""
    if meta.get("collided"):
        return f"Collision at t = {meta['collision_time']:.1f} s (vehicle {meta['collision_vehicle']})."
    text = (f"Uniform flow {meta['flow_speed']:.2f} m/s at {meta['flow_headway']:.2f} m, linear growth rate "
            f"{meta['linear_growth']:+.3g} 1/s. ")
    if not meta.get("jam"):
        return text + f"No jam: speeds over the window within {meta['speed_range_window']:.2g} m/s."
    speed, period, jams = meta.get("wave_speed_kmh"), meta.get("period_s"), meta.get("jams")
    parts = [f"wave speed {speed:+.1f} km/h ({'backwards' if speed < 0 else 'forwards'})" if speed is not None else
             "no wave speed", f"a vehicle's stop-and-go period {period:.0f} s" if period else "no period",
             f"{jams:.1f} jams on the ring" if jams else ""]
    return text + "Jam over the window (shaded): " + ", ".join(p for p in parts if p) + \
        f"; {meta['stops']} stops, speeds {meta['min_speed_window']:.1f} to {meta['max_speed_window']:.1f} m/s."


def record(exp: Experiment, table: pd.DataFrame, meta: dict) -> Recorded:
    """The run itself."""
    return Recorded([("ring", exp.model, None)])

