"""The numba platoon kernel: forward Euler at a fixed update time, for every control law and both actuators.

The law (accplat.laws: the commanded acceleration A from the headway, the speeds and the predecessor's
acceleration), the shared actuator (the clip to [-b_max, a_max], feedback xi, delay t_d and lag tau, Eqs. 2.1,
5.1-5.2) and the road (an open road behind a leader driven by a per-step acceleration array, or a ring, where
vehicle 1 follows vehicle N) are separate: a law is a small inlined function, chosen per vehicle by its id. One
fused time loop (`_run_one`) serves both actuators: the simple model (Eqs. 2.1-2.3) is the general model (Eqs.
5.1-5.2) with tau = t_d = xi = 0. Two time loops are compiled: `_run_one` (one platoon) and `_lanes_chunk` (the
lanes path below, which repeats `_run_one`'s operations with chunks of runs innermost and gives the same numbers bit
for bit). The entry points around them are plain Python: `_run_batch` / `_run_runs` (summaries of many parameter
sets, runs spread over threads, never vehicles), `_run_trajectory` (full, decimated time series of one run) and
`_run_lanes` (chunks spread over threads). Compiling each loop once, with no `parallel=True` wrapper that would
compile it again, is what keeps numba's cold compile short (docs/performance.md). Nothing compiled allocates inside
a time loop, touches a Python object, or does I/O: the public wrappers in `accplat.simulate` validate, cast and
allocate. (Measured speeds are in docs/performance.md.)

State of vehicle n (1-based in the paper, 0-based here) at step t:
    H[n]  headway H_n = x_{n-1} - x_n - D (Eq. 4.14).  We integrate H itself, dH_n/dt = v_{n-1} - v_n,
          rather than positions. In exact arithmetic this is the same Euler scheme; in floating point it
          keeps round-off relative to H, so a follower creeping towards H = 0 behind a stopped leader is not
          pushed below 0 by the ~1e-13 m cancellation error of subtracting two positions of ~1 km.
    v[n]  speed;   a[n]  actual acceleration (a state variable only when tau > 0).
The leader (n = 0 in the paper) is its speed v_lead, driven by a per-step acceleration array.

A law with a state of its own (laws.STATEFUL: pi_saturation) is called through `_command_state` with its state,
kept per vehicle from when the law starts, and with the running mean of the vehicle's own speed where it reads one
(PARAM_MEAN_STEPS); the lanes keep both in arrays present only in a chunk with such a law.

Per-vehicle parameter columns (PARAM_* indices into each run's (vehicles, columns) parameter matrix): the law id,
its feed-forward delay in steps, a_max, b_max, tau, xi and the law's coefficients (t_d enters as an integer number
of steps per vehicle, `delay_steps`). A uniform platoon has equal rows; a mixed one (per-vehicle overrides) does not,
and only then does the time loop read each vehicle's own values. Commands are clipped to [-b_max, a_max] (Eqs. 2.1,
5.2); with b_max = a_max (the paper's symmetric limit) -b_max is exactly -a_max, so the numbers are the same bits.
Shared options (same for the whole batch; modelling choices the paper leaves open, docs/model.md):
    semi_implicit   False: explicit Euler, x and v advance with the values at t (default, "explicit").
                    True: v advances first and H uses the new speeds ("semi_implicit").
    speed_floor     True: a speed that would go negative is set to 0 (a vehicle stops, it never reverses).
    threshold       collision when H_n <= threshold (Eq. 3.1 with the paper's threshold 0).
    history_initial False: the delayed command is 0 before t = 0 (equilibrium history, "zero").
                    True: it is the command computed from the initial state ("initial").
"""

import hashlib
import os
import threading
from concurrent.futures import ThreadPoolExecutor
from contextlib import contextmanager
from pathlib import Path

import numba
import numpy as np
from numba import njit

from . import elementary, laws
from . import random as rng
from .laws import N_COEF

# The parameter matrix's columns: per vehicle, its law (an id of accplat.laws, as a float), the feed-forward delay
# in steps (cacc's theta / dt; 0 for laws without one), the shared actuator's a_max, b_max, tau, xi, and the law's
# N_COEF coefficients (accplat.laws: `coefficients`). Integers held as floats are exact (well below 2^53).
PARAM_LAW, PARAM_FF_STEPS, PARAM_A_MAX, PARAM_B_MAX, PARAM_TAU, PARAM_XI = range(6)
PARAM_C0 = 6
# Then the noise (docs/model.md, "Noise and lossy links"), each a pure function of the random numbers of
# accplat.random: the run's seed and ensemble member (the same in every vehicle of a run; integers held as floats);
# the acceleration noise's sigma_a sqrt(dt) (Euler-Maruyama); the sensing errors' Ornstein-Uhlenbeck coefficients,
# rho = exp(-dt / tau_c) and the stationary standard deviation sigma and innovation sigma sqrt(1 - rho^2), for the
# headway and for the speed difference; the link from the vehicle ahead: the beacon period in steps (0: no link
# model, the law reads the predecessor's acceleration directly), whether a lost message degrades the law (1) or is
# held (0), and the Gilbert-Elliott chain's loss probabilities: of the first message (the stationary loss), after a
# lost one and after a received one.
(PARAM_SEED, PARAM_MEMBER, PARAM_Q_A, PARAM_RHO, PARAM_SIGMA_H, PARAM_Q_H, PARAM_SIGMA_DV, PARAM_Q_DV, PARAM_BEACON,
 PARAM_DEGRADE, PARAM_LOSS, PARAM_LOSS_BB, PARAM_LOSS_GB) = range(PARAM_C0 + N_COEF, PARAM_C0 + N_COEF + 13)
# Then the switch of law at a time (docs/model.md, "Engaging a controller"): the step from which the vehicle runs
# its own law (0: from the start), and the law and coefficients it runs before that step.
PARAM_ENGAGE, PARAM_LAW_BEFORE = PARAM_LOSS_GB + 1, PARAM_LOSS_GB + 2
PARAM_CB0 = PARAM_LAW_BEFORE + 1
# Then, for a law that reads the mean of its own speed (laws.mean_window), that window in steps (0: none).
PARAM_MEAN_STEPS = PARAM_CB0 + N_COEF
N_PARAMS = PARAM_MEAN_STEPS + 1

# numba's cache (cache=True) is keyed by this file's timestamp only, and the laws' commands are compiled into the
# loops below: an edit of a law alone would leave a stale kernel in the cache. So the cache lives in a directory
# named by the hash of the sources the compiled code depends on (under $NUMBA_CACHE_DIR where it is set, else in
# accplat/__pycache__), and a changed law is a fresh compile.
_SOURCES = [Path(__file__), Path(elementary.__file__), Path(rng.__file__),
            *sorted(Path(laws.__file__).parent.glob("*.py"))]
_KEY = hashlib.sha256(b"".join(p.read_bytes() for p in _SOURCES)).hexdigest()[:16]
_CACHE_ROOT = os.environ.get("NUMBA_CACHE_DIR") or str(Path(__file__).parent / "__pycache__")
_previous_cache_dir = numba.config.CACHE_DIR
numba.config.CACHE_DIR = str(Path(_CACHE_ROOT) / f"accplat-kernel-{_KEY}")

# Collision / failure status codes of a run; STATUS_RERUN only between the lanes and `_run_lanes`: a run the
# lanes hand to the scalar loop.
STATUS_OK, STATUS_COLLIDED, STATUS_DIVERGED, STATUS_RERUN = 0, 1, 2, -1

# One place for numba flags. No fastmath: it would let LLVM assume no NaN/inf, and the divergence
# check below relies on them.
JIT = dict(cache=True, nogil=True, error_model="numpy")


@njit(**JIT)
def _clip(x, lo, hi):
    """x limited to [lo, hi]."""
    return min(max(x, lo), hi)


@njit(inline="always", **JIT)
def _speed_after(v_old, acceleration, dt, noisy, increment, speed_floor):
    """A speed one step on, by Euler (`noisy`: Euler-Maruyama, v + a dt + sigma_a sqrt(dt) z, `increment` the last
    term), floored at 0 where `speed_floor` is set."""
    v_new = v_old + acceleration * dt
    if noisy:
        v_new += increment
    if speed_floor and v_new < 0.0:
        v_new = 0.0
    return v_new


@njit(**JIT)
def _is_mixed(p, nd):
    """Whether the vehicles of one run differ in any parameter or delay (p: (vehicles, columns), nd: (vehicles,))."""
    for i in range(1, p.shape[0]):
        if nd[i] != nd[0]:
            return True
        for c in range(p.shape[1]):
            if p[i, c] != p[0, c]:
                return True
    return False


def _generated(name: str, source: str, namespace: dict):
    """A function compiled from generated source: the dispatch over the registered laws, written out so that
    adding a law is adding its module (the law id is a constant at each call site, so numba inlines one law).
    Generated code has no file for numba's cache: these are inlined into the cached loops, never cached alone."""
    exec(compile(source, f"<accplat.kernel {name}>", "exec"), namespace)
    return namespace[name]


INLINE = dict(inline="always", nogil=True, error_model="numpy")  # the laws' commands and the generated dispatch
# The elementary functions first: the laws' commands call them (ovm's tanh, idm's pow), and numba resolves a
# called function when it compiles the caller. error_model="numpy" matters to them: numba's "python" model checks
# every division for zero, and log, tanh and pow would not vectorise.
elementary.compile_functions(njit(**INLINE))
rng.compile_functions(njit(**INLINE))  # after elementary: the Gaussian deviates call its log and sincos
laws.compile_commands(njit(**INLINE))
# One id per (law, command): a law's variants (laws.VARIANTS) are laws of their own to the kernel.
_LAW_IDS = tuple(range(len(laws.KERNEL_COMMANDS)))
_COMMANDS = {f"law_{i}": getattr(laws.LAWS[name], command) for (name, command), i in laws.KERNEL_ID.items()}
_COMMAND_ARGS = "c0, c1, c2, c3, c4, c5, c6, c7, H, v, v_front, a_front"
# The law's command A (before the actuator) for a runtime law id: the scalar loop's dispatch.
_command = njit(**INLINE)(_generated(
    "_command", f"def _command(law, {_COMMAND_ARGS}):\n" + "".join(
        f"    if law == {i}:\n        return law_{i}({_COMMAND_ARGS})\n" for i in _LAW_IDS) + "    return np.nan\n",
    dict(_COMMANDS, np=np)))


@njit(**JIT)
def _initial_command(law, c0, c1, c2, c3, c4, c5, c6, c7, H, v, v_front, a_front):
    """`_command` as a function of its own, not inlined: the command of the initial state that fills a delay line
    (history_initial), in both loops before their time loop. numba deep-copies an inlined function's whole IR,
    every law and elementary function in it, at each call site (docs/performance.md, "What a cold compile spends
    now"); called here, the laws are compiled once for both loops' histories instead of once more in each."""
    return _command(law, c0, c1, c2, c3, c4, c5, c6, c7, H, v, v_front, a_front)


# The laws with a state of their own (laws.STATEFUL): whether a law id is one, its start and its command with the
# state, each dispatched over those ids as `_command` is over all of them.
_STATE_ARGS = "c0, c1, c2, c3, c4, c5, c6, c7, H, v, v_front"
_STATEFUL = {f"law_{i}": laws.LAWS[laws.KERNEL_COMMANDS[i][0]] for i in laws.STATEFUL}
_is_stateful = njit(**INLINE)(_generated(
    "_is_stateful", "def _is_stateful(law):\n    return "
    + (" or ".join(f"law == {i}" for i in laws.STATEFUL) or "False") + "\n", {}))
_start_state = njit(**INLINE)(_generated(
    "_start_state", f"def _start_state(law, {_STATE_ARGS}):\n" + "".join(
        f"    if law == {i}:\n        return law_{i}({_STATE_ARGS})\n" for i in laws.STATEFUL)
    + "    return 0.0, 0.0\n",
    {name: module.start_state for name, module in _STATEFUL.items()}))
_command_state = njit(**INLINE)(_generated(
    "_command_state", f"def _command_state(law, {_COMMAND_ARGS}, v_mean, s0, s1, dt):\n" + "".join(
        f"    if law == {i}:\n        return law_{i}({_COMMAND_ARGS}, v_mean, s0, s1, dt)\n" for i in laws.STATEFUL)
    + "    return np.nan, s0, s1\n", dict({name: module.command_state for name, module in _STATEFUL.items()}, np=np)))


@njit(**JIT)
def _normals(step, stream, k0, k1, member, z):
    """z[n] = the standard normal deviate of vehicle n at `step` in `stream` (accplat.random's counter layout:
    vehicle pair n // 2, output n % 2), for every vehicle."""
    n = z.shape[0]
    for j in range((n + 1) // 2):
        z0, z1 = rng.normal_pair(np.uint64(step), np.uint64(j), member, np.uint64(stream), k0, k1)
        z[2 * j] = z0
        if 2 * j + 1 < n:
            z[2 * j + 1] = z1


@njit(**JIT)
def _noise_flags(p):
    """Which noise a platoon has (p: (vehicles, columns)): acceleration noise, headway errors, speed-difference
    errors, a modelled link. Each is off (and then not computed at all) unless some vehicle has it."""
    accel = headway = speed = link = False
    for i in range(p.shape[0]):
        accel = accel or p[i, PARAM_Q_A] != 0.0
        headway = headway or p[i, PARAM_SIGMA_H] != 0.0
        speed = speed or p[i, PARAM_SIGMA_DV] != 0.0
        link = link or p[i, PARAM_BEACON] > 0.0
    return accel, headway, speed, link


@njit(**JIT)
def _run_one(p, nd, H, v, a, v_lead, a_lead, dt, semi_implicit, speed_floor, threshold, history_initial, on_ring,
             stop_at_collision, stats, every, D, out_H, out_v, out_a, out_x, out_v_lead, out_x_lead):
    """Advance one platoon from (H, v, a, v_lead) through the leader's accelerations, in place.

    `p` holds one parameter row per vehicle (columns PARAM_*), `nd` one delay (in steps) per vehicle. One fused
    time loop (no allocation inside it) serves every law and both entry points: summaries go into `stats` (rows:
    min H, time of min H, peak |a|, min v, max v); when every > 0 the state at every `every`-th step (t = 0 first)
    is also recorded into the out_* arrays, with every follower's position x_n = x_{n-1} - D - H_n (Eq. 4.14, D
    the vehicle length) in out_x. Returns (status, event time, 0-based event vehicle).

    Per step, in this order: (1) every follower's command from the state at t (its law, accplat.laws), front to
    back, then the shared actuator (Eqs. 2.1, 5.1-5.2): the acceleration acting during [t, t + dt) and, with a
    lag, a(t + dt) by Euler on Eq. 5.1; (2) the kinematics; (3) the checks on the new state. A law that reads the
    predecessor's acceleration (cacc) gets the one it applied during the step that began ff steps ago: with
    ff = 0 the same step's, already computed front to back (the leader's: a_lead of the step, 0 after the last).
    A vehicle with PARAM_ENGAGE = s > 0 runs the law and coefficients of PARAM_LAW_BEFORE, PARAM_CB0 ... in the
    steps before s and its own from step s on (its actuator, delay line and noise are its own throughout).

    On a ring (`on_ring`) vehicle 0 follows vehicle N-1, nobody is scripted and a_lead only counts the steps:
    vehicle 0's predecessor speed is v[N-1] at t (in the semi-implicit order its headway advances with v[N-1] at
    t + dt, computed before vehicle 0's as the loop computes it, SUMO's order), and the acceleration it reads is
    what vehicle N-1 applied during the step that began ff steps ago when ff >= 1, and during the previous step
    when ff = 0 (vehicle N-1's command of the same step comes after vehicle 0's; 0 before t = 0). out_v_lead and
    out_x_lead then record vehicle 0's speed and its position, from x = 0 at t = 0, and out_x is unwrapped (vehicle 0 at
    out_x_lead, the others behind it; the caller takes it modulo the circumference).
    """
    # A mixed platoon reads each vehicle's parameters inside the vehicle loop; a uniform one keeps vehicle 0's
    # (the branch on `mixed` is the same at every step; docs/performance.md says what it costs).
    engaging = False  # a vehicle that switches law during the run reads its own parameters, as a mixed one
    for i in range(p.shape[0]):
        engaging = engaging or p[i, PARAM_ENGAGE] > 0.0
    mixed = engaging or _is_mixed(p, nd)
    law, ff = int(p[0, PARAM_LAW]), int(p[0, PARAM_FF_STEPS])
    a_max, b_max, tau, xi = p[0, PARAM_A_MAX], p[0, PARAM_B_MAX], p[0, PARAM_TAU], p[0, PARAM_XI]
    c0, c1, c2, c3, c4, c5, c6, c7 = (p[0, PARAM_C0], p[0, PARAM_C0 + 1], p[0, PARAM_C0 + 2], p[0, PARAM_C0 + 3],
                                      p[0, PARAM_C0 + 4], p[0, PARAM_C0 + 5], p[0, PARAM_C0 + 6], p[0, PARAM_C0 + 7])
    inv_1xi = 1.0 / (1.0 + xi)
    lag = tau > 0.0
    dt_tau = dt / tau if lag else 0.0
    n_veh = H.shape[0]
    n_steps = a_lead.shape[0]
    # The noise (docs/model.md): each deviate a pure function of (seed, member, vehicle, step, stream), so that
    # this loop and the lanes draw the same numbers. Sensing errors start from their stationary law.
    accel_noise, headway_noise, speed_noise, link = _noise_flags(p)
    k0, k1 = rng.key(np.uint64(int(p[0, PARAM_SEED])))
    member = np.uint64(int(p[0, PARAM_MEMBER]))
    z_a, z_h, z_dv = np.zeros(n_veh), np.zeros(n_veh), np.zeros(n_veh)
    e_h, e_dv = np.zeros(n_veh), np.zeros(n_veh)
    if headway_noise or speed_noise:
        for i in range(n_veh):
            z0, z1 = rng.normal_pair(np.uint64(0), np.uint64(i), member, np.uint64(rng.STREAM_INITIAL), k0, k1)
            e_h[i], e_dv[i] = p[i, PARAM_SIGMA_H] * z0, p[i, PARAM_SIGMA_DV] * z1
    # the state of a law with one (laws.STATEFUL), from when the law starts: at t = 0, or when it engages; and for
    # a law that reads the mean of its own speed, the running sum, its count and a delay line of the speed
    s0, s1, started = np.zeros(n_veh), np.zeros(n_veh), np.zeros(n_veh, dtype=np.bool_)
    n_mean = 0
    for i in range(n_veh):
        n_mean = max(n_mean, int(p[i, PARAM_MEAN_STEPS]))
    speeds = np.zeros((n_mean, n_veh))
    v_sum, n_in, at = np.zeros(n_veh), np.zeros(n_veh, dtype=np.int64), np.zeros(n_veh, dtype=np.int64)
    heard = np.zeros(n_veh)  # the predecessor's acceleration as the link last delivered it
    msg = np.zeros(n_veh)  # the last message received
    p_next = p[:, PARAM_LOSS].copy()  # the probability that the next message is lost (Gilbert-Elliott)
    nd_i = nd[0]  # the delay steps of the vehicle at hand (vehicle 0's in a uniform platoon)
    n_ring = nd.max() + 1
    ring = np.zeros((n_ring, n_veh))  # delay line of commands a_d; zero history = equilibrium
    acting = np.zeros(n_veh)  # the acceleration acting during the current step (0 before t = 0)
    ff_max = 0
    for i in range(n_veh):
        ff_max = max(ff_max, int(p[i, PARAM_FF_STEPS]))
    n_acc = ff_max + 1
    # applied accelerations of the vehicle ahead of each follower (column 0: the leader), the last n_acc steps;
    # zero before t = 0, the equilibrium
    acc_ring = np.zeros((n_acc, n_veh))
    if history_initial:
        v_front, a_front = (v[n_veh - 1] if on_ring else v_lead), 0.0
        for i in range(n_veh):
            if nd[i] > 0:  # the command of the initial state (the law at t = 0) fills vehicle i's delay line
                cl, cc = (PARAM_LAW_BEFORE, PARAM_CB0) if p[i, PARAM_ENGAGE] > 0.0 else (PARAM_LAW, PARAM_C0)
                A = _initial_command(int(p[i, cl]), p[i, cc], p[i, cc + 1], p[i, cc + 2], p[i, cc + 3],
                                     p[i, cc + 4], p[i, cc + 5], p[i, cc + 6], p[i, cc + 7], H[i], v[i], v_front,
                                     a_front)
                ring[:, i] = _clip(A - p[i, PARAM_XI] * a[i], -p[i, PARAM_B_MAX], p[i, PARAM_A_MAX])
            v_front, a_front = v[i], a[i]
    status, event_t, event_n = STATUS_OK, -1.0, -1
    for i in range(n_veh):
        stats[0, i], stats[1, i], stats[2, i], stats[3, i], stats[4, i] = H[i], 0.0, abs(a[i]), v[i], v[i]
        if H[i] <= threshold and status == STATUS_OK:
            status, event_t, event_n = STATUS_COLLIDED, 0.0, i
    if status != STATUS_OK and stop_at_collision:
        return status, event_t, event_n
    x_lead = 0.0
    row = 0
    # the collision threshold until the first collision is recorded, then -inf: one comparison per vehicle-step
    # (measured: the single-run loop about 10 % faster than testing the status as well)
    thr = threshold if status == STATUS_OK else -np.inf
    for step in range(n_steps + 1):
        write = step % n_ring
        read = (step + 1) % n_ring  # the slot written n_ring - 1 steps ago: a_d(t - t_d); = write when nd = 0
        if on_ring:  # vehicle N-1 at t, and what it applied during the previous step
            v_front, a_front = v[n_veh - 1], acting[n_veh - 1]
        else:
            v_front = v_lead
            a_front = a_lead[step] if step < n_steps else 0.0
        record = every > 0 and step % every == 0  # this step's state goes into row `row` of the out_* arrays
        if accel_noise:
            _normals(step, rng.STREAM_ACCELERATION, k0, k1, member, z_a)
        if headway_noise and step > 0:  # Ornstein-Uhlenbeck, exact discretisation: e <- rho e + sigma sqrt(1-rho^2) z
            _normals(step, rng.STREAM_HEADWAY, k0, k1, member, z_h)
            for i in range(n_veh):
                e_h[i] = p[i, PARAM_RHO] * e_h[i] + p[i, PARAM_Q_H] * z_h[i]
        if speed_noise and step > 0:
            _normals(step, rng.STREAM_SPEED_DIFFERENCE, k0, k1, member, z_dv)
            for i in range(n_veh):
                e_dv[i] = p[i, PARAM_RHO] * e_dv[i] + p[i, PARAM_Q_DV] * z_dv[i]
        for i in range(n_veh):
            if mixed:  # vehicle i's own parameters and delay line slot
                # its law, or the law it runs until it engages its own
                cl, cc = (PARAM_LAW_BEFORE, PARAM_CB0) if step < p[i, PARAM_ENGAGE] else (PARAM_LAW, PARAM_C0)
                law, ff = int(p[i, cl]), int(p[i, PARAM_FF_STEPS])
                a_max, b_max, xi = p[i, PARAM_A_MAX], p[i, PARAM_B_MAX], p[i, PARAM_XI]
                c0, c1, c2, c3 = p[i, cc], p[i, cc + 1], p[i, cc + 2], p[i, cc + 3]
                c4, c5, c6, c7 = p[i, cc + 4], p[i, cc + 5], p[i, cc + 6], p[i, cc + 7]
                inv_1xi = 1.0 / (1.0 + xi)
                lag = p[i, PARAM_TAU] > 0.0
                dt_tau = dt / p[i, PARAM_TAU] if lag else 0.0
                nd_i = nd[i]
                read = write - nd_i  # the slot written nd_i steps ago
                if read < 0:
                    read += n_ring
            if ff > 0:  # what vehicle i - 1 applied during the step that began ff steps ago
                a_front = acc_ring[(step - ff) % n_acc, i]
            a_heard = a_front
            beacon = int(p[i, PARAM_BEACON])
            sent = step - ff  # the step whose acceleration arrives now; before t = 0 the history is heard as it is
            if beacon > 0 and sent >= 0:
                if sent % beacon == 0:  # a message: lost or received (Gilbert-Elliott)
                    u0, u1 = rng.uniform_pair(np.uint64(sent), np.uint64(i // 2), member,
                                              np.uint64(rng.STREAM_LOSS), k0, k1)
                    lost = (u1 if i % 2 else u0) < p_next[i]
                    p_next[i] = p[i, PARAM_LOSS_BB] if lost else p[i, PARAM_LOSS_GB]
                    if not lost:
                        msg[i] = a_front
                    # hold: the last message received; degrade: nothing (kappa = 0) until the next one arrives
                    heard[i] = 0.0 if lost and p[i, PARAM_DEGRADE] != 0.0 else msg[i]
                a_heard = heard[i]
            v_i = v[i]
            h_seen = H[i] + e_h[i] if headway_noise else H[i]  # the law reads H + e_H and v_front + e_dv
            v_seen = v_front + e_dv[i] if speed_noise else v_front
            if _is_stateful(law):
                if not started[i]:
                    s0[i], s1[i] = _start_state(law, c0, c1, c2, c3, c4, c5, c6, c7, h_seen, v_i, v_seen)
                    started[i] = True
                n_w = int(p[i, PARAM_MEAN_STEPS])
                v_mean = v_i
                if n_w > 0:  # the running mean of its own speed over the last n_w steps (those since it started)
                    v_sum[i] = v_sum[i] + v_i if n_in[i] < n_w else v_sum[i] + (v_i - speeds[at[i], i])
                    speeds[at[i], i] = v_i
                    n_in[i] = min(n_in[i] + 1, n_w)
                    at[i] = at[i] + 1 if at[i] + 1 < n_w else 0
                    v_mean = v_sum[i] / float(n_in[i])
                A, s0[i], s1[i] = _command_state(law, c0, c1, c2, c3, c4, c5, c6, c7, h_seen, v_i, v_seen, a_heard,
                                                 v_mean, s0[i], s1[i], dt)
            else:
                A = _command(law, c0, c1, c2, c3, c4, c5, c6, c7, h_seen, v_i, v_seen, a_heard)
            v_front = v_i
            if not lag and nd_i == 0:
                # a = clip(A - xi a) solved exactly: a = clip(A / (1 + xi)); xi = 0 is Eq. 2.1.
                a_i = _clip(A * inv_1xi, -b_max, a_max)
                a[i] = a_i
            elif not lag:
                a_i = ring[read, i]  # Eq. 5.1 with tau = 0: a_n(t) = a_dn(t - t_d)
                ring[write, i] = _clip(A - xi * a_i, -b_max, a_max)  # Eq. 5.2
                a[i] = a_i
            else:
                a_i = a[i]
                ring[write, i] = _clip(A - xi * a_i, -b_max, a_max)  # Eq. 5.2
                a[i] = a_i + (ring[read, i] - a_i) * dt_tau  # Eq. 5.1, Euler: tau da/dt = a_d(t - t_d) - a
            acting[i] = a_i
            a_front = a_i
            if record:  # the state at t, element by element (a slice copy per step costs more than the step)
                out_H[row, i], out_v[row, i], out_a[row, i] = H[i], v_i, a_i
                # Eq. 4.14 summed front to back: x_n = x_lead - sum_{k<=n} (H_k + D); on a ring vehicle 0 is at
                # x_lead and the sum starts behind it. Here it is an add and a subtraction per recorded value;
                # numpy's add, cumsum and subtract over the rows afterwards took 3.6 ms of a 25-29 ms single run
                # (300 s, 10 vehicles; docs/performance.md).
                if i == 0:
                    behind = 0.0 if on_ring else H[0] + D
                elif on_ring and i == 1:
                    behind = H[1] + D
                else:
                    behind += H[i] + D
                out_x[row, i] = x_lead - behind
        if ff_max > 0 and step < n_steps:
            slot = step % n_acc
            acc_ring[slot, 0] = acting[n_veh - 1] if on_ring else a_lead[step]
            for i in range(1, n_veh):
                acc_ring[slot, i] = acting[i - 1]
        if record:
            out_v_lead[row] = v[0] if on_ring else v_lead
            out_x_lead[row] = x_lead
            row += 1
        if step == n_steps:
            break
        new_lead = v_lead + a_lead[step] * dt
        if speed_floor and new_lead < 0.0:
            new_lead = 0.0
        if on_ring and semi_implicit:  # vehicle N-1's new speed, as the loop below computes it
            last = n_veh - 1
            v_front = _speed_after(v[last], acting[last], dt, accel_noise, p[last, PARAM_Q_A] * z_a[last],
                                   speed_floor)
        elif on_ring:  # explicit order: vehicle N-1's speed at t (it is advanced last, below)
            v_front = v[n_veh - 1]
            x_lead += v[0] * dt
        else:
            v_front = new_lead if semi_implicit else v_lead
            x_lead += v_front * dt
        t = (step + 1) * dt
        for i in range(n_veh):
            v_old = v[i]
            v_new = _speed_after(v_old, acting[i], dt, accel_noise, p[i, PARAM_Q_A] * z_a[i], speed_floor)
            # explicit: headway and speed advance with the speeds at t; semi-implicit: speeds first
            H[i] += (v_front - (v_new if semi_implicit else v_old)) * dt
            v_front = v_new if semi_implicit else v_old
            v[i] = v_new
            h_i = H[i]
            stats[2, i] = max(stats[2, i], abs(acting[i]))
            # a sum is finite only if every term is: one test for NaN/inf in H, v, a
            if not np.isfinite(h_i + v_new + a[i]):
                return STATUS_DIVERGED, t, i
            if h_i < stats[0, i]:
                stats[0, i] = h_i
                stats[1, i] = t
            stats[3, i] = min(stats[3, i], v_new)
            stats[4, i] = max(stats[4, i], v_new)
            if h_i <= thr:
                status, event_t, event_n = STATUS_COLLIDED, t, i
                if stop_at_collision:
                    return status, event_t, event_n
                thr = -np.inf
        if on_ring and semi_implicit:  # vehicle 0 moves with its new speed
            x_lead += v[0] * dt
        v_lead = new_lead
    return status, event_t, event_n


def _run_into(r, params, delay_steps, H0, v0, a0, v_lead0, a_lead, dt, semi_implicit, speed_floor, threshold,
              history_initial, on_ring, stop_at_collision, status, event_time, event_vehicle, min_headway,
              min_headway_time, peak_abs_a, min_speed, max_speed, final_speed, final_headway):
    """Run r of a batch through `_run_one`; write its status, event and summaries into row r of the outputs."""
    n_veh = H0.shape[1]
    H, v, a = H0[r].copy(), v0[r].copy(), a0[r].copy()
    stats = np.empty((5, n_veh))
    no_rows, no_row = np.empty((0, n_veh)), np.empty(0)
    status[r], event_time[r], event_vehicle[r] = _run_one(
        params[r], delay_steps[r], H, v, a, v_lead0[r], a_lead, dt, semi_implicit, speed_floor, threshold,
        history_initial, on_ring, stop_at_collision, stats, 0, 0.0, no_rows, no_rows, no_rows, no_rows, no_row, no_row)
    min_headway[r], min_headway_time[r], peak_abs_a[r], min_speed[r], max_speed[r] = stats
    final_speed[r], final_headway[r] = v, H


# Kernel batches called from a thread inside `one_thread()` run on that thread alone.
_CALLER = threading.local()


@contextmanager
def one_thread():
    """Run the kernel batches this thread calls on this thread only: for a caller that already runs independent
    work side by side on the cores (accplat.kinds.platoon_fit fits cars in worker processes, one core each), where
    the kernel's own threads would only compete for the same cores."""
    before = getattr(_CALLER, "one", False)
    _CALLER.one = True
    try:
        yield
    finally:
        _CALLER.one = before


def _in_threads(work, n: int) -> None:
    """work(j) for j in range(n), on up to numba.get_num_threads() threads (NUMBA_NUM_THREADS, or
    numba.set_num_threads; one inside `one_thread`). The compiled calls release the GIL (nogil), so threads of the
    process run them side by side: numba's `parallel=True` would do the same for a loop over independent runs, at
    the cost of compiling every entry point a second time, as a parallel kernel, and re-optimising everything it
    calls (docs/performance.md)."""
    threads = 1 if getattr(_CALLER, "one", False) else min(n, numba.get_num_threads())
    if threads <= 1:
        for j in range(n):
            work(j)
        return
    pool = ThreadPoolExecutor(threads, thread_name_prefix="accplat-kernel")
    try:
        for _ in pool.map(work, range(n)):  # in order, so that the first failure is raised
            pass
    finally:
        pool.shutdown(wait=True, cancel_futures=True)


def _run_runs(runs, params, delay_steps, H0, v0, a0, v_lead0, a_lead, dt, semi_implicit, speed_floor, threshold,
              history_initial, on_ring, stop_at_collision, status, event_time, event_vehicle, min_headway,
              min_headway_time, peak_abs_a, min_speed, max_speed, final_speed, final_headway):
    """`_run_batch` for the runs `runs` (indices into the batch) only, one per thread at a time."""
    def one(j):
        _run_into(int(runs[j]), params, delay_steps, H0, v0, a0, v_lead0, a_lead, dt, semi_implicit, speed_floor,
                  threshold, history_initial, on_ring, stop_at_collision, status, event_time, event_vehicle,
                  min_headway, min_headway_time, peak_abs_a, min_speed, max_speed, final_speed, final_headway)
    _in_threads(one, len(runs))


def _run_batch(params, delay_steps, H0, v0, a0, v_lead0, a_lead, dt, semi_implicit, speed_floor, threshold,
               history_initial, on_ring, stop_at_collision, status, event_time, event_vehicle, min_headway,
               min_headway_time, peak_abs_a, min_speed, max_speed, final_speed, final_headway):
    """Run R independent platoons through the scalar loop (threads across runs, never across vehicles): params
    (R, vehicles, columns), delay_steps (R, vehicles); write per-run and per-vehicle summaries into the output
    arrays. event_time / event_vehicle: first collision (or divergence) time and 0-based vehicle, -1 if none."""
    _run_runs(np.arange(H0.shape[0]), params, delay_steps, H0, v0, a0, v_lead0, a_lead, dt, semi_implicit,
              speed_floor, threshold, history_initial, on_ring, stop_at_collision, status, event_time, event_vehicle,
              min_headway, min_headway_time, peak_abs_a, min_speed, max_speed, final_speed, final_headway)


# ----------------------------------------------------------------------------------------------------------
# The lanes path: many runs advanced together, runs innermost.
#
# A chunk of LANES runs advances one time step at a time with its state shaped (vehicle, field, lane), so the
# innermost loop is over independent runs and LLVM turns it into vector instructions (AVX2/AVX-512), which
# `_run_one`'s loop over coupled vehicles cannot be. Per run, every floating-point operation is `_run_one`'s, in
# the same order, so the numbers are the same bits. The runs of a chunk share each vehicle's law, delay steps nd,
# feed-forward steps and model branch (MODE_*), so the loops and the ring slots are the same in every lane.

LANES = 32  # runs per chunk, a compile-time constant (docs/performance.md has the measurement)

# The branches of `_run_one`'s command step; with tau > 0 and nd = 0 the delay line is skipped, since
# _run_one reads back the command it has just written.
MODE_INSTANT, MODE_DELAY, MODE_LAG, MODE_LAG_NO_DELAY = 0, 1, 2, 3

# A chunk's arrays are flat, lane fastest, and indexed with np.uint64 offsets in the hot loop: numba adds a
# negative-index wraparound to signed indices, which hides the access pattern from LLVM, and with everything
# the loop writes in one array, at compile-time offsets, LLVM proves that nothing overlaps (with a dozen
# separate arrays it would need too many run-time alias checks and leaves the loop scalar).
#
# lp[(block * N_LANE_PARAMS + row) * LANES + lane]: what `_run_one` derives from p before its time loop, one block
# for every vehicle of a chunk with a mixed platoon in it, else one block for all (its vehicles read block 0, at
# the cache footprint of a single vehicle); and in block 0 the collision threshold (-inf once a lane's first
# collision is recorded, so that it is recorded once). Rows LP_C0 .. LP_C0 + N_COEF - 1 hold the law's
# coefficients; a law's command reads those it uses, and LLVM drops the loads of the others.
LP_A_MAX, LP_B_MAX, LP_XI, LP_INV_1XI, LP_DT_TAU, LP_THR = range(6)
LP_C0 = 6
N_LANE_PARAMS = LP_C0 + N_COEF
PBLOCK = N_LANE_PARAMS * LANES  # one vehicle's parameters
# The noise's coefficients (PARAM_Q_A ...: sigma_a sqrt(dt), rho, the two innovations, the chain's losses) in an
# array of their own, nlp[(block * N_NOISE_PARAMS + row) * LANES + lane], blocks as lp's, and the acceleration
# noise's increments sigma_a sqrt(dt) z of this step in another, za[vehicle * LANES + lane] (a spare row past the
# last follower): a noiseless chunk's lp and st are the size they were before there was noise, and the noisy
# actuator's loop reads za, a separate array, where LLVM needs one run-time check against st's stores to keep it
# vectorised (a run-time offset into st itself needed more, and it left the loop scalar: 7.6x the noiseless time).
NP_Q_A, NP_RHO, NP_Q_H, NP_Q_DV, NP_LOSS_BB, NP_LOSS_GB = range(6)
N_NOISE_PARAMS = 6
NPBLOCK = N_NOISE_PARAMS * LANES
# st[(vehicle * N_FIELDS + field) * LANES + lane]: vehicle 0 is the leader (F_V, F_V_OLD and F_ACC only; on a ring
# a copy of vehicle N's, made at the start of each step), 1..N the followers; F_V_OLD is the speed at t once F_V
# holds the speed at t + dt, F_ACC the acceleration the vehicle applies during the step (what a follower with
# feed-forward at ff = 0 reads). The delay line of commands ring[slot, follower, lane] is a separate array, copied
# to F_DELAYED (a_d(t - t_d)) before each step and from F_COMMAND after it, so that the actuator's loop touches st
# and lp only; the applied accelerations of the vehicle ahead, acc_ring[slot, follower, lane], follow the vehicle
# blocks in st's memory (copied from F_ACC after each step), and a follower with feed-forward ff > 0 steps late
# reads its slot there directly. Within a step F_COMMAND first holds the law's command A, from the law's own loop
# (`_lanes_command`), which the actuator's loop (`_lanes_vehicle`) reads and replaces by the delayed command a_d.
F_H, F_V, F_V_OLD, F_A, F_MIN_H, F_PEAK_A, F_DELAYED, F_COMMAND, F_ACC = range(9)
N_FIELDS = 9
BLOCK = N_FIELDS * LANES  # one vehicle's fields
_U = np.uint64
_LANES, _BLOCK, _PBLOCK, _NPBLOCK = _U(LANES), _U(BLOCK), _U(PBLOCK), _U(NPBLOCK)
_H, _V, _V_OLD, _A, _MIN_H, _PEAK_A, _DELAYED, _COMMAND, _ACC = (
    _U(f * LANES) for f in range(N_FIELDS))
_A_MAX, _B_MAX, _XI, _INV_1XI, _DT_TAU, _THR = (_U(f * LANES) for f in range(LP_C0))
_C0, _C1, _C2, _C3, _C4, _C5, _C6, _C7 = (_U((LP_C0 + j) * LANES) for j in range(N_COEF))
_Q_A, _RHO, _Q_H, _Q_DV, _LOSS_BB, _LOSS_GB = (_U(f * LANES) for f in range(N_NOISE_PARAMS))
# The noise's state, nz[(vehicle * NZ_FIELDS + field) * LANES + lane] in st's memory after acc_ring, present only in
# a chunk with noise, one block per follower and a last one that takes the unused deviate of an odd vehicle count:
# this step's deviates of the two sensing errors (NZ_Z_*; the acceleration noise's are in za),
# the errors themselves (NZ_E_*), what the law reads (NZ_H_SEEN = H + e_H, NZ_VF_SEEN = v_front + e_dv, NZ_HEARD:
# the predecessor's acceleration as the link delivers it), the last message received and the probability that the
# next one is lost; NZ_H_TRUE and NZ_VF_TRUE keep the true values while the law reads the perceived ones.
NZ_Z_H, NZ_Z_DV, NZ_E_H, NZ_E_DV, NZ_H_SEEN, NZ_VF_SEEN, NZ_HEARD, NZ_MSG, NZ_P_NEXT, NZ_H_TRUE, NZ_VF_TRUE = range(11)
NZ_FIELDS = 11
NZ_BLOCK = NZ_FIELDS * LANES
_NZ_BLOCK = _U(NZ_BLOCK)
_Z_H, _Z_DV, _E_H, _E_DV, _H_SEEN, _VF_SEEN, _HEARD, _MSG, _P_NEXT, _H_TRUE, _VF_TRUE = (
    _U(f * LANES) for f in range(NZ_FIELDS))


# The state of a law with one, ls[(vehicle * N_LS + row) * LANES + lane], present only in a chunk with such a law:
# its state variables (laws.N_STATE of them) and the running sum of its own speed (laws.mean_window).
LS_S0, LS_S1, LS_SUM = range(laws.N_STATE + 1)
N_LS = laws.N_STATE + 1
_LS_S0, _LS_S1, _LS_SUM = (_U(f * LANES) for f in range(N_LS))


def run_mode(tau, nd):
    """The MODE_* branch of runs with lag tau and delay steps nd (arrays)."""
    tau, nd = np.asarray(tau), np.asarray(nd)
    return np.where(tau > 0.0, np.where(nd > 0, MODE_LAG, MODE_LAG_NO_DELAY),
                    np.where(nd > 0, MODE_DELAY, MODE_INSTANT))


@njit(inline="always", **JIT)
def _lanes_command(command, lp, st, me, pme, front):
    """One follower's law, one step, every lane: its command A from the state at t into F_COMMAND. `me` is the
    follower's offset in st (the vehicle ahead is the block before; its F_V_OLD is its speed at t, as it has been
    advanced already), `pme` the offset of its parameters in lp, `front` the offset of the predecessor's
    acceleration it reads (the block ahead's F_ACC, its slot of acc_ring, or NZ_HEARD through a modelled link), all
    np.uint64. With sensing errors the caller puts what the law perceives into F_H and the block ahead's F_V_OLD for
    this loop and the true values back after it, so that the loop reads at constant offsets from `me`, as it did
    before there was noise (from run-time offsets LLVM must check the store against each load). Inlined
    with a constant law, so each law compiles to its own loop, apart from the actuator's loops: one loop per law and
    per actuator branch rather than one per pair keeps the chunk small enough for LLVM to keep every loop fast
    (measured: with
    the 16 fused (law, branch) loops of four laws in one chunk, davis's ran 35 % slower than before there were
    laws; split, 20 %, the cost of the extra loop and of A's store and load)."""
    ahead = me - _BLOCK
    for ln in range(_LANES):
        st[me + _COMMAND + ln] = command(lp[pme + _C0 + ln], lp[pme + _C1 + ln], lp[pme + _C2 + ln],
                                       lp[pme + _C3 + ln], lp[pme + _C4 + ln], lp[pme + _C5 + ln],
                                       lp[pme + _C6 + ln], lp[pme + _C7 + ln], st[me + _H + ln], st[me + _V + ln],
                                       st[ahead + _V_OLD + ln], st[front + ln])


@njit(inline="always", **JIT)
def _lanes_vehicle(mode, noisy, semi_implicit, speed_floor, dt, lp, st, me, pme, za, zme):
    """One follower, one step, every lane: `_run_one`'s actuator (Eqs. 5.1-5.2) on the law's command in F_COMMAND,
    kinematics and summaries fused in one loop over lanes (`me`, `pme` as for `_lanes_command`); `noisy`: the
    acceleration noise's increment za[zme ...] (sigma_a sqrt(dt) z) is added to the speed. The
    summaries are updated even from a non-finite state, where `_run_one` stops first: the caller re-runs such a run
    through it.
    Returns the number of lanes with an event (a non-finite state, or H <= threshold), which the caller sorts out.
    Inlined with a constant `mode`, so each branch compiles to its own loop."""
    ahead = me - _BLOCK
    events = 0
    for ln in range(_LANES):
        v_i = st[me + _V + ln]
        h_i = st[me + _H + ln]
        v_ahead, v_ahead_new = st[ahead + _V_OLD + ln], st[ahead + _V + ln]
        a_max, lo = lp[pme + _A_MAX + ln], -lp[pme + _B_MAX + ln]  # the clip [-b_max, a_max] of Eqs. 2.1, 5.2
        A = st[me + _COMMAND + ln]
        if mode == MODE_INSTANT:
            a_i = _clip(A * lp[pme + _INV_1XI + ln], lo, a_max)
            a_next = a_i
        elif mode == MODE_DELAY:
            a_i = st[me + _DELAYED + ln]  # a_n(t) = a_dn(t - t_d)
            st[me + _COMMAND + ln] = _clip(A - lp[pme + _XI + ln] * a_i, lo, a_max)  # Eq. 5.2
            a_next = a_i
        elif mode == MODE_LAG:
            a_i = st[me + _A + ln]
            st[me + _COMMAND + ln] = _clip(A - lp[pme + _XI + ln] * a_i, lo, a_max)  # Eq. 5.2
            a_next = a_i + (st[me + _DELAYED + ln] - a_i) * lp[pme + _DT_TAU + ln]  # Eq. 5.1, Euler
        else:
            a_i = st[me + _A + ln]
            a_next = a_i + (_clip(A - lp[pme + _XI + ln] * a_i, lo, a_max) - a_i) * lp[pme + _DT_TAU + ln]  # 5.1-5.2
        st[me + _A + ln] = a_next
        st[me + _ACC + ln] = a_i
        v_new = v_i + a_i * dt
        if noisy:  # Euler-Maruyama, as _run_one
            v_new += za[zme + ln]
        if speed_floor and v_new < 0.0:
            v_new = 0.0
        # explicit: headway and speed advance with the speeds at t; semi-implicit: speeds first
        h_new = h_i + ((v_ahead_new if semi_implicit else v_ahead) - (v_new if semi_implicit else v_i)) * dt
        st[me + _V_OLD + ln] = v_i
        st[me + _V + ln] = v_new
        st[me + _H + ln] = h_new
        # Only the summaries a sweep reads (accplat.simulate.SWEEP_FIELDS): each one more costs a load and a
        # store per vehicle-step, which is what bounds this loop. min() keeps the old value unless h_new is
        # smaller, as _run_one's `if h < min`.
        st[me + _PEAK_A + ln] = max(st[me + _PEAK_A + ln], abs(a_i))
        st[me + _MIN_H + ln] = min(st[me + _MIN_H + ln], h_new)
        # a sum is finite only if every term is: one test for NaN/inf in H, v, a
        events += (not np.isfinite(h_new + v_new + a_next)) | (h_new <= lp[_THR + ln])
    return events


@njit(inline="always", **JIT)
def _lanes_actuator(mode, noisy, semi_implicit, speed_floor, dt, lp, st, me, pme, za, zme):
    """`_lanes_vehicle` for a runtime mode (MODE_*), each arm a call with constant mode and noise, so that each
    branch compiles to its own loop."""
    if mode == MODE_INSTANT:
        return _lanes_vehicle(MODE_INSTANT, noisy, semi_implicit, speed_floor, dt, lp, st, me, pme, za, zme)
    if mode == MODE_DELAY:
        return _lanes_vehicle(MODE_DELAY, noisy, semi_implicit, speed_floor, dt, lp, st, me, pme, za, zme)
    if mode == MODE_LAG:
        return _lanes_vehicle(MODE_LAG, noisy, semi_implicit, speed_floor, dt, lp, st, me, pme, za, zme)
    return _lanes_vehicle(MODE_LAG_NO_DELAY, noisy, semi_implicit, speed_floor, dt, lp, st, me, pme, za, zme)


@njit(**JIT)
def _lanes_noisy_actuator(mode, semi_implicit, speed_floor, dt, lp, st, me, pme, za, zme):
    """`_lanes_actuator` with acceleration noise, a function of its own (not inlined into the chunk, as
    `_lanes_noise`)."""
    return _lanes_actuator(mode, True, semi_implicit, speed_floor, dt, lp, st, me, pme, za, zme)


@njit(**JIT)
def _lanes_link_step(sent, vehicle, degrade, keys, nlp, st, npme, nzme, front):
    """`_lanes_link`, a function of its own (not inlined into the chunk, as `_lanes_noise`)."""
    _lanes_link(sent, vehicle, degrade, keys, nlp, st, npme, nzme, front)


@njit(inline="always", **JIT)
def _lanes_start(start_state, lp, st, me, pme, ls, lsme):
    """A law with a state starts, every lane: its state from the state at hand into ls[lsme ...] (one row of LANES
    per state variable)."""
    ahead = me - _BLOCK
    for ln in range(_LANES):
        u, w = start_state(lp[pme + _C0 + ln], lp[pme + _C1 + ln], lp[pme + _C2 + ln], lp[pme + _C3 + ln],
                           lp[pme + _C4 + ln], lp[pme + _C5 + ln], lp[pme + _C6 + ln], lp[pme + _C7 + ln],
                           st[me + _H + ln], st[me + _V + ln], st[ahead + _V_OLD + ln])
        ls[lsme + _LS_S0 + ln] = u
        ls[lsme + _LS_S1 + ln] = w


@njit(inline="always", **JIT)
def _lanes_command_state(command_state, lp, st, me, pme, front, ls, lsme, dt, speeds, sme, n_w, n_in, at):
    """`_lanes_command` for a law with a state: its command into F_COMMAND and its state one step on in
    ls[lsme ...] (rows LS_S0, LS_S1); for a law that reads the mean of its own speed over n_w > 0 steps, the running
    sum in row LS_SUM, and this step's speed into its delay line, speeds[sme + at * LANES ...], as `_run_one` keeps
    them (n_in: the samples in the window before this one; the same in every lane)."""
    ahead = me - _BLOCK
    full = n_in >= n_w
    count = float(min(n_in + 1, n_w))
    slot = sme + _U(at) * _LANES
    for ln in range(_LANES):
        v_i = st[me + _V + ln]
        v_mean = v_i
        if n_w > 0:
            total = ls[lsme + _LS_SUM + ln] + (v_i - speeds[slot + ln]) if full else ls[lsme + _LS_SUM + ln] + v_i
            speeds[slot + ln] = v_i
            ls[lsme + _LS_SUM + ln] = total
            v_mean = total / count
        A, u, w = command_state(lp[pme + _C0 + ln], lp[pme + _C1 + ln], lp[pme + _C2 + ln], lp[pme + _C3 + ln],
                                lp[pme + _C4 + ln], lp[pme + _C5 + ln], lp[pme + _C6 + ln], lp[pme + _C7 + ln],
                                st[me + _H + ln], v_i, st[ahead + _V_OLD + ln], st[front + ln], v_mean,
                                ls[lsme + _LS_S0 + ln], ls[lsme + _LS_S1 + ln], dt)
        st[me + _COMMAND + ln] = A
        ls[lsme + _LS_S0 + ln] = u
        ls[lsme + _LS_S1 + ln] = w


# A law with a state, one step, for a runtime law id (laws.STATEFUL), generated as `_lanes_law` is.
_lanes_state_dispatch = njit(**INLINE)(_generated(
    "_lanes_state_dispatch", "def _lanes_state_dispatch(law, start, lp, st, me, pme, front, ls, lsme, dt, speeds, "
    "sme, n_w, n_in, at):\n" + "".join(
        f"    if law == {i}:\n        if start:\n"
        f"            _lanes_start(start_{i}, lp, st, me, pme, ls, lsme)\n"
        f"        _lanes_command_state(law_{i}, lp, st, me, pme, front, ls, lsme, dt, speeds, sme, n_w, n_in, at)\n"
        for i in laws.STATEFUL)
    + "    return\n",
    dict({f"law_{i}": _STATEFUL[f"law_{i}"].command_state for i in laws.STATEFUL},
         **{f"start_{i}": _STATEFUL[f"law_{i}"].start_state for i in laws.STATEFUL},
         _lanes_start=_lanes_start, _lanes_command_state=_lanes_command_state)))


@njit(**JIT)
def _lanes_law_state(law, start, lp, st, me, pme, front, ls, lsme, dt, speeds, sme, n_w, n_in, at):
    """`_lanes_state_dispatch` (its state first set from the state at hand where `start`), a function of its own,
    not inlined into the chunk (as `_lanes_noise`), so that the stateless laws' loops stay as they were."""
    _lanes_state_dispatch(law, start, lp, st, me, pme, front, ls, lsme, dt, speeds, sme, n_w, n_in, at)


# One follower's law for a runtime law id, generated from the registry of laws: each arm a call with a constant
# law, so that each law's loop is its own.
_lanes_law = njit(**INLINE)(_generated(
    "_lanes_law", "def _lanes_law(law, lp, st, me, pme, front):\n" + "".join(
        f"    {'if' if j == 0 else 'elif'} law == {i}:\n        _lanes_command(law_{i}, lp, st, me, pme, front)\n"
        for j, i in enumerate(_LAW_IDS)), dict(_COMMANDS, _lanes_command=_lanes_command)))


@njit(inline="always", **JIT)
def _lanes_normals(step, pair, stream, keys, out, out0, out1):
    """The standard normal deviates of a vehicle pair at `step` in `stream`, every lane (accplat.random's counter
    layout; `keys` (3, LANES) np.uint64: each lane's key words and member): the even vehicle's into out[out0 ...],
    the odd one's into out[out1 ...]."""
    c0, c1, c3 = _U(step), _U(pair), _U(stream)
    for ln in range(_LANES):
        z0, z1 = rng.normal_pair(c0, c1, keys[2, ln], c3, keys[0, ln], keys[1, ln])
        out[out0 + ln] = z0
        out[out1 + ln] = z1


@njit(inline="always", **JIT)
def _lanes_ou(nlp, st, e_at, z_at, q_at, npme):
    """An Ornstein-Uhlenbeck error one step on, every lane, as _run_one: e <- rho e + q z."""
    for ln in range(_LANES):
        st[e_at + ln] = nlp[npme + _RHO + ln] * st[e_at + ln] + nlp[q_at + ln] * st[z_at + ln]


@njit(inline="always", **JIT)
def _lanes_increments(step, pair, keys, za, nlp, q0, q1):
    """The acceleration noise's increments sigma_a sqrt(dt) z of a vehicle pair at `step`, every lane, as
    _run_one's q z: the even vehicle's into za[2 pair ...] with its q at nlp[q0 ...], the odd one's into the next
    row with q at nlp[q1 ...]."""
    c0, c1, c3 = _U(step), _U(pair), _U(rng.STREAM_ACCELERATION)
    even = _U(2) * c1 * _LANES
    for ln in range(_LANES):
        z0, z1 = rng.normal_pair(c0, c1, keys[2, ln], c3, keys[0, ln], keys[1, ln])
        za[even + ln] = nlp[q0 + ln] * z0
        za[even + _LANES + ln] = nlp[q1 + ln] * z1


@njit(inline="always", **JIT)
def _lanes_add(st, dst, a, b):
    """st[dst ...] = st[a ...] + st[b ...] over the lanes: a reading plus its error."""
    for ln in range(_LANES):
        st[dst + ln] = st[a + ln] + st[b + ln]


@njit(inline="always", **JIT)
def _lanes_link(sent, vehicle, degrade, keys, nlp, st, npme, nzme, front):
    """A message from the vehicle ahead, sent at step `sent`, every lane, as _run_one: lost with the probability
    in NZ_P_NEXT (then the chain's next probability is its loss after a loss, else after a reception); NZ_HEARD
    becomes the message (st[front ...]) when it arrives, and when it is lost the last message (hold) or 0
    (degrade)."""
    c0, c1, c3 = _U(sent), _U(vehicle // 2), _U(rng.STREAM_LOSS)
    odd = vehicle % 2 == 1
    for ln in range(_LANES):
        u0, u1 = rng.uniform_pair(c0, c1, keys[2, ln], c3, keys[0, ln], keys[1, ln])
        lost = (u1 if odd else u0) < st[nzme + _P_NEXT + ln]
        st[nzme + _P_NEXT + ln] = nlp[npme + _LOSS_BB + ln] if lost else nlp[npme + _LOSS_GB + ln]
        message = st[nzme + _MSG + ln] if lost else st[front + ln]
        st[nzme + _MSG + ln] = message
        st[nzme + _HEARD + ln] = 0.0 if lost and degrade else message


@njit(inline="always", **JIT)
def _ring_back(slot, n, size):
    """The slot of a delay line of `size` slots written n steps before `slot` (0 <= slot, n < size)."""
    back = slot - n
    return back + size if back < 0 else back


@njit(inline="always", **JIT)
def _lanes_copy(dst, d, src, s):
    """dst[d:d + LANES] = src[s:s + LANES], with np.uint64 offsets (a loop LLVM vectorises, where numba's slice
    copy between the delay lines and the state costs more than a vehicle's step)."""
    for ln in range(_LANES):
        dst[d + ln] = src[s + ln]


@njit(**JIT)
def _lanes_write(st3, ln, r, st_l, t_l, n_l, status, event_time, event_vehicle, min_headway, min_headway_time,
                 peak_abs_a, min_speed, max_speed, final_speed, final_headway):
    """Copy lane ln's status, summaries and state into run r's entries of the outputs (its values are final).
    The lanes keep only the sweep's summaries (min H, peak |a|); min_headway_time, min_speed and max_speed
    are left as they are."""
    status[r], event_time[r], event_vehicle[r] = st_l, t_l, n_l
    for i in range(st3.shape[0] - 1):
        s = st3[i + 1]
        min_headway[r, i], peak_abs_a[r, i] = s[F_MIN_H, ln], s[F_PEAK_A, ln]
        final_speed[r, i], final_headway[r, i] = s[F_V, ln], s[F_H, ln]


@njit(**JIT)
def _lanes_noise(step, n_veh, mixed, accel_noise, headway_noise, speed_noise, keys, za, nlp_flat, st_flat, nz0):
    """One step's noise for a chunk (`_lanes_chunk`), vehicle pair by pair as _run_one draws it: the acceleration
    noise's increments into za, the sensing errors one step on and what the law perceives (NZ_H_SEEN, NZ_VF_SEEN).
    A function of its own, called once a step, not inlined, so that the deviates' arithmetic (Philox, Box-Muller)
    does not grow the chunk that LLVM optimises with the noiseless loops in it (docs/performance.md, "Noise")."""
    for j in range((n_veh + 1) // 2):
        even = nz0 + _U(2 * j) * _NZ_BLOCK
        odd = even + _NZ_BLOCK  # the spare block past the last follower when n_veh is odd
        if accel_noise:  # into za (an odd count's spare deviate into its spare row, scaled by any q)
            q0 = (_U(2 * j) * _NPBLOCK if mixed else _U(0)) + _Q_A
            q1 = (_U(min(2 * j + 1, n_veh - 1)) * _NPBLOCK if mixed else _U(0)) + _Q_A
            _lanes_increments(step, j, keys, za, nlp_flat, q0, q1)
        if headway_noise and step > 0:
            _lanes_normals(step, j, rng.STREAM_HEADWAY, keys, st_flat, even + _Z_H, odd + _Z_H)
        if speed_noise and step > 0:
            _lanes_normals(step, j, rng.STREAM_SPEED_DIFFERENCE, keys, st_flat, even + _Z_DV, odd + _Z_DV)
    for i in range(n_veh):
        nzme, me = nz0 + _U(i) * _NZ_BLOCK, _U(i + 1) * _BLOCK
        npme = _U(i) * _NPBLOCK if mixed else _U(0)
        if headway_noise:
            if step > 0:
                _lanes_ou(nlp_flat, st_flat, nzme + _E_H, nzme + _Z_H, npme + _Q_H, npme)
            _lanes_add(st_flat, nzme + _H_SEEN, me + _H, nzme + _E_H)
        if speed_noise:
            if step > 0:
                _lanes_ou(nlp_flat, st_flat, nzme + _E_DV, nzme + _Z_DV, npme + _Q_DV, npme)
            # the speed ahead at t: the leader's block has been advanced already, a follower's not yet
            _lanes_add(st_flat, nzme + _VF_SEEN, me - _BLOCK + (_V_OLD if i == 0 else _V), nzme + _E_DV)


@njit(**JIT)
def _lanes_chunk(runs, params, delay_steps, H0, v0, a0, v_lead0, a_lead, dt, semi_implicit, speed_floor, threshold,
                 history_initial, on_ring, stop_at_collision, status, event_time, event_vehicle, min_headway,
                 min_headway_time, peak_abs_a, min_speed, max_speed, final_speed, final_headway, every, rec_H, rec_v):
    """Advance the runs `runs` (1 to LANES indices into the batch, all with the same law, nd, ff and mode vehicle
    by vehicle: `lane_chunks`) together, one per lane, and write their outputs as `_run_batch` does; with
    every > 0 also each follower's headway and speed every `every`-th step (t = 0 first) into rec_H[r, row, i] and
    rec_v[r, row, i] (the rows a run reaches before it stops; a calibration's samples). Lanes past
    the last run repeat the first run; their outputs are dropped. A run that stops has its outputs written at once
    (a collision with stop_at_collision) or its status set to STATUS_RERUN (a divergence: `_run_lanes` then runs
    it through `_run_one`), and its lane is parked on a harmless state (zero coefficients and limits, at rest,
    H = 1 m), where every law commands 0, so it raises no further events; the chunk ends when every lane has
    stopped."""
    n_real = runs.shape[0]
    n_veh = H0.shape[1]
    n_steps = a_lead.shape[0]
    nd = delay_steps[runs[0]]  # per vehicle, the same in every run of the chunk
    modes = np.empty(n_veh, dtype=np.int64)
    law = np.empty(n_veh, dtype=np.int64)
    ff = np.empty(n_veh, dtype=np.int64)
    beacon = np.empty(n_veh, dtype=np.int64)  # the link's period in steps (0: none), the same in every lane
    degrade = np.empty(n_veh, dtype=np.bool_)
    # a vehicle that engages its own law at step engage[i] > 0 (the same in every lane) runs the law before it
    # until then: law[i] and its lp coefficients are the law before, replaced at that step
    engage = np.empty(n_veh, dtype=np.int64)
    own_law = np.empty(n_veh, dtype=np.int64)
    for i in range(n_veh):
        lag = params[runs[0], i, PARAM_TAU] > 0.0
        modes[i] = (MODE_LAG if nd[i] > 0 else MODE_LAG_NO_DELAY) if lag else (MODE_DELAY if nd[i] > 0 else
                                                                                MODE_INSTANT)
        law[i], ff[i] = int(params[runs[0], i, PARAM_LAW]), int(params[runs[0], i, PARAM_FF_STEPS])
        beacon[i] = int(params[runs[0], i, PARAM_BEACON])
        degrade[i] = params[runs[0], i, PARAM_DEGRADE] != 0.0
        engage[i] = int(params[runs[0], i, PARAM_ENGAGE])
        own_law[i] = law[i]
        if engage[i] > 0:
            law[i] = int(params[runs[0], i, PARAM_LAW_BEFORE])
    engaging = engage.max() > 0
    stateful = False  # a law with a state in the chunk (its own or the one before): their states, per vehicle
    for i in range(n_veh):
        stateful = stateful or _is_stateful(own_law[i]) or _is_stateful(law[i])
    ls_flat = np.zeros(n_veh * N_LS * LANES if stateful else 0)
    started = np.zeros(n_veh, dtype=np.bool_)
    # the delay lines of the speed of the vehicles whose law reads its mean: one of n_mean slots each (the same
    # window in every lane), the vehicles' lines after each other
    n_w = np.empty(n_veh, dtype=np.int64)
    line = np.full(n_veh, -1, dtype=np.int64)
    n_lines = 0
    for i in range(n_veh):
        n_w[i] = int(params[runs[0], i, PARAM_MEAN_STEPS])
        if n_w[i] > 0:
            line[i] = n_lines
            n_lines += 1
    n_mean = max(n_w.max(), 0)
    speeds_flat = np.zeros(n_lines * n_mean * LANES)
    n_in, at = np.zeros(n_veh, dtype=np.int64), np.zeros(n_veh, dtype=np.int64)
    accel_noise = headway_noise = speed_noise = link = False  # what noise any run of the chunk has
    for j in range(n_real):
        a_j, h_j, s_j, l_j = _noise_flags(params[runs[j]])
        accel_noise, headway_noise, speed_noise, link = (accel_noise or a_j, headway_noise or h_j,
                                                         speed_noise or s_j, link or l_j)
    noisy = accel_noise or headway_noise or speed_noise or link
    mixed = engaging  # a run whose vehicles differ in a parameter, or switch law: one lp block per vehicle
    for j in range(n_real):
        mixed = mixed or _is_mixed(params[runs[j]], nd)
    n_blocks = n_veh if mixed else 1
    nd_max = nd.max()
    n_ring = nd_max + 1
    ff_max = ff.max()
    n_acc = ff_max + 1
    lp_flat = np.empty(n_blocks * PBLOCK)
    nlp_flat = np.zeros(n_blocks * NPBLOCK if noisy else 0)
    nlp = nlp_flat.reshape((n_blocks if noisy else 0, N_NOISE_PARAMS, LANES))
    za = np.zeros((n_veh + 1) * LANES if noisy else 0)
    n_st = (n_veh + 1) * BLOCK  # the vehicle blocks; acc_ring follows them in the same memory, then the noise's
    n_acc_ring = n_acc * n_veh * LANES
    n_nz = n_veh + 1 if noisy else 0
    st_flat = np.zeros(n_st + n_acc_ring + n_nz * NZ_BLOCK)
    lp = lp_flat.reshape((n_blocks, N_LANE_PARAMS, LANES))  # the same memory, by block, row and lane
    st = st_flat[:n_st].reshape((n_veh + 1, N_FIELDS, LANES))
    ring_flat = np.zeros(n_ring * n_veh * LANES)  # delay line of commands a_d; zero history = equilibrium
    ring = ring_flat.reshape((n_ring, n_veh, LANES))  # the same memory, by slot, follower and lane
    # applied accelerations of the vehicle ahead, by slot, follower and lane; zero before t = 0
    acc_ring = st_flat[n_st:n_st + n_acc_ring].reshape((n_acc, n_veh, LANES))
    acc0 = _U(n_st)
    nz0 = _U(n_st + n_acc_ring)
    nz = st_flat[n_st + n_acc_ring:].reshape((n_nz, NZ_FIELDS, LANES))
    keys = np.zeros((3, LANES), dtype=np.uint64)  # each lane's key words and ensemble member (accplat.random)
    lane_status = np.full(LANES, STATUS_OK)
    lane_t = np.full(LANES, -1.0)
    lane_n = np.full(LANES, -1)
    done = np.zeros(LANES, dtype=np.bool_)
    n_done = 0
    for ln in range(LANES):
        r = runs[ln] if ln < n_real else runs[0]
        for b in range(n_blocks):
            p, q = params[r, b], lp[b]
            cc = PARAM_CB0 if p[PARAM_ENGAGE] > 0.0 else PARAM_C0  # the law's coefficients at t = 0
            for j in range(N_COEF):
                q[LP_C0 + j, ln] = p[cc + j]
            q[LP_A_MAX, ln], q[LP_B_MAX, ln], q[LP_XI, ln] = p[PARAM_A_MAX], p[PARAM_B_MAX], p[PARAM_XI]
            q[LP_THR, ln] = threshold
            q[LP_INV_1XI, ln] = 1.0 / (1.0 + p[PARAM_XI])
            # tau > 0 for this vehicle in every lane of the chunk or in none
            q[LP_DT_TAU, ln] = dt / p[PARAM_TAU] if p[PARAM_TAU] > 0.0 else 0.0
            if noisy:
                w = nlp[b]
                w[NP_Q_A, ln], w[NP_RHO, ln], w[NP_Q_H, ln] = p[PARAM_Q_A], p[PARAM_RHO], p[PARAM_Q_H]
                w[NP_Q_DV, ln], w[NP_LOSS_BB, ln], w[NP_LOSS_GB, ln] = (p[PARAM_Q_DV], p[PARAM_LOSS_BB],
                                                                      p[PARAM_LOSS_GB])
        keys[0, ln], keys[1, ln] = rng.key(np.uint64(int(params[r, 0, PARAM_SEED])))
        keys[2, ln] = np.uint64(int(params[r, 0, PARAM_MEMBER]))
        if noisy:  # as _run_one: the sensing errors from their stationary law, the chain from its stationary loss
            for i in range(n_veh):
                z0, z1 = rng.normal_pair(_U(0), _U(i), keys[2, ln], _U(rng.STREAM_INITIAL), keys[0, ln],
                                         keys[1, ln])
                nz[i, NZ_E_H, ln] = params[r, i, PARAM_SIGMA_H] * z0 if headway_noise else 0.0
                nz[i, NZ_E_DV, ln] = params[r, i, PARAM_SIGMA_DV] * z1 if speed_noise else 0.0
                nz[i, NZ_P_NEXT, ln] = params[r, i, PARAM_LOSS]
        st[0, F_V, ln] = v_lead0[r]
        v_front, a_front = (v0[r, n_veh - 1] if on_ring else v_lead0[r]), 0.0
        for i in range(n_veh):
            s = st[i + 1]
            s[F_H, ln], s[F_V, ln], s[F_A, ln] = H0[r, i], v0[r, i], a0[r, i]
            if history_initial:  # as _run_one: the command of the initial state fills the delay line
                if nd[i] > 0:
                    q = lp[i if mixed else 0]
                    A = _initial_command(law[i], q[LP_C0, ln], q[LP_C0 + 1, ln], q[LP_C0 + 2, ln],
                                         q[LP_C0 + 3, ln], q[LP_C0 + 4, ln], q[LP_C0 + 5, ln], q[LP_C0 + 6, ln],
                                         q[LP_C0 + 7, ln], H0[r, i], v0[r, i], v_front, a_front)
                    ring[:, i, ln] = _clip(A - q[LP_XI, ln] * a0[r, i], -q[LP_B_MAX, ln], q[LP_A_MAX, ln])
                v_front, a_front = v0[r, i], a0[r, i]
            s[F_MIN_H, ln], s[F_PEAK_A, ln] = H0[r, i], abs(a0[r, i])
            if H0[r, i] <= threshold and lane_status[ln] == STATUS_OK:
                lane_status[ln], lane_t[ln], lane_n[ln] = STATUS_COLLIDED, 0.0, i
                lp[0, LP_THR, ln] = -np.inf
        if lane_status[ln] != STATUS_OK and stop_at_collision:
            done[ln] = True
            n_done += 1
            if ln < n_real:
                _lanes_write(st, ln, r, lane_status[ln], lane_t[ln], lane_n[ln], status, event_time, event_vehicle,
                             min_headway, min_headway_time, peak_abs_a, min_speed, max_speed, final_speed,
                             final_headway)
    parked = n_done > 0
    if every > 0:
        for ln in range(n_real):
            for i in range(n_veh):
                rec_H[runs[ln], 0, i], rec_v[runs[ln], 0, i] = st[i + 1, F_H, ln], st[i + 1, F_V, ln]
    for step in range(n_steps):
        if n_done == LANES:
            break
        if parked:  # stopped lanes: every law commands 0 there, so they stay finite and quiet whatever the leader does
            for ln in range(LANES):
                if done[ln]:
                    for b in range(n_blocks):
                        for j in range(N_COEF):
                            lp[b, LP_C0 + j, ln] = 0.0
                        lp[b, LP_A_MAX, ln], lp[b, LP_B_MAX, ln] = 0.0, 0.0
                        if noisy:
                            nlp[b, NP_Q_A, ln] = 0.0  # no acceleration noise either
                    lp[0, LP_THR, ln] = -np.inf
                    st[1:, F_H, ln], st[1:, F_V, ln], st[1:, F_A, ln], ring[:, :, ln] = 1.0, 0.0, 0.0, 0.0
                    acc_ring[:, :, ln] = 0.0
            parked = False
        if engaging:  # a vehicle engages its own law at this step: its law id and coefficients, lane by lane
            for i in range(n_veh):
                if engage[i] == step:
                    law[i] = own_law[i]
                    for ln in range(LANES):
                        if not done[ln]:  # a parked lane keeps its zeros
                            r = runs[ln] if ln < n_real else runs[0]
                            for j in range(N_COEF):
                                lp[i, LP_C0 + j, ln] = params[r, i, PARAM_C0 + j]
        t = (step + 1) * dt
        # this step's slots in the delay lines (one integer division per step, not per vehicle: it costs as much
        # as a vehicle's pass over the lanes)
        slot, acc_slot = step % n_ring, step % n_acc
        if nd_max > 0:  # the slot written nd steps ago holds a_d(t - t_d); it is overwritten below with a_d(t)
            for i in range(n_veh):
                if nd[i] > 0:
                    _lanes_copy(st_flat, _U(i + 1) * _BLOCK + _DELAYED, ring_flat,
                                _U(_ring_back(slot, nd[i], n_ring) * n_veh + i) * _LANES)
        if on_ring:  # block 0 stands for vehicle N-1 at t, and what it applied during the previous step
            last = _U(n_veh) * _BLOCK
            _lanes_copy(st_flat, _V_OLD, st_flat, last + _V)
            _lanes_copy(st_flat, _V, st_flat, last + _V)
            _lanes_copy(st_flat, _ACC, st_flat, last + _ACC)
        else:
            for ln in range(LANES):
                new_lead = st[0, F_V, ln] + a_lead[step] * dt
                if speed_floor and new_lead < 0.0:
                    new_lead = 0.0
                st[0, F_V_OLD, ln] = st[0, F_V, ln]
                st[0, F_V, ln] = new_lead
                st[0, F_ACC, ln] = a_lead[step]
        if noisy:  # this step's deviates and sensing errors, as _run_one draws them
            _lanes_noise(step, n_veh, mixed, accel_noise, headway_noise, speed_noise, keys, za, nlp_flat, st_flat,
                         nz0)
        for i in range(n_veh):
            me = _U(i + 1) * _BLOCK
            pme = _U(i) * _PBLOCK if mixed else _U(0)
            nzme = nz0 + _U(i) * _NZ_BLOCK
            # what the vehicle ahead applied during this step, or during the step that began ff steps ago
            front = (acc0 + _U(_ring_back(acc_slot, ff[i], n_acc) * n_veh + i) * _LANES if ff[i] > 0 else
                     me - _BLOCK + _ACC)
            sent = step - ff[i]  # the step whose acceleration arrives now (before t = 0: the history, as it is)
            if beacon[i] > 0 and sent >= 0:
                if sent % beacon[i] == 0:
                    _lanes_link_step(sent, i, degrade[i], keys, nlp_flat, st_flat,
                                     _U(i) * _NPBLOCK if mixed else _U(0), nzme, front)
                front = nzme + _HEARD
            # the law reads what it perceives, in place of the true values (`_lanes_command`), for its loop only
            if headway_noise:
                _lanes_copy(st_flat, nzme + _H_TRUE, st_flat, me + _H)
                _lanes_copy(st_flat, me + _H, st_flat, nzme + _H_SEEN)
            if speed_noise:
                _lanes_copy(st_flat, nzme + _VF_TRUE, st_flat, me - _BLOCK + _V_OLD)
                _lanes_copy(st_flat, me - _BLOCK + _V_OLD, st_flat, nzme + _VF_SEEN)
            if stateful and _is_stateful(law[i]):
                _lanes_law_state(law[i], not started[i], lp_flat, st_flat, me, pme, front, ls_flat,
                                 _U(i * N_LS) * _LANES, dt, speeds_flat, _U(max(line[i], 0) * n_mean) * _LANES,
                                 n_w[i], n_in[i], at[i])
                started[i] = True
                if n_w[i] > 0:
                    n_in[i] = min(n_in[i] + 1, n_w[i])
                    at[i] = at[i] + 1 if at[i] + 1 < n_w[i] else 0
            else:
                _lanes_law(law[i], lp_flat, st_flat, me, pme, front)
            if headway_noise:
                _lanes_copy(st_flat, me + _H, st_flat, nzme + _H_TRUE)
            if speed_noise:
                _lanes_copy(st_flat, me - _BLOCK + _V_OLD, st_flat, nzme + _VF_TRUE)
            mode = modes[i]
            if accel_noise:
                events = _lanes_noisy_actuator(mode, semi_implicit, speed_floor, dt, lp_flat, st_flat, me, pme, za,
                                               _U(i) * _LANES)
            else:
                events = _lanes_actuator(mode, False, semi_implicit, speed_floor, dt, lp_flat, st_flat, me, pme, za,
                                         _U(0))
            if events == 0:
                continue
            s = st[i + 1]
            for ln in range(LANES):  # rare: which lanes, and what happened (in _run_one's order of checks)
                if done[ln]:
                    continue
                stop = False
                diverged = not np.isfinite(s[F_H, ln] + s[F_V, ln] + s[F_A, ln])
                if diverged:  # rare and final: _run_one gives this run's outputs (the lane's summaries took a
                    stop = True  # non-finite step, which _run_one's never do); `_run_lanes` runs it there
                    if ln < n_real:
                        status[runs[ln]] = STATUS_RERUN
                elif s[F_H, ln] <= lp[0, LP_THR, ln]:
                    lane_status[ln], lane_t[ln], lane_n[ln] = STATUS_COLLIDED, t, i
                    lp[0, LP_THR, ln] = -np.inf
                    stop = stop_at_collision
                if stop:  # the vehicles behind i keep their state at t, as in _run_one
                    done[ln] = True
                    n_done += 1
                    parked = True
                    if ln < n_real and not diverged:
                        _lanes_write(st, ln, runs[ln], lane_status[ln], lane_t[ln], lane_n[ln], status, event_time,
                                     event_vehicle, min_headway, min_headway_time, peak_abs_a, min_speed,
                                     max_speed, final_speed, final_headway)
        if nd_max > 0:
            for i in range(n_veh):
                _lanes_copy(ring_flat, _U(slot * n_veh + i) * _LANES, st_flat, _U(i + 1) * _BLOCK + _COMMAND)
        if ff_max > 0:
            for i in range(n_veh):  # on a ring vehicle 0 hears vehicle N-1's acceleration of this step
                _lanes_copy(st_flat, acc0 + _U(acc_slot * n_veh + i) * _LANES, st_flat,
                            _U(n_veh if on_ring and i == 0 else i) * _BLOCK + _ACC)
        if every > 0 and (step + 1) % every == 0:  # a recorded row: the state at t, lane by lane
            row = (step + 1) // every
            for ln in range(n_real):
                if not done[ln]:
                    for i in range(n_veh):
                        rec_H[runs[ln], row, i], rec_v[runs[ln], row, i] = st[i + 1, F_H, ln], st[i + 1, F_V, ln]
    for ln in range(n_real):
        if not done[ln]:
            _lanes_write(st, ln, runs[ln], lane_status[ln], lane_t[ln], lane_n[ln], status, event_time, event_vehicle,
                         min_headway, min_headway_time, peak_abs_a, min_speed, max_speed, final_speed, final_headway)


def _run_lanes(order, chunk_lo, chunk_hi, params, delay_steps, H0, v0, a0, v_lead0, a_lead, dt, semi_implicit,
               speed_floor, threshold, history_initial, on_ring, stop_at_collision, status, event_time, event_vehicle,
               min_headway, min_headway_time, peak_abs_a, min_speed, max_speed, final_speed, final_headway,
               every=0, rec_H=None, rec_v=None):
    """`_run_batch` through the lanes path, the same outputs bit for bit: chunk c is the runs
    order[chunk_lo[c]:chunk_hi[c]] (see `lane_chunks`), a few chunks per thread at a time (`_in_threads`); a run
    the lanes hand back (it diverged) then goes through the scalar loop, which records no rows for it. With
    every > 0 each run's headways and speeds every `every`-th step go into rec_H and rec_v (runs, rows, vehicles)
    as `_lanes_chunk` records them."""
    if every <= 0:
        rec_H = rec_v = np.empty((0, 0, 0))
    outputs = (status, event_time, event_vehicle, min_headway, min_headway_time, peak_abs_a, min_speed, max_speed,
               final_speed, final_headway)
    common = (params, delay_steps, H0, v0, a0, v_lead0, a_lead, dt, semi_implicit, speed_floor, threshold,
              history_initial, on_ring, stop_at_collision)
    # about four pieces per thread, so that a thread with short chunks (runs stopped early) takes more of them
    bounds = np.linspace(0, chunk_lo.shape[0], min(chunk_lo.shape[0], 4 * numba.get_num_threads()) + 1).astype(int)

    def piece(j):
        for c in range(bounds[j], bounds[j + 1]):
            _lanes_chunk(order[chunk_lo[c]:chunk_hi[c]], *common, *outputs, every, rec_H, rec_v)
    _in_threads(piece, bounds.size - 1)
    runs = np.concatenate([order[a:b] for a, b in zip(chunk_lo, chunk_hi)]) if chunk_lo.size else order[:0]
    rerun = runs[status[runs] == STATUS_RERUN]
    if rerun.size:
        _run_runs(rerun, *common, *outputs)


def lane_chunks(params, delay_steps, lanes: int = LANES) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Group runs by their vehicles' (law, nd, ff, mode, link, engage step, law before, mean window) and cut each
    group into chunks of at most `lanes` runs.

    `params` is (runs, vehicles, N_PARAMS) and `delay_steps` (runs, vehicles). Returns (order, lo, hi): chunk c is
    the runs order[lo[c]:hi[c]], which share law, delay steps, feed-forward steps and branch vehicle by vehicle.
    Groups come in order of their rows and the sort is stable, so runs keep their batch order within a group."""
    nd = np.asarray(delay_steps, dtype=np.int64)
    nd = nd.reshape(nd.shape[0], -1)
    params = np.asarray(params).reshape(nd.shape[0], -1, N_PARAMS)
    if not nd.shape[0]:
        empty = np.empty(0, dtype=np.int64)
        return empty, empty, empty
    mode = run_mode(params[:, :, PARAM_TAU], nd)
    key = np.concatenate([nd, mode, params[:, :, PARAM_LAW].astype(np.int64),
                          params[:, :, PARAM_FF_STEPS].astype(np.int64), params[:, :, PARAM_BEACON].astype(np.int64),
                          params[:, :, PARAM_DEGRADE].astype(np.int64), params[:, :, PARAM_ENGAGE].astype(np.int64),
                          params[:, :, PARAM_LAW_BEFORE].astype(np.int64),
                          params[:, :, PARAM_MEAN_STEPS].astype(np.int64)], axis=1)
    _, group = np.unique(key, axis=0, return_inverse=True)
    group = group.reshape(-1)
    order = np.argsort(group, kind="stable").astype(np.int64)
    new_group = np.r_[True, np.diff(group[order]) != 0]
    starts = np.flatnonzero(new_group)
    ends = np.r_[starts[1:], order.size].astype(np.int64)
    lo = [np.arange(s, e, lanes, dtype=np.int64) for s, e in zip(starts, ends)]
    hi = [np.minimum(x + lanes, e) for x, e in zip(lo, ends)]
    return order, np.concatenate(lo), np.concatenate(hi)


def _run_trajectory(params, delay_steps, H0, v0, a0, v_lead0, a_lead, dt, semi_implicit, speed_floor, threshold,
                    history_initial, on_ring, stop_at_collision, every, D, out_H, out_v, out_a, out_x, out_v_lead,
                    out_x_lead, summary):
    """One run; record H, v, a and the position x of every follower (vehicle length D; on a ring unwrapped,
    as `_run_one` records it) and the leader's speed and position (x_lead(0) = 0) every `every` steps, t = 0 first,
    through the same `_run_one` as the batch, which stops at the first collision when `stop_at_collision` is set
    (as the batch does) and at a divergence always. summary (7, N) receives the batch's per-vehicle summaries
    (min H, its time, peak |a|, min v, max v, final v, final H), up to and including the step of the stop when the
    run stopped. Returns (rows written, status, event time, 0-based event vehicle) as `_run_one` (-1.0, -1 if no
    event).

    Rows written: all of them (a_lead.size // every + 1) for a run to the end; for a run that stopped in the step
    from t to t + dt, the rows up to and including t's (the state at the stop is in the summaries, not a row:
    `_run_one` stops inside the step, vehicles behind the stopping one not advanced). A collision in the initial
    state stops before any step: its one row is the initial state (H0, v0, a0 as the acceleration)."""
    H, v = H0.copy(), v0.copy()
    stats = np.empty((5, H0.shape[0]))
    status, t, n = _run_one(params, delay_steps, H, v, a0.copy(), v_lead0, a_lead, dt, semi_implicit, speed_floor,
                            threshold, history_initial, on_ring, stop_at_collision, stats, every, D, out_H, out_v,
                            out_a, out_x, out_v_lead, out_x_lead)
    summary[:5, :] = stats
    summary[5, :] = v
    summary[6, :] = H
    rows = a_lead.shape[0] // every + 1
    if status == STATUS_DIVERGED or (status == STATUS_COLLIDED and stop_at_collision):
        stopped_step = int(np.round(t / dt)) - 1  # the step that began at stopped_step * dt; -1: the initial state
        if stopped_step < 0:  # the initial state, recorded by a run of no steps that does not stop
            _run_one(params, delay_steps, H0.copy(), v0.copy(), a0.copy(), v_lead0, a_lead[:0], dt, semi_implicit,
                     speed_floor, threshold, history_initial, on_ring, False, np.empty_like(stats), 1, D, out_H, out_v,
                     out_a, out_x, out_v_lead, out_x_lead)
            out_a[0, :] = a0
            rows = 1
        else:
            rows = stopped_step // every + 1
    return rows, status, t, n


numba.config.CACHE_DIR = _previous_cache_dir  # the locators above are fixed; leave numba's setting as it was
