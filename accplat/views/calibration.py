"""A calibration: the measured against the fitted gap and speed of each fitted vehicle (a ring fit: the best
parameters' ring run, drawn as the ring kind draws it); the recording replays both series."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ..config import Experiment
from .common import Recorded, finish

if TYPE_CHECKING:  # pandas and matplotlib are imported where a figure is drawn
    import pandas as pd


def _ring(exp: Experiment) -> Experiment:
    """The ring experiment of a ring fit's best run (for the ring view)."""
    from ..kinds import calibration

    return dataclasses.replace(exp, kind="ring", sweep=calibration.ring_sweep(exp.sweep))


def draw(exp: Experiment, table: pd.DataFrame, meta: dict, out: Path) -> None:
    """Two panels against time, gap above and speed below: each fitted vehicle fitted (broad, coloured) and
    measured (thin, black, drawn over it), the validation part shaded; the parameters and the RMSEs in the caption."""
    if exp.road.kind == "ring":
        from . import ring

        ring.draw(_ring(exp), table, {**meta, **meta["ring"]}, out)
        return
    from matplotlib.figure import Figure

    fig = Figure(figsize=(7.2, 7.0))
    gap_ax, speed_ax = fig.subplots(2, 1, sharex=True)
    fig.subplots_adjust(bottom=0.27, top=0.95, left=0.1, right=0.97, hspace=0.12)
    followers = [n for n in np.unique(table["vehicle"]) if n in meta["followers"]]
    colors = [f"C{i % 10}" for i in range(len(followers))]
    for n, color in zip(followers, colors):
        run = table[table["vehicle"] == n]
        t = run["time"].to_numpy()
        for ax, q in ((gap_ax, "gap"), (speed_ax, "speed")):
            ax.plot(t, run[f"{q}_fitted"], color=color, lw=1.8, alpha=0.75, label=f"vehicle {n}, fitted")
            ax.plot(t, run[f"{q}_measured"], color="0.1", lw=0.5)  # over the fit: both show where they agree
    ahead = table[table["vehicle"] == min(meta["followers"]) - 1]
    speed_ax.plot(ahead["time"], ahead["speed_measured"], color="0.6", lw=0.8, ls="--",
                  label=f"vehicle {min(meta['followers']) - 1} (drives the fit)")
    gap_ax.plot([], [], color="0.1", lw=0.5, label="measured")
    for ax in (gap_ax, speed_ax):
        if meta.get("validation"):
            ax.axvspan(meta["t_split"], float(table["time"].max()), color="0.5", alpha=0.12, lw=0)
        ax.grid(alpha=0.3)
    gap_ax.set_ylabel("gap [m]")
    speed_ax.set_ylabel("speed [m/s]")
    speed_ax.set_xlabel("t [s]")
    gap_ax.legend(fontsize=7, loc="upper right", ncols=2)
    speed_ax.legend(fontsize=7, loc="upper right")
    finish(fig, gap_ax, exp, meta, out, _text(exp, meta))


def _text(exp: Experiment, meta: dict) -> str:
    """The fit as one sentence: parameters with their uncertainty, the RMSEs, the validation, the stability."""
    from ..kinds.calibration import names

    unc = meta.get("uncertainty") or {}
    fitted = ", ".join(f"{n} = {meta['parameters'][n]:.4g}" + (f" +- {unc[n]:.2g}" if unc.get(n) is not None else "")
                       + (" (at its bound)" if n in meta.get("at_bounds", ()) else "") for n in names(exp))
    text = (f"Fitted (the {meta['objective']}'s RMSE): {fitted}; RMSE gap {meta['rmse_gap']:.3g} m, speed "
            f"{meta['rmse_speed']:.3g} m/s over {meta['samples_fit']} samples.")
    if meta.get("validation"):
        v = meta["validation"]
        text += (f" Validation (the last {v['share']:.0%}, shaded): gap {v['rmse_gap']:.3g} m, speed "
                 f"{v['rmse_speed']:.3g} m/s.")
    if "string_speeds" in meta:
        from ..calibrate import verdict_text

        text += f" {verdict_text(meta)[0].upper()}{verdict_text(meta)[1:]}."
    elif meta.get("string_stable") is not None:  # a ring fit's
        text += (f" At {meta['mean_speed']:.3g} m/s the fitted law is "
                 f"{'string stable' if meta['string_stable'] else 'string unstable'} (peak gain "
                 f"{meta['peak_gain']:.3f}).")
    return text + f" {meta['evaluations']} kernel runs; uncertainty: {meta['uncertainty_method']}."


def record(exp: Experiment, table: pd.DataFrame, meta: dict) -> Recorded:
    """The measured and the fitted series as two runs, each behind the vehicle ahead (as recorded, as simulated),
    the fitted one with the fitted parameters; a ring fit's best run, with its parameters."""
    from ..calibrate import candidate
    from ..kinds.calibration import names

    fitted = candidate(exp.model, names(exp), [meta["parameters"][n] for n in names(exp)], exp.numerics.dt) \
        if meta.get("parameters") else exp.model
    if exp.road.kind == "ring":
        t = np.unique(table["t"].to_numpy())
        shape = (t.size, -1)
        traj = {q: table[q].to_numpy().reshape(shape) for q in ("x", "v", "H", "a")}
        traj.update(t=t, v_lead=traj["v"][:, 0], x_lead=traj["x"][:, 0], collided=False)
        return Recorded([("best fit", fitted, None)], trajectories={"best fit": traj})
    runs, trajectories = [], {}
    full = table.pivot(index="time", columns="vehicle")  # rows where a vehicle has no sample are NaN
    t = full.index.to_numpy()
    for part in ("measured", "fitted"):
        x, v = full[f"position_{part}"].to_numpy(), full[f"speed_{part}"].to_numpy()
        H = full[f"gap_{part}"].to_numpy()[:, 1:]
        a = np.gradient(v[:, 1:], t, axis=0) if t.size > 1 else np.zeros_like(v[:, 1:])
        trajectories[part] = dict(t=t, x=x[:, 1:], v=v[:, 1:], H=H, a=a, v_lead=v[:, 0], x_lead=x[:, 0],
                                  collided=False)
        model = fitted if part == "fitted" else exp.model
        runs.append((part, dataclasses.replace(model, vehicles=x.shape[1] - 1), None))
    return Recorded(runs, trajectories=trajectories)
