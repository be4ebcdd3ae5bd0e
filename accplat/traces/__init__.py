"""Measured car-following data (docs/data.md): one reader per format, each giving one `Trace`.

A trace holds its vehicles in the file's order, on one sample grid (the union of every vehicle's sample times):
speed, the recorded bumper-to-bumper gap to the vehicle directly ahead where the file has one, and the position
along the road where it has one, NaN where a vehicle has no sample. Vehicle numbers are the file's own (OpenACC's
`Speed3` is vehicle 3, ARED's `Vehicle_3` is 3, an NGSIM chain's k-th column group is k, the US DOT table's
`Vehicle_ID` itself, the tidy form's as written). Each vehicle names the vehicle directly ahead (`ahead`), or none.

A fit (accplat.calibrate) simulates a vehicle behind its recorded leader over **stretches**: runs of samples on a
regular grid where every quantity it needs is recorded and every gap is > 0 (a gap <= 0 is not car following: the
recorded car is beside or past the one ahead, or the file's gap is an artefact). `stretches` finds them.

Formats (`FORMATS`), detected from the file (`detect`) or named (`--format`): tidy, openacc, ared, ngsim_chain,
ngsim.
"""

from __future__ import annotations

import gzip
import hashlib
import io
import math
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from ..config import ConfigError

FORMATS = ("tidy", "openacc", "ared", "ngsim_chain", "ngsim")
# Speeds down to this much below zero are sensor noise at a stop (ARED dips to about -0.3 m/s): set to 0 and
# counted (`Trace.clipped`). Below it a file is refused: a car does not reverse in a platoon.
NEGATIVE_SPEED_TOLERANCE = 0.5  # [m/s]
# The default shortest stretch a fit keeps [s]: the 25 s NGSIM chains stay whole.
MIN_STRETCH = 20.0
# Two sample times closer than this (relative) are one sample: decimal times from different columns or vehicles
# differ in their last bits.
SAME_TIME = 1e-9
# A stretch ends where consecutive samples are further apart than this many sampling intervals (a row missing).
GRID_BREAK = 1.5
# The Savitzky-Golay filter of the recorded accelerations (`accelerations`): a quadratic over this window [s].
ACCEL_WINDOW = 1.0
ACCEL_ORDER = 2


@dataclass(frozen=True)
class Vehicle:
    """One recorded vehicle: the file's number and label, the number of the vehicle directly ahead (None: it
    leads, or its leader is not in the file), its length [m] where the data determine it, and where its gap to the
    vehicle ahead comes from (`gap_source`: 'recorded', 'positions' or '' for none, with `note` saying why)."""

    number: int
    label: str
    ahead: int | None
    length: float | None = None
    gap_source: str = ""
    note: str = ""


@dataclass(frozen=True)
class Trace:
    """A measured trace (module docstring). Arrays are (samples, vehicles) in the order of `vehicles`, read-only.
    `gap` is the file's own gap column (NaN where it has none: see `following_gap`); `position` the front bumper
    along the road, NaN where the file has none. `clipped`: per vehicle, the small negative speeds set to 0.
    `sha256`: the content hash of what was read (uncompressed)."""

    path: str
    sha256: str
    format: str
    time: np.ndarray
    vehicles: tuple[Vehicle, ...]
    speed: np.ndarray
    gap: np.ndarray
    position: np.ndarray
    road: str = "open"
    circumference: float | None = None
    clipped: tuple[int, ...] = ()
    notes: tuple[str, ...] = field(default=())

    @property
    def numbers(self) -> list[int]:
        """The vehicles' numbers, in order."""
        return [v.number for v in self.vehicles]

    def index(self, number: int) -> int:
        """The column of vehicle `number`."""
        try:
            return self.numbers.index(number)
        except ValueError:
            raise ConfigError(f"trace {self.path}: no vehicle {number}; its vehicles are "
                              f"{', '.join(map(str, self.numbers))}") from None

    @property
    def dt(self) -> float:
        """The sampling interval: the median step of the sample grid [s]."""
        return float(np.median(np.diff(self.time))) if self.time.size > 1 else math.nan

    def ahead_index(self, i: int) -> int | None:
        """The column of the vehicle directly ahead of column i, None if it has none in the trace."""
        a = self.vehicles[i].ahead
        return None if a is None or a not in self.numbers else self.numbers.index(a)

    def following_gap(self, D: float) -> np.ndarray:
        """(samples, vehicles): each vehicle's gap to the vehicle directly ahead: the recorded gap where the file
        has a gap column for it (a missing sample stays missing), else from positions, x_ahead - x - L with the
        leader's length L where the data determine it and D otherwise (Eq. 4.14), on a ring modulo its
        circumference; NaN for a vehicle with neither."""
        out = np.full(self.speed.shape, np.nan)
        for i, v in enumerate(self.vehicles):
            j = self.ahead_index(i)
            if v.gap_source == "recorded":
                out[:, i] = self.gap[:, i]
            elif v.gap_source == "positions" and j is not None:
                length = self.vehicles[j].length
                g = self.position[:, j] - self.position[:, i] - (D if length is None else length)
                if self.road == "ring":
                    g = np.mod(g, self.circumference)
                out[:, i] = g
        return out

    def fittable(self, number: int) -> str:
        """'' if vehicle `number` can be fitted behind its recorded leader, else why not (one phrase)."""
        i = self.index(number)
        v = self.vehicles[i]
        if v.ahead is None:
            return v.note or f"vehicle {number} has no vehicle ahead in the file"
        if self.ahead_index(i) is None:
            return v.note or f"vehicle {number}'s leader, vehicle {v.ahead}, is not recorded"
        if not v.gap_source:
            return v.note or f"vehicle {number} has no recorded gap and no positions"
        return ""

    def chain(self) -> list[int]:
        """The columns of the platoon that a shared fit (`--follower 0`) simulates: the first vehicle, then the
        vehicle whose leader it is, and so on while each can be fitted behind the one before."""
        out = [0]
        while True:
            nxt = [i for i, v in enumerate(self.vehicles) if v.ahead == self.vehicles[out[-1]].number
                   and i not in out and not self.fittable(v.number)]
            if not nxt:
                return out
            out.append(nxt[0])

    def span(self, t0: float, t1: float) -> Trace:
        """The samples with t0 <= time <= t1 (the file's own time, both ends included)."""
        keep = (self.time >= t0 - SAME_TIME * max(1.0, abs(t0))) & (self.time <= t1 + SAME_TIME * max(1.0, abs(t1)))
        if keep.sum() < 2:
            raise ConfigError(f"span = {t0:g}:{t1:g}: the trace {self.path} has fewer than two samples there; its "
                              f"time runs {float(self.time[0]):g} to {float(self.time[-1]):g} s")
        arrays = {n: _frozen(getattr(self, n)[keep]) for n in ("time", "speed", "gap", "position")}
        return replace(self, **arrays)


def _frozen(a: np.ndarray) -> np.ndarray:
    """a, read-only."""
    a.setflags(write=False)
    return a


def parse_span(text: str) -> tuple[float, float] | None:
    """--span T0:T1 as two floats (T0 <= T1); '' is None."""
    if not text.strip():
        return None
    parts = text.split(":")
    try:
        t0, t1 = (float(p) for p in parts)
    except ValueError:
        raise ConfigError(f"span = {text!r}: expected T0:T1, two times in the file's own seconds") from None
    if not (math.isfinite(t0) and math.isfinite(t1)) or t0 >= t1:
        raise ConfigError(f"span = {text!r}: expected finite T0 < T1")
    return t0, t1


# ---------------------------------------------------------------------------------------------- building a trace


def build(path: Path | str, sha256: str, fmt: str, columns: list[dict], *, road: str = "open",
          circumference: float | None = None, notes: tuple[str, ...] = ()) -> Trace:
    """A trace from per-vehicle columns, each a dict with `vehicle` (a Vehicle), `time`, `speed` and optionally
    `gap`, `position` (arrays of one length): put on one grid (the union of the sample times), small negative
    speeds set to 0 and counted, larger ones refused."""
    where = f"trace {path}"
    times = np.concatenate([c["time"] for c in columns])
    grid = np.unique(times)
    if grid.size > 1:  # merge times that differ only in their last bits
        close = np.diff(grid) <= SAME_TIME * np.maximum(1.0, np.abs(grid[1:]))
        grid = grid[np.r_[True, ~close]]
    S, V = grid.size, len(columns)
    speed, gap, position = (np.full((S, V), np.nan) for _ in range(3))
    clipped = []
    for i, c in enumerate(columns):
        t = c["time"]
        rows = np.clip(np.searchsorted(grid, t - SAME_TIME * np.maximum(1.0, np.abs(t))), 0, S - 1)
        v = np.array(c["speed"], dtype=float)
        neg = v < 0
        if np.any(v < -NEGATIVE_SPEED_TOLERANCE):
            k = int(np.flatnonzero(v < -NEGATIVE_SPEED_TOLERANCE)[0])
            raise ConfigError(f"{where}: vehicle {c['vehicle'].number}'s speed at t = {float(t[k]):g} s is "
                              f"{float(v[k]):g} m/s: allowed >= -{NEGATIVE_SPEED_TOLERANCE:g} m/s (smaller negative "
                              "speeds at a stop are sensor noise and are set to 0)")
        v[neg] = 0.0
        clipped.append(int(neg.sum()))
        speed[rows, i] = v
        if "gap" in c:
            gap[rows, i] = c["gap"]
        if "position" in c:
            position[rows, i] = c["position"]
    return Trace(str(path), sha256, fmt, _frozen(grid), tuple(c["vehicle"] for c in columns), _frozen(speed),
                 _frozen(gap), _frozen(position), road, circumference, tuple(clipped), notes)


# ---------------------------------------------------------------------------------------------- reading files


def open_text(path: Path) -> str:
    """A file's text, gunzipped where it ends in .gz; one-line errors for an unreadable or non-UTF-8 file."""
    where = f"trace {path}"
    try:
        raw = gzip.decompress(path.read_bytes()) if path.suffix == ".gz" else path.read_bytes()
    except FileNotFoundError:
        raise ConfigError(f"{where}: file not found") from None
    except OSError as e:
        raise ConfigError(f"{where}: cannot read: {getattr(e, 'strerror', None) or e}") from None
    except (EOFError, gzip.BadGzipFile) as e:
        raise ConfigError(f"{where}: not a readable gzip file ({e})") from None
    try:
        return raw.decode("utf-8-sig")
    except UnicodeDecodeError:
        raise ConfigError(f"{where}: not UTF-8 text (a CSV or .csv.gz; or a .parquet file in the tidy form)") \
            from None


def content_sha256(path: Path, where: str = "") -> str:
    """The sha256 of what a reader reads: a file's uncompressed content (a .gz is hashed decompressed, as the
    catalogue's hashes are of the origin's plain files); a folder (ARED) hashes the sorted list of its car files'
    names (without .gz) and content hashes."""
    where = where or f"trace {path}"
    if path.is_dir():
        files = car_files(path)
        lines = "".join(f"{name}\t{content_sha256(p, where)}\n" for name, p in files)
        return hashlib.sha256(lines.encode()).hexdigest()
    if not path.is_file():
        raise ConfigError(f"{where}: file not found")
    from .. import data

    try:
        return data.content_sha256(path)
    except OSError as e:
        raise ConfigError(f"{where}: cannot read: {e.strerror or e}") from None


def car_files(folder: Path) -> list[tuple[str, Path]]:
    """An ARED folder's per-car files (Vehicle_<k>_....csv[.gz]), by car number: (name without .gz, path)."""
    from .ared import CAR_FILE

    found = []
    for p in folder.iterdir():
        m = CAR_FILE.fullmatch(p.name)
        if m:
            found.append((int(m.group(1)), p.name.removesuffix(".gz"), p))
    return [(name, p) for _, name, p in sorted(found)]


def check_catalogued(path: Path) -> None:
    """A file of the data catalogue must have its catalogued content (accplat.data)."""
    from .. import data

    targets = [p for _, p in car_files(path)] if path.is_dir() else [path]
    for p in targets:
        data.check_catalogued(p)


def detect(path: Path) -> str:
    """The format of a file or folder, from its content (module docstring); one-line error listing the known ones."""
    where = f"trace {path}"
    if path.is_dir():
        if car_files(path):
            return "ared"
        raise ConfigError(f"{where}: a folder without Vehicle_<k>_*.csv car files (ARED); known formats: "
                          f"{', '.join(FORMATS)}")
    if not path.exists():
        raise ConfigError(f"{where}: file not found")
    if path.suffix.lower() in (".parquet", ".pq"):
        return "tidy"
    text = open_text(path)
    first = text.lstrip().split("\n", 1)[0].strip()
    header = [h.strip() for h in first.split(",")]
    if header[0] == "Date":
        return "openacc"
    if header[:4] == ["t1", "ID1", "Y1", "v1"]:
        return "ngsim_chain"
    if {"Vehicle_ID", "Frame_ID", "Local_Y", "v_Vel", "Preceding"} <= set(header):
        return "ngsim"
    if from_ared_name(path):
        return "ared"
    lines = [ln for ln in text.splitlines() if ln.strip() and not ln.lstrip().startswith("#")]
    if lines and {"time", "vehicle"} & {h.strip() for h in lines[0].split(",")}:
        return "tidy"  # the tidy reader names a missing column
    raise ConfigError(f"{where}: unknown format (its first line is {first[:60]!r}); known formats: "
                      f"{', '.join(FORMATS)} (docs/data.md); name one with --format, or map a tidy file's columns "
                      "with --columns")


def from_ared_name(path: Path) -> bool:
    """A single ARED car file, by its name."""
    from .ared import CAR_FILE

    return bool(CAR_FILE.fullmatch(path.name))


@dataclass(frozen=True)
class Options:
    """How a file is read: its format ('' to detect), a tidy file's column names, a ring's circumference [m] (0:
    the format's default)."""

    format: str = ""
    columns: tuple[tuple[str, str], ...] = ()
    circumference: float = 0.0


def read(path: Path | str, options: Options = Options()) -> Trace:
    """Read any format (module docstring) and check it; a catalogued file must match its sha256."""
    path = Path(path)
    fmt = options.format or ("tidy" if options.columns else detect(path))
    if fmt not in FORMATS:
        raise ConfigError(f"format = {fmt!r}: unknown; known formats: {', '.join(FORMATS)}")
    if not path.exists():
        raise ConfigError(f"trace {path}: file not found")
    check_catalogued(path)
    sha = content_sha256(path)
    if fmt == "tidy":
        from . import tidy

        return tidy.read(path, sha, dict(options.columns))
    if options.columns:
        raise ConfigError(f"columns: only the tidy form's columns can be named; {path} is {fmt}")
    if fmt == "openacc":
        from . import openacc

        return openacc.read(path, sha)
    if fmt == "ared":
        from . import ared

        return ared.read(path, sha, options.circumference or ared.CIRCUMFERENCE)
    from . import ngsim

    return ngsim.read_chain(path, sha) if fmt == "ngsim_chain" else ngsim.read_table(path, sha)


def csv_table(path: Path, lines: list[str], first_line: int, where: str = "") -> tuple[list[str], dict]:
    """A comma-separated table: its header (lines[0]) and each column as floats (an empty cell is NaN). A row with
    another number of fields than the header (a truncated row), or a cell that is not a number, is a one-line
    error naming the file's line (first_line: the header's line number in the file) and the column."""
    import pandas as pd

    where = where or f"trace {path}"
    header = [h.strip() for h in lines[0].split(",")]
    n = len(header)
    for k, line in enumerate(lines[1:], start=1):
        if line.count(",") + 1 != n and line.strip():
            raise ConfigError(f"{where}: line {first_line + k} has {line.count(',') + 1} fields, the header "
                              f"{n}: a truncated or malformed row")
    body = "\n".join(ln for ln in lines[1:] if ln.strip())
    df = pd.read_csv(io.StringIO(body), header=None, names=list(range(n)), dtype=str, keep_default_na=False)
    out = {}
    for i, name in enumerate(header):
        raw = df[i].str.strip()
        values = pd.to_numeric(raw.where(raw != "", None), errors="coerce").to_numpy(dtype=float)
        bad = np.flatnonzero(np.isnan(values) & (raw.to_numpy() != "") & ~raw.str.lower().isin(["nan"]).to_numpy())
        if bad.size:
            k = int(bad[0])
            raise ConfigError(f"{where}: line {first_line + 1 + k}, column {name!r} is {raw.iloc[k]!r}: allowed a "
                              "number or an empty cell")
        out[name] = values
    return header, out


def check_time(where: str, t: np.ndarray, first_line: int = 0, what: str = "time") -> None:
    """Sample times finite and strictly increasing; one line naming the first that is not."""
    bad = np.flatnonzero(~np.isfinite(t))
    if bad.size:
        raise ConfigError(f"{where}: {what} at {_row(first_line, bad[0])} is not a number")
    back = np.flatnonzero(np.diff(t) <= 0)
    if back.size:
        k = int(back[0]) + 1
        raise ConfigError(f"{where}: {what} goes backwards at {_row(first_line, k)} ({float(t[k]):g} s after "
                          f"{float(t[k - 1]):g} s)")


def _row(first_line: int, k: int) -> str:
    """'line N' of the file (first_line: the line of the first data row) or 'data row N'."""
    return f"line {first_line + int(k)}" if first_line else f"data row {int(k) + 1}"


# ---------------------------------------------------------------------------------------------- stretches


@dataclass(frozen=True)
class Stretch:
    """Samples first..last (inclusive) of a trace: one restart of a fit."""

    first: int
    last: int

    def seconds(self, trace: Trace) -> float:
        """Its length [s]."""
        return float(trace.time[self.last] - trace.time[self.first])


def stretches(trace: Trace, columns: list[int], gap: np.ndarray, min_seconds: float = MIN_STRETCH) -> list[Stretch]:
    """The stretches over which the vehicles in `columns` can be simulated behind the first one's leader: samples
    where the leader's speed, and every one's speed and gap (`gap`: (samples, vehicles), Trace.following_gap) are
    recorded with every gap > 0, consecutive on the sample grid (no step longer than GRID_BREAK sampling
    intervals); those shorter than `min_seconds` left out."""
    lead = trace.ahead_index(columns[0])
    need = [trace.speed[:, lead]] + [trace.speed[:, c] for c in columns]
    ok = np.all(np.isfinite(np.column_stack(need)), axis=1)
    g = gap[:, columns]
    with np.errstate(invalid="ignore"):
        ok &= np.all(np.isfinite(g) & (g > 0), axis=1)
    t = trace.time
    breaks = np.r_[False, np.diff(t) > GRID_BREAK * trace.dt] if t.size > 1 else np.zeros(t.size, bool)
    out, start = [], None
    for s in range(t.size):
        if ok[s] and (start is None or breaks[s]):
            if start is not None:
                out.append(Stretch(start, s - 1))
            start = s
        elif not ok[s] and start is not None:
            out.append(Stretch(start, s - 1))
            start = None
    if start is not None:
        out.append(Stretch(start, t.size - 1))
    return [st for st in out if st.last > st.first and st.seconds(trace) >= min_seconds - 1e-9]


def accelerations(trace: Trace) -> np.ndarray:
    """(samples, vehicles): each vehicle's acceleration from its recorded speed, by a Savitzky-Golay filter (a
    quadratic over ACCEL_WINDOW seconds, its first derivative) over each run of recorded samples on a regular grid;
    NaN in runs shorter than the window."""
    from scipy.signal import savgol_filter

    dt = trace.dt
    width = max(3, int(round(ACCEL_WINDOW / dt)) | 1)  # odd, at least 3 samples
    out = np.full(trace.speed.shape, np.nan)
    breaks = np.r_[False, np.diff(trace.time) > GRID_BREAK * dt]
    for i in range(trace.speed.shape[1]):
        ok = np.isfinite(trace.speed[:, i])
        edges = np.flatnonzero(np.diff(np.r_[0, ok.astype(int), 0]) != 0)
        for a, b in zip(edges[::2], edges[1::2]):
            cuts = [a] + [s for s in np.flatnonzero(breaks[a:b]) + a if s > a] + [b]
            for lo, hi in zip(cuts[:-1], cuts[1:]):
                if hi - lo >= width:
                    out[lo:hi, i] = savgol_filter(trace.speed[lo:hi, i], width, ACCEL_ORDER, deriv=1, delta=dt)
    return out


# ---------------------------------------------------------------------------------------------- what a file is


def _range(a: np.ndarray) -> tuple[float | None, float | None]:
    """(min, max) of the finite values, None where there are none."""
    a = a[np.isfinite(a)]
    return (float(a.min()), float(a.max())) if a.size else (None, None)


def _stretch_rows(trace: Trace, found: list[Stretch]) -> list[dict]:
    """Stretches as {t_start, t_end, seconds, samples}."""
    return [dict(t_start=float(trace.time[s.first]), t_end=float(trace.time[s.last]), seconds=s.seconds(trace),
                 samples=s.last - s.first + 1) for s in found]


def summary(trace: Trace, D: float, min_stretch: float = MIN_STRETCH) -> dict:
    """What `accplat traces --json` prints (docs/data.md): the file's format, time span, sampling interval,
    road; the stretches of a shared fit (`--follower 0`: Trace.chain); per vehicle its number, label, the vehicle
    ahead, length, samples, share of the grid missing, speed, gap and acceleration ranges (gap: Trace.following_gap
    with D where a leader's length is unknown; acceleration: `accelerations`), where its gap comes from, how
    many gaps are <= 0, how many negative speeds were set to 0, its own stretches behind its leader and, for a
    vehicle that cannot be fitted, why."""
    gap = trace.following_gap(D)
    accel = accelerations(trace)
    chain = trace.chain()
    shared = stretches(trace, chain[1:], gap, min_stretch) if len(chain) > 1 else []
    vehicles = []
    for i, v in enumerate(trace.vehicles):
        why = trace.fittable(v.number)
        own = [] if why else stretches(trace, [i], gap, min_stretch)
        recorded = np.isfinite(trace.speed[:, i])
        with np.errstate(invalid="ignore"):
            nonpositive = int(np.sum(gap[:, i] <= 0))
        (v_lo, v_hi), (g_lo, g_hi), (a_lo, a_hi) = _range(trace.speed[:, i]), _range(gap[:, i]), _range(accel[:, i])
        vehicles.append(dict(
            number=v.number, label=v.label, ahead=v.ahead, length=v.length, samples=int(recorded.sum()),
            missing_share=float(1.0 - recorded.mean()), speed_min=v_lo, speed_max=v_hi, gap_min=g_lo, gap_max=g_hi,
            accel_min=a_lo, accel_max=a_hi, gap_source=v.gap_source or None, gaps_nonpositive=nonpositive,
            speeds_clipped=trace.clipped[i] if trace.clipped else 0, fittable=not why, left_out=why or None,
            stretches=_stretch_rows(trace, own)))
    return dict(path=trace.path, sha256=trace.sha256, format=trace.format, t_start=float(trace.time[0]),
                t_end=float(trace.time[-1]), dt=trace.dt, samples=int(trace.time.size), road=trace.road,
                circumference=trace.circumference, min_stretch=min_stretch,
                chain=[trace.vehicles[c].number for c in chain], stretches=_stretch_rows(trace, shared),
                notes=list(trace.notes), vehicles=vehicles)


def tidy_frame(trace: Trace, D: float):
    """The trace in the tidy form (accplat.traces.tidy): one row per vehicle and recorded sample, with the gap a
    fit uses (Trace.following_gap) and the vehicle ahead, so that reading it back gives the same fit."""
    import pandas as pd

    gap = trace.following_gap(D)
    parts = []
    for i, v in enumerate(trace.vehicles):
        ok = np.isfinite(trace.speed[:, i])
        ahead = np.nan if trace.ahead_index(i) is None else float(v.ahead)
        parts.append(pd.DataFrame(dict(time=trace.time[ok], vehicle=v.number, position=trace.position[ok, i],
                                       speed=trace.speed[ok, i], gap=gap[ok, i], ahead=ahead)))
    frame = pd.concat(parts, ignore_index=True)
    frame["ahead"] = frame["ahead"].astype("Int64")
    return frame
