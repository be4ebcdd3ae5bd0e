"""What the kinds share: grids, swept values as the kernel takes them, and one batch of model variants."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Callable

import numpy as np

from .. import params
from ..config import Experiment, choice, integer, legal_value, number

Progress = Callable[[int, int], None]  # (runs done, runs planned)


@dataclass(frozen=True)
class AlphaKGrid:
    """The [sweep] keys of an x-y grid of cells, by default the paper's (alpha, k) plane of Fig. 2: the kinds that
    map it (collision_map, ring_map) extend it with their own keys."""

    x: str = choice("alpha", choices=params.SWEEPABLE)
    x_start: float = number(0.1, ge=-100.0, le=1000.0)
    x_stop: float = number(3.0, ge=-100.0, le=1000.0)
    x_num: int = integer(30, ge=2, le=2000)
    y: str = choice("k", choices=params.SWEEPABLE)
    y_start: float = number(0.0, ge=-100.0, le=1000.0)
    y_stop: float = number(2.0, ge=-100.0, le=1000.0)
    y_num: int = integer(41, ge=2, le=2000)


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
