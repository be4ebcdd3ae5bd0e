"""The figure of `accplat transfer`: a panel per leader/follower pair, the empirical |G(f)| with its error bars, the
kept band shaded, the fitted law's |G| where a fit file was given, and a line at 1 (accplat.transfer)."""

from __future__ import annotations

import math
import textwrap
from pathlib import Path

import numpy as np


def draw(report: dict, out: Path) -> None:
    """Draw `report` (accplat.transfer.analyse, with model_gains where a fit was given) to the PNG `out`,
    atomically. Kept frequencies: dots with z-sigma error bars (the verdict's); the others: faint crosses."""
    from matplotlib.figure import Figure

    from .store import atomic_write_bytes

    rows = report["pairs"]
    cols = 2 if len(rows) > 1 else 1
    nrow = math.ceil(len(rows) / cols)
    height = 1.9 * nrow + 1.3  # [in]: the panels, the title above, the caption below
    fig = Figure(figsize=(7.2, height))
    axes = np.atleast_1d(fig.subplots(nrow, cols, sharex=True, squeeze=False)).ravel()
    fig.subplots_adjust(bottom=0.95 / height, top=1 - 0.45 / height, left=0.09, right=0.98, hspace=0.45,
                        wspace=0.18)
    z = report["thresholds"]["z"]
    for ax, row in zip(axes, rows):
        title = f"{row['follower']} behind {row['leader']}"
        spec = row.get("spectrum")
        if spec is None:
            ax.text(0.5, 0.5, row["why"], ha="center", va="center", fontsize=6, wrap=True, transform=ax.transAxes)
            ax.set_title(title + ": not estimated", fontsize=8)
            continue
        f, g, e, kept = (np.asarray(spec[k], dtype=float) for k in ("hz", "gain", "gain_error", "kept"))
        kept = kept.astype(bool)
        ax.plot(f[~kept], g[~kept], "x", color="0.65", ms=3, lw=0, label="not kept")
        ax.errorbar(f[kept], g[kept], yerr=z * e[kept], fmt="o", ms=3, color="C0", ecolor="C0", elinewidth=0.8,
                    capsize=1.5, label=f"|G| kept, +-{z:g} sigma")
        if row["band_hz"] is not None:
            half = row["resolution_hz"] / 2
            ax.axvspan(row["band_hz"][0] - half, row["band_hz"][1] + half, color="C0", alpha=0.12, lw=0)
        model = row.get("model") or {}
        if model.get("curve"):
            ax.plot(model["curve"]["hz"], model["curve"]["gain"], color="C3", lw=1.2,
                    label=f"fitted {model['law']} at {model['mean_speed']:.3g} m/s")
        ax.axhline(1.0, color="0.2", lw=0.7, ls="--")
        top = max([1.5] + [float(v) for v in g[kept] + z * e[kept]])
        ax.set_ylim(0, min(top * 1.1, 4.0))
        ax.set_xlim(0, float(f.max()) if f.size else 1.0)
        verdict = {True: "amplifies", False: "attenuates"}.get(row["amplifies"], "undetermined")
        ax.set_title(f"{title}: {verdict}", fontsize=8)
        ax.tick_params(labelsize=7)
        ax.grid(alpha=0.3)
    for ax in axes[len(rows):]:
        ax.set_visible(False)
    for ax in axes[-cols:]:
        ax.set_xlabel("f [Hz]", fontsize=8)
    axes[0].legend(fontsize=6, loc="upper right")
    fig.suptitle(f"Empirical speed transfer |G(f)| = |S_lf / S_ll|: {Path(report['trace']).name}", fontsize=9,
                 y=1 - 0.08 / height)
    th = report["thresholds"]
    caption = (f"Welch, {report['segment_s']:g} s {th['window']} segments, {th['overlap']:.0%} overlap, each "
               f"segment's mean removed; {report['fs_hz']:g} Hz. Kept (shaded band): 0 < f <= {th['f_max_hz']:g} Hz, "
               f"coherence >= max({th['coherence_min']:g}, the {th['false_keep']:g} false-keep level), leader's "
               f"spectrum >= {th['leader_floor']:g} x its floor. Error bars: {z:g} x the random error of eq. 9.90 "
               "(Bendat and Piersol); 'amplifies' where some kept |G| - z sigma > 1, 'attenuates' where every kept "
               "|G| + z sigma < 1. H1 is biased low by noise in the leader's speed (docs/transfer.md).")
    fig.text(0.01, 0.005, "\n".join(textwrap.wrap(caption, 130)), fontsize=6, va="bottom", ha="left", color="0.25")
    atomic_write_bytes(out, lambda tmp: fig.savefig(tmp, dpi=130, format="png"))
