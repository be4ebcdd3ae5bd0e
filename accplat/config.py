"""Experiment configuration: frozen dataclasses, TOML loading, defaults, validation, canonical JSON, hash.

Standard library only. Every field carries its allowed range in its metadata, so one validator gives every
bad input the same one-line error: the field, the value, and what is allowed.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

NAME_RE = re.compile(r"^[a-z0-9_-]+$")


class ConfigError(ValueError):
    """A user mistake in a config, an option or an override. Its message is one line."""


def _f(default, *, gt=None, ge=None, le=None, lt=None, doc=""):
    return field(default=default, metadata=dict(kind="float", gt=gt, ge=ge, le=le, lt=lt, doc=doc))


def _i(default, *, ge=None, le=None, doc=""):
    return field(default=default, metadata=dict(kind="int", ge=ge, le=le, doc=doc))


def _b(default, *, doc=""):
    return field(default=default, metadata=dict(kind="bool", doc=doc))


def _fl(default, *, ge=None, le=None, doc=""):
    return field(default=default, metadata=dict(kind="floats", ge=ge, le=le, gt=None, lt=None, doc=doc))


def _s(default, *, choices=None, doc=""):
    return field(default=default, metadata=dict(kind="str", choices=choices, doc=doc))


@dataclass(frozen=True)
class Model:
    """Control law and vehicle (Eqs. 2.1-2.3, 5.1-5.2). `simple` requires tau = t_d = xi = 0."""

    model: str = _s("simple", choices=("simple", "general"), doc="simple: Eqs. 2.1-2.3; general: Eqs. 5.1-5.2")
    alpha: float = _f(2.0, gt=0.0, le=1000.0, doc="sensitivity alpha [1/s]")
    k: float = _f(1.0, ge=-100.0, le=100.0, doc="relative-velocity gain k [1/s]")
    h: float = _f(1.0, gt=0.0, le=100.0, doc="headway time h [s]")
    a_max: float = _f(1.0, gt=0.0, le=100.0, doc="acceleration limit a_max [m/s^2]")
    v_max: float = _f(32.0, gt=0.0, le=1000.0, doc="speed limit v_max of V_op [m/s]")
    tau: float = _f(0.0, ge=0.0, le=100.0, doc="mechanical lag tau [s]")
    td: float = _f(0.0, ge=0.0, le=100.0, doc="explicit delay t_d [s]")
    xi: float = _f(0.0, gt=-1.0, le=100.0, doc="acceleration-feedback gain xi")
    vehicles: int = _i(10, ge=1, le=100000, doc="followers behind the leader")
    D: float = _f(5.0, ge=0.0, le=1000.0, doc="vehicle length plus margin D [m]; shifts positions only")


@dataclass(frozen=True)
class Leader:
    profile: str = _s("square-wave", choices=("square-wave", "brake-to-stop", "steady", "csv"),
                      doc="leader speed profile")
    v0: float = _f(16.0, ge=0.0, le=1000.0, doc="leader's initial speed [m/s]")
    period: float = _f(20.0, gt=0.0, le=1e6, doc="square-wave period T_p [s] (Eq. 3.2)")
    trace: str = _s("", doc="CSV of time [s], speed [m/s] (profile = csv)")


@dataclass(frozen=True)
class Numerics:
    """The choices the paper leaves open (see ../shared/paper/NOTES.md), each with the default we use."""

    dt: float = _f(0.01, gt=0.0, le=1.0, doc="update time [s]")
    duration: float = _f(300.0, gt=0.0, le=1e6, doc="simulated time [s]")
    update_order: str = _s("explicit", choices=("explicit", "semi_implicit"),
                           doc="explicit: x, v advance with values at t; semi_implicit: v first")
    speed_floor: bool = _b(True, doc="a speed that would go negative is set to 0")
    collision_threshold: float = _f(0.0, ge=-100.0, le=100.0,
                                    doc="collision when H <= this [m]; the paper (Eq. 3.1): 0")
    delay_rounding: str = _s("reject", choices=("reject", "round"),
                             doc="t_d not a multiple of dt: reject, or round to the nearest step")
    delay_history: str = _s("zero", choices=("zero", "initial"),
                            doc="delayed command before t = 0: zero (equilibrium) or the initial command")


@dataclass(frozen=True)
class Perturbation:
    """Vehicle 1's initial offset from equilibrium (Sec. 6). dx > 0 moves it forward (shorter headway)."""

    vehicle: int = _i(1, ge=1, doc="which follower is perturbed (1 = first)")
    dx: float = _f(0.0, ge=-1e4, le=1e4, doc="position offset [m], + = forward")
    dv: float = _f(0.0, ge=-1e3, le=1e3, doc="speed offset [m/s]")


@dataclass(frozen=True)
class BoundarySweep:
    """A collision boundary per column: scan the row axis, then bisect the highest collision/safe bracket."""

    column: str = _s("alpha", choices=("alpha", "k", "tau", "td", "xi"), doc="swept parameter, one column each")
    column_start: float = _f(0.1, ge=-100.0, le=1000.0)
    column_stop: float = _f(4.0, ge=-100.0, le=1000.0)
    column_num: int = _i(40, ge=1, le=10000)
    row: str = _s("k", choices=("alpha", "k", "tau", "td", "xi"), doc="parameter searched for the boundary")
    row_min: float = _f(0.0, ge=-100.0, le=1000.0)
    row_max: float = _f(2.0, ge=-100.0, le=1000.0)
    scan_step: float = _f(0.05, gt=0.0, le=100.0, doc="coarse scan step along the row axis")
    resolution: float = _f(0.005, gt=0.0, le=100.0, doc="bisection stops when the bracket is this small")


@dataclass(frozen=True)
class ClosedFormSweep:
    """Fig. 3: alpha grid at k = k_min(alpha), closed forms beside the kernel."""

    alpha_start: float = _f(0.1, gt=0.0, le=1000.0)
    alpha_stop: float = _f(4.0, gt=0.0, le=1000.0)
    alpha_num: int = _i(40, ge=1, le=10000)


PARAMS = ("alpha", "k", "tau", "td", "xi")


@dataclass(frozen=True)
class MapSweep:
    """A 2-D map (x columns, y rows) per panel: string stability from G (every cell) and collisions from the
    kernel (every cell), plus per column the smallest y with a collision, bisected to `boundary_resolution`."""

    x: str = _s("tau", choices=PARAMS)
    x_start: float = _f(0.0, ge=-100.0, le=1000.0)
    x_stop: float = _f(1.0, ge=-100.0, le=1000.0)
    x_num: int = _i(41, ge=2, le=2000)
    y: str = _s("xi", choices=PARAMS)
    y_start: float = _f(0.0, ge=-100.0, le=1000.0)
    y_stop: float = _f(1.5, ge=-100.0, le=1000.0)
    y_num: int = _i(41, ge=2, le=2000)
    panel: str = _s("", choices=("", *PARAMS), doc="parameter that differs between panels ('' = one panel)")
    panel_values: tuple = _fl((0.0,), ge=-100.0, le=1000.0, doc="its value in each panel")
    outline: tuple = _fl((), ge=-100.0, le=1000.0,
                         doc="extra panel values computed for an outline drawn on every panel")
    boundary_in_stable: bool = _b(False, doc="boundary: smallest y with a collision among string-stable cells only")
    boundary_resolution: float = _f(0.01, gt=0.0, le=100.0)


@dataclass(frozen=True)
class PerturbationSweep:
    """Sec. 6: one perturbed platoon's time series, and the critical speed of vehicle 1 by bisection."""

    style: str = _s("panels", choices=("panels", "offset"), doc="panels: v and a per vehicle; offset: v stacked")
    plot_vehicles: tuple = _fl((1.0, 2.0, 3.0), ge=1.0, le=100000.0, doc="vehicles drawn (1 = first follower)")
    offset: float = _f(10.0, ge=0.0, le=1000.0, doc="vertical offset between stacked curves [m/s]")
    every: int = _i(5, ge=1, le=100000, doc="store every n-th step of the time series")
    critical_dv_max: float = _f(20.0, gt=0.0, le=1000.0, doc="search |dv| of vehicle 1 up to this [m/s]")
    critical_resolution: float = _f(0.01, gt=0.0, le=10.0, doc="bisection resolution of the critical dv [m/s]")


@dataclass(frozen=True)
class RegionSweep:
    """Fig. 11: the region of (dx, dv) of vehicle 1 with no collision and a recovered platoon, per variant,
    by bisection along rays from the origin in the plane scaled by (x_scale, v_scale)."""

    rays: int = _i(72, ge=4, le=10000)
    x_scale: float = _f(20.0, gt=0.0, le=1e4, doc="dx [m] that counts as one unit along a ray")
    v_scale: float = _f(10.0, gt=0.0, le=1e4, doc="dv [m/s] that counts as one unit along a ray")
    r_max: float = _f(3.0, gt=0.0, le=100.0, doc="largest radius searched (scaled units)")
    scan_points: int = _i(12, ge=2, le=1000, doc="coarse scan points per ray before bisection")
    resolution: float = _f(0.005, gt=0.0, le=10.0, doc="bisection resolution of the radius (scaled units)")
    recover_tol: float = _f(0.01, gt=0.0, le=100.0, doc="stable motion: final |v - v0| below this [m/s]")
    variant_tau: tuple = _fl((0.0, 0.3), ge=0.0, le=100.0)
    variant_td: tuple = _fl((0.0, 0.3), ge=0.0, le=100.0)
    variant_xi: tuple = _fl((0.0, 0.75), ge=-0.99, le=100.0)


@dataclass(frozen=True)
class Single:
    """One platoon, no sweep: the table is its per-vehicle summary."""


SWEEPS = {"collision_boundary": BoundarySweep, "brake_closed_form": ClosedFormSweep, "stability_map": MapSweep,
          "perturbation": PerturbationSweep, "perturbation_region": RegionSweep, "single": Single}
SECTIONS = {"model": Model, "leader": Leader, "numerics": Numerics, "perturbation": Perturbation}


@dataclass(frozen=True)
class Experiment:
    name: str
    kind: str
    model: Model
    leader: Leader
    numerics: Numerics
    perturbation: Perturbation
    sweep: Any
    title: str = ""
    caption: str = ""
    trace_sha256: str = ""  # content hash of a CSV leader trace, so editing the file changes the key

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    def numeric_dict(self) -> dict:
        """Everything that changes a number: the part of the config that is hashed."""
        d = self.to_dict()
        for presentation in ("name", "title", "caption"):
            d.pop(presentation)
        return d


def _check_value(section: str, f: dataclasses.Field, value: Any) -> Any:
    """Type- and range-check one value; return it normalised (int -> float for float fields)."""
    m = f.metadata
    where = f"{section}.{f.name}" if section else f.name
    kind = m["kind"]
    if kind == "float":
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{where} = {value!r}: must be a number")
        value = float(value)
        if not math.isfinite(value):
            raise ConfigError(f"{where} = {value!r}: must be a finite number")
        rng = _range_text(m)
        if ((m["gt"] is not None and not value > m["gt"]) or (m["ge"] is not None and not value >= m["ge"])
                or (m["lt"] is not None and not value < m["lt"]) or (m["le"] is not None and not value <= m["le"])):
            raise ConfigError(f"{where} = {value!r} is out of range: allowed {rng}")
    elif kind == "int":
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{where} = {value!r}: must be an integer")
        if (m["ge"] is not None and value < m["ge"]) or (m["le"] is not None and value > m["le"]):
            raise ConfigError(f"{where} = {value!r} is out of range: allowed {_range_text(m)}")
    elif kind == "floats":
        if not isinstance(value, (list, tuple)) or not value:
            raise ConfigError(f"{where} = {value!r}: must be a non-empty list of numbers")
        sub = dict(m, kind="float")
        fake = dataclasses.field(metadata=sub)
        fake.name = f.name
        value = tuple(_check_value(section, fake, x) for x in value)
    elif kind == "bool":
        if not isinstance(value, bool):
            raise ConfigError(f"{where} = {value!r}: must be true or false")
    elif kind == "str":
        if not isinstance(value, str):
            raise ConfigError(f"{where} = {value!r}: must be a string")
        if m["choices"] and value not in m["choices"]:
            raise ConfigError(f"{where} = {value!r}: allowed values are {', '.join(m['choices'])}")
    return value


def _range_text(m) -> str:
    parts = []
    if m.get("gt") is not None:
        parts.append(f"> {m['gt']:g}")
    if m.get("ge") is not None:
        parts.append(f">= {m['ge']:g}")
    if m.get("lt") is not None:
        parts.append(f"< {m['lt']:g}")
    if m.get("le") is not None:
        parts.append(f"<= {m['le']:g}")
    return " and ".join(parts) if parts else "any value"


def build_section(cls, section: str, raw: dict) -> Any:
    """Build one frozen section from a TOML table: defaults filled, unknown keys and bad values refused."""
    if not isinstance(raw, dict):
        raise ConfigError(f"[{section}] must be a table")
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(raw) - set(fields))
    if unknown:
        raise ConfigError(f"{section}.{unknown[0]}: unknown key; allowed keys are {', '.join(fields)}")
    values = {name: _check_value(section, f, raw[name]) for name, f in fields.items() if name in raw}
    return cls(**values)


def field_docs(cls) -> dict[str, str]:
    return {f.name: f.metadata.get("doc", "") for f in dataclasses.fields(cls)}


def parse_override(text: str) -> tuple[list[str], Any]:
    """`section.key=value` with the value read as a TOML literal (never evaluated as code).

    A value that is not a TOML literal is taken as a bare string, so `leader.profile=steady` works.
    """
    if "=" not in text:
        raise ConfigError(f"--set {text!r}: expected section.key=value")
    key, value = text.split("=", 1)
    path = key.strip().split(".")
    if not all(path):
        raise ConfigError(f"--set {text!r}: expected section.key=value")
    try:
        parsed = tomllib.loads(f"v = {value.strip()}")["v"]
    except tomllib.TOMLDecodeError:
        parsed = value.strip()
    return path, parsed


def apply_overrides(raw: dict, overrides: list[str]) -> dict:
    raw = json.loads(json.dumps(raw))  # deep copy of plain TOML data
    for text in overrides:
        path, value = parse_override(text)
        if len(path) == 1 and path[0] in ("title", "caption"):
            raw[path[0]] = value
            continue
        if len(path) != 2 or path[0] not in (*SECTIONS, "sweep"):
            raise ConfigError(f"--set {text!r}: unknown key {'.'.join(path)}; use one of "
                              f"{', '.join((*SECTIONS, 'sweep'))} followed by .key")
        raw.setdefault(path[0], {})[path[1]] = value
    return raw


def resolve(raw: dict, name: str, base_dir: Path | None = None) -> Experiment:
    """Turn TOML data into a validated Experiment with every default filled in."""
    if not NAME_RE.match(name):
        raise ConfigError(f"name = {name!r}: must match [a-z0-9_-]+")
    top_allowed = {"kind", "title", "caption", "sweep", *SECTIONS}
    unknown = sorted(set(raw) - top_allowed)
    if unknown:
        raise ConfigError(f"{unknown[0]}: unknown top-level key; allowed keys are {', '.join(sorted(top_allowed))}")
    kind = raw.get("kind")
    if kind not in SWEEPS:
        raise ConfigError(f"kind = {kind!r}: allowed values are {', '.join(SWEEPS)}")
    sections = {s: build_section(cls, s, raw.get(s, {})) for s, cls in SECTIONS.items()}
    sweep = build_section(SWEEPS[kind], "sweep", raw.get("sweep", {}))
    for key in ("title", "caption"):
        if not isinstance(raw.get(key, ""), str):
            raise ConfigError(f"{key}: must be a string")
    model, leader, num = sections["model"], sections["leader"], sections["numerics"]
    if model.model == "simple" and (model.tau, model.td, model.xi) != (0.0, 0.0, 0.0):
        raise ConfigError("model.model = 'simple' needs tau = td = xi = 0; use model = 'general' for Eqs. 5.1-5.2")
    if leader.v0 > model.v_max:
        raise ConfigError(f"leader.v0 = {leader.v0!r} is out of range: allowed <= model.v_max = {model.v_max!r}")
    if num.duration < num.dt:
        raise ConfigError(f"numerics.duration = {num.duration!r} is out of range: allowed >= numerics.dt = {num.dt!r}")
    check_timing(model.tau, model.td, num.dt, num.delay_rounding)
    fastest = min(model.h, 1.0 / (model.alpha + abs(model.k)))
    if num.dt >= fastest:
        raise ConfigError(f"numerics.dt = {num.dt!r} is too coarse: allowed < {fastest:.4g} s, the fastest time "
                          "constant of the control law, min(h, 1/(alpha + |k|))")
    pert = sections["perturbation"]
    if pert.vehicle > model.vehicles:
        raise ConfigError(f"perturbation.vehicle = {pert.vehicle}: allowed 1..model.vehicles")
    if leader.profile != "csv" and leader.v0 + pert.dv < 0:
        raise ConfigError(f"perturbation.dv = {pert.dv!r} is out of range: allowed >= -leader.v0 = {-leader.v0!r} "
                          "(no vehicle starts with a negative speed)")
    if isinstance(sweep, BoundarySweep):
        if sweep.row_max <= sweep.row_min:
            raise ConfigError(f"sweep.row_max = {sweep.row_max!r}: allowed > sweep.row_min = {sweep.row_min!r}")
        if sweep.row == sweep.column:
            raise ConfigError(f"sweep.row = {sweep.row!r}: must differ from sweep.column")
        if sweep.resolution > sweep.scan_step:
            raise ConfigError(f"sweep.resolution = {sweep.resolution!r}: allowed <= sweep.scan_step")
    if isinstance(sweep, MapSweep):
        if len({sweep.x, sweep.y, sweep.panel or sweep.x}) < 2 + bool(sweep.panel):
            raise ConfigError(f"sweep.x, sweep.y, sweep.panel = {sweep.x!r}, {sweep.y!r}, {sweep.panel!r}: must differ")
        if sweep.x_stop <= sweep.x_start or sweep.y_stop <= sweep.y_start:
            raise ConfigError("sweep.x_stop / sweep.y_stop: allowed > x_start / y_start")
        if model.model != "general":
            raise ConfigError("model.model: a stability_map needs model = 'general'")
    _check_swept(model, num, sweep)
    if isinstance(sweep, PerturbationSweep) and max(sweep.plot_vehicles) > model.vehicles:
        raise ConfigError(f"sweep.plot_vehicles: allowed 1..model.vehicles = {model.vehicles}")
    if isinstance(sweep, RegionSweep) and not len(sweep.variant_tau) == len(sweep.variant_td) == len(sweep.variant_xi):
        raise ConfigError("sweep.variant_tau, variant_td, variant_xi: must have the same length")
    trace_sha = ""
    if leader.profile == "csv":
        if not leader.trace:
            raise ConfigError("leader.trace: a CSV path is required when leader.profile = 'csv'")
        path = Path(leader.trace)
        if base_dir is not None and not path.is_absolute():
            path = base_dir / path
        if not path.is_file():
            raise ConfigError(f"leader.trace = {leader.trace!r}: file not found")
        trace_sha = hashlib.sha256(path.read_bytes()).hexdigest()
        # The trace sets the leader's (and so the platoon's equilibrium) initial speed: speed at t = 0.
        rows = read_trace(path)
        if rows[0][0] > 0:
            raise ConfigError(f"leader.trace: the first time is {rows[0][0]!r} s; it must start at t <= 0")
        v_start = _speed_at(rows, 0.0)
        if v_start > model.v_max:
            raise ConfigError(f"leader.trace: initial speed {v_start!r} is out of range: allowed <= model.v_max")
        leader = dataclasses.replace(leader, trace=str(path.resolve()), v0=float(v_start))
    return Experiment(name=name, kind=kind, model=model, leader=leader, numerics=num,
                      perturbation=sections["perturbation"], sweep=sweep, title=raw.get("title", ""),
                      caption=raw.get("caption", ""), trace_sha256=trace_sha)


def legal_value(param: str, value: float, dt: float) -> float:
    """A swept value as the kernel can take it: a delay on the dt grid, a lag of 0 or at least dt."""
    if param == "td":
        return round(value / dt) * dt
    if param == "tau" and 0.0 < value < dt:
        return dt
    return value


def _swept_ranges(sweep) -> list[dict[str, float]]:
    """The parameter sets at the corners of what a sweep reaches (axes, bisection ranges, panels)."""
    import itertools

    if isinstance(sweep, BoundarySweep):
        ranges = {sweep.column: (sweep.column_start, sweep.column_stop), sweep.row: (sweep.row_min, sweep.row_max)}
    elif isinstance(sweep, MapSweep):
        ranges = {sweep.x: (sweep.x_start, sweep.x_stop), sweep.y: (sweep.y_start, sweep.y_stop)}
        if sweep.panel:
            values = sweep.panel_values + sweep.outline
            ranges[sweep.panel] = (min(values), max(values))
    elif isinstance(sweep, RegionSweep):
        return [dict(tau=t, td=d, xi=x) for t, d, x in zip(sweep.variant_tau, sweep.variant_td, sweep.variant_xi)]
    elif isinstance(sweep, ClosedFormSweep):
        return [dict(alpha=sweep.alpha_start), dict(alpha=sweep.alpha_stop)]
    else:
        return []
    names = list(ranges)
    return [dict(zip(names, combo)) for combo in itertools.product(*(ranges[n] for n in names))]


def _check_swept(model: Model, num: Numerics, sweep) -> None:
    """Every value a sweep reaches must be a valid model: ranges, timing, dt against the time constants.
    Checked at the corners of the swept ranges (the checks are monotone in each parameter)."""
    for corner in _swept_ranges(sweep):
        values = {p: legal_value(p, v, num.dt) for p, v in corner.items()}
        if isinstance(sweep, RegionSweep):
            values["model"] = "general"
        if isinstance(sweep, ClosedFormSweep):
            values["k"] = max(1 / model.h - values["alpha"] / 2, 2 * math.sqrt(values["alpha"] / model.h) - values["alpha"])
        where = ", ".join(f"{p} = {v:g}" for p, v in corner.items())
        try:
            m = build_section(Model, "model", {**dataclasses.asdict(model), **values})
            if m.model == "simple" and (m.tau, m.td, m.xi) != (0.0, 0.0, 0.0):
                raise ConfigError("model.model = 'simple' needs tau = td = xi = 0")
            check_timing(m.tau, m.td, num.dt, "round")
            fastest = min(m.h, 1.0 / (m.alpha + abs(m.k)))
            if num.dt >= fastest:
                raise ConfigError(f"numerics.dt = {num.dt!r} is too coarse: allowed < {fastest:.4g} s "
                                  "= min(h, 1/(alpha + |k|))")
        except ConfigError as e:
            raise ConfigError(f"sweep reaches {where}: {e}") from None


def check_timing(tau: float, td: float, dt: float, delay_rounding: str = "reject") -> int:
    """Validate tau and t_d against dt; return t_d in steps.

    Forward Euler on Eq. 5.1 is stable only for dt < 2 tau and overshoots for dt > tau, so a lag is
    either 0 (instantaneous) or at least one update time.
    """
    if 0.0 < tau < dt:
        raise ConfigError(f"model.tau = {tau!r} is out of range: allowed 0 or >= numerics.dt = {dt!r}")
    steps = td / dt
    nearest = round(steps)
    if abs(steps - nearest) > 1e-6 * max(1.0, steps) and delay_rounding == "reject":
        raise ConfigError(f"model.td = {td!r}: must be a multiple of numerics.dt = {dt!r} "
                          "(or set numerics.delay_rounding = 'round')")
    return int(nearest)


def read_trace(path: Path) -> list[tuple[float, float]]:
    """A leader trace: CSV rows of time [s], speed [m/s] (a header line and # comments allowed); checked for
    finite numbers, strictly increasing time and speeds >= 0."""
    import csv

    rows = []
    try:
        with open(path, newline="", encoding="utf-8") as fh:
            for i, row in enumerate(csv.reader(fh)):
                if not row or row[0].lstrip().startswith("#"):
                    continue
                try:
                    rows.append((float(row[0]), float(row[1])))
                except (ValueError, IndexError):
                    if i == 0:
                        continue  # a header line
                    raise ConfigError(f"leader.trace line {i + 1}: expected 'time,speed' numbers") from None
    except UnicodeDecodeError:
        raise ConfigError(f"leader.trace = {str(path)!r}: not UTF-8 text") from None
    except OSError as e:
        raise ConfigError(f"leader.trace = {str(path)!r}: cannot read: {e.strerror}") from None
    if len(rows) < 2:
        raise ConfigError("leader.trace: needs at least two rows of time,speed")
    if not all(math.isfinite(t) and math.isfinite(v) for t, v in rows):
        raise ConfigError("leader.trace: time and speed must be finite numbers")
    if any(b[0] <= a[0] for a, b in zip(rows, rows[1:])):
        raise ConfigError("leader.trace: time must be strictly increasing")
    if any(v < 0 for _, v in rows):
        raise ConfigError("leader.trace: speed must be >= 0")
    return rows


def _speed_at(rows: list[tuple[float, float]], t: float) -> float:
    """Linear interpolation of a trace (as leaders.csv_trace does) at time t within it."""
    for (ta, va), (tb, vb) in zip(rows, rows[1:]):
        if ta <= t <= tb:
            return va + (vb - va) * (t - ta) / (tb - ta)
    return rows[-1][1]


def load(path: Path, name: str | None = None, overrides: list[str] = ()) -> Experiment:
    try:
        raw = tomllib.loads(path.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"{path.name}: malformed TOML: {e}") from None
    except UnicodeDecodeError:
        raise ConfigError(f"{path.name}: not UTF-8 text") from None
    except OSError as e:
        raise ConfigError(f"{path}: cannot read: {e.strerror}") from None
    raw = apply_overrides(raw, list(overrides))
    return resolve(raw, name or path.stem, base_dir=path.parent)


def canonical_json(obj: Any) -> str:
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), allow_nan=False)


def config_hash(exp: Experiment, code_version: str) -> str:
    """sha256 of the canonical JSON of the numeric config plus the model/kernel code version."""
    payload = canonical_json({"config": exp.numeric_dict(), "code": code_version})
    return hashlib.sha256(payload.encode()).hexdigest()[:16]
