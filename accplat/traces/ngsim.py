"""NGSIM (docs/data.md): the 6-car chain files and the US DOT trajectory table.

**Chains** (`ngsim_chain`; e.g. PERL's I-80 chains): header `t1,ID1,Y1,v1,a1,ID2,Y2,v2,a2,...`, 10 Hz; `Yk` [m] the
front bumper's position along the lane, `vk` [m/s], `ak` [m/s^2]; the k-th column group is vehicle k, car 1
leads, car k follows car k - 1. No gap column and no lengths: the gap follows from positions minus the model's
vehicle length D (accplat.traces.Trace.following_gap).

**The US DOT trajectory table** (`ngsim`): one row per vehicle and frame, columns `Vehicle_ID, Frame_ID,
Global_Time, Local_X, Local_Y, v_Length, v_Vel, v_Acc, Lane_ID, Preceding, Following, Space_Headway`, in feet and
feet per second at 10 Hz (US DOT's documentation). The reader converts to metres; time is Frame_ID / 10 [s]. A
vehicle's chain is its first run of frames in one lane behind one preceding vehicle (`Preceding` != 0): a lane
change, or a new vehicle ahead, ends it, and its later frames are left out (counted in the trace's notes). Its
gap is `Space_Headway` (front to front) minus the preceding vehicle's length; its length is its `v_Length`.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from ..config import ConfigError
from . import Vehicle, build, check_time, csv_table, open_text

FOOT = 0.3048  # [m]
FRAME = 0.1  # [s] the US DOT table's frame
GROUP = ("ID", "Y", "v", "a")
TABLE = ("Vehicle_ID", "Frame_ID", "Local_Y", "v_Length", "v_Vel", "Lane_ID", "Preceding", "Space_Headway")


def read_chain(path: Path, sha256: str):
    """A chain file (module docstring)."""
    where = f"trace {path}"
    lines = open_text(path).splitlines()
    header, cols = csv_table(path, lines, 1)
    k = 1
    columns = []
    t = cols.get("t1")
    if t is None:
        raise ConfigError(f"{where}: an NGSIM chain file's first column is t1")
    check_time(where, t, 2, "t1")
    while f"ID{k}" in cols:
        missing = [f"{g}{k}" for g in GROUP if f"{g}{k}" not in cols]
        if missing:
            raise ConfigError(f"{where}: vehicle {k} has no column {missing[0]}")
        for g in ("Y", "v"):
            if not np.isfinite(cols[f"{g}{k}"]).any():
                raise ConfigError(f"{where}: column {g}{k} has no samples")
        ids = cols[f"ID{k}"][np.isfinite(cols[f"ID{k}"])]
        label = f"ID {int(ids[0])}" if ids.size and np.all(ids == ids[0]) else f"car {k}"
        ok = np.isfinite(cols[f"v{k}"])
        columns.append(dict(vehicle=Vehicle(k, label, k - 1 if k > 1 else None, None, "positions" if k > 1 else ""),
                            time=t[ok], speed=cols[f"v{k}"][ok], position=cols[f"Y{k}"][ok]))
        k += 1
    extra = [h for h in header if not re.fullmatch(r"t1|(ID|Y|v|a)\d+", h)]
    if extra or len(columns) < 2:
        raise ConfigError(f"{where}: an NGSIM chain has t1 and groups IDk,Yk,vk,ak for k = 1, 2, ...; "
                          + (f"found column {extra[0]!r}" if extra else "found fewer than two vehicles"))
    return build(path, sha256, "ngsim_chain", columns)


def read_table(path: Path, sha256: str):
    """A US DOT trajectory table (module docstring)."""
    where = f"trace {path}"
    lines = open_text(path).splitlines()
    header, cols = csv_table(path, lines, 1)
    missing = [c for c in TABLE if c not in cols]
    if missing:
        raise ConfigError(f"{where}: no column {missing[0]!r}; the US DOT trajectory table has {', '.join(TABLE)}")
    for c in TABLE:
        bad = np.flatnonzero(~np.isfinite(cols[c]))
        if bad.size:
            raise ConfigError(f"{where}: line {int(bad[0]) + 2}, column {c!r} is empty: allowed a number")
    ids = cols["Vehicle_ID"].astype(np.int64)
    order = np.lexsort((cols["Frame_ID"], ids))
    lengths = {}
    for vid in np.unique(ids):
        lengths[int(vid)] = float(np.median(cols["v_Length"][ids == vid])) * FOOT
    columns, dropped = [], 0
    for vid in np.unique(ids):
        rows = order[ids[order] == vid]
        frames = cols["Frame_ID"][rows]
        back = np.flatnonzero(np.diff(frames) <= 0)
        if back.size:
            raise ConfigError(f"{where}: line {int(rows[back[0] + 1]) + 2}: vehicle {int(vid)}'s Frame_ID "
                              f"{int(frames[back[0] + 1])} repeats or goes backwards")
        lane, prec = cols["Lane_ID"][rows], cols["Preceding"][rows].astype(np.int64)
        # the chain: the first run of frames in the first lane behind the first vehicle ahead (0: none)
        same = (lane == lane[0]) & (prec == prec[0])
        first_break = np.flatnonzero(~same)
        keep = rows[: first_break[0]] if first_break.size else rows
        ahead = int(prec[0]) or None
        dropped += rows.size - keep.size
        t = cols["Frame_ID"][keep] * FRAME
        check_time(where, t, 0, f"vehicle {int(vid)}'s time")
        c = dict(time=t, speed=cols["v_Vel"][keep] * FOOT, position=cols["Local_Y"][keep] * FOOT)
        if ahead is not None:
            c["gap"] = cols["Space_Headway"][keep] * FOOT - lengths.get(ahead, np.nan)
            note = "" if ahead in lengths else f"vehicle {int(vid)}'s preceding vehicle {ahead} is not in the table"
            source = "recorded" if ahead in lengths else ""
        else:
            source, note = "", ""
        c["vehicle"] = Vehicle(int(vid), f"Vehicle_ID {int(vid)}", ahead, lengths[int(vid)], source, note)
        columns.append(c)
    notes = (f"{dropped} samples after a lane change or a change of the vehicle ahead left out",) if dropped else ()
    return build(path, sha256, "ngsim", columns, notes=notes)
