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


# ----------------------------------------------------------------------------------------------------------
# Adaptive maps: run a coarse grid, refine only where the classes disagree.

Classify = Callable[[np.ndarray], np.ndarray]  # (flat cell indices) -> class per cell (ints), one kernel batch


def coarse_step(n: int, coarse_num: int) -> int:
    """The block size (in grid steps) of an axis of n points on a coarse grid of about coarse_num points."""
    return max(1, (n - 1) // max(1, coarse_num - 1))


def refine(shape: tuple[int, ...], classify: Classify, known: np.ndarray, coarse: tuple[int, int]
           ) -> tuple[np.ndarray, np.ndarray, int]:
    """The class of every cell of a (nx, ny) grid, or of (panels, nx, ny) grids refined together, running only
    part of it: the cells of a coarse grid (every coarse[0]-th x and coarse[1]-th y index, and the last), then,
    block by block, the cells of every block whose run cells (its corners, and any cell of its edges a
    neighbour ran) disagree in class or whose cells disagree in their `known` class (an int per cell computed
    without the kernel, e.g. the linear analysis: a block it cuts is refined whatever the corners say). A block
    that agrees takes its corners' class for all its cells. Blocks are halved (in index, the larger side first)
    until they are one step wide; each level's new cells, of every panel, go to `classify` (flat indices into
    the whole shape) as one batch.

    Returns (class per cell, whether the cell was run, number of batches). What it can miss: a feature smaller
    than a coarse block that touches none of its corners and no change of `known` (an island of collisions
    inside a block whose corners and linear classes all agree)."""
    flat_shape = tuple(shape)
    shape = (1, *flat_shape) if len(flat_shape) == 2 else flat_shape
    panels, nx, ny = shape
    cls = np.full(shape, -1, dtype=np.int64)
    ran = np.zeros(shape, dtype=bool)
    known = np.asarray(known).reshape(shape)
    xs = np.unique(np.r_[np.arange(0, nx, coarse[0]), nx - 1])
    ys = np.unique(np.r_[np.arange(0, ny, coarse[1]), ny - 1])
    batches = 0

    def run(points):
        """Classify the cells (p, i, j) not run yet, in one batch."""
        nonlocal batches
        points = np.unique(np.asarray(points, dtype=np.int64).reshape(-1, 3), axis=0)
        points = points[~ran[points[:, 0], points[:, 1], points[:, 2]]]
        if points.size:
            where = (points[:, 0], points[:, 1], points[:, 2])
            cls[where] = np.asarray(classify(np.ravel_multi_index(where, shape)), dtype=np.int64)
            ran[where] = True
            batches += 1

    run(np.array(np.meshgrid(np.arange(panels), xs, ys, indexing="ij")).reshape(3, -1).T)
    blocks = [(p, int(a), int(b), int(c), int(d)) for p in range(panels) for a, b in zip(xs[:-1], xs[1:])
              for c, d in zip(ys[:-1], ys[1:])]
    while blocks:
        split = []
        for p, i0, i1, j0, j1 in blocks:
            box = (p, slice(i0, i1 + 1), slice(j0, j1 + 1))
            seen, inner = cls[box][ran[box]], known[box]  # the corners, and any cell a neighbour's refinement ran
            if (seen == seen[0]).all() and (inner == inner.flat[0]).all():
                cls[box] = np.where(ran[box], cls[box], seen[0])
                continue
            if i1 - i0 <= 1 and j1 - j0 <= 1:
                continue  # every cell of a one-step block is a corner: all run
            if i1 - i0 >= j1 - j0:
                m = (i0 + i1) // 2
                split += [(p, i0, m, j0, j1), (p, m, i1, j0, j1)]
            else:
                m = (j0 + j1) // 2
                split += [(p, i0, i1, j0, m), (p, i0, i1, m, j1)]
        run([(p, i, j) for p, a, b, c, d in split for i, j in ((a, c), (a, d), (b, c), (b, d))])
        blocks = split
    return cls.reshape(flat_shape), ran.reshape(flat_shape), batches
