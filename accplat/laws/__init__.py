"""The control laws, one module each: the only place a law's formula is written.

A law module defines
    PARAMS                 its parameters (accplat.params.Param: name, symbol, unit, default, range), which become
                           fields of the config's [model] section, `--set model.NAME=...`, sweep axes (where
                           sweepable) and [[vehicles]] keys;
    coefficients(m)        the numbers its command reads, from a model `m` (anything with its parameters as
                           attributes), at most N_COEF floats: what the kernel stores per vehicle (e.g. 1/h, computed
                           once here rather than at every step);
    command(c0, ..., c7, H, v, v_front, a_front)
                           the commanded acceleration A before the shared actuator (clip, lag, delay, feedback): a
                           small function of floats in the subset of Python numba compiles; accplat.kernel compiles
                           it in place (`compile_commands`) and inlines it into both of its time loops, so that
                           resolving a config never loads numba;
    equilibrium_headway(m, v)  H with A = 0 at speed v behind a vehicle at speed v (initial states);
    dt_bound(m)            the largest update time dt it tolerates (its fastest time constant);
    linearise(m, v)        (dA/dH, dA/dv, dA/dv_front, dA/da_front) at the equilibrium of speed v, NumPy, broadcasting
                           over arrays of parameters; accplat.stability builds G(s) from them;
where a fit should search one of its parameters over another range than the parameter's declared `fit` range (a
parameter it shares with another law), `FIT_RANGES` {name: (lo, hi)}; and, where the law reads the predecessor's
acceleration over a delay, `feedforward_delay(m)` [s]; where its
parameters must agree with each other, `check(m)`: None, or the one-line message of what is wrong; where one formula
needs a cheaper specialised form for some parameters (idm: a product in place of pow for an integer delta),
    VARIANTS               names of further commands in the module, each with `command`'s signature,
    variant(m)             which of "command" and VARIANTS model `m` uses,
    INLINED                names of the helpers those commands share (the formula, written once), compiled with them.
Each (law, command) pair is a kernel law id of its own (`KERNEL_ID`), so that a chunk of the lanes runs one of them
and never evaluates the other: a select would compute both sides in every lane.

A law with a state of its own (pi_saturation: an average of its own speed and its previous speed command) also
defines
    STATE                  the names of its state variables, at most N_STATE, which the kernel keeps per vehicle;
    start_state(c0, ..., c7, H, v, v_front)
                           the state when the law starts (t = 0, or when its vehicle engages it);
    command_state(c0, ..., c7, H, v, v_front, a_front, v_mean, s0, s1, dt)
                           (A, s0, s1): the command and the state one update time dt on, which the kernel calls in
                           place of `command` (states padded with zeros up to N_STATE); `command` is then what the
                           law commands from its start state (for the parts of accplat that read a law without one);
and, where it reads the mean of its own speed over a past window, `mean_window(m)` [s]: the kernel then keeps a
running mean over a delay line of the vehicle's speed (v_mean: this step's speed included, over the samples there
are while the window fills after the law starts; the vehicle's speed itself where the law has no window).

The registry below finds every module of this package, gives each law a fixed id (its place in name order) and
refuses, at import, a law missing a part. Adding a law is its module, its page in docs/laws/ and its tests.
"""

from __future__ import annotations

import importlib
import pkgutil
from types import ModuleType

N_COEF = 8  # coefficients per vehicle in the kernel's parameter matrix
N_STATE = 2  # state variables per vehicle the kernel keeps for a law with a state
PARTS = ("PARAMS", "coefficients", "command", "equilibrium_headway", "dt_bound", "linearise")
STATE_PARTS = ("start_state", "command_state")  # what a law with a STATE defines besides
NAMES = tuple(sorted(m.name for m in pkgutil.iter_modules(__path__)))
DEFAULT = "davis"


class LawError(ImportError):
    """A law module is missing a part. Its message is one line."""


def _load(name: str) -> ModuleType:
    """One law module, checked to define every part."""
    module = importlib.import_module(f"{__name__}.{name}")
    missing = [p for p in (*PARTS, *(STATE_PARTS if hasattr(module, "STATE") else ())) if not hasattr(module, p)]
    if hasattr(module, "STATE") and not 1 <= len(module.STATE) <= N_STATE:
        raise LawError(f"law {name!r} has {len(module.STATE)} state variables; the kernel keeps 1 to {N_STATE}")
    if missing:
        raise LawError(f"law {name!r} ({module.__name__}) is missing {', '.join(missing)}; every law defines "
                       f"{', '.join(PARTS)}")
    return module


LAWS: dict[str, ModuleType] = {name: _load(name) for name in NAMES}
LAW_ID = {name: i for i, name in enumerate(NAMES)}  # each law's place in name order: its `command`'s kernel id


def commands(name: str) -> tuple[str, ...]:
    """The names of law `name`'s commands: "command", then its VARIANTS."""
    return ("command", *getattr(LAWS[name], "VARIANTS", ()))


# The kernel's per-vehicle law column: one id per (law, command), each law's `command` at LAW_ID[law], the variants
# after all of them.
KERNEL_COMMANDS = tuple((name, "command") for name in NAMES) + tuple(
    (name, c) for name in NAMES for c in commands(name)[1:])
KERNEL_ID = {pair: i for i, pair in enumerate(KERNEL_COMMANDS)}
# The kernel law ids of the laws with a state: the kernel calls their `command_state`
STATEFUL = tuple(KERNEL_ID[(name, "command")] for name in NAMES if hasattr(LAWS[name], "STATE"))


def command_name(m) -> str:
    """Which of its law's commands model `m` uses ("command" unless the law's `variant` says otherwise)."""
    variant = getattr(LAWS[m.law], "variant", None)
    name = variant(m) if variant else "command"
    if name not in commands(m.law):
        raise LawError(f"law {m.law!r}: variant {name!r} is not among its commands {commands(m.law)}")
    return name


def kernel_id(m) -> int:
    """The kernel's law id of model `m`: its law and the command it uses."""
    return KERNEL_ID[(m.law, command_name(m))]


def kernel_command(m):
    """The command function model `m` runs (compiled once `compile_commands` has run)."""
    return getattr(LAWS[m.law], command_name(m))


def compile_commands(njit) -> None:
    """Replace every law's commands and their INLINED helpers by their numba-compiled forms (`njit`: the kernel's
    decorator), all before any is compiled, so that a law calling another's command (cacc calls davis's) calls
    the compiled one. Idempotent."""
    for name, module in LAWS.items():
        state = STATE_PARTS if hasattr(module, "STATE") else ()
        for part in (*getattr(module, "INLINED", ()), *state, *commands(name)):
            if not hasattr(getattr(module, part), "py_func"):
                setattr(module, part, njit(getattr(module, part)))


def coefficient_row(m) -> tuple[float, ...]:
    """The law's coefficients of model `m`, padded with zeros to N_COEF."""
    c = tuple(float(x) for x in LAWS[m.law].coefficients(m))
    if len(c) > N_COEF:
        raise LawError(f"law {m.law!r} has {len(c)} coefficients; the kernel holds {N_COEF}")
    return c + (0.0,) * (N_COEF - len(c))


def mean_window(m):
    """The window of the mean of its own speed the law reads [s] (0 for laws that read none)."""
    f = getattr(LAWS[m.law], "mean_window", None)
    return f(m) if f else 0.0


def feedforward_delay(m):
    """The law's delay on the predecessor's acceleration [s] (0 for laws that do not read it); `m` may hold
    arrays of parameters."""
    f = getattr(LAWS[m.law], "feedforward_delay", None)
    return f(m) if f else 0.0
