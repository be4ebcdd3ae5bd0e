"""What a parameter declaration is (accplat.params gathers them; each law declares its own in accplat.laws)."""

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
    sweepable: bool = False  # a sweep may vary it (an axis, a bisected row, a panel)
    per_vehicle: bool = True  # a [[vehicles]] override may set it for one vehicle or a range (a mixed platoon)
    # The range a calibration searches when it is not given bounds (accplat.calibrate; docs/calibration.md): a
    # plausible span inside the declared one, wide enough for the values published for the law. None: not searched
    # without --bounds.
    fit: tuple[float, float] | None = None
