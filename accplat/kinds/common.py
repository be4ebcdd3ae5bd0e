"""What the kinds share: grids, swept values as the kernel takes them, and one batch of model variants."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Callable

import numpy as np

from .. import params
from ..config import Comm, ConfigError, Experiment, Noise, choice, integer, legal_value, number

Progress = Callable[[int, int], None]  # (runs done, runs planned)


@dataclass(frozen=True)
class Ensemble:
    """The [sweep] key of the kinds with a collision verdict that run ensembles (accplat.ensemble): M members,
    each with its own noise (the same in every cell: common random numbers)."""

    members: int = integer(1, ge=1, le=100000, doc="ensemble members per cell (1: one run, the deterministic "
                                                   "answer where there is no noise)")


def check_placements(exp: Experiment, field: str, zero: str) -> None:
    """The kinds that place a [[vehicles]] template among the platoon (acc_share's spacings, av_count's counts):
    sweep.`field` holds whole, distinct numbers from 0 (`zero`: what 0 means) to the platoon's length."""
    values, n = getattr(exp.sweep, field), exp.model.vehicles
    for m in values:
        if m != int(m) or m > n:
            raise ConfigError(f"sweep.{field} = {m!r}: allowed whole numbers from 0 ({zero}) to model.vehicles = {n}")
    if len(set(values)) != len(values):
        raise ConfigError(f"sweep.{field} = {list(values)}: values must differ")


def check_members(exp: Experiment, members: int | None = None, where: str = "sweep.members") -> None:
    """Members (the sweep's, or `members`) need something random to differ in: noise or a lossy link."""
    m = exp.sweep.members if members is None else members
    if m > 1 and not (exp.noise.on or exp.comm.on(exp.numerics.dt) or any(o.noise_values for o in exp.vehicles)):
        raise ConfigError(f"{where} = {m}: the experiment has no noise (every [noise] sigma is 0 and there is "
                          "no lossy [comm]), so every member would be the same run; allowed 1, or add noise")


def deterministic(exp: Experiment) -> Experiment:
    """The experiment without its noise and with a perfect link: what an ensemble is drawn around."""
    vehicles = tuple(dataclasses.replace(o, values=tuple((k, v) for k, v in o.values if k in o.model_values))
                     for o in exp.vehicles)
    vehicles = tuple(o for o in vehicles if o.values)
    return dataclasses.replace(exp, noise=Noise(), comm=Comm(), vehicles=vehicles,
                               sweep=dataclasses.replace(exp.sweep, members=1))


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


def run_models(exp: Experiment, values: dict[str, np.ndarray], a_lead: np.ndarray, stop_at_collision: bool,
               members: np.ndarray | None = None) -> dict:
    """One batch: run i is the experiment's model with parameter p set to values[p][i], and the noise of ensemble
    member members[i] (default: member 0 throughout)."""
    from .. import executors, simulate  # the numba kernel: loaded when a run starts

    n = len(next(iter(values.values())))
    members = np.zeros(n, dtype=np.int64) if members is None else np.asarray(members)
    models = [dataclasses.replace(exp.model, **{p: float(v[i]) for p, v in values.items()}) for i in range(n)]
    return executors.run_batch([simulate.platoon(exp, m, member=int(j)) for m, j in zip(models, members)], a_lead,
                               exp.numerics, stop_at_collision=stop_at_collision)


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
