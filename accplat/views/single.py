"""One platoon: no figure (the per-vehicle table is the result); the recording replays the run."""

from __future__ import annotations

from typing import TYPE_CHECKING

from ..config import Experiment
from .common import Recorded

if TYPE_CHECKING:  # pandas and matplotlib are imported where a figure is drawn
    import pandas as pd

draw = None  # the table is the result


def record(exp: Experiment, table: pd.DataFrame, meta: dict) -> Recorded:
    """The run itself."""
    return Recorded([("run", exp.model, exp.perturbation)])
