"""The one declaration of the model's parameters: the shared actuator's here (Eqs. 2.1, 5.1-5.2), each control
law's in its module (accplat.laws).

Everything that names a model parameter derives from `MODEL_PARAMS`: the `Model` config section's fields
(default, range, doc), the parameters a sweep may vary (`SWEEPABLE`), those a `[[vehicles]]` override may set for
some vehicles (`PER_VEHICLE`, a mixed platoon), which law owns which (`LAW_PARAMS`) and the axis labels of the
figures (`label`).
"""

from __future__ import annotations

from .parameter import Param


# The actuator every law's command goes through: clip to [-b_max, a_max], feedback xi, delay t_d, lag tau.
ACTUATOR_PARAMS = (
    Param("a_max", "a_{max}", "m/s^2", "acceleration limit a_max", 1.0, gt=0.0, le=100.0, fit=(0.2, 5.0)),
    # None: equal to a_max (the paper's symmetric limit); config.resolve fills it in, so the resolved config states it
    Param("b_max", "b_{max}", "m/s^2", "braking limit b_max (default: a_max)", None, gt=0.0, le=100.0,
          fit=(0.2, 10.0)),
    Param("tau", r"\tau", "s", "mechanical lag tau", 0.0, ge=0.0, le=100.0, sweepable=True,
          fit=(0.0, 2.0)),
    Param("td", "t_d", "s", "explicit delay t_d", 0.0, ge=0.0, le=100.0, sweepable=True, fit=(0.0, 1.0)),
    Param("xi", r"\xi", "", "acceleration-feedback gain xi", 0.0, gt=-1.0, le=100.0, sweepable=True,
          fit=(0.0, 2.0)),
)


def _law_params() -> tuple[dict[str, tuple[str, ...]], tuple[Param, ...]]:
    """Each law's parameter names, and every law parameter once (a law may share another's, as cacc davis's)."""
    from .laws import LAWS

    owned, seen = {}, {}
    for law, module in LAWS.items():
        for p in module.PARAMS:
            if p.name in seen and seen[p.name] != p:
                raise ImportError(f"law {law!r} declares {p.name!r} differently from another law")
            seen[p.name] = p
        owned[law] = tuple(p.name for p in module.PARAMS)
    return owned, tuple(seen.values())


LAW_PARAMS, _ALL_LAW_PARAMS = _law_params()
MODEL_PARAMS = _ALL_LAW_PARAMS + ACTUATOR_PARAMS
BY_NAME = {p.name: p for p in MODEL_PARAMS}
SWEEPABLE = tuple(p.name for p in MODEL_PARAMS if p.sweepable)
PER_VEHICLE = ("law",) + tuple(p.name for p in MODEL_PARAMS if p.per_vehicle)  # the keys of a [[vehicles]] override


def label(name: str) -> str:
    """A figure axis label for a parameter, e.g. '$\\alpha$ [1/s]'; other names are returned unchanged."""
    p = BY_NAME.get(name)
    if p is None:
        return name
    unit = f" [{p.unit.replace('^2', '$^2$')}]" if p.unit else ""
    return f"${p.symbol}${unit}"
