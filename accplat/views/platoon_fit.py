"""Every car of a measured platoon fitted on its own: per car and law the ranking error and the fitted law's peak
gain against the line |G| = 1, the verdict drawn filled where the data decide it and hollow where they do not;
the recording replays the measured platoon."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ..config import Experiment
from .common import Recorded, finish

if TYPE_CHECKING:  # pandas and matplotlib are imported where a figure is drawn
    import pandas as pd

MARKERS = "osD^v<>ph*"


def draw(exp: Experiment, table: pd.DataFrame, meta: dict, out: Path) -> None:
    """Two panels against the car's place in the file: above, each law's ranking error (validation RMSE where
    there is one); below, its peak gain |G| at the trace's speeds, stable below the line at 1."""
    from matplotlib.figure import Figure

    waves = "oscillation" in meta
    fig = Figure(figsize=(7.2, 8.6 if waves else 6.6))
    axes = fig.subplots(3 if waves else 2, 1, sharex=True)
    err_ax, gain_ax = axes[0], axes[1]
    fig.subplots_adjust(bottom=0.26 if waves else 0.3, top=0.96, left=0.11, right=0.97, hspace=0.1)
    numbers = sorted(np.unique(table["number"]))
    at = {n: i for i, n in enumerate(numbers)}
    laws = list(meta["laws"])
    width = 0.6 / max(1, len(laws))
    for j, law in enumerate(laws):
        rows = table[table["law"] == law]
        x = np.array([at[n] for n in rows["number"]]) + (j - (len(laws) - 1) / 2) * width
        color, marker = f"C{j % 10}", MARKERS[j % len(MARKERS)]
        err_ax.plot(x, rows["score"], marker, color=color, label=law)
        decided = rows["string_stable"].isin(["true", "false"]).to_numpy()
        gain = rows["peak_gain"].to_numpy()
        gain_ax.plot(x[decided], gain[decided], marker, color=color, label=f"{law}: decided")
        gain_ax.plot(x[~decided], gain[~decided], marker, mfc="none", color=color, label=f"{law}: undetermined")
    if "data_gain_max" in table:
        first = table.drop_duplicates("number")
        amplifies = first["data_amplifies"].to_numpy() == "true"
        x = np.array([at[n] for n in first["number"]])
        gain_ax.plot(x, first["data_gain_max"], "x", color="k", ms=7, label="data: largest |G(f)|")
        gain_ax.plot(x[amplifies], first["data_gain_max"].to_numpy()[amplifies], "o", mfc="none", mec="k", ms=12,
                     label="data: amplifies beyond its error")
    if waves:
        _oscillation(axes[2], meta["oscillation"], at)
    gain_ax.axhline(1.0, color="0.3", lw=0.8, ls="--")
    err_ax.set_ylabel(f"{meta['ranked_by']} [{'m/s' if 'speed' in meta['ranked_by'] else 'm'}]")
    gain_ax.set_ylabel("peak gain |G| of the fit")
    labels = table.drop_duplicates("number").set_index("number")["label"]
    axes[-1].set_xticks(range(len(numbers)), [f"{n}\n{str(labels[n])[:13]}" for n in numbers], fontsize=5.5)
    axes[-1].set_xlabel("car (its number in the file)")
    for ax in axes:
        ax.grid(alpha=0.3)
    err_ax.legend(fontsize=7, loc="upper left")
    gain_ax.legend(fontsize=6, loc="best", ncols=2)
    finish(fig, err_ax, exp, meta, out, _text(meta))


def _oscillation(ax, osc: dict, at: dict) -> None:
    """Each car's speed deviation (RMS about its mean) along the platoon: recorded, replayed, and the fitted laws'
    linear prediction from the first follower's."""
    cars = [n for n in osc["numbers"] if n in at]
    x = [at[n] for n in cars]
    for key, style, label in (("recorded_rms", "ko-", "recorded"), ("replayed_rms", "C1s-", "replayed (closed loop)"),
                              ("predicted_rms", "C2^--", f"product of the fitted |G| at {osc['dominant_hz']:.3g} Hz")):
        values = dict(zip(osc["numbers"], osc[key]))
        ax.plot(x, [np.nan if values[n] is None else values[n] for n in cars], style, ms=4, label=label)
    ax.set_ylabel("speed deviation, RMS [m/s]")
    ax.legend(fontsize=7, loc="upper left")


def _text(meta: dict) -> str:
    """The platoon's fits as two sentences: how many cars, which law ranks first how often, the verdicts."""
    best = [c["law"] for c in meta["cars"]]
    counts = ", ".join(f"{law} first for {best.count(law)}" for law in meta["laws"] if best.count(law))
    verdicts = [c["string_stable"] for c in meta["cars"]]
    told = {k: sum(1 for v in verdicts if v is k or v == k) for k in (True, False, "undetermined")}
    text = (f"{len(meta['cars'])} cars, each fitted behind its recorded leader by {', '.join(meta['laws'])}, "
            f"ranked by the {meta['ranked_by']} ({counts}). The best law's verdict: {told[True]} string stable, "
            f"{told[False]} unstable, {told['undetermined']} undetermined by the data (hollow).")
    if meta["cars"] and meta["cars"][0].get("data") is not None or any(c.get("data") for c in meta["cars"]):
        told = [str((c.get("data") or {}).get("amplifies", "undetermined")).lower() for c in meta["cars"]]
        text += (f" From the data alone: {told.count('true')} amplify, {told.count('false')} attenuate, "
                 f"{told.count('undetermined')} undetermined.")
    if "oscillation" in meta:
        o = meta["oscillation"]
        text += (f" Speed deviation from car {o['numbers'][1]} to car {o['numbers'][-1]}: recorded "
                 f"{o['recorded_rms'][1]:.3g} to {o['recorded_rms'][-1]:.3g} m/s, replayed {o['replayed_rms'][1]:.3g}"
                 f" to {o['replayed_rms'][-1]:.3g}, linear prediction {o['predicted_rms'][-1]:.3g}.")
    if meta.get("left_out"):
        text += " Left out: " + "; ".join(f"car {c['number']} ({c['why']})" for c in meta["left_out"]) + "."
    return text


def record(exp: Experiment, table: pd.DataFrame, meta: dict) -> Recorded:
    """The measured platoon (the first vehicle's chain of followers in the file) as one run."""
    from ..kinds import calibration

    tr = calibration.trace_of(exp)
    cols = tr.chain()
    t = tr.time - tr.time[0]
    x0 = float(np.nanmin(tr.position[:, cols[0]])) if np.isfinite(tr.position[:, cols[0]]).any() else 0.0
    x = tr.position[:, cols] - x0
    v = tr.speed[:, cols]
    gap = tr.following_gap(exp.model.D)[:, cols[1:]]
    a = np.gradient(v[:, 1:], t, axis=0) if t.size > 1 else np.zeros_like(v[:, 1:])
    traj = dict(t=t, x=x[:, 1:], v=v[:, 1:], H=gap, a=a, v_lead=v[:, 0], x_lead=x[:, 0], collided=False)
    model = dataclasses.replace(exp.model, vehicles=len(cols) - 1)
    return Recorded([("measured", model, None)], trajectories={"measured": traj})
