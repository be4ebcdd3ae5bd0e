"""The one declaration of the model's parameters (Eqs. 2.1-2.3, 5.1-5.2).

Everything that names a model parameter derives from `MODEL_PARAMS`: the `Model` config section's fields
(default, range, doc), the kernel's parameter columns (`KERNEL_COLUMNS`, the order of `simulate.param_row`),
the parameters a sweep may vary (`SWEEPABLE`), those a `[[vehicles]]` override may set for some vehicles
(`PER_VEHICLE`, a mixed platoon) and the axis labels of the figures (`label`).
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Param:
    """One model parameter: its config name, symbol (LaTeX, without $), unit, default and allowed range."""

    name: str
    symbol: str
    unit: str
    doc: str
    default: float | None
    gt: float | None = None
    ge: float | None = None
    le: float | None = None
    kernel: bool = True  # a float column of the kernel's parameter matrix (t_d enters as a step count instead)
    sweepable: bool = False  # a sweep may vary it (an axis, a bisected row, a panel)
    per_vehicle: bool = True  # a [[vehicles]] override may set it for one vehicle or a range (a mixed platoon)


MODEL_PARAMS = (
    Param("alpha", r"\alpha", "1/s", "sensitivity alpha", 2.0, gt=0.0, le=1000.0, sweepable=True),
    Param("k", "k", "1/s", "relative-velocity gain k", 1.0, ge=-100.0, le=100.0, sweepable=True),
    Param("h", "h", "s", "headway time h", 1.0, gt=0.0, le=100.0),
    Param("a_max", "a_{max}", "m/s^2", "acceleration limit a_max", 1.0, gt=0.0, le=100.0),
    # None: equal to a_max (the paper's symmetric limit); config.resolve fills it in, so the resolved config states it
    Param("b_max", "b_{max}", "m/s^2", "braking limit b_max (default: a_max)", None, gt=0.0, le=100.0),
    Param("v_max", "v_{max}", "m/s", "speed limit v_max of V_op", 32.0, gt=0.0, le=1000.0, per_vehicle=False),
    Param("tau", r"\tau", "s", "mechanical lag tau", 0.0, ge=0.0, le=100.0, sweepable=True),
    Param("td", "t_d", "s", "explicit delay t_d", 0.0, ge=0.0, le=100.0, kernel=False, sweepable=True),
    Param("xi", r"\xi", "", "acceleration-feedback gain xi", 0.0, gt=-1.0, le=100.0, sweepable=True),
)

BY_NAME = {p.name: p for p in MODEL_PARAMS}
KERNEL_COLUMNS = tuple(p.name for p in MODEL_PARAMS if p.kernel)  # column order of the kernel's parameter matrix
COLUMN = {name: i for i, name in enumerate(KERNEL_COLUMNS)}
SWEEPABLE = tuple(p.name for p in MODEL_PARAMS if p.sweepable)
PER_VEHICLE = tuple(p.name for p in MODEL_PARAMS if p.per_vehicle)  # the keys of a [[vehicles]] override


def label(name: str) -> str:
    """A figure axis label for a parameter, e.g. '$\\alpha$ [1/s]'; other names are returned unchanged."""
    p = BY_NAME.get(name)
    if p is None:
        return name
    unit = f" [{p.unit.replace('^2', '$^2$')}]" if p.unit else ""
    return f"${p.symbol}${unit}"
