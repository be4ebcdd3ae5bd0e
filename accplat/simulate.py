"""Public wrappers around the kernel: validate, cast to fixed dtypes, allocate, call, package the result.

Casting here (float64 / int64, C-contiguous) means numba compiles each kernel once per signature.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from . import kernel
from . import laws
from .config import (Comm, Experiment, Model, Noise, Numerics, Perturbation, beacon_steps, check_feedforward,
                     check_timing, engage_list, law_of, noise_models, ring_state, vehicle_models, with_b_max)
from .leaders import leader_arrays, n_steps

BATCH_FIELDS = ("min_headway", "min_headway_time", "peak_abs_a", "min_speed", "max_speed",
                "final_speed", "final_headway")
# What run_batch returns per run and vehicle: the summaries every sweep reads. The lanes kernel keeps no others
# (each one costs a load and a store per vehicle-step); run_trajectory gives all of BATCH_FIELDS for one run.
SWEEP_FIELDS = ("min_headway", "peak_abs_a", "final_speed", "final_headway")


def param_row(model: Model, num: Numerics, noise: Noise = Noise(), comm: Comm = Comm(), member: int = 0,
              before: Model | None = None, engage: int = 0) -> np.ndarray:
    """One row of the kernel's parameter matrix (kernel.PARAM_*): the law's id and feed-forward delay in steps,
    the actuator's a_max, b_max (unset: a_max, the symmetric limit), tau, xi, the law's coefficients, the
    noise's columns (`noise_columns`) for ensemble member `member`, and the switch of law: from step `engage` > 0
    on the vehicle runs `model`'s law, before it `before`'s (zeros when it never switches)."""
    model = with_b_max(model)
    ff = check_feedforward(model, num, "round")
    switch = (float(engage), laws.kernel_id(before), *laws.coefficient_row(before)) if engage > 0 else (
        (0.0,) * (2 + laws.N_COEF))
    # the window of the mean of its own speed that its law (or the one before) reads, in steps (at least one)
    window = laws.mean_window(model) or (laws.mean_window(before) if engage > 0 else 0.0)
    mean_steps = float(max(1, round(window / num.dt))) if window > 0 else 0.0
    return np.array([laws.kernel_id(model), ff, model.a_max, model.b_max, model.tau, model.xi,
                     *laws.coefficient_row(model), *noise_columns(model, num, noise, comm, member), *switch,
                     mean_steps], dtype=np.float64)


def noise_columns(model: Model, num: Numerics, noise: Noise, comm: Comm, member: int) -> tuple[float, ...]:
    """The kernel's noise columns (kernel.PARAM_SEED ... PARAM_LOSS_GB; docs/model.md):
    seed, member; sigma_a sqrt(dt) (Euler-Maruyama); the sensing errors' rho = exp(-dt / tau_c) (0 at tau_c = 0:
    independent each step), and for the headway and the speed difference the stationary sigma and the innovation
    sigma sqrt(1 - rho^2) of the exact discretisation of the Ornstein-Uhlenbeck process; the link (for a law with
    feed-forward, when it is not perfect): the beacon in steps, degrade, and the Gilbert-Elliott chain's loss
    probabilities of the first message (the stationary loss p), after a loss (1 - (1 - p) / burst) and after a
    reception (p / burst), whose stationary loss is p and mean burst length burst / (1 - p)."""
    dt = num.dt
    rho = math.exp(-dt / noise.tau_c) if noise.tau_c > 0.0 else 0.0
    innovation = math.sqrt(1.0 - rho * rho)
    link = hasattr(law_of(model), "feedforward_delay") and comm.on(dt)
    p = comm.loss
    return (float(noise.seed), float(member), noise.sigma_a * math.sqrt(dt), rho,
            noise.sigma_headway, noise.sigma_headway * innovation, noise.sigma_dv, noise.sigma_dv * innovation,
            float(beacon_steps(comm, dt)) if link else 0.0, float(comm.on_loss == "degrade"),
            p, 1.0 - (1.0 - p) / comm.burst, p / comm.burst)


def equilibrium(models: list[Model], v: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Every follower at speed v with its law's equilibrium headway for v (davis: H = h v, Eq. 3.3), at rest in
    acceleration; `models` holds each follower's model, vehicle 1 first."""
    H = np.array([float(law_of(m).equilibrium_headway(m, v)) for m in models], dtype=np.float64)
    return H, np.full(len(models), float(v)), np.zeros(len(models))


def perturb(H: np.ndarray, v: np.ndarray, p: Perturbation) -> tuple[np.ndarray, np.ndarray]:
    """Sec. 6: move vehicle p.vehicle forward by dx (its headway shrinks, the next one's grows), add dv."""
    H, v = H.copy(), v.copy()
    j = p.vehicle - 1
    H[j] -= p.dx
    if j + 1 < H.size:
        H[j + 1] += p.dx
    v[j] += p.dv
    return H, v


@dataclass(frozen=True)
class Platoon:
    """Everything one kernel run needs, as arrays: parameters, initial state, leader. `params` and `delay_steps`
    are the platoon's own; a mixed platoon also has one row and one delay per vehicle (`vehicle_params`,
    `vehicle_delay_steps`), which the kernel then takes instead. On a ring (`ring_length` > 0, its circumference)
    vehicle 1 follows vehicle N and v_lead0 is unused."""

    params: np.ndarray  # (N_PARAMS,)
    delay_steps: int
    H0: np.ndarray
    v0: np.ndarray
    a0: np.ndarray
    v_lead0: float
    vehicle_params: np.ndarray | None = None  # (vehicles, N_PARAMS), or None: every vehicle has `params`
    vehicle_delay_steps: np.ndarray | None = None  # (vehicles,)
    ring_length: float = 0.0  # the ring's circumference [m]; 0: the open road behind the leader

    def rows(self) -> tuple[np.ndarray, np.ndarray]:
        """The kernel's per-vehicle parameter matrix (vehicles, N_PARAMS) and delay steps (vehicles,)."""
        n = self.H0.size
        if self.vehicle_params is None:
            return np.tile(self.params, (n, 1)), np.full(n, self.delay_steps, dtype=np.int64)
        return self.vehicle_params, self.vehicle_delay_steps


def platoon(exp: Experiment, model: Model | None = None, perturbation: Perturbation | None = None,
            member: int = 0) -> Platoon:
    """One kernel run of the experiment: its (or the given) model with the experiment's [[vehicles]] overrides
    applied on top, and its (or the given) perturbation, from equilibrium; its noise that of ensemble member
    `member` (docs/model.md)."""
    model = model or exp.model
    perturbation = perturbation or exp.perturbation
    num = exp.numerics
    nd = check_timing(model.tau, model.td, num.dt, num.delay_rounding)
    rows = delays = None
    models = [model] * model.vehicles
    if exp.vehicles:
        models = vehicle_models(model, exp.vehicles)
        starts = vehicle_models(model, exp.vehicles, at_start=True)
        rows = np.array([param_row(m, num, n, exp.comm, member, b, e) for m, n, b, e in
                         zip(models, noise_models(exp), starts, engage_list(exp))])
        delays = np.array([check_timing(m.tau, m.td, num.dt, num.delay_rounding) for m in models], dtype=np.int64)
    row = param_row(model, num, exp.noise, exp.comm, member)
    if exp.road.kind == "ring":  # the uniform flow that fills the ring, perturbed (accplat.road)
        H, v = ring_state(exp, model, perturbation)
        return Platoon(row, nd, H, v, np.zeros(H.size), 0.0, rows, delays, exp.road.length)
    H, v, a = equilibrium(models, exp.leader.v0)
    H, v = perturb(H, v, perturbation)
    return Platoon(row, nd, H, v, a, exp.leader.v0, rows, delays)


def leader(exp: Experiment) -> tuple[float, np.ndarray]:
    """The experiment's leader: initial speed and per-step accelerations (on a ring, with no leader, zeros that
    only count the steps)."""
    if exp.road.kind == "ring":
        return 0.0, np.zeros(n_steps(exp.numerics.duration, exp.numerics.dt))
    return leader_arrays(exp.leader, exp.model.a_max, exp.numerics.duration, exp.numerics.dt)


def semi_implicit_order(num: Numerics) -> bool:
    """Whether speeds advance before headways (numerics.update_order)."""
    return num.update_order == "semi_implicit"


def _options(num: Numerics) -> tuple[bool, bool, bool]:
    """The kernel's flags for the numerics options: semi-implicit order, speed floor, initial delay history."""
    return semi_implicit_order(num), bool(num.speed_floor), num.delay_history == "initial"


def _on_ring(p: Platoon, num: Numerics) -> bool:
    """Whether the platoon runs on a ring."""
    return p.ring_length > 0


def _outputs(status: np.ndarray, event_time: np.ndarray, event_vehicle: np.ndarray) -> dict[str, np.ndarray]:
    """The per-run entries of a result: status, collided, diverged, collision_time, collision_vehicle."""
    return dict(status=status, collided=status == kernel.STATUS_COLLIDED, diverged=status == kernel.STATUS_DIVERGED,
                collision_time=np.where(status == kernel.STATUS_COLLIDED, event_time, np.nan),
                collision_vehicle=np.where(status == kernel.STATUS_COLLIDED, event_vehicle + 1, 0))


# A chunk of lanes costs LANES runs' work whatever its number of real runs; below this many, the scalar kernel
# is cheaper (see docs/performance.md). Both give the same bits.
MIN_LANES_RUNS = kernel.LANES // 4


def run_batch(platoons: list[Platoon], a_lead: np.ndarray, num: Numerics,
              stop_at_collision: bool = False, chunk: int = 512, between_calls=None) -> dict[str, np.ndarray]:
    """Run many platoons (same size, same leader acceleration) in parallel; return summary arrays.

    Per run: status (kernel.STATUS_*), collided, diverged, collision_time, collision_vehicle (1-based,
    0 if none). Per run and vehicle (R, N): the SWEEP_FIELDS.

    Runs sharing delay steps and model branch, vehicle by vehicle, go through the lanes kernel
    (`kernel._run_lanes`) in chunks of kernel.LANES; what is left of a group below MIN_LANES_RUNS goes through
    the scalar one. Per run the numbers are the same bits either way.
    """
    args, outputs, out, on_ring = _batch(platoons, a_lead, num, stop_at_collision)
    status, event_time, event_vehicle = outputs[:3]
    params, nd = args[:2]
    order, lo, hi = kernel.lane_chunks(params, nd)
    # The lanes advance each vehicle's speed and headway in one pass, front to back; on a ring in the semi-implicit
    # order vehicle 1's headway needs vehicle N's new speed first, which the scalar loop computes: runs go there.
    wide = (hi - lo >= MIN_LANES_RUNS) & (not (on_ring and semi_implicit_order(num)))
    # Calls of about `chunk` runs: the kernel holds the GIL-free loop for a call at a time, so Ctrl-C and
    # progress are seen between calls rather than after the whole batch. Runs are independent: this changes
    # nothing in the numbers.
    lo_w, hi_w = lo[wide], hi[wide]
    per_call = max(1, chunk // kernel.LANES)
    for c in range(0, lo_w.size, per_call):
        kernel._run_lanes(order, lo_w[c:c + per_call], hi_w[c:c + per_call], *args, *outputs)
        if between_calls is not None:  # e.g. a Ctrl-C check (accplat.executors.checking)
            between_calls()
    narrow = np.concatenate([order[a:b] for a, b in zip(lo[~wide], hi[~wide])]) if (~wide).any() else order[:0]
    for c in range(0, narrow.size, chunk):
        kernel._run_runs(narrow[c:c + chunk], *args, *outputs)
        if between_calls is not None:
            between_calls()
    out = {name: out[name] for name in SWEEP_FIELDS}  # the scalar kernel fills the others; the lanes do not
    out.update(_outputs(status, event_time, event_vehicle))
    return out


def _batch(platoons: list[Platoon], a_lead: np.ndarray, num: Numerics, stop_at_collision: bool) -> tuple:
    """A batch's kernel arguments, its output arrays (status, event time, event vehicle, then BATCH_FIELDS), the
    summaries by name, and whether it is on a ring."""
    R = len(platoons)
    N = platoons[0].H0.size
    if any(p.H0.size != N for p in platoons):
        raise ValueError("all platoons in one batch must have the same number of vehicles")
    on_ring = _on_ring(platoons[0], num)
    if any((p.ring_length > 0) != on_ring for p in platoons):
        raise ValueError("all platoons in one batch must be on the same road (open, or a ring)")
    f64 = lambda xs: np.ascontiguousarray(np.array(xs, dtype=np.float64))  # noqa: E731
    if all(p.vehicle_params is None for p in platoons):  # uniform platoons: one row each, repeated per vehicle
        params = f64(np.repeat(f64([p.params for p in platoons]).reshape(R, 1, kernel.N_PARAMS), N, axis=1))
        nd = np.ascontiguousarray(np.repeat(np.array([p.delay_steps for p in platoons], dtype=np.int64)[:, None], N,
                                            axis=1))
    else:
        rows = [p.rows() for p in platoons]
        params = f64([r[0] for r in rows]).reshape(R, N, kernel.N_PARAMS)
        nd = np.ascontiguousarray(np.array([r[1] for r in rows], dtype=np.int64).reshape(R, N))
    H0, v0, a0 = f64([p.H0 for p in platoons]), f64([p.v0 for p in platoons]), f64([p.a0 for p in platoons])
    v_lead0 = f64([p.v_lead0 for p in platoons])
    status = np.empty(R, dtype=np.int64)
    event_time = np.empty(R)
    event_vehicle = np.empty(R, dtype=np.int64)
    out = {name: np.empty((R, N)) for name in BATCH_FIELDS}
    semi, floor, hist = _options(num)
    a_lead = np.ascontiguousarray(a_lead, dtype=np.float64)
    args = (params, nd, H0, v0, a0, v_lead0, a_lead, float(num.dt), semi, floor, float(num.collision_threshold),
            hist, on_ring, bool(stop_at_collision))
    outputs = (status, event_time, event_vehicle, *(out[name] for name in BATCH_FIELDS))
    return args, outputs, out, on_ring


def run_sampled(platoons: list[Platoon], a_lead: np.ndarray, num: Numerics, every: int) -> dict[str, np.ndarray]:
    """Many open-road platoons (as `run_batch`: the same leader, the lanes where a group fills them) with each
    follower's headway and speed every `every`-th step, t = 0 first: H and v (runs, rows, N), and per run
    `complete`, whether it ran to the end (a diverged run stops; its rows past the stop are NaN). Runs go on through
    a collision. What a calibration compares with a trace (accplat.calibrate)."""
    args, outputs, _, on_ring = _batch(platoons, a_lead, num, False)
    if on_ring:
        raise ValueError("run_sampled runs platoons on the open road")
    params, nd = args[:2]
    R, N = nd.shape
    rows = a_lead.size // every + 1
    rec_H, rec_v = np.full((R, rows, N), np.nan), np.full((R, rows, N), np.nan)
    order, lo, hi = kernel.lane_chunks(params, nd)
    wide = hi - lo >= MIN_LANES_RUNS
    kernel._run_lanes(order, lo[wide], hi[wide], *args, *outputs, np.int64(every), rec_H, rec_v)
    status = outputs[0]
    narrow = np.concatenate([order[a:b] for a, b in zip(lo[~wide], hi[~wide])]) if (~wide).any() else order[:0]

    def one(j):
        """A run the lanes did not take: the scalar loop's recording."""
        r = int(narrow[j])
        got = run_trajectory(platoons[r], a_lead, num, every=every)
        rec_H[r, :got["rows"]], rec_v[r, :got["rows"]] = got["H"], got["v"]
        status[r] = got["status"]
    kernel._in_threads(one, narrow.size)
    return dict(H=rec_H, v=rec_v, complete=status != kernel.STATUS_DIVERGED)


def run_trajectory(p: Platoon, a_lead: np.ndarray, num: Numerics, every: int = 1, D: float = 0.0,
                   stop_at_collision: bool = False) -> dict:
    """Full time series of one run, every `every`-th step: t, H, v, a, x (N columns) and the leader's v, x;
    and what `run_batch` reports for the run (collisions at num.collision_threshold): status, collided, diverged,
    collision_time (NaN if none), collision_vehicle (1-based, 0 if none) and the BATCH_FIELDS as (N,) arrays;
    `rows`, the number of rows of the time series, and `stopped`, whether the run ended before its last step.

    By default the run goes on through a collision (vehicles pass through each other) to the end. With
    stop_at_collision it stops in the step of the first collision, as run_batch(..., stop_at_collision=True)
    does: the summaries then cover the run up to and including that step (bit for bit the batch's), and the time
    series ends at the collision: the rows recorded before it (every `every`-th step, t < collision_time) and a
    last row at t = collision_time, the whole platoon's state then (a second kernel call over the steps up to the
    collision; its `a` is the acceleration each vehicle would apply next, with the leader's taken as 0 there).
    Nothing after the collision is in the arrays. A divergence (non-finite state) stops a run either way; its
    time series ends at the last row recorded before it."""
    if every < 1:
        raise ValueError("every must be >= 1")
    steps = a_lead.size
    rows = steps // every + 1
    N = p.H0.size
    H, v, a, x = np.empty((rows, N)), np.empty((rows, N)), np.empty((rows, N)), np.empty((rows, N))
    v_lead, x_lead = np.empty(rows), np.empty(rows)
    summary = np.empty((len(BATCH_FIELDS), N))
    semi, floor, hist = _options(num)
    per_vehicle, delays = p.rows()
    n, status, event_time, event_vehicle = kernel._run_trajectory(
        np.ascontiguousarray(per_vehicle, dtype=np.float64), np.ascontiguousarray(delays, dtype=np.int64),
        np.ascontiguousarray(p.H0, dtype=np.float64), np.ascontiguousarray(p.v0, dtype=np.float64),
        np.ascontiguousarray(p.a0, dtype=np.float64), float(p.v_lead0), np.ascontiguousarray(a_lead, dtype=np.float64),
        float(num.dt), semi, floor, float(num.collision_threshold), hist, _on_ring(p, num), bool(stop_at_collision),
        np.int64(every), float(D),
        H, v, a, x, v_lead, x_lead, summary)
    assert 1 <= n <= rows
    stopped = status == kernel.STATUS_DIVERGED or (status == kernel.STATUS_COLLIDED and bool(stop_at_collision))
    H, v, a, x, v_lead, x_lead = H[:n], v[:n], a[:n], x[:n], v_lead[:n], x_lead[:n]
    t = np.arange(n) * every * num.dt
    if p.ring_length > 0:  # x_lead is vehicle 1's position; positions wrap around the ring
        x = np.mod(x, p.ring_length)
    done = int(round(event_time / num.dt))  # the steps run up to the stop
    if stopped and status == kernel.STATUS_COLLIDED and done > 0:
        # The state at the collision: the same run over `done` steps, recorded at t = 0 and at its end.
        last = run_trajectory(p, a_lead[:done], num, every=done, D=D)
        H, v, a = np.vstack([H, last["H"][-1:]]), np.vstack([v, last["v"][-1:]]), np.vstack([a, last["a"][-1:]])
        x = np.vstack([x, last["x"][-1:]])
        v_lead, x_lead = np.r_[v_lead, last["v_lead"][-1]], np.r_[x_lead, last["x_lead"][-1]]
        t = np.r_[t, event_time]
        n += 1
    result = dict(t=t, H=H, v=v, a=a, x=x, v_lead=v_lead, x_lead=x_lead, rows=int(n), stopped=bool(stopped))
    result.update({key: value[0] for key, value in _outputs(np.array([status]), np.array([event_time]),
                                                            np.array([event_vehicle])).items()})
    result.update(zip(BATCH_FIELDS, summary))
    return result
