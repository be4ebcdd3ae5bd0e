"""What the views share: axis labels from the parameter declaration, a captioned figure, recorded runs."""

from __future__ import annotations

import textwrap
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..params import label  # noqa: F401  (re-exported for the views)
from ..store import atomic_write_bytes


@dataclass(frozen=True)
class Recorded:
    """What a recording replays: labelled runs (label, model, perturbation or None for the experiment's, and
    optionally the run's own [[vehicles]] overrides in place of the experiment's), the
    map points behind the figure (x, y, verdict class per point, x_label, y_label, class names), the step between
    recorded rows (None: the caller's choice), and whether the figure is about the acceleration limit being
    reached (Figs. 3, 9), so the recording marks the moments a vehicle saturates. `trajectories` maps a run's label
    to its time series where the table already holds it (a calibration's measured and fitted series), in
    accplat.simulate.run_trajectory's form: that run is not simulated again."""

    runs: list
    points: dict | None = None
    every: int | None = None
    saturation: bool = False
    trajectories: dict | None = None


def new_figure(height: float = 5.6):
    """One axes on the house's figure size, with room below for the caption."""
    # Figures are made as plain Figure objects, never through pyplot: saving one needs no GUI backend, and importing
    # the views leaves a notebook's backend (inline) as it was. matplotlib is imported here, where a figure is
    # made, so that `accplat status` (which asks the views whether a kind has a figure) never loads it.
    from matplotlib.figure import Figure

    fig = Figure(figsize=(7.2, height))
    ax = fig.subplots()
    fig.subplots_adjust(bottom=0.27, top=0.93, left=0.11, right=0.97)
    return fig, ax


def save_captioned(fig, caption: str, config_hash: str, out: Path, *, width: int = 120, dpi: int = 130,
                   y: float = 0.01) -> None:
    """Write the caption (wrapped to `width` characters) and the config hash at the foot, save atomically, close."""
    fig.text(0.01, y, "\n".join(textwrap.wrap(caption, width)) + f"\nconfig hash {config_hash}",
             fontsize=6.5, va="bottom", ha="left", color="0.25")
    atomic_write_bytes(out, lambda tmp: fig.savefig(tmp, dpi=dpi, format="png"))


def finish(fig, ax, exp, meta: dict, out: Path, note: str) -> None:
    """Title on the axes, the experiment's caption plus `note` at the foot, then save."""
    ax.set_title(exp.title, fontsize=10)
    save_captioned(fig, exp.caption + (" " + note if note else ""), meta["hash"], out)


def spread(n: int, k: int = 3) -> list[int]:
    """Up to k indices spread evenly over range(n): the runs a recording picks from a column of results."""
    return sorted(set(np.linspace(0, n - 1, min(k, n)).round().astype(int).tolist())) if n else []
