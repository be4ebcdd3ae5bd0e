"""Experiment configuration: frozen dataclasses, TOML loading, defaults, validation, canonical JSON, hash.

Standard library only. Every field carries its allowed range in its metadata, so one validator gives every
bad input the same one-line error: the field, the value, and what is allowed.
"""

from __future__ import annotations

import dataclasses
import hashlib
import itertools
import json
import math
import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from types import ModuleType
from typing import Any

from . import params

NAME_RE = re.compile(r"^[a-z0-9_-]+$")


class ConfigError(ValueError):
    """A user mistake in a config, an option or an override. Its message is one line."""


class NeedsData(ConfigError):
    """An experiment reads a measured file that the data directory does not hold (accplat.data): not a mistake but
    a file to fetch; `reproduce`, `status` and the report say so and go on. Its message is one line, the command
    that fetches the dataset."""

    def __init__(self, message: str, dataset: str):
        super().__init__(message)
        self.dataset = dataset


# A kind's trace given as `data:<dataset>/<file>` is looked up in the data directory (accplat.data.data_dir).
DATA_PREFIX = "data:"


def number(default, *, gt=None, ge=None, le=None, lt=None, doc=""):
    """A float field with its allowed range (bounds are inclusive for ge/le, strict for gt/lt)."""
    return field(default=default, metadata=dict(kind="float", gt=gt, ge=ge, le=le, lt=lt, doc=doc))


def integer(default, *, ge=None, le=None, doc=""):
    """An int field with its allowed range."""
    return field(default=default, metadata=dict(kind="int", ge=ge, le=le, doc=doc))


def flag(default, *, doc=""):
    """A bool field."""
    return field(default=default, metadata=dict(kind="bool", doc=doc))


def numbers(default, *, ge=None, le=None, doc=""):
    """A tuple of floats, each in the range; non-empty unless the default is empty."""
    return field(default=default, metadata=dict(kind="floats", ge=ge, le=le, gt=None, lt=None, doc=doc,
                                                empty_ok=not default))


def choice(default, *, choices=None, doc=""):
    """A string field, one of `choices` when given."""
    return field(default=default, metadata=dict(kind="str", choices=choices, doc=doc))


def model_param(name: str):
    """A Model field declared once in accplat.params (default, range, doc with unit)."""
    p = params.BY_NAME[name]
    return number(p.default, gt=p.gt, ge=p.ge, le=p.le, doc=f"{p.doc} [{p.unit}]" if p.unit else p.doc)


def _model_class():
    """The [model] section, generated from the declarations (accplat.params, accplat.laws): the control law, the
    actuator choice, every parameter of every law and of the actuator, and the platoon's size."""
    from .laws import DEFAULT, NAMES

    fields = [("model", str, choice("simple", choices=("simple", "general"),
                                    doc="simple: Eqs. 2.1-2.3 (no tau, t_d, xi); general: Eqs. 5.1-5.2")),
              ("law", str, choice(DEFAULT, choices=NAMES, doc=f"control law: {', '.join(NAMES)} (accplat laws)"))]
    fields += [(p.name, float | None, model_param(p.name)) for p in params.MODEL_PARAMS]
    fields += [("vehicles", int, integer(10, ge=1, le=100000, doc="followers behind the leader")),
               ("D", float, number(5.0, ge=0.0, le=1000.0, doc="vehicle length plus margin D [m]; shifts positions "
                                                                  "only"))]
    cls = dataclasses.make_dataclass("Model", fields, frozen=True)
    cls.__module__ = __name__
    cls.__doc__ = ("Control law, actuator and platoon (Eqs. 2.1-2.3, 5.1-5.2; the laws in accplat.laws). `simple` "
                   "requires tau = t_d = xi = 0. Only the parameters of the laws in use are stored (`used_params`).")
    return cls


Model = _model_class()


def law_of(model) -> ModuleType:
    """The law module of a model."""
    from .laws import LAWS

    return LAWS[model.law]


@dataclass(frozen=True)
class Leader:
    profile: str = choice("square-wave", choices=("square-wave", "brake-to-stop", "steady", "csv"),
                          doc="leader speed profile")
    v0: float = number(16.0, ge=0.0, le=1000.0, doc="leader's initial speed [m/s]")
    period: float = number(20.0, gt=0.0, le=1e6, doc="square-wave period T_p [s] (Eq. 3.2)")
    trace: str = choice("", doc="CSV of time [s], speed [m/s] (profile = csv)")


@dataclass(frozen=True)
class Numerics:
    """The choices the paper leaves open (docs/model.md), each with the default we use."""

    dt: float = number(0.01, gt=0.0, le=1.0, doc="update time [s]")
    duration: float = number(300.0, gt=0.0, le=1e6, doc="simulated time [s]")
    update_order: str = choice("explicit", choices=("explicit", "semi_implicit"),
                                doc="explicit: x, v advance with values at t; semi_implicit: v first")
    speed_floor: bool = flag(True, doc="a speed that would go negative is set to 0")
    collision_threshold: float = number(0.0, ge=-100.0, le=100.0,
                                        doc="collision when H <= this [m]; the paper (Eq. 3.1): 0")
    delay_rounding: str = choice("reject", choices=("reject", "round"),
                                  doc="t_d not a multiple of dt: reject, or round to the nearest step")
    delay_history: str = choice("zero", choices=("zero", "initial"),
                                 doc="delayed command before t = 0: zero (equilibrium) or the initial command")


@dataclass(frozen=True)
class Perturbation:
    """Vehicle 1's initial offset from equilibrium (Sec. 6). dx > 0 moves it forward (shorter headway)."""

    vehicle: int = integer(1, ge=1, doc="which follower is perturbed (1 = first)")
    dx: float = number(0.0, ge=-1e4, le=1e4, doc="position offset [m], + = forward")
    dv: float = number(0.0, ge=-1e3, le=1e3, doc="speed offset [m/s]")


@dataclass(frozen=True)
class Road:
    """Where the platoon drives (accplat.road, docs/model.md): the open road behind the scripted [leader], or a ring
    of circumference `length` on which vehicle 1 follows vehicle N and nobody is scripted."""

    kind: str = choice("open", choices=("open", "ring"),
                       doc="open: behind the [leader]; ring: a closed circuit, vehicle 1 follows vehicle N")
    length: float = number(230.0, gt=0.0, le=1e7, doc="the ring's circumference [m] (kind = ring)")


@dataclass(frozen=True)
class Noise:
    """Randomness for the followers (docs/model.md, "Noise and lossy links"; a scripted leader keeps its script, on
    a ring every vehicle is a follower), a pure function of (seed, ensemble member, vehicle, step, stream) through
    accplat.random. Every sigma 0 (the default): no noise, the deterministic numbers bit for bit. The sigmas and
    tau_c may be set per vehicle in [[vehicles]]."""

    seed: int = integer(0, ge=0, le=2**53, doc="the random numbers' seed (with the member and vehicle)")
    sigma_a: float = number(0.0, ge=0.0, le=100.0, doc="acceleration noise sigma_a [m/s^1.5]: a Wiener process "
                                                       "added to the applied acceleration (Euler-Maruyama)")
    sigma_headway: float = number(0.0, ge=0.0, le=1000.0, doc="headway sensing error, stationary standard deviation "
                                                               "[m] (Ornstein-Uhlenbeck)")
    sigma_dv: float = number(0.0, ge=0.0, le=100.0, doc="sensing error of the speed ahead, stationary standard "
                                                         "deviation [m/s] (Ornstein-Uhlenbeck)")
    tau_c: float = number(0.0, ge=0.0, le=1e5, doc="the sensing errors' correlation time [s]; 0: independent "
                                                    "each step")

    @property
    def on(self) -> bool:
        return (self.sigma_a, self.sigma_headway, self.sigma_dv) != (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class Comm:
    """The radio link over which a law with feed-forward (cacc) hears its predecessor's acceleration (docs/model.md):
    messages every `beacon`, each lost with probability `loss`, in bursts (a Gilbert-Elliott chain). loss = 0 at a
    beacon of dt: a perfect link, the numbers of no link model bit for bit."""

    loss: float = number(0.0, ge=0.0, le=1.0, doc="probability that a message is lost (stationary)")
    burst: float = number(1.0, ge=1.0, le=1e6, doc="burstiness: the mean length of a loss burst in units of "
                                                    "independent losses' 1/(1 - loss); 1: independent losses")
    beacon: float | None = number(None, gt=0.0, le=1e4, doc="message period [s], a multiple of numerics.dt "
                                                            "(default: dt)")
    on_loss: str = choice("hold", choices=("hold", "degrade"),
                          doc="hold: the last message received (its age adds to theta); degrade: kappa = 0 until "
                              "the next message arrives (plain ACC)")

    def on(self, dt: float) -> bool:
        """Whether the link differs from a perfect one at update time dt."""
        return self.loss > 0.0 or (self.beacon is not None and abs(self.beacon - dt) > 1e-9 * dt)


SECTIONS = {"model": Model, "leader": Leader, "numerics": Numerics, "perturbation": Perturbation, "road": Road,
            "noise": Noise, "comm": Comm}
# The [noise] keys a [[vehicles]] override may set for some vehicles (the seed is the run's)
NOISE_PER_VEHICLE = ("sigma_a", "sigma_headway", "sigma_dv", "tau_c")
# The key of a [[vehicles]] override that switches its vehicles from the platoon's law (the [model] section's) to
# their own at a time (docs/model.md, "Engaging a controller"); only in [[vehicles]], never in [model]
ENGAGE_AT = "engage_at"
ENGAGE_RANGE = (0.0, 1e6)


@dataclass(frozen=True)
class Vehicles:
    """One `[[vehicles]]` table of a mixed platoon: model parameters set for followers `first`..`last` (1-based,
    inclusive) in place of the platoon's (and of any value a sweep gives the platoon). `values` holds
    (key, value) pairs in params.PER_VEHICLE order."""

    first: int
    last: int
    values: tuple[tuple[str, float], ...]

    @property
    def model_values(self) -> dict:
        """The [model] keys this override sets."""
        return {k: v for k, v in self.values if k not in NOISE_PER_VEHICLE and k != ENGAGE_AT}

    @property
    def engage_at(self) -> float:
        """When its vehicles switch from the platoon's law to their own [s]; 0: they run their own from the start."""
        return float(dict(self.values).get(ENGAGE_AT, 0.0))

    @property
    def noise_values(self) -> dict:
        """The [noise] keys this override sets."""
        return {k: v for k, v in self.values if k in NOISE_PER_VEHICLE}

    def text(self) -> str:
        """One line for people, e.g. "3-5: law=idm, T=1.2"."""
        return f"{self.first}-{self.last}: " + ", ".join(f"{k}={v:g}" if isinstance(v, float) else f"{k}={v}"
                                                         for k, v in self.values)

    def as_toml(self) -> dict:
        """The stored form, which parses back to the same override: from, to and the keys it sets."""
        return {"from": self.first, "to": self.last, **dict(self.values)}


@dataclass(frozen=True)
class Experiment:
    name: str
    kind: str
    model: Model
    leader: Leader
    numerics: Numerics
    perturbation: Perturbation
    sweep: Any
    road: Road = Road()
    noise: Noise = Noise()
    comm: Comm = Comm()
    title: str = ""
    caption: str = ""
    trace_sha256: str = ""  # content hash of a CSV leader trace, so editing the file changes the key
    vehicles: tuple[Vehicles, ...] = ()  # per-vehicle overrides (a mixed platoon); () for a uniform platoon

    def to_dict(self) -> dict:
        """The whole experiment as plain data (as stored in a table's metadata)."""
        d = dataclasses.asdict(self)
        d["vehicles"] = [v.as_toml() for v in self.vehicles]
        keep = used_params(self.model.law, [dict(v.values).get("law", self.model.law) for v in self.vehicles])
        d["model"] = {key: value for key, value in d["model"].items() if key in keep}
        # what does not change a number is not stored: the open road's ring length, a ring's (absent) leader
        if self.road.kind == "open":
            d.pop("road")
        else:
            d.pop("leader")
            d.pop("trace_sha256")
        if self.noise == Noise() and not any(v.noise_values for v in self.vehicles):
            d.pop("noise")  # no noise: the config of the deterministic experiment, its hash unchanged
        if self.comm == Comm():
            d.pop("comm")
        if d["sweep"].get("trace"):  # a kind's own trace file (sweep.trace): its path beside the config, not in it
            d["trace_path"] = d["sweep"].pop("trace")
        return d

    def numeric_dict(self) -> dict:
        """Everything that changes a number: the part of the config that is hashed."""
        d = self.to_dict()
        for presentation in ("name", "title", "caption"):
            d.pop(presentation)
        d.pop("trace_path", None)  # where a kind's trace lies is provenance: its content hash keys the numbers
        return d


def used_params(*law_names) -> set[str]:
    """The [model] keys that matter for platoons of these laws (names, or lists of names): the section's own keys,
    the actuator's parameters and each law's; the parameters of other laws are left out of the stored config."""
    names = set()
    for item in law_names:
        names.update([item] if isinstance(item, str) else item)
    law_keys = {p for law in names for p in params.LAW_PARAMS[law]}
    all_law_keys = {p for keys in params.LAW_PARAMS.values() for p in keys}
    return {f.name for f in dataclasses.fields(Model) if f.name not in all_law_keys} | law_keys


def check_law_keys(where: str, law: str, keys) -> None:
    """Refuse a parameter of another law: one line naming the law and its parameters."""
    own = params.LAW_PARAMS[law]
    others = {p for keys_ in params.LAW_PARAMS.values() for p in keys_} - set(own)
    bad = sorted(set(keys) & others)
    if bad:
        actuator = ", ".join(p.name for p in params.ACTUATOR_PARAMS)
        raise ConfigError(f"{where}.{bad[0]}: law {law!r} has no parameter {bad[0]}; its parameters are "
                          f"{', '.join(own)} (and the actuator's: {actuator})")


def _check_value(section: str, f: dataclasses.Field, value: Any) -> Any:
    """Type- and range-check one value; return it normalised (int -> float for float fields)."""
    m = f.metadata
    where = f"{section}.{f.name}" if section else f.name
    kind = m["kind"]
    if value is None and f.default is None:  # unset where unset is a value (comm.beacon: dt), as stored
        return None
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
        if not isinstance(value, (list, tuple)) or not (value or m["empty_ok"]):
            raise ConfigError(f"{where} = {value!r}: must be a {'' if m['empty_ok'] else 'non-empty '}list of numbers")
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
    """The allowed range of a field, e.g. "> 0 and <= 100"."""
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
    """Each field's doc string, by name (the CLI's option help)."""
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
    """The raw TOML data with every `--set section.key=value` applied (a copy)."""
    raw = json.loads(json.dumps(raw))  # deep copy of plain TOML data
    for text in overrides:
        path, value = parse_override(text)
        if len(path) == 1 and path[0] in ("title", "caption", "vehicles"):
            raw[path[0]] = value
            continue
        if len(path) != 2 or path[0] not in (*SECTIONS, "sweep"):
            raise ConfigError(f"--set {text!r}: unknown key {'.'.join(path)}; use one of "
                              f"{', '.join((*SECTIONS, 'sweep'))} followed by .key, or vehicles=[{{index=3, tau=0.5}}]")
        raw.setdefault(path[0], {})[path[1]] = value
    return raw


def resolve(raw: dict, name: str, base_dir: Path | None = None) -> Experiment:
    """Turn TOML data into a validated Experiment with every default filled in."""
    from . import kinds

    if not NAME_RE.match(name):
        raise ConfigError(f"name = {name!r}: must match [a-z0-9_-]+")
    top_allowed = {"kind", "title", "caption", "sweep", "vehicles", *SECTIONS}
    unknown = sorted(set(raw) - top_allowed)
    if unknown:
        raise ConfigError(f"{unknown[0]}: unknown top-level key; allowed keys are {', '.join(sorted(top_allowed))}")
    kind = raw.get("kind")
    if kind not in kinds.KINDS:
        raise ConfigError(f"kind = {kind!r}: allowed values are {', '.join(kinds.KINDS)}")
    sections = {s: build_section(cls, s, raw.get(s, {})) for s, cls in SECTIONS.items()}
    sweep = build_section(kinds.KINDS[kind].Sweep, "sweep", raw.get("sweep", {}))
    if hasattr(kinds.KINDS[kind], "given"):  # what a kind reads of the config beyond its sweep (calibration's limits)
        sweep = kinds.KINDS[kind].given(sweep, raw)
    sweep, sweep_sha = _resolve_sweep_trace(sweep, base_dir)
    for key in ("title", "caption"):
        if not isinstance(raw.get(key, ""), str):
            raise ConfigError(f"{key}: must be a string")
    model, leader, num = with_b_max(sections["model"]), sections["leader"], sections["numerics"]
    check_law_keys("model", model.law, raw.get("model", {}))
    check_model(model, num)
    road = sections["road"]
    check_road(kind, kinds.KINDS, road)
    if road.kind == "ring":
        check_ring(raw, num)
    elif "v_max" in params.LAW_PARAMS[model.law] and leader.v0 > model.v_max:
        raise ConfigError(f"leader.v0 = {leader.v0!r} is out of range: allowed <= model.v_max = {model.v_max!r}")
    if num.duration < num.dt:
        raise ConfigError(f"numerics.duration = {num.duration!r} is out of range: allowed >= numerics.dt = {num.dt!r}")
    check_timing(model.tau, model.td, num.dt, num.delay_rounding)
    check_feedforward(model, num, num.delay_rounding)
    pert = sections["perturbation"]
    if pert.vehicle > model.vehicles:
        raise ConfigError(f"perturbation.vehicle = {pert.vehicle}: allowed 1..model.vehicles")
    if road.kind == "open" and leader.profile != "csv" and leader.v0 + pert.dv < 0:
        raise ConfigError(f"perturbation.dv = {pert.dv!r} is out of range: allowed >= -leader.v0 = {-leader.v0!r} "
                          "(no vehicle starts with a negative speed)")
    b_given = isinstance(raw.get("model"), dict) and "b_max" in raw["model"]
    overrides = parse_vehicles(raw.get("vehicles", []), model, num, b_given)
    leader, trace_sha = _resolve_trace(leader, model, base_dir)
    if sweep_sha and trace_sha:
        raise ConfigError("leader.profile = 'csv': this kind drives the leader from sweep.trace; leave out the "
                          "leader's trace")
    trace_sha = sweep_sha or trace_sha
    check_comm(sections["comm"], model, overrides, num)
    exp = Experiment(name=name, kind=kind, model=model, leader=leader, numerics=num, perturbation=pert, sweep=sweep,
                     title=raw.get("title", ""), caption=raw.get("caption", ""), trace_sha256=trace_sha,
                     vehicles=overrides, road=road, noise=sections["noise"], comm=sections["comm"])
    if road.kind == "ring":
        ring_state(exp)  # the ring holds its vehicles, and the perturbation keeps them apart
    kinds.KINDS[kind].check(exp)
    check_corners(exp, kinds.KINDS[kind].corners(exp))
    return exp


def from_dict(d: dict) -> Experiment:
    """The typed Experiment back from its `to_dict()` (as stored in a table's metadata), every section checked."""
    from . import kinds

    sections = {s: build_section(cls, s, d.get(s, {})) for s, cls in SECTIONS.items()}  # to_dict drops the unused
    sections["model"] = with_b_max(sections["model"])
    sweep = build_section(kinds.KINDS[d["kind"]].Sweep, "sweep", {**d["sweep"], **(
        {"trace": d["trace_path"]} if "trace_path" in d else {})})
    overrides = parse_vehicles(d.get("vehicles", []), sections["model"], sections["numerics"], True)
    return Experiment(name=d["name"], kind=d["kind"], sweep=sweep, title=d.get("title", ""),
                      caption=d.get("caption", ""), trace_sha256=d.get("trace_sha256", ""), vehicles=overrides,
                      **sections)


def check_comm(comm: Comm, model: Model, overrides: tuple[Vehicles, ...], num: Numerics) -> None:
    """A link needs a law that hears its predecessor (a feed-forward law, cacc), and messages on the dt grid."""
    if comm == Comm():
        return
    from .laws import LAWS

    names = {model.law, *(o.model_values.get("law", model.law) for o in overrides)}
    if not any(hasattr(LAWS[n], "feedforward_delay") for n in names):
        with_ff = ", ".join(n for n, m in LAWS.items() if hasattr(m, "feedforward_delay"))
        raise ConfigError(f"comm: law {model.law!r} reads no message from its predecessor; [comm] applies to the laws "
                          f"with feed-forward ({with_ff}); remove the [comm] section")
    if comm.beacon is not None:
        steps = comm.beacon / num.dt
        if abs(steps - round(steps)) > 1e-6 * max(1.0, steps) or round(steps) < 1:
            raise ConfigError(f"comm.beacon = {comm.beacon!r}: must be a multiple of numerics.dt = {num.dt!r}")


def beacon_steps(comm: Comm, dt: float) -> int:
    """The message period in steps."""
    return 1 if comm.beacon is None else int(round(comm.beacon / dt))


def noise_models(exp: Experiment) -> list[Noise]:
    """The noise of each follower, vehicle 1 first: the experiment's [noise] with each override's keys applied."""
    noises = [exp.noise] * exp.model.vehicles
    for o in exp.vehicles:
        if o.noise_values:
            n = dataclasses.replace(exp.noise, **o.noise_values)
            noises[o.first - 1:o.last] = [n] * (o.last - o.first + 1)
    return noises


def check_road(kind: str, registry: dict, road: Road) -> None:
    """A kind runs on the roads its module lists in ROADS (default: the open road only)."""
    roads = getattr(registry[kind], "ROADS", ("open",))
    if road.kind not in roads:
        others = ", ".join(n for n, m in registry.items() if road.kind in getattr(m, "ROADS", ("open",)))
        raise ConfigError(f"road.kind = {road.kind!r}: kind {kind!r} runs on the {' or '.join(roads)} road only; "
                          f"the kinds for road.kind = {road.kind!r} are {others}")


def check_ring(raw: dict, num: Numerics) -> None:
    """What a ring refuses: a scripted leader."""
    if "leader" in raw:
        raise ConfigError("leader: a ring has no scripted leader (road.kind = 'ring'; vehicle 1 follows vehicle N); "
                          "remove the [leader] section")


def ring_state(exp: Experiment, model: Model | None = None, perturbation: Perturbation | None = None):
    """The ring's initial (H, v) for the experiment (or the given model and perturbation): its uniform flow with the
    perturbation applied (accplat.road); ConfigError, one line, where there is none."""
    from . import road

    model = model or exp.model
    pert = perturbation or exp.perturbation
    models = vehicle_models(model, exp.vehicles, at_start=True)
    H, v = road.ring_flow(models, exp.road.length, model.D)
    return road.perturb_ring(H, v, pert.vehicle, pert.dx, pert.dv)


def with_b_max(model: Model) -> Model:
    """The model with its braking limit stated: b_max unset means the paper's symmetric limit, b_max = a_max."""
    return model if model.b_max is not None else dataclasses.replace(model, b_max=model.a_max)


def _vehicle_number(where: str, value: Any, n: int) -> int:
    """A follower's 1-based number, within the platoon of n."""
    if isinstance(value, bool) or not isinstance(value, int):
        raise ConfigError(f"{where} = {value!r}: must be an integer")
    if not 1 <= value <= n:
        raise ConfigError(f"{where} = {value!r} is out of range: allowed 1 to model.vehicles = {n}")
    return value


def parse_vehicles(raw: Any, model: Model, num: Numerics, b_given: bool = True) -> tuple[Vehicles, ...]:
    """The `[[vehicles]]` tables of a mixed platoon, each checked: `index`, or `from` and `to`, within the platoon
    and overlapping no other table, plus at least one key of params.PER_VEHICLE, each in its range; and the vehicle
    it makes a valid model (a simple model takes no tau, t_d or xi; dt and t_d as for the platoon).

    Without a platoon-wide b_max (`b_given` false) a vehicle whose a_max is set gets b_max = that a_max too: the
    default braking limit is each vehicle's own acceleration limit."""
    if not isinstance(raw, (list, tuple)):
        raise ConfigError("vehicles: must be an array of tables, e.g. [[vehicles]] index = 3  tau = 0.5")
    allowed = ("index", "from", "to", *params.PER_VEHICLE, *NOISE_PER_VEHICLE, ENGAGE_AT)
    out: list[Vehicles] = []
    for j, item in enumerate(raw):
        where = f"vehicles[{j}]"
        if not isinstance(item, dict):
            raise ConfigError(f"{where}: must be a table with index (or from, to) and model keys")
        unknown = sorted(set(item) - set(allowed))
        if unknown:
            raise ConfigError(f"{where}.{unknown[0]}: unknown key; allowed keys are {', '.join(allowed)}")
        if "index" in item and ("from" in item or "to" in item):
            raise ConfigError(f"{where}: give index or from and to, not both")
        if "index" in item:
            first = last = _vehicle_number(f"{where}.index", item["index"], model.vehicles)
        elif "from" in item and "to" in item:
            first = _vehicle_number(f"{where}.from", item["from"], model.vehicles)
            last = _vehicle_number(f"{where}.to", item["to"], model.vehicles)
            if last < first:
                raise ConfigError(f"{where}.to = {last}: allowed >= {where}.from = {first}")
        else:
            raise ConfigError(f"{where}: needs index, or from and to (1-based followers)")
        given = build_section(Model, where, {key: item[key] for key in params.PER_VEHICLE if key in item})
        noise = build_section(Noise, where, {key: item[key] for key in NOISE_PER_VEHICLE if key in item})
        check_law_keys(where, given.law if "law" in item else model.law, {k: item[k] for k in item
                                                                          if k not in (*NOISE_PER_VEHICLE, ENGAGE_AT)})
        values = {key: getattr(given, key) for key in params.PER_VEHICLE if key in item}
        values.update({key: getattr(noise, key) for key in NOISE_PER_VEHICLE if key in item})
        if ENGAGE_AT in item:
            values[ENGAGE_AT] = engage_time(f"{where}.{ENGAGE_AT}", item[ENGAGE_AT], num)
        if not values:
            raise ConfigError(f"{where}: sets no model key (nor a noise key); allowed keys are "
                              f"{', '.join((*params.PER_VEHICLE, *NOISE_PER_VEHICLE))}")
        if not b_given and "a_max" in values and "b_max" not in values:
            values = dict(values, b_max=values["a_max"])
        for i, other in enumerate(out):
            if first <= other.last and other.first <= last:
                raise ConfigError(f"{where}: vehicles {first}-{last} overlap vehicles[{i}] ({other.first}-"
                                  f"{other.last}); each vehicle is overridden at most once")
        entry = Vehicles(first, last, tuple((key, values[key]) for key in (*params.PER_VEHICLE, *NOISE_PER_VEHICLE,
                                                                           ENGAGE_AT) if key in values))
        check_vehicle(where, dataclasses.replace(model, **entry.model_values), num)
        if entry.engage_at > 0.0:
            check_engage(where, model, entry, num)
        out.append(entry)
    return tuple(out)


def engage_time(where: str, value: Any, num: Numerics) -> float:
    """A [[vehicles]] engage_at [s]: a number in ENGAGE_RANGE, on the dt grid, within the run."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(f"{where} = {value!r}: must be a number [s]")
    value = float(value)
    lo, hi = ENGAGE_RANGE
    if not lo <= value <= min(hi, num.duration):
        raise ConfigError(f"{where} = {value!r} is out of range: allowed {lo:g} to numerics.duration = "
                          f"{num.duration!r} [s]")
    steps = value / num.dt
    if abs(steps - round(steps)) > 1e-6 * max(1.0, steps):
        raise ConfigError(f"{where} = {value!r}: must be a multiple of numerics.dt = {num.dt!r}")
    return value


def engage_steps(o: Vehicles, dt: float) -> int:
    """The step from which the override's vehicles run their own law (0: from the start)."""
    return int(round(o.engage_at / dt))


def check_engage(where: str, model: Model, o: Vehicles, num: Numerics) -> None:
    """A vehicle that engages its law at a time drives with the platoon's law before: that law must be valid for
    it (dt against its time constants), and read the predecessor's acceleration with the same delay as its own
    (the kernel keeps one feed-forward delay per vehicle)."""
    own = dataclasses.replace(model, **o.model_values)
    before = dataclasses.replace(own, law=model.law)
    check_vehicle(f"{where} (before {ENGAGE_AT}, law {model.law!r})", before, num)
    if check_feedforward(before, num, "round") != check_feedforward(own, num, "round"):
        raise ConfigError(f"{where}.{ENGAGE_AT}: the platoon's law {model.law!r} and the vehicle's {own.law!r} read "
                          "the predecessor's acceleration with different delays; a vehicle that engages keeps one")


def check_vehicle(where: str, model: Model, num: Numerics, delay_rounding: str | None = None) -> None:
    """One overridden vehicle's model checked as the platoon's is, its errors prefixed with `where`."""
    try:
        check_model(model, num)
        check_timing(model.tau, model.td, num.dt, delay_rounding or num.delay_rounding)
        check_feedforward(model, num, delay_rounding or num.delay_rounding)
    except ConfigError as e:
        raise ConfigError(f"{where}: {e}") from None


def vehicle_models(model: Model, overrides: tuple[Vehicles, ...], at_start: bool = False) -> list[Model]:
    """The model of each follower, vehicle 1 first: the platoon's `model` with each override applied; `at_start`:
    the models they drive with at t = 0, where a vehicle that engages its own law later runs the platoon's law (its
    other parameters its own)."""
    models = [model] * model.vehicles
    for o in overrides:
        m = dataclasses.replace(model, **o.model_values)
        if at_start and o.engage_at > 0.0:
            m = dataclasses.replace(m, law=model.law)
        models[o.first - 1:o.last] = [m] * (o.last - o.first + 1)
    return models


def engage_list(exp: Experiment) -> list[int]:
    """Each follower's engage step (0: its own law from the start), vehicle 1 first."""
    steps = [0] * exp.model.vehicles
    for o in exp.vehicles:
        steps[o.first - 1:o.last] = [engage_steps(o, exp.numerics.dt)] * (o.last - o.first + 1)
    return steps


def check_model(model: Model, num: Numerics) -> None:
    """The checks across one model's fields: the simple model has no lag, delay or feedback, and dt resolves
    the fastest time constant of the control law."""
    if model.model == "simple" and (model.tau, model.td, model.xi) != (0.0, 0.0, 0.0):
        raise ConfigError("model.model = 'simple' needs tau = td = xi = 0; use model = 'general' for Eqs. 5.1-5.2")
    law = law_of(model)
    problem = law.check(model) if hasattr(law, "check") else None  # a law's own checks across its parameters
    if problem:
        raise ConfigError(problem)
    fastest = law.dt_bound(model)
    if num.dt >= fastest:
        bound = " ".join(law.dt_bound.__doc__.split())
        raise ConfigError(f"numerics.dt = {num.dt!r} is too coarse: allowed < {fastest:.4g} s, the fastest time "
                          f"constant of the control law ({model.law}: {bound[0].lower() + bound[1:].rstrip('.')})")


def check_feedforward(model, num: Numerics, delay_rounding: str = "reject") -> int:
    """The law's delay on the predecessor's acceleration, in steps (a multiple of dt, as t_d)."""
    from .laws import feedforward_delay

    theta = float(feedforward_delay(model))
    steps = theta / num.dt
    if abs(steps - round(steps)) > 1e-6 * max(1.0, steps) and delay_rounding == "reject":
        raise ConfigError(f"model.theta = {theta!r}: must be a multiple of numerics.dt = {num.dt!r} "
                          "(or set numerics.delay_rounding = 'round')")
    return int(round(steps))


def _resolve_trace(leader: Leader, model: Model, base_dir: Path | None) -> tuple[Leader, str]:
    """A CSV leader: the trace's absolute path, its speed at t = 0 as v0, and its content hash (so editing the
    file changes the key). Other profiles pass through with an empty hash."""
    if leader.profile != "csv":
        return leader, ""
    if not leader.trace:
        raise ConfigError("leader.trace: a CSV path is required when leader.profile = 'csv'")
    path = Path(leader.trace)
    if base_dir is not None and not path.is_absolute():
        path = base_dir / path
    if not path.is_file():
        raise ConfigError(f"leader.trace = {leader.trace!r}: file not found")
    trace_sha = hashlib.sha256(path.read_bytes()).hexdigest()
    rows = read_trace(path)
    if rows[0][0] > 0:
        raise ConfigError(f"leader.trace: the first time is {rows[0][0]!r} s; it must start at t <= 0")
    v_start = _speed_at(rows, 0.0)
    if "v_max" in params.LAW_PARAMS[model.law] and v_start > model.v_max:
        raise ConfigError(f"leader.trace: initial speed {v_start!r} is out of range: allowed <= model.v_max")
    return dataclasses.replace(leader, trace=str(path.resolve()), v0=float(v_start)), trace_sha


def _resolve_sweep_trace(sweep, base_dir: Path | None):
    """A kind's own trace file (sweep.trace, a calibration's measured trace): its absolute path (a relative one is
    taken from the experiment file's folder) and its content hash, which keys the table instead of the path."""
    if not getattr(sweep, "trace", ""):
        return sweep, ""
    if sweep.trace.startswith(DATA_PREFIX):
        path = _data_file(sweep.trace[len(DATA_PREFIX):])
    else:
        path = Path(sweep.trace)
    if base_dir is not None and not path.is_absolute():
        path = base_dir / path
    from .traces import content_sha256  # a folder (ARED) or a .gz: the hash of what the reader reads

    sha = content_sha256(path, f"sweep.trace = {sweep.trace!r}")
    return dataclasses.replace(sweep, trace=str(path.resolve())), sha


def _data_file(name: str) -> Path:
    """`<dataset>/<file>` in the data directory (a .gz copy too), or NeedsData naming the command that fetches the
    dataset (an unknown dataset is a ConfigError)."""
    from . import data

    dataset = name.split("/")[0]
    if dataset not in data.CATALOGUE:
        raise ConfigError(f"sweep.trace = {DATA_PREFIX}{name!r}: unknown dataset {dataset!r}; the catalogue has "
                          f"{', '.join(data.CATALOGUE)} (`accplat data list`)")
    root = data.data_dir()
    for path in (root / name, root / f"{name}.gz"):
        if path.exists():
            return path.resolve()
    raise NeedsData(data.needs_data(dataset), dataset)


def file_sha256(path: Path, where: str) -> str:
    """A file's content hash, or the one-line error `where`: file not found, or cannot read (the reason)."""
    if not path.is_file():
        raise ConfigError(f"{where}: file not found")
    try:
        return hashlib.sha256(path.read_bytes()).hexdigest()
    except OSError as e:
        raise ConfigError(f"{where}: cannot read: {e.strerror}") from None


def legal_value(param: str, value: float, dt: float) -> float:
    """A swept value as the kernel can take it: a delay on the dt grid, a lag of 0 or at least dt."""
    if param == "td":
        return round(value / dt) * dt
    if param == "tau" and 0.0 < value < dt:
        return dt
    return value


def box_corners(ranges: dict[str, tuple[float, float]]) -> list[dict[str, float]]:
    """Every corner of a box of parameter ranges, as {name: value} dicts."""
    names = list(ranges)
    return [dict(zip(names, combo)) for combo in itertools.product(*(ranges[n] for n in names))]


def check_corners(exp: Experiment, corners: list[dict]) -> None:
    """Every value a sweep reaches must be a valid model: ranges, timing, dt against the time constants.
    Checked at the corners of the swept ranges (each check is monotone in each parameter). A corner gives model
    fields; swept delays and lags are taken as the kernel takes them (`legal_value`)."""
    num = exp.numerics
    for corner in corners[:1]:
        check_law_keys("sweep", exp.model.law, corner)
    for corner in corners:
        values = {p: legal_value(p, v, num.dt) if p in params.BY_NAME else v for p, v in corner.items()}
        where = ", ".join(f"{p} = {v:g}" if isinstance(v, float) else f"{p} = {v}" for p, v in corner.items())
        try:
            m = build_section(Model, "model", {**dataclasses.asdict(exp.model), **values})
            check_model(m, num)
            check_timing(m.tau, m.td, num.dt, "round")
            check_feedforward(m, num, num.delay_rounding)
            for j, o in enumerate(exp.vehicles):
                check_vehicle(f"vehicles[{j}]", dataclasses.replace(m, **o.model_values), num, "round")
                if o.engage_at > 0.0:
                    check_engage(f"vehicles[{j}]", m, o, num)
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
    """Read, override and resolve one experiment file; every failure is a one-line ConfigError."""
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
    """Sorted-key, compact JSON: the same config always gives the same bytes."""
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), allow_nan=False)


def config_hash(exp: Experiment, code_version: str) -> str:
    """sha256 of the canonical JSON of the numeric config plus the model/kernel code version."""
    payload = canonical_json({"config": exp.numeric_dict(), "code": code_version})
    return hashlib.sha256(payload.encode()).hexdigest()[:16]
