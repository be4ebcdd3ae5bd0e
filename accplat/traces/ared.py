"""The Arizona Ring Experiments Dataset (ARED; docs/data.md): a folder of headerless per-car files
`Vehicle_<k>_Experiment_<X>.csv` (or `.csv.gz`), read as one trace on a ring.

Each file has four columns: time [s] (30 Hz), speed [m/s], position [m] (arc length, unwrapped, all cars in one
frame) and spacing [m] (the bumper-to-bumper gap to the car ahead). Car k follows car k - 1 and car 1 follows the
last car. For every pair position(leader) - position(follower) - spacing(follower) is constant in time: the
leader's length, which the reader takes from the data (the median of that difference). The frame wraps between
one pair of cars, whose spacing lacks one circumference (Experiment A: car 8, about -252 m); the reader adds the
circumference to that pair's spacing. The files do not fix the circumference (any value is consistent with them):
it is a named parameter, `CIRCUMFERENCE` = 260 m by default (Stern et al. 2018, Transportation Research Part C 89,
205-221), checked for plausibility: the unwrapped gap must look like its neighbours' (`check_circumference`).
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from ..config import ConfigError
from . import Vehicle, build, car_files, check_time, csv_table, open_text

CAR_FILE = re.compile(r"Vehicle_(\d+)_Experiment_\w+\.csv(?:\.gz)?")
CIRCUMFERENCE = 260.0  # [m] the ARED track (Stern et al. 2018)
COLUMNS = ("time", "speed", "position", "spacing")
# The plausibility of a circumference: the unwrapped pair's median gap must lie within this factor of the range of
# the other pairs' median gaps, and be > 0 throughout.
PLAUSIBLE = 2.0


def read(path: Path, sha256: str, circumference: float = CIRCUMFERENCE):
    """The folder (or a folder's one car file: refused, since the ring needs every car) as a trace."""
    if not path.is_dir():
        raise ConfigError(f"trace {path}: one ARED car file; pass the folder that holds every Vehicle_<k> file of "
                          "the experiment (the ring needs all its cars)")
    if not (np.isfinite(circumference) and circumference > 0):
        raise ConfigError(f"circumference = {circumference!r}: allowed a length > 0 m")
    files = car_files(path)
    cars = []
    for name, p in files:
        number = int(CAR_FILE.fullmatch(p.name).group(1))
        where = f"trace {p}"
        lines = open_text(p).splitlines()
        header, cols = csv_table(p, [",".join(COLUMNS)] + lines, 0, where)
        if len(header) != len(COLUMNS):
            raise ConfigError(f"{where}: {len(header)} columns; an ARED car file has 4: {', '.join(COLUMNS)}")
        check_time(where, cols["time"], 1)
        cars.append((number, cols))
    numbers = [n for n, _ in cars]
    if numbers != list(range(1, len(numbers) + 1)) or len(numbers) < 2:
        raise ConfigError(f"trace {path}: ARED cars must be numbered 1..N without a hole; found "
                          f"{', '.join(map(str, numbers))}")
    grid_time = np.unique(np.concatenate([c["time"] for _, c in cars]))
    # Put every car on the common grid to compare pairs sample by sample.
    on_grid = {}
    for n, c in cars:
        rows = np.searchsorted(grid_time, c["time"])
        full = {k: np.full(grid_time.size, np.nan) for k in ("position", "spacing")}
        for k in full:
            full[k][rows] = c[k]
        on_grid[n] = full
    lengths, gaps = {}, {}
    for n in numbers:
        ahead = n - 1 if n > 1 else numbers[-1]
        diff = on_grid[ahead]["position"] - on_grid[n]["position"] - on_grid[n]["spacing"]
        lengths[ahead] = float(np.nanmedian(diff))
        gaps[n] = on_grid[n]["spacing"]
    wrapped = [n for n in numbers if np.nanmedian(gaps[n]) < -circumference / 2.0]
    unwrapped = {n: (gaps[n] + circumference if n in wrapped else gaps[n]) for n in numbers}
    check_circumference(path, circumference, unwrapped, wrapped)
    columns = []
    for n, c in cars:
        rows = np.searchsorted(grid_time, c["time"])
        columns.append(dict(vehicle=Vehicle(n, f"Vehicle_{n}", n - 1 if n > 1 else numbers[-1], lengths[n],
                                            "recorded"),
                            time=c["time"], speed=c["speed"], position=c["position"], gap=unwrapped[n][rows]))
    notes = tuple(f"the frame wraps behind vehicle {n - 1 if n > 1 else numbers[-1]}: vehicle {n}'s spacing + "
                  f"{circumference:g} m" for n in wrapped)
    return build(path, sha256, "ared", columns, road="ring", circumference=circumference, notes=notes)


def check_circumference(path: Path, circumference: float, gaps: dict, wrapped: list[int]) -> None:
    """The circumference is plausible: exactly one pair wraps, and its unwrapped gap is > 0 and its median within
    PLAUSIBLE of the range of the other pairs' medians."""
    where = f"trace {path}"
    if len(wrapped) != 1:
        raise ConfigError(f"{where}: {len(wrapped)} pairs of cars wrap around the ring with circumference = "
                          f"{circumference:g} m; one frame wraps once (check the circumference)")
    n = wrapped[0]
    others = [float(np.nanmedian(g)) for k, g in gaps.items() if k != n]
    got = float(np.nanmedian(gaps[n]))
    lo, hi = min(others) / PLAUSIBLE, max(others) * PLAUSIBLE
    if not (lo <= got <= hi) or np.nanmin(gaps[n]) <= 0:
        raise ConfigError(f"circumference = {circumference:g} m: car {n}'s gap across the wrap would be {got:.3g} m "
                          f"(least {float(np.nanmin(gaps[n])):.3g} m), unlike its neighbours' ({min(others):.3g} to "
                          f"{max(others):.3g} m); the ARED track is {CIRCUMFERENCE:g} m (Stern et al. 2018)")
