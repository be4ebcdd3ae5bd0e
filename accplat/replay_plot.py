"""The figure of a replay (accplat.replay, docs/replay.md): recorded against replayed speed, one small panel per
follower in platoon order, in the house's style (accplat.views.calibration: the replay broad and coloured, the
recording thin and black over it; matplotlib's Agg through a plain Figure, never pyplot)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

# Panels per row: one column up to this many followers, two beyond (part12's ten: five rows of two).
ONE_COLUMN = 4
PANEL_HEIGHT = 1.35  # [in] per row of panels


def draw(rep, out: Path, key: str) -> Path:
    """Write the figure of Replay `rep` to `out` (atomically) and return `out`; `key` goes into the foot."""
    from matplotlib.figure import Figure

    from .views.common import save_captioned

    s, r = rep.series, rep.report
    n = len(r["vehicles"])
    cols = 1 if n <= ONE_COLUMN else 2
    nrows = math.ceil(n / cols)
    fig = Figure(figsize=(7.2, 1.6 + PANEL_HEIGHT * nrows))
    axes = np.atleast_1d(fig.subplots(nrows, cols, sharex=True, squeeze=False)).ravel()
    fig.subplots_adjust(bottom=1.35 / fig.get_figheight(), top=1 - 0.45 / fig.get_figheight(), left=0.08,
                        right=0.98, hspace=0.45, wspace=0.18)
    t = s["time"]
    for i, (ax, v) in enumerate(zip(axes, r["vehicles"])):
        ax.plot(t, s["speed_recorded"][:, i], color="0.6", lw=0.8, ls="--")  # the car ahead, as recorded
        ax.plot(t, s["speed_replayed"][:, i], color=f"C{i % 10}", lw=1.8, alpha=0.75)
        ax.plot(t, s["speed_recorded"][:, i + 1], color="0.1", lw=0.5)
        rmse = "-" if v["rmse_speed"] is None else f"{v['rmse_speed']:.3g}"
        ax.set_title(f"{v['number']} {v['label'][:16]} ({v['law']}): RMSE {rmse} m/s", fontsize=7, pad=2)
        ax.tick_params(labelsize=6)
        ax.grid(alpha=0.3)
        if r["collision"] is not None:
            ax.axvline(r["collision"]["time"], color="red", lw=0.8)
    for ax in axes[n:]:
        ax.set_visible(False)
    for ax in axes[::cols]:
        ax.set_ylabel("v [m/s]", fontsize=7)
    for ax in axes[max(0, n - cols):n]:
        ax.set_xlabel("t [s]", fontsize=7)
        ax.xaxis.set_tick_params(labelbottom=True)
    axes[0].plot([], [], color="C0", lw=1.8, alpha=0.75, label="replayed")
    axes[0].plot([], [], color="0.1", lw=0.5, label="recorded")
    axes[0].plot([], [], color="0.6", lw=0.8, ls="--", label="car ahead, recorded")
    axes[0].legend(fontsize=6, loc="best")
    lead = r["leader"]
    fig.suptitle(f"Replay of {Path(r['trace']).name}: closed loop behind vehicle {lead['number']} ({lead['label']})",
                 fontsize=9)
    save_captioned(fig, caption(r), key, out)
    return out


def caption(r: dict) -> str:
    """The replay in words: start, end, the growth along the platoon, the collision."""
    g = r["growth"]["rmse_speed"]
    text = (f"Every follower with its own fitted model, each following the simulated car ahead (closed loop), "
            f"from t_start = {r['t_start']:g} s (the first sample where every car has a recorded speed and gap) to "
            f"{r['t_end']:g} s, dt = {r['dt']:g} s. Thin black: recorded; broad: replayed; dashed: the car ahead as "
            "recorded.")
    if g["slope"] is not None:
        text += f" Speed RMSE grows by {g['slope']:+.3g} m/s per car along the platoon"
        text += f" (last / first {g['ratio_last_first']:.3g})." if g["ratio_last_first"] is not None else "."
    c = r["collision"]
    text += (f" Collision: vehicle {c['vehicle']} at t = {c['time']:.2f} s (red line); the run stops there."
             if c else " No collision.")
    return text
