"""Calibration (docs/calibration.md): the parameters of a law that best reproduce a measured car-following trace,
or a ring's readings, by a global search over the parameters' ranges and a local polish.

A trace is any measured file accplat.traces reads (the tidy form `accplat.api.simulate` returns, OpenACC, the
Arizona ring, NGSIM; docs/data.md), its vehicles under the file's own numbers. A fit drives the leader of the
fitted vehicles by its recorded speed, linear between samples, and over each stretch of clean data
(accplat.traces.stretches) starts each fitted follower from its recorded gap and speed at the stretch's first
sample, runs the kernel at the model's dt and compares the simulated gaps and speeds with the recorded
ones at the trace's sample times (`TraceFit`). The search is SciPy's differential evolution with `vectorized=True`:
a generation's whole population is one batch of kernel runs, spread over the kernel's threads, and so is each
gradient of the bounded local polish that follows (L-BFGS-B with forward differences). Runs are independent and
every deviate of the search comes from its seed, so a fit gives the same bits on any number of threads.

The uncertainty of each fitted parameter is a segment (block) bootstrap, linearised: the fitted part of the trace is
cut into equal segments of about `segment` seconds, and each replicate reweights the residuals by how often it drew
each segment; its parameter shift is the Gauss-Newton step of the reweighted least squares from the optimum, with
the Jacobian of the residuals taken once, by forward differences. The standard deviation of the shifts is the
stated uncertainty (`block_bootstrap`).

On a ring there is no trace: the same search minimises the distance of the ring's readings
(accplat.kinds.ring.readings: wave_speed_kmh, period_s, ...) from targets (`RingFit`).
"""

from __future__ import annotations

import copy
import math
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from . import traces
from .config import ConfigError, Experiment, Model, legal_value

# A fit's report (the calibration kind's info, `accplat calibrate --json`), in the order it is printed: a trace fit
# has all but the ring's keys (targets ... tolerance), a ring fit all but the trace's.
REPORT = ("parameters", "rmse_gap", "rmse_speed", "objective", "objective_value", "uncertainty", "uncertainty_method",
          "validation", "string_stable", "string_agreement", "string_speeds", "peak_gain", "mean_speed", "correlation",
          "confounded", "profiles", "targets", "readings", "distance", "reached", "tolerance", "bounds", "at_bounds",
          "limits_raised", "td_profile", "evaluations", "generations", "polish_iterations", "seconds", "followers",
          "leader", "gap_source", "stretches", "format", "t0", "t_split", "samples_fit", "samples_validation",
          "trace_sha256")
OBJECTIVES = ("gap", "speed", "mixed")
# The actuator's limits against the data (TraceFit.raise_limits): with `limits = "trace"` a limit that the fitted
# vehicles' recorded accelerations (accplat.traces.accelerations) exceed on the fitted samples is raised, for the
# fit, to RAISE_LIMIT times the recorded extreme: a model that cannot accelerate as hard as the car did would bend
# its other parameters to make up for it (and a binding a_max makes the linear verdict meaningless).
LIMITS = ("trace", "model")
LIMIT_NAMES = ("a_max", "b_max")
RAISE_LIMIT = 1.2
# The verdict on string stability (TraceFit.verdict): the fitted law's linear analysis at these percentiles of the
# fitted vehicles' recorded speeds (unstable if unstable at any); it stands only where at least AGREEMENT of the
# bootstrap replicates give the same verdict and, for a parameter at a bound, the verdict holds at PROFILE_POINTS
# values across its search range with the other parameters re-fitted (at most PROFILE_POLISH L-BFGS-B
# iterations); else it is "undetermined".
VERDICT_PERCENTILES = (10.0, 50.0, 90.0)
AGREEMENT = 0.9
PROFILE_POINTS = 5
PROFILE_POLISH = 20
# A fitted parameter within this share of its search range from an end of it is at a bound (`at_bounds`).
AT_BOUND = 0.005
# Two fitted parameters whose bootstrap correlation exceeds this in magnitude are not told apart by the trace.
CONFOUNDED = 0.95
# Parameters that move the numbers only in whole steps of dt, which a continuous search cannot move through: theta
# is never fitted; td is fitted by profiling a grid (`td_grid`, every TD_STEP seconds across its range): one whole
# fit of the other parameters per grid value, the best kept (accplat.kinds.calibration.run).
WHOLE_STEPS = ("theta",)
PROFILED_STEPS = ("td",)
TD_STEP = 0.1  # [s]
# The objective of a candidate whose run diverged (a non-finite state) or that the road cannot hold: larger than any
# error a run that finishes can make, so that the search leaves it, and finite, so that its statistics stay numbers.
PENALTY = 1e6
# A sample time within this fraction of a step of the dt grid is on it (decimal times such as 0.1 s are not exact
# multiples of 0.01 in binary).
ON_GRID = 1e-6
# The search's absolute tolerance on the objective, as a share of the measured quantity's root mean square
# (`search`).
ABS_TOL = 1e-3
# The forward-difference step of the polish's gradient and of the bootstrap's Jacobian, as a share of each
# parameter's search range: small against the range, large against round-off in a 1e5-step run.
FD_STEP = 1e-6


# ---------------------------------------------------------------------------------------------- the trace


def parse_pairs(text: str, what: str) -> dict[str, str]:
    """'a=x,b=y' as {'a': 'x', 'b': 'y'} (spaces around names and values ignored); '' is {}."""
    out = {}
    for item in filter(None, (p.strip() for p in text.split(","))):
        name, sep, value = item.partition("=")
        if not sep or not name.strip() or not value.strip():
            raise ConfigError(f"{what} = {text!r}: expected NAME=VALUE[,NAME=VALUE...], got {item!r}")
        if name.strip() in out:
            raise ConfigError(f"{what} = {text!r}: {name.strip()} is given twice")
        out[name.strip()] = value.strip()
    return out


# Traces read in this process, by (path, content hash, reading options): a fit reads its trace where its config is
# built and again where it runs. Their arrays are read-only.
_READ: dict = {}


def read_trace(path: str | Path, options: traces.Options = traces.Options()) -> traces.Trace:
    """Read and check a trace of any format (accplat.traces), once per process."""
    path = Path(path)
    key = (str(path.resolve()), traces.content_sha256(path), options)
    if key not in _READ:
        _READ.clear()  # one trace at a time is what a process fits
        _READ[key] = traces.read(path, options)
    return _READ[key]


def fitted_vehicles(trace: traces.Trace, follower: int) -> np.ndarray:
    """The columns of the vehicles a fit simulates: `follower` 0, the platoon of the first vehicle and every vehicle
    that follows it in an unbroken chain (Trace.chain) but the first, one shared parameter set; n, vehicle n (the
    file's own number) alone behind its recorded leader."""
    if follower == 0:
        chain = trace.chain()
        if len(chain) < 2:
            why = trace.fittable(trace.vehicles[1].number) if len(trace.vehicles) > 1 else "it has one vehicle"
            raise ConfigError(f"trace {trace.path}: no vehicle can be fitted behind the first one ({why})")
        return np.array(chain[1:])
    if follower not in trace.numbers:
        can = [v.number for v in trace.vehicles if not trace.fittable(v.number)]
        raise ConfigError(f"follower = {follower}: the trace has no vehicle {follower}; the vehicles that can be "
                          f"fitted are {', '.join(map(str, can)) or 'none'} (0: the platoon, one shared set)")
    why = trace.fittable(follower)
    if why:
        raise ConfigError(f"follower = {follower}: cannot be fitted: {why}")
    return np.array([trace.index(follower)])


# ---------------------------------------------------------------------------------------------- what is fitted


def fittable(law: str) -> tuple[str, ...]:
    """The parameters a fit of `law` may search: the law's and the actuator's, but those that move in whole steps."""
    from . import params

    names = params.LAW_PARAMS[law] + tuple(p.name for p in params.ACTUATOR_PARAMS)
    return tuple(n for n in names if n not in WHOLE_STEPS)


def default_fit(law: str) -> tuple[str, ...]:
    """What a fit of `law` searches when --fit names nothing: the law's own parameters that declare a fit range
    (davis alpha, k, h; idm all six; the actuator's limits, lag and delay stay as the model gives them)."""
    from .laws import LAWS

    return tuple(p.name for p in LAWS[law].PARAMS if p.fit is not None and p.name not in WHOLE_STEPS)


def parse_fit(text: str, law: str) -> tuple[str, ...]:
    """--fit alpha,k,h: the fitted names, each one the law has (`fittable`), none twice; '' the law's own
    (`default_fit`)."""
    names = tuple(filter(None, (n.strip() for n in text.split(",")))) or default_fit(law)
    if not names:
        raise ConfigError(f"fit = {text!r}: law {law!r} has no parameter with a fit range; name the parameters to "
                          f"fit: {', '.join(fittable(law))}")
    for n in names:
        if n in WHOLE_STEPS:
            raise ConfigError(f"fit: {n} is a whole number of steps of dt, which a continuous search cannot fit; fix "
                              f"it with --set model.{n}=...")
        if n not in fittable(law):
            raise ConfigError(f"fit: law {law!r} has no parameter {n!r}; its parameters are "
                              f"{', '.join(fittable(law))}")
    if len(set(names)) != len(names):
        raise ConfigError(f"fit = {text!r}: a parameter is named twice")
    return names


def td_grid(lo: float, hi: float, dt: float) -> list[float]:
    """The delays a td profile tries: lo, lo + TD_STEP, ... up to hi, each a whole number of steps of dt."""
    n = int(math.floor((hi - lo) / TD_STEP + 1e-9))
    return sorted({round(round((lo + k * TD_STEP) / dt) * dt, 12) for k in range(n + 1)})


def parse_bounds(text: str, names: tuple[str, ...], law: str = "") -> dict[str, tuple[float, float]]:
    """Each fitted parameter's search range: --bounds NAME=LO:HI where given, else the law's own range for it
    (its FIT_RANGES, accplat.laws) or the parameter's declared `fit` range; refused outside the parameter's declared
    range, with LO >= HI, or for a name not fitted."""
    import dataclasses

    from . import params
    from .laws import LAWS

    own = getattr(LAWS[law], "FIT_RANGES", {}) if law else {}
    from .config import _check_value, _range_text

    fields = {f.name: f for f in dataclasses.fields(Model)}
    given = parse_pairs(text, "bounds")
    for name in given:
        if name not in names:
            raise ConfigError(f"bounds: {name!r} is not fitted (fit = {', '.join(names)})")
    out = {}
    for name in names:
        p = params.BY_NAME[name]
        if name in given:
            lo_hi = given[name].split(":")
            try:
                lo, hi = (float(x) for x in lo_hi)
            except ValueError:
                raise ConfigError(f"bounds: {name}={given[name]!r}: expected LO:HI, two numbers") from None
            if not (math.isfinite(lo) and math.isfinite(hi)) or lo >= hi:
                raise ConfigError(f"bounds: {name}={given[name]!r}: expected finite LO < HI")
            for x in (lo, hi):  # within the declared range: the model field's own check and message
                _check_value("bounds", fields[name], x)
            out[name] = (lo, hi)
        elif name in own:
            out[name] = own[name]
        elif p.fit is None:
            raise ConfigError(f"bounds: {name} has no default search range; give --bounds {name}=LO:HI within "
                              f"{_range_text(fields[name].metadata)}")
        else:
            out[name] = p.fit
    return out


def candidate(model: Model, names: tuple[str, ...], x, dt: float) -> Model:
    """The model with the fitted parameters set to x (a lag below dt taken as dt, as a sweep takes it). A copy with
    those fields set: equal to dataclasses.replace's, which runs Model's __init__ over all its fields (Model has
    no __post_init__ to run) and cost a tenth of a fit, once per candidate."""
    out = copy.copy(model)
    for n, value in zip(names, x):
        object.__setattr__(out, n, legal_value(n, float(value), dt))
    return out


# ---------------------------------------------------------------------------------------------- the search


@dataclass
class Counter:
    """Kernel runs so far, and the progress callback (done, total) the search reports to."""

    total: int
    progress: object = None
    runs: int = 0

    def add(self, n: int) -> None:
        """Count n more runs and report them."""
        self.runs += n
        if self.progress is not None:
            self.progress(min(self.runs, self.total), self.total)


@dataclass(frozen=True)
class Search:
    """The optimiser's settings (the calibration kind's sweep): differential evolution's population (per
    parameter), generations, relative tolerance and seed, the polish's iterations (0: none)."""

    popsize: int = 15
    maxiter: int = 100
    tol: float = 0.01
    seed: int = 0
    polish: int = 50

    def planned_runs(self, n_params: int) -> int:
        """An upper estimate of kernel runs: every generation and the initial population, every polish gradient."""
        return self.popsize * n_params * (self.maxiter + 1) + self.polish * (n_params + 1) * 2


def search(squared, bounds: list[tuple[float, float]], s: Search, atol: float, gradient=None) -> tuple[np.ndarray,
                                                                                                    dict]:
    """Minimise `squared` (the objective squared: (n_params, population) -> (population,)) over `bounds`:
    differential evolution, each generation one call, until the population's objectives squared spread by less than
    atol + s.tol times their mean (SciPy's criterion: `atol` ends a fit whose optimum is an exact one, where the
    mean goes to 0 with the spread), then (with `gradient`, (x) -> (value, gradient)) L-BFGS-B from its best point
    for at most s.polish iterations, on the objective squared divided by its value there, so that the polish's
    tolerances do not depend on the objective's unit. Returns the best x and what happened."""
    from scipy.optimize import differential_evolution, minimize

    de = differential_evolution(squared, bounds, popsize=s.popsize, maxiter=s.maxiter, tol=s.tol, atol=atol,
                                seed=s.seed, vectorized=True, updating="deferred", polish=False,
                                init="latinhypercube")
    x, value = np.asarray(de.x, dtype=float), float(de.fun)
    info = dict(generations=int(de.nit), search_value=math.sqrt(value), search_converged=bool(de.success))
    if gradient is not None and s.polish > 0 and value > 0:
        def scaled(z):
            """The objective squared and its gradient, relative to the search's best value."""
            f, g = gradient(z)
            return f / value, g / value

        res = minimize(scaled, x, jac=True, method="L-BFGS-B", bounds=bounds, options=dict(maxiter=s.polish))
        if float(res.fun) <= 1.0:  # the polish never makes it worse (1: the search's best, scaled)
            x, value = np.asarray(res.x, dtype=float), float(res.fun) * value
        info.update(polish_iterations=int(res.nit))
    info["value"] = math.sqrt(max(value, 0.0))
    return x, info


def at_bounds(names: tuple[str, ...], x: np.ndarray, bounds: list[tuple[float, float]]) -> list[str]:
    """The parameters the search left at an end of its range (within AT_BOUND of the range): their optimum may lie
    outside it, and the verdict is checked along their profiles (TraceFit.verdict)."""
    return [n for n, value, (lo, hi) in zip(names, x, bounds) if min(value - lo, hi - value) <= AT_BOUND * (hi - lo)]


def fd_points(x: np.ndarray, bounds: list[tuple[float, float]]) -> tuple[np.ndarray, np.ndarray]:
    """x and x + h_i e_i for each parameter i (columns), with h_i = FD_STEP times its range, stepping down where x_i
    is at its upper bound; and the h_i (signed)."""
    h = np.array([FD_STEP * (hi - lo) for lo, hi in bounds])
    h = np.where(x + h > np.array([hi for _, hi in bounds]), -h, h)
    pts = np.repeat(x[:, None], x.size + 1, axis=1)
    pts[np.arange(x.size), np.arange(1, x.size + 1)] += h
    return pts, h


def block_bootstrap(J: np.ndarray, r: np.ndarray, blocks: np.ndarray, replicates: int, seed: int) -> np.ndarray:
    """The linearised segment bootstrap's parameter shifts (module docstring), (replicates, p).

    J (M, p): the residuals' Jacobian at the optimum; r (M,): the residuals there; blocks (M,): each residual's
    segment (0 .. K-1). Each replicate draws K segments with replacement, weights each residual by its segment's
    count w, and takes the Gauss-Newton step -(J' W J)^-1 J' W r; a replicate whose weighted normal equations are
    singular is a row of NaN."""
    K = int(blocks.max()) + 1
    rng = np.random.default_rng(seed)
    steps = np.full((replicates, J.shape[1]), np.nan)
    for b in range(replicates):
        w = np.bincount(rng.integers(0, K, K), minlength=K)[blocks].astype(float)
        A = J.T @ (w[:, None] * J)
        try:
            steps[b] = -np.linalg.solve(A, J.T @ (w * r))
        except np.linalg.LinAlgError:
            continue
    return steps


def bootstrap_spread(steps: np.ndarray) -> np.ndarray:
    """The (ddof = 1) standard deviation of each parameter's shift over the replicates that could be solved; NaN
    with fewer than two."""
    ok = np.isfinite(steps).all(axis=1)
    if ok.sum() < 2:
        return np.full(steps.shape[1], np.nan)
    return steps[ok].std(axis=0, ddof=1)


def correlation(names: tuple[str, ...], steps: np.ndarray) -> tuple[dict | None, list[list[str]]]:
    """The fitted parameters' correlation matrix over the bootstrap's shifts ({name: {name: r}}; None with one
    parameter or fewer than three replicates), and the pairs with |r| > CONFOUNDED: the trace does not tell them
    apart. A parameter whose shifts do not vary (held at a bound in every replicate) correlates with none."""
    ok = np.isfinite(steps).all(axis=1)
    if len(names) < 2 or ok.sum() < 3:
        return None, []
    d = steps[ok]
    sd = d.std(axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):
        r = np.corrcoef(d, rowvar=False)
    r = np.where(np.outer(sd > 0, sd > 0), r, np.nan)
    matrix = {a: {b: (None if not math.isfinite(r[i, j]) else float(r[i, j])) for j, b in enumerate(names)}
              for i, a in enumerate(names)}
    pairs = [[a, b] for i, a in enumerate(names) for j, b in enumerate(names)
             if i < j and math.isfinite(r[i, j]) and abs(r[i, j]) > CONFOUNDED]
    return matrix, pairs


# ---------------------------------------------------------------------------------------------- a trace fit


def sample_rows(t: np.ndarray, t_start: float, dt: float) -> tuple[int, int, np.ndarray, np.ndarray]:
    """A run from t_start through the last of the sample times t, and where each sample lies among its recorded
    rows: (steps, every, row, w). On the dt grid (every sample within ON_GRID of a step) the run records every
    `every`-th step (the gcd of the samples' steps) and each sample is row `row` (w = 0); off it every step, and a
    sample is linear between row `row` and the next with weight w on the next."""
    steps = int(math.ceil((float(t[-1]) - t_start) / dt - ON_GRID))
    at = (t - t_start) / dt  # each sample's position on the step grid
    if np.all(np.abs(at - np.round(at)) <= ON_GRID):
        k = np.round(at).astype(np.int64)
        every = int(np.gcd.reduce(np.r_[k, steps])) or 1
        return steps, every, k // every, np.zeros(k.size)
    row = np.minimum(np.floor(at).astype(np.int64), steps)
    return steps, 1, row, at - row


def recorded_leader(time: np.ndarray, speed: np.ndarray, t_start: float, steps: int, dt: float
                    ) -> tuple[np.ndarray, float]:
    """A recorded vehicle as the kernel's leader from t_start for `steps` steps: its recorded speed (NaN where not
    recorded) linear between its samples on the dt grid; the per-step accelerations of that line and its speed at
    t_start."""
    have = ~np.isnan(speed)
    line = np.interp(t_start + np.arange(steps + 1) * dt, time[have], speed[have])
    return np.diff(line) / dt, float(line[0])


@dataclass(frozen=True)
class Window:
    """One simulation of the fitted vehicles over part of the trace: the leader's accelerations per step, the
    followers' start, and for each compared sample its recorded row and weight (linear between rows where a sample
    time is off the dt grid)."""

    a_lead: np.ndarray
    v_lead0: float
    H0: np.ndarray
    v0: np.ndarray
    every: int
    row: np.ndarray  # (K,) the row at or before each sample
    w: np.ndarray  # (K,) the weight of the next row
    samples: np.ndarray  # (K,) indices into the trace's samples

    def at(self, a: np.ndarray) -> np.ndarray:
        """Recorded values (..., rows, vehicles) at the samples (..., K, vehicles): the row itself on the dt grid,
        linear between the rows either side off it."""
        rows = a.shape[-2]
        value = a[..., np.minimum(self.row, rows - 1), :]
        if not self.w.any():
            return value
        w = self.w[:, None]
        return (1.0 - w) * value + w * a[..., np.minimum(self.row + 1, rows - 1), :]


@dataclass
class TraceFit:
    """A fit of `names` of `model` to `trace` (module docstring). `follower` 0 fits the platoon of the trace's
    first vehicle (Trace.chain) with one shared parameter set behind the recorded first vehicle; n >= 1 fits
    vehicle n (the file's own number) alone behind its recorded leader. The fit runs over the trace's stretches
    (accplat.traces.stretches: at least `min_stretch` seconds where everything it needs is recorded and every gap
    is > 0), each restarted from its recorded state. `validate`: the share of the used time held back from the fit,
    at its end. `duration`: the trace's time used, from the first stretch's start."""

    trace: traces.Trace
    model: Model
    num: object  # config.Numerics
    names: tuple[str, ...]
    bounds: dict[str, tuple[float, float]]
    objective: str = "gap"
    follower: int = 0
    validate: float = 0.0
    duration: float = math.inf
    min_stretch: float = traces.MIN_STRETCH
    counter: Counter = field(default_factory=lambda: Counter(0))
    limits: str = "trace"
    keep_limits: tuple[str, ...] = ()

    def __post_init__(self):
        """Which vehicles, which stretches and samples, and the scales of the mixed objective."""
        tr = self.trace
        self.fitted = fitted_vehicles(tr, self.follower)
        self.ahead = tr.ahead_index(int(self.fitted[0]))
        gap = tr.following_gap(self.model.D)
        found = traces.stretches(tr, [int(c) for c in self.fitted], gap, self.min_stretch)
        if not found:
            longest = traces.stretches(tr, [int(c) for c in self.fitted], gap, 0.0)
            best = max((st.seconds(tr) for st in longest), default=0.0)
            raise ConfigError(f"trace {tr.path}: no stretch of at least {self.min_stretch:g} s where vehicle(s) "
                              f"{', '.join(str(tr.vehicles[c].number) for c in self.fitted)} and the leader are all "
                              f"recorded with gaps > 0 (the longest is {best:.3g} s); lower --min-stretch")
        self.t0 = float(tr.time[found[0].first])
        t_end = min(float(tr.time[found[-1].last]), self.t0 + self.duration)
        self.t_split = self.t0 + (1.0 - self.validate) * (t_end - self.t0)
        self.stretch_of = np.full(tr.time.size, -1)
        for k, st in enumerate(found):
            self.stretch_of[st.first:st.last + 1] = k
        self.all_stretches = found
        used = (self.stretch_of >= 0) & (tr.time >= self.t0) & (tr.time <= t_end + 1e-9)
        # Every fitted sample: the fit's up to t_split, the validation's after it.
        self.fit_samples = np.flatnonzero(used & (tr.time <= self.t_split + 1e-9))
        self.validation_samples = np.flatnonzero(used & (tr.time > self.t_split + 1e-9))
        if self.fit_samples.size < 2:
            raise ConfigError(f"trace {tr.path}: fewer than two samples to fit before the validation part")
        self.stretches = [st for k, st in enumerate(found) if np.any(used & (self.stretch_of == k))]
        self.limits_raised = self.raise_limits() if self.limits == "trace" else {}
        self.gap = gap[:, self.fitted]
        self.speed = tr.speed[:, self.fitted]
        fit_rows = self.fit_samples
        # The mixed objective's scales: the root mean square of the measured gap and speed over the fitted part.
        self.scale_gap = float(np.sqrt(np.nanmean(self.gap[fit_rows] ** 2)))
        self.scale_speed = float(np.sqrt(np.nanmean(self.speed[fit_rows] ** 2)))
        if self.objective == "mixed" and not (self.scale_gap > 0 and self.scale_speed > 0):
            raise ConfigError("objective = 'mixed': the trace's gaps and speeds must not all be 0")

    @property
    def numbers(self) -> list[int]:
        """The fitted vehicles' numbers (the file's own)."""
        return [self.trace.vehicles[int(c)].number for c in self.fitted]

    def raise_limits(self) -> dict:
        """Raise the model's a_max and b_max where the fitted vehicles' recorded accelerations on the fitted samples
        exceed them (LIMITS), unless the limit is fitted or kept (`keep_limits`): {name: {model, recorded, fit}}."""
        accel = traces.accelerations(self.trace)[np.ix_(self.fit_samples, self.fitted)]
        accel = accel[np.isfinite(accel)]
        if not accel.size:
            return {}
        recorded = dict(a_max=float(accel.max()), b_max=float(-accel.min()))
        raised = {}
        for name in LIMIT_NAMES:
            limit = float(getattr(self.model, name))
            if name in self.names or name in self.keep_limits or recorded[name] <= limit:
                continue
            raised[name] = dict(model=limit, recorded=recorded[name], fit=RAISE_LIMIT * recorded[name])
        if raised:
            self.model = replace(self.model, **{n: r["fit"] for n, r in raised.items()})
        return raised

    # -- the simulation

    def window(self, samples: np.ndarray, first: int) -> Window:
        """The simulation from sample `first` (a stretch's start: the recorded state there) through the last of
        `samples`."""
        tr, dt = self.trace, self.num.dt
        t_start = float(tr.time[first])
        steps, every, row, w = sample_rows(tr.time[samples], t_start, dt)
        a_lead, v_lead0 = recorded_leader(tr.time, tr.speed[:, self.ahead], t_start, steps, dt)
        return Window(a_lead, v_lead0, self.gap[first].copy(), self.speed[first].copy(), every, row, w, samples)

    def windows(self, samples: np.ndarray) -> list[Window]:
        """One simulation per stretch that `samples` reach beyond its first sample, each from the stretch's start."""
        out = []
        for k in np.unique(self.stretch_of[samples]):
            part = samples[self.stretch_of[samples] == k]
            first = self.all_stretches[int(k)].first
            if part[-1] > first:
                out.append(self.window(part, first))
        return out

    def simulate(self, xs: np.ndarray, win: Window) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Run each candidate (columns of xs) over the window, one batch (accplat.simulate.run_sampled: the lanes);
        its simulated gaps and speeds at the window's samples, (candidates, K, fitted), and whether it ran to the
        end (a diverged run is penalised)."""
        from . import simulate as sim
        from .config import check_timing

        num = self.num
        n = self.fitted.size
        platoons = []
        for j in range(xs.shape[1]):
            m = candidate(self.model, self.names, xs[:, j], num.dt)
            platoons.append(sim.Platoon(sim.param_row(m, num), check_timing(m.tau, m.td, num.dt, "round"), win.H0,
                                        win.v0, np.zeros(n), win.v_lead0))
        got = sim.run_sampled(platoons, win.a_lead, num, win.every)
        self.counter.add(len(platoons))
        return win.at(got["H"]), win.at(got["v"]), got["complete"]

    # -- the objective

    def residuals(self, gap: np.ndarray, speed: np.ndarray, samples: np.ndarray, objective: str = "") -> np.ndarray:
        """(candidates, M): the residuals whose mean square is the objective squared (the fit's objective, or the
        one named; NaN-free: a missing sample is left out). gap: simulated minus measured gap; speed: the same for
        speed; mixed: both, each divided by its measured root mean square, one after the other, so that the mean
        square over all is the mean of the two normalised mean squares."""
        objective = objective or self.objective
        have = ~np.isnan(self.gap[samples])
        rg = (gap - self.gap[samples])[:, have]
        rs = (speed - self.speed[samples])[:, have]
        if objective == "gap":
            return rg
        if objective == "speed":
            return rs
        return np.concatenate([rg / self.scale_gap, rs / self.scale_speed], axis=1)

    def stacked(self, xs: np.ndarray, wins: list[Window]) -> tuple[np.ndarray, np.ndarray]:
        """The residuals of each candidate over all the windows, one after the other (candidates, M), and whether
        each candidate ran to the end of every window."""
        parts, ok = [], np.ones(xs.shape[1], bool)
        for win in wins:
            gap, speed, done = self.simulate(xs, win)
            ok &= done
            parts.append(self.residuals(gap, speed, win.samples))
        return (parts[0] if len(parts) == 1 else np.concatenate(parts, axis=1)), ok

    def squared(self, xs: np.ndarray, wins: list[Window] | None = None) -> np.ndarray:
        """The objective squared of each candidate (columns of xs) over the fit's samples; PENALTY^2 for a
        candidate whose run diverged."""
        wins = wins or self._fit_windows
        r, ok = self.stacked(np.atleast_2d(np.asarray(xs, dtype=float).T).T, wins)
        return np.where(ok, np.mean(r * r, axis=1) if r.shape[1] else 0.0, PENALTY ** 2)

    def rmse(self, x: np.ndarray, samples: np.ndarray, scored: np.ndarray | None = None) -> dict:
        """rmse_gap [m] and rmse_speed [m/s] of one parameter set over `scored` (default: all of `samples`, the
        samples it is run through): the root mean squares of the gap and the speed objective's residuals."""
        scored = samples if scored is None else scored
        parts: dict = {"gap": [], "speed": []}
        for win in self.windows(samples):
            gap, speed, ok = self.simulate(x[:, None], win)
            if not ok[0]:
                return dict(rmse_gap=math.inf, rmse_speed=math.inf)
            keep = np.isin(win.samples, scored)
            for name in parts:
                parts[name].append(self.residuals(gap[:, keep], speed[:, keep], win.samples[keep], name))
        rmse = {}
        for name, r in parts.items():
            r = np.concatenate(r, axis=1)
            rmse[f"rmse_{name}"] = float(np.sqrt(np.mean(r * r)))
        return rmse

    def series(self, x: np.ndarray) -> dict:
        """The measured and the fitted series of one parameter set at every used sample (fit and validation), one
        run of the scalar loop per stretch (accplat.simulate.run_trajectory: the lanes' numbers, bit for bit), with
        the vehicle ahead of the fitted ones (`ahead`) as recorded and as simulated (its recorded speed
        interpolated, its position integrated from its recorded one at the stretch's start). Arrays (samples,
        vehicles) over [ahead, *fitted]."""
        from . import simulate as sim
        from .config import check_timing

        m = candidate(self.model, self.names, x, self.num.dt)
        n = self.fitted.size
        cols = np.r_[self.ahead, self.fitted]
        got: dict = {k: [] for k in ("samples", "position", "speed", "gap")}
        complete = True
        for win in self.windows(np.r_[self.fit_samples, self.validation_samples]):
            p = sim.Platoon(sim.param_row(m, self.num), check_timing(m.tau, m.td, self.num.dt, "round"), win.H0,
                            win.v0, np.zeros(n), win.v_lead0)
            tr = sim.run_trajectory(p, win.a_lead, self.num, every=win.every, D=m.D)

            def at(a):
                """The run's values at the samples."""
                return win.at(a.reshape(tr["rows"], -1))

            first = int(self.all_stretches[int(self.stretch_of[win.samples[0]])].first)
            x0 = float(self.trace.position[first, self.ahead])
            got["samples"].append(win.samples)
            got["position"].append(x0 + np.c_[at(tr["x_lead"]), at(tr["x"])])
            got["speed"].append(np.c_[at(tr["v_lead"]), at(tr["v"])])
            got["gap"].append(np.c_[np.full(win.samples.size, np.nan), at(tr["H"])])
            complete &= not tr["stopped"]
        samples = np.concatenate(got["samples"])
        return dict(time=self.trace.time[samples], vehicles=np.array([self.trace.vehicles[c].number for c in cols]),
                    validation=np.isin(samples, self.validation_samples),
                    position_measured=self.trace.position[samples][:, cols],
                    speed_measured=self.trace.speed[samples][:, cols],
                    gap_measured=np.c_[np.full(samples.size, np.nan), self.gap[samples]],
                    position_fitted=np.concatenate(got["position"]), speed_fitted=np.concatenate(got["speed"]),
                    gap_fitted=np.concatenate(got["gap"]), complete=bool(complete))

    def optimum(self, s: Search) -> tuple[np.ndarray, dict]:
        """The search alone (module docstring): the best parameters and what happened (`search`)."""
        bounds = [self.bounds[n] for n in self.names]
        self._fit_windows = self.windows(self.fit_samples)

        def value_and_gradient(x):
            """The objective squared at x and its forward-difference gradient: one batch of p + 1 runs."""
            pts, h = fd_points(np.asarray(x, dtype=float), bounds)
            f = self.squared(pts)
            return float(f[0]), (f[1:] - f[0]) / h

        # the search ends where the population's root mean squares agree to a thousandth of the measured one's
        scale = {"gap": self.scale_gap, "speed": self.scale_speed, "mixed": 1.0}[self.objective]
        return search(self.squared, bounds, s, (ABS_TOL * scale) ** 2, value_and_gradient if s.polish else None)

    def fit(self, s: Search, bootstrap: int = 200, segment: float = 30.0) -> dict:
        """Search (`optimum`); the report: the fitted parameters, their bootstrap uncertainty, the RMSEs on the
        fitted and the validation part, and the verdict on the fitted law's string stability (`verdict`)."""
        start = time.perf_counter()
        bounds = [self.bounds[n] for n in self.names]
        x, info = self.optimum(s)
        # The uncertainty: the residuals and their Jacobian at the optimum, one batch per stretch.
        pts, h = fd_points(x, bounds)
        r, ok = self.stacked(pts, self._fit_windows)
        J = (r[1:] - r[0]).T / h
        t_res = []
        for win in self._fit_windows:
            t_of = np.repeat(self.trace.time[win.samples], self.fitted.size).reshape(-1, self.fitted.size)
            t_res.append(t_of[~np.isnan(self.gap[win.samples])])
        t_res = np.concatenate(t_res)
        if self.objective == "mixed":
            t_res = np.r_[t_res, t_res]
        # the fitted part's span cut into K equal segments of about `segment` seconds (none of a lone sample)
        span = float(self.trace.time[self.fit_samples[-1]]) - self.t0
        K = max(1, round(span / segment))
        blocks = np.minimum(np.floor((t_res - self.t0) / span * K), K - 1).astype(np.int64)
        blocks = np.unique(blocks, return_inverse=True)[1].reshape(-1)
        steps = block_bootstrap(J, r[0], blocks, bootstrap, s.seed) if ok.all() and bootstrap > 0 else \
            np.full((0, x.size), np.nan)
        se = bootstrap_spread(steps)
        matrix, confounded = correlation(self.names, steps)
        fitted = self.rmse(x, self.fit_samples)
        m = candidate(self.model, self.names, x, self.num.dt)
        tr = self.trace
        report = dict(parameters={n: float(getattr(m, n)) for n in self.names},
                      bounds={n: list(self.bounds[n]) for n in self.names}, objective=self.objective,
                      objective_value=info["value"], rmse_gap=fitted["rmse_gap"], rmse_speed=fitted["rmse_speed"],
                      uncertainty={n: (None if not math.isfinite(u) else float(u)) for n, u in zip(self.names, se)},
                      uncertainty_method=(f"linearised block bootstrap: {bootstrap} replicates of the trace's "
                                          f"{int(blocks.max()) + 1} segments of {span / K:.3g} s"),
                      at_bounds=at_bounds(self.names, x, bounds), limits_raised=self.limits_raised, td_profile=None,
                      correlation=matrix, confounded=confounded,
                      generations=info["generations"], polish_iterations=info.get("polish_iterations", 0),
                      t0=self.t0, t_split=self.t_split, samples_fit=int(self.fit_samples.size),
                      samples_validation=int(self.validation_samples.size),
                      followers=self.numbers, trace_sha256=tr.sha256, format=tr.format,
                      leader=tr.vehicles[self.ahead].number,
                      gap_source={str(n): tr.vehicles[int(c)].gap_source for n, c in zip(self.numbers, self.fitted)},
                      stretches=[[float(tr.time[st.first]), float(tr.time[st.last])] for st in self.stretches])
        # the validation: each stretch run from its start, scored on the held-back samples
        report["validation"] = dict(share=self.validate, **self.rmse(
            x, np.r_[self.fit_samples, self.validation_samples], self.validation_samples)) \
            if self.validation_samples.size else None
        report.update(self.verdict(x, steps, bounds, report["at_bounds"], s))
        report["evaluations"] = self.counter.runs
        report["seconds"] = time.perf_counter() - start
        return dict(report, x=x)

    def judge(self, x: np.ndarray, replicates: np.ndarray | None = None) -> dict:
        """The fitted law's linear analysis (accplat.stability) at VERDICT_PERCENTILES of the fitted vehicles'
        recorded speeds on the fitted samples: per speed its peak gain and verdict, and string_stable (stable at
        every speed); None for a law without a linearisation. With `replicates` (n, p), also each replicate's
        verdict (n,)."""
        import dataclasses
        from types import SimpleNamespace

        from . import stability

        speeds = self.speed[self.fit_samples]
        speeds = np.percentile(speeds[np.isfinite(speeds)], VERDICT_PERCENTILES)
        m = candidate(self.model, self.names, x, self.num.dt)
        values = {} if replicates is None or not replicates.size else \
            {n: replicates[:, i] for i, n in enumerate(self.names)}

        def linearised(v: float) -> bytes:
            """The point's and the replicates' linear coefficients at speed v: a law whose linearisation does not
            depend on the speed (davis, linear_acc) is analysed once."""
            ns = SimpleNamespace(**{f.name: values.get(f.name, getattr(m, f.name)) for f in dataclasses.fields(m)})
            both = stability.linear_coefficients(m, v) + stability.linear_coefficients(ns, v)
            return b"".join(np.asarray(c, dtype=float).tobytes() for c in both)

        rows, each, seen = [], None, {}
        for v in speeds:
            # a replicate (or the point) with no equilibrium at v (idm above its v0) has NaN coefficients: its
            # peak gain is NaN and handled below, not a warning on the user's terminal
            with np.errstate(invalid="ignore", divide="ignore"):
                key = linearised(float(v))
                if key not in seen:
                    seen[key] = (stability.analyse_model(m, {}, float(v)),
                                 stability.analyse_model(m, values, float(v)) if values else None)
            r, got = seen[key]
            peak = float(r["peak_gain"])
            if not math.isfinite(peak):
                return dict(string_stable=None, speeds=[], replicates=None)
            rows.append(dict(speed=float(v), peak_gain=peak, string_stable=bool(r["string_stable"])))
            if got is not None:
                stable = np.asarray(got["string_stable"], bool) & np.isfinite(np.asarray(got["peak_gain"]))
                each = stable if each is None else each & stable
        return dict(string_stable=all(r["string_stable"] for r in rows), speeds=rows, replicates=each)

    def profile(self, i: int, x: np.ndarray, bounds: list[tuple[float, float]]) -> list[dict]:
        """Parameter i held at PROFILE_POINTS values across its search range, the others re-fitted from x (L-BFGS-B,
        at most PROFILE_POLISH iterations, forward differences): per point the value, the objective and the
        verdict."""
        from scipy.optimize import minimize

        others = [j for j in range(x.size) if j != i]
        sub = [bounds[j] for j in others]
        out = []
        for value in np.linspace(bounds[i][0], bounds[i][1], PROFILE_POINTS):
            def full(z, value=value):
                """The whole parameter vector with parameter i at the point."""
                y = x.copy()
                y[others], y[i] = z, value
                return y

            z = x[others].copy()
            if others:
                def value_and_gradient(z):
                    """The objective squared at z and its gradient over the other parameters: one batch."""
                    pts, h = fd_points(z, sub)
                    f = self.squared(np.array([full(pts[:, c]) for c in range(pts.shape[1])]).T)
                    return float(f[0]), (f[1:] - f[0]) / h

                z = np.asarray(minimize(value_and_gradient, z, jac=True, method="L-BFGS-B", bounds=sub,
                                        options=dict(maxiter=PROFILE_POLISH)).x, dtype=float)
            y = full(z)
            out.append(dict(value=float(value), objective=math.sqrt(float(self.squared(y[:, None])[0])),
                            string_stable=self.judge(y)["string_stable"]))
        return out

    def verdict(self, x: np.ndarray, steps: np.ndarray, bounds: list[tuple[float, float]], edge: list[str],
                s: Search) -> dict:
        """string_stable: True or False where the data decide it, "undetermined" where they do not (module
        constants AGREEMENT, PROFILE_POINTS), None for a law without a linearisation; string_agreement: the share
        of the bootstrap's replicates (the fitted x plus each shift, kept inside the search range) with the fitted
        verdict; string_speeds: the verdict and peak gain at each speed; peak_gain: the largest; profiles: those of
        the parameters at a bound."""
        ok = np.isfinite(steps).all(axis=1)
        lo, hi = np.array([b[0] for b in bounds]), np.array([b[1] for b in bounds])
        reps = np.clip(x + steps[ok], lo, hi)
        point = self.judge(x, reps)
        mean_speed = float(np.nanmean(self.speed[self.fit_samples]))
        if point["string_stable"] is None:
            return dict(mean_speed=mean_speed, string_stable=None, string_agreement=None, string_speeds=[],
                        peak_gain=None, profiles={})
        agreement = None if point["replicates"] is None else \
            float(np.mean(point["replicates"] == point["string_stable"]))
        profiles = {n: self.profile(self.names.index(n), x, bounds) for n in edge}
        flips = any(p["string_stable"] != point["string_stable"] for rows in profiles.values() for p in rows)
        decided = (agreement is None or agreement >= AGREEMENT) and not flips
        return dict(mean_speed=mean_speed, string_stable=point["string_stable"] if decided else "undetermined",
                    string_agreement=agreement, string_speeds=point["speeds"],
                    peak_gain=max(r["peak_gain"] for r in point["speeds"]), profiles=profiles)


def verdict_text(report: dict) -> str:
    """A trace fit's verdict on string stability in words (TraceFit.verdict): the CLI's line, the figure's."""
    verdict = report.get("string_stable")
    if verdict is None:
        return "string stability: the fitted law has no linear analysis"
    speeds = ", ".join(f"{r['speed']:.3g} m/s: peak gain {r['peak_gain']:.4f}" for r in report["string_speeds"])
    agreement = report.get("string_agreement")
    share = "" if agreement is None else f"; {agreement:.0%} of the bootstrap replicates agree"
    if verdict == "undetermined":
        why = [f"only {agreement:.0%} of the bootstrap replicates agree"] if agreement is not None and \
            agreement < AGREEMENT else []
        why += [f"the verdict changes along {n}'s profile" for n, rows in (report.get("profiles") or {}).items()
                if len({str(p["string_stable"]) for p in rows}) > 1]
        return (f"string stability UNDETERMINED: this trace does not decide it ({'; '.join(why) or 'see profiles'})"
                f" [{speeds}]")
    return (f"the fitted law is {'string stable' if verdict else 'string UNSTABLE'} at the trace's speeds "
            f"({speeds}{share})")


# ---------------------------------------------------------------------------------------------- a ring fit


@dataclass
class RingFit:
    """A fit of `names` of the ring experiment's model to target readings (accplat.kinds.ring.readings): the
    search minimises the Euclidean distance of the readings from the targets, in the targets' units; a candidate
    without a reading (no jam, a collision, a ring that cannot hold the flow) is at PENALTY."""

    exp: Experiment  # a `ring` experiment: road, model, numerics and the window read
    names: tuple[str, ...]
    bounds: dict[str, tuple[float, float]]
    targets: dict[str, float]
    counter: Counter = field(default_factory=lambda: Counter(0))

    def readings(self, xs: np.ndarray) -> list[dict | None]:
        """Each candidate's ring readings, None where there are none."""
        from . import kernel, simulate as sim
        from .kinds import ring

        out: list = [None] * xs.shape[1]
        num = self.exp.numerics
        _, a_lead = sim.leader(self.exp)

        def one(j):
            """Candidate j's ring run and readings."""
            exp = replace(self.exp, model=candidate(self.exp.model, self.names, xs[:, j], num.dt))
            try:
                p = sim.platoon(exp)
            except ConfigError:  # the ring cannot hold this flow
                return
            tr = sim.run_trajectory(p, a_lead, num, every=exp.sweep.every, D=exp.model.D, stop_at_collision=True)
            if not (tr["collided"] or tr["diverged"]):
                out[j] = ring.readings(exp, tr)

        kernel._in_threads(one, xs.shape[1])
        self.counter.add(xs.shape[1])
        return out

    def distance(self, got: dict | None) -> float:
        """The distance of one candidate's readings from the targets (PENALTY without them)."""
        if got is None or any(got.get(k) is None for k in self.targets):
            return PENALTY
        return math.sqrt(sum((float(got[k]) - t) ** 2 for k, t in self.targets.items()))

    def squared(self, xs: np.ndarray) -> np.ndarray:
        """The distance squared of each candidate (columns of xs)."""
        return np.array([self.distance(g) ** 2 for g in self.readings(np.atleast_2d(xs.T).T)])

    def fit(self, s: Search, tolerance: float) -> tuple[dict, object]:
        """Differential evolution only: the readings move in steps (a median over slowdowns), with no gradient to
        polish along. Returns the report (the parameters, their readings, the distance and whether it is within
        `tolerance`, and the best run's ring info under `ring`) and the best run's table (accplat.kinds.ring.run,
        whose readings are the search's: the same run)."""
        from .kinds import ring

        start = time.perf_counter()
        bounds = [self.bounds[n] for n in self.names]
        x, info = search(self.squared, bounds, replace(s, polish=0), (tolerance / 10.0) ** 2)
        m = candidate(self.exp.model, self.names, x, self.exp.numerics.dt)
        table, got = ring.run(replace(self.exp, model=m))
        self.counter.add(1)
        d = self.distance(None if got["collided"] else got)
        return dict(parameters={n: float(getattr(m, n)) for n in self.names},
                    bounds={n: list(self.bounds[n]) for n in self.names}, at_bounds=at_bounds(self.names, x, bounds),
                    targets=self.targets, readings={k: got.get(k) for k in self.targets},
                    distance=None if d >= PENALTY else d, reached=bool(d <= tolerance), tolerance=tolerance,
                    generations=info["generations"], evaluations=self.counter.runs,
                    seconds=time.perf_counter() - start, ring=got), table
