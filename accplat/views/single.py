"""One platoon: no figure (the per-vehicle table is the result); the recording replays the run."""

from __future__ import annotations

import pandas as pd

from ..config import Experiment
from .common import Recorded

draw = None  # the table is the result


def record(exp: Experiment, table: pd.DataFrame) -> Recorded:
    """The run itself."""
    return Recorded([("run", exp.model, exp.perturbation)])
