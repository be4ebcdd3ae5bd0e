"""JRC OpenACC campaign files (ZalaZone and AstaZero layout; docs/data.md).

Five metadata lines (`Date,D,M,YYYY`; `Vehicle_order,veh1,veh2,...` with a trailing comma;
`Number_of_vehicles,N`; `ACC,1|0`; `Distance_setting,S|M|L`), then the header `Time,Speed1,E1,N1,Lon1,Lat1,Alt1,
...,IVS1,IVS2,...` and the data at 10 Hz. `Speedk` [m/s] is vehicle k (vehicle 1, the target car, leads);
`IVSk` [m] is the bumper-to-bumper gap from vehicle k to vehicle k + 1 (from GNSS, minus a constant that differs
by file), so vehicle k + 1's recorded gap. `Ek`, `Nk` are plane coordinates, not a position along the road: the
trace has no positions, and the fits use IVS. Vehicles listed without columns (no data) are left out; a vehicle
whose leader has no IVS column has no gap and cannot be fitted.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from ..config import ConfigError
from . import Vehicle, build, check_time, csv_table, open_text

METADATA = ("Date", "Vehicle_order", "Number_of_vehicles", "ACC", "Distance_setting")
SPEED = re.compile(r"Speed(\d+)")
GAP = re.compile(r"IVS(\d+)")


def read(path: Path, sha256: str):
    """The file as a trace (module docstring)."""
    where = f"trace {path}"
    lines = open_text(path).splitlines()
    if len(lines) < len(METADATA) + 2:
        raise ConfigError(f"{where}: an OpenACC file has {len(METADATA)} metadata lines, a header and data; this "
                          f"has {len(lines)} lines")
    meta = {}
    for k, name in enumerate(METADATA):
        cells = [c.strip() for c in lines[k].split(",")]
        if cells[0] != name:
            raise ConfigError(f"{where}: line {k + 1} should start with {name!r} (OpenACC metadata), found "
                              f"{cells[0]!r}")
        meta[name] = [c for c in cells[1:] if c]
    try:
        count = int(meta["Number_of_vehicles"][0])
    except (IndexError, ValueError):
        raise ConfigError(f"{where}: line 3, Number_of_vehicles is {lines[2]!r}: allowed a whole number") from None
    labels = meta["Vehicle_order"]
    if len(labels) != count:
        raise ConfigError(f"{where}: line 2 lists {len(labels)} vehicles but line 3 says Number_of_vehicles = "
                          f"{count}")
    header_line = len(METADATA) + 1
    header, cols = csv_table(path, lines[len(METADATA):], header_line)
    if header[0] != "Time":
        raise ConfigError(f"{where}: line {header_line}: the header's first column should be 'Time', found "
                          f"{header[0]!r}")
    t = cols["Time"]
    check_time(where, t, header_line + 1, "Time")
    recorded = sorted(int(m.group(1)) for h in header if (m := SPEED.fullmatch(h)))
    gaps = sorted(int(m.group(1)) for h in header if (m := GAP.fullmatch(h)))
    for name, k in [(f"Speed{k}", k) for k in recorded] + [(f"IVS{k}", k) for k in gaps]:
        if not 1 <= k <= count:
            raise ConfigError(f"{where}: line {header_line}, column {name}: vehicle {k} is beyond "
                              f"Number_of_vehicles = {count}")
        if not np.isfinite(cols[name]).any():
            raise ConfigError(f"{where}: column {name} has no samples")
    columns = []
    for k in recorded:
        ahead = k - 1 if k > 1 else None
        c = dict(time=t, speed=cols[f"Speed{k}"])
        if ahead is not None and f"IVS{ahead}" in cols:
            c["gap"] = cols[f"IVS{ahead}"]
            source, note = "recorded", ""
        else:
            source = ""
            note = "" if ahead is None else f"vehicle {k} has no recorded gap (the file has no IVS{ahead})"
        ok = np.isfinite(c["speed"])
        c = {n: (a[ok] if isinstance(a, np.ndarray) else a) for n, a in c.items()}
        c["vehicle"] = Vehicle(k, labels[k - 1], ahead, None, source, note)
        columns.append(c)
    notes = (f"ACC {'on' if meta['ACC'][:1] == ['1'] else 'off (human driving)'}; distance setting "
             f"{(meta['Distance_setting'] or ['none'])[0]}",)
    return build(path, sha256, "openacc", columns, notes=notes)
