"""The one search every sweep uses: a coarse scan for the first failure, then bisection of the bracket.

A sweep's verdict along a line of parameter values (a row of k, a ray in the dx-dv plane, ...) is "fails"
(a collision, a divergence, no recovery) or not. `first_failure` reads a scan's verdicts; `bisect` halves
brackets [good, bad] of many lines at once, one kernel batch per halving; `bisection_steps` is the number of
halvings a bracket needs, which the kinds' `planned_runs` use too.
"""

from __future__ import annotations

import math
from typing import Callable

import numpy as np


def scan_points(start: float, stop: float, step: float) -> np.ndarray:
    """start, start + step, ... up to stop (inclusive, to 1e-9 of a step)."""
    n = int(math.floor((stop - start) / step + 1e-9)) + 1
    return start + step * np.arange(n)


def bisection_steps(width: float, resolution: float) -> int:
    """Halvings that take a bracket of `width` to at most `resolution`."""
    return max(0, math.ceil(math.log2(width / resolution) - 1e-12))


def first_failure(bad: np.ndarray, counts: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Per line (row of `bad`, shape (lines, points)): the index of the first point that fails and counts
    (-1 where none), and whether the verdict is monotone: every counted point from there on fails too.

    `counts` (same shape, default all) marks the points that take part: a point not counted is neither a
    first failure nor a break of monotonicity. Reverse the point axis to search from the far end.
    """
    counts = np.ones(bad.shape, dtype=bool) if counts is None else counts
    eligible = bad & counts
    has = eligible.any(axis=1)
    j = np.where(has, np.argmax(eligible, axis=1), -1)
    monotone = np.array([bool(bad[i, j[i]:][counts[i, j[i]:]].all()) if has[i] else True for i in range(bad.shape[0])],
                        dtype=bool)
    return j, monotone


SAME = 1e-12  # a snapped midpoint this close to a bracket end is that end

Fails = Callable[[np.ndarray, np.ndarray], np.ndarray]  # (line indices, values) -> fails per line


def bisect(good: np.ndarray, bad: np.ndarray, fails: Fails, *, steps: int | None = None,
           resolution: float | None = None, snap: Callable[[np.ndarray], np.ndarray] | None = None,
           on_step: Callable[[], None] | None = None) -> tuple[np.ndarray, np.ndarray, int]:
    """Halve the brackets [good[i], bad[i]] (NaN: no bracket) until each is decided; return the new
    (good, bad) arrays and the number of evaluations made.

    A line is halved at a step while both: fewer than `steps` halvings were made (when given; a count planned
    from the bracket width keeps `planned_runs` exact) and its bracket is wider than `resolution` (when given).
    The midpoint is taken through `snap` (values the kernel can take, e.g. a delay on the dt grid); a midpoint
    that snaps onto an end of its bracket (within SAME) would repeat a known verdict, so it is not run and the
    line stops.
    `fails(lines, values)` runs one batch. `on_step` is called after every halving (progress).
    """
    if steps is None and resolution is None:
        raise ValueError("bisect needs steps, resolution or both")
    good, bad = np.array(good, dtype=float), np.array(bad, dtype=float)
    active = np.flatnonzero(~(np.isnan(good) | np.isnan(bad)))
    runs = 0
    step = 0
    while active.size and (steps is None or step < steps):
        if resolution is not None:
            active = active[np.abs(bad[active] - good[active]) > resolution]
        mid = (good[active] + bad[active]) / 2
        if snap is not None:
            mid = snap(mid)
            inside = (np.abs(mid - good[active]) > SAME) & (np.abs(mid - bad[active]) > SAME)
            active, mid = active[inside], mid[inside]
        if active.size:
            f = np.asarray(fails(active, mid), dtype=bool)
            runs += active.size
            bad[active] = np.where(f, mid, bad[active])
            good[active] = np.where(f, good[active], mid)
        step += 1
        if on_step is not None:
            on_step()
        if steps is None and not active.size:
            break
    return good, bad, runs
