"""What the kinds share: grids, swept values as the kernel takes them, and one batch of model variants."""

from __future__ import annotations

import dataclasses
from typing import Callable

import numpy as np

from ..config import Experiment, legal_value

Progress = Callable[[int, int], None]  # (runs done, runs planned)


def no_progress(done: int, total: int) -> None:
    """The default progress callback: report nothing."""


def axis(start: float, stop: float, num: int) -> np.ndarray:
    """An inclusive grid of `num` values."""
    return np.linspace(start, stop, num)


def snap(param: str, values, dt: float) -> np.ndarray:
    """Swept values as the kernel takes them (config.legal_value): a delay on the dt grid, a lag 0 or >= dt."""
    return np.array([legal_value(param, float(v), dt) for v in np.atleast_1d(values)])


def run_models(exp: Experiment, values: dict[str, np.ndarray], a_lead: np.ndarray, stop_at_collision: bool) -> dict:
    """One batch: run i is the experiment's model with parameter p set to values[p][i]."""
    from .. import executors, simulate  # the numba kernel: loaded when a run starts

    n = len(next(iter(values.values())))
    models = [dataclasses.replace(exp.model, **{p: float(v[i]) for p, v in values.items()}) for i in range(n)]
    return executors.run_batch([simulate.platoon(exp, m) for m in models], a_lead, exp.numerics,
                               stop_at_collision=stop_at_collision)


def unsafe(result: dict) -> np.ndarray:
    """A run fails a search when it collided or diverged."""
    return result["collided"] | result["diverged"]


def stack(tables: list):
    """The tables (pandas DataFrames) one below the other, every column one contiguous array: a string column
    concatenated from pieces stays in pieces in Arrow, and would be stored (and checksummed) differently from how
    it reads back."""
    import pandas as pd

    table = pd.concat(tables, ignore_index=True)
    return pd.DataFrame({name: np.array(table[name].tolist()) if table[name].dtype == object or
                         pd.api.types.is_string_dtype(table[name]) else table[name].to_numpy() for name in table})
