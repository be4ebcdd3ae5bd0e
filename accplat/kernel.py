"""The numba platoon kernel: forward Euler at a fixed update time, for both of the paper's models.

One step function (`_step`) serves both models: the simple model (Eqs. 2.1-2.3) is the general model
(Eqs. 5.1-5.2) with tau = t_d = xi = 0. Two loops drive it: `_run_batch` (summaries of many parameter
sets, `prange` across independent runs, never across vehicles) and `_run_trajectory` (full, decimated
time series of one run). Nothing here allocates inside a time loop, touches a Python object, or does I/O:
the public wrappers in `accplat.simulate` validate, cast and allocate.

State of vehicle n (1-based in the paper, 0-based here) at step t:
    H[n]  headway H_n = x_{n-1} - x_n - D (Eq. 4.14).  We integrate H itself, dH_n/dt = v_{n-1} - v_n,
          rather than positions. In exact arithmetic this is the same Euler scheme; in floating point it
          keeps round-off relative to H, so a follower creeping towards H = 0 behind a stopped leader is not
          pushed below 0 by the ~1e-13 m cancellation error of subtracting two positions of ~1 km.
    v[n]  speed;   a[n]  actual acceleration (a state variable only when tau > 0).
The leader (n = 0 in the paper) is its speed v_lead, driven by a per-step acceleration array.

Per-run parameter columns (PARAM_* indices into the float parameter matrix):
    alpha, k, h, a_max, v_max, tau, xi      (t_d enters as an integer number of steps, `delay_steps`)
Shared options (same for the whole batch; modelling choices the paper leaves open, see NOTES.md):
    semi_implicit   False: explicit Euler, x and v advance with the values at t (default, "explicit").
                    True: v advances first and H uses the new speeds ("semi_implicit").
    speed_floor     True: a speed that would go negative is set to 0 (a vehicle stops, it never reverses).
    threshold       collision when H_n <= threshold (Eq. 3.1 with the paper's threshold 0).
    history_initial False: the delayed command is 0 before t = 0 (equilibrium history, "zero").
                    True: it is the command computed from the initial state ("initial").
"""

import numpy as np
from numba import njit, prange

# Bump when the numerics change in a way that changes numbers (part of every result's cache key).
KERNEL_VERSION = "1"

PARAM_ALPHA, PARAM_K, PARAM_H, PARAM_A_MAX, PARAM_V_MAX, PARAM_TAU, PARAM_XI = range(7)
N_PARAMS = 7

# Collision / failure status codes of a run.
STATUS_OK, STATUS_COLLIDED, STATUS_DIVERGED = 0, 1, 2

# One place for numba flags. No fastmath: it would let LLVM assume no NaN/inf, and the divergence
# check below relies on them.
JIT = dict(cache=True, nogil=True, error_model="numpy")


@njit(**JIT)
def _clip(x, lo, hi):
    return min(max(x, lo), hi)


@njit(**JIT)
def _commands(H, v, a, v_lead, ring, step, p, delay_steps, a_next):
    """Compute every follower's acceleration from the state at `step` (all before any update).

    Writes the acceleration used for this step's kinematics into `a` (for tau = 0, where it is not a
    state) and the acceleration at step + 1 into `a_next`. Eq. numbers are the paper's.
    """
    alpha, k, h = p[PARAM_ALPHA], p[PARAM_K], p[PARAM_H]
    a_max, v_max, tau, xi = p[PARAM_A_MAX], p[PARAM_V_MAX], p[PARAM_TAU], p[PARAM_XI]
    n_ring = ring.shape[0]  # delay_steps + 1
    write = step % n_ring
    read = (step + 1) % n_ring  # the slot written delay_steps steps ago, i.e. a_d(t - t_d)
    for n in range(H.shape[0]):
        v_front = v_lead if n == 0 else v[n - 1]
        v_op = _clip(H[n] / h, 0.0, v_max)  # Eq. 2.3
        A = alpha * (v_op - v[n]) + k * (v_front - v[n])  # Eq. 2.2
        if tau == 0.0 and delay_steps == 0:
            # a = clip(A - xi a): solved exactly, a = clip(A / (1 + xi)). xi = 0: Eq. 2.1.
            a[n] = _clip(A / (1.0 + xi), -a_max, a_max)
            a_next[n] = a[n]
            continue
        if tau == 0.0:
            a[n] = ring[read, n]  # Eq. 5.1 with tau = 0: a_n(t) = a_dn(t - t_d)
        ring[write, n] = _clip(A - xi * a[n], -a_max, a_max)  # Eq. 5.2
        if tau == 0.0:
            a_next[n] = a[n]
        else:
            # Eq. 5.1, forward Euler: tau da/dt = a_d(t - t_d) - a.
            # dt is stored after the model parameters, at p[N_PARAMS].
            a_next[n] = a[n] + (ring[read, n] - a[n]) * (p[N_PARAMS] / tau)


@njit(**JIT)
def _kinematics(H, v, a, a_next, v_lead, a_lead, dt, semi_implicit, speed_floor):
    """Advance headways, speeds and accelerations by one step; return the leader's new speed."""
    n = H.shape[0]
    if semi_implicit:
        new_lead = v_lead + a_lead * dt
        if speed_floor and new_lead < 0.0:
            new_lead = 0.0
        for i in range(n):
            v_i = v[i] + a[i] * dt
            if speed_floor and v_i < 0.0:
                v_i = 0.0
            v[i] = v_i
        H[0] += (new_lead - v[0]) * dt
        for i in range(1, n):
            H[i] += (v[i - 1] - v[i]) * dt
    else:
        H[0] += (v_lead - v[0]) * dt
        for i in range(1, n):
            H[i] += (v[i - 1] - v[i]) * dt
        new_lead = v_lead + a_lead * dt
        if speed_floor and new_lead < 0.0:
            new_lead = 0.0
        for i in range(n):
            v_i = v[i] + a[i] * dt
            if speed_floor and v_i < 0.0:
                v_i = 0.0
            v[i] = v_i
    for i in range(n):
        a[i] = a_next[i]
    return new_lead


@njit(**JIT)
def _init_ring(H, v, a, v_lead, ring, p, delay_steps, history_initial, a_next):
    """Fill the delay line before t = 0: zeros (equilibrium) or the command of the initial state."""
    ring[:, :] = 0.0
    if history_initial and delay_steps > 0:
        a_save = a.copy()
        _commands(H, v, a, v_lead, ring, 0, p, delay_steps, a_next)
        for j in range(ring.shape[0]):
            ring[j, :] = ring[0, :]
        a[:] = a_save


@njit(parallel=True, **JIT)
def _run_batch(params, delay_steps, H0, v0, a0, v_lead0, a_lead, dt, semi_implicit, speed_floor,
               threshold, history_initial, stop_at_collision,
               status, event_time, event_vehicle, min_headway, min_headway_time, peak_abs_a,
               min_speed, max_speed, final_speed, final_headway):
    """Run R independent platoons; write per-run and per-vehicle summaries into the output arrays.

    event_time / event_vehicle: first collision (or divergence) time and 0-based vehicle, -1 if none.
    """
    n_runs, n_veh = H0.shape
    n_steps = a_lead.shape[0]
    for r in prange(n_runs):
        p = np.empty(N_PARAMS + 1)
        p[:N_PARAMS] = params[r]
        p[N_PARAMS] = dt
        nd = delay_steps[r]
        H = H0[r].copy()
        v = v0[r].copy()
        a = a0[r].copy()
        a_next = np.empty(n_veh)
        ring = np.empty((nd + 1, n_veh))
        v_lead = v_lead0[r]
        _init_ring(H, v, a, v_lead, ring, p, nd, history_initial, a_next)
        status[r] = STATUS_OK
        event_time[r] = -1.0
        event_vehicle[r] = -1
        for i in range(n_veh):
            min_headway[r, i] = H[i]
            min_headway_time[r, i] = 0.0
            peak_abs_a[r, i] = abs(a[i])
            min_speed[r, i] = v[i]
            max_speed[r, i] = v[i]
            if H[i] <= threshold and status[r] == STATUS_OK:
                status[r] = STATUS_COLLIDED
                event_time[r] = 0.0
                event_vehicle[r] = i
        if status[r] != STATUS_OK and stop_at_collision:
            final_speed[r, :] = v
            final_headway[r, :] = H
            continue
        for step in range(n_steps):
            _commands(H, v, a, v_lead, ring, step, p, nd, a_next)
            for i in range(n_veh):
                if abs(a[i]) > peak_abs_a[r, i]:
                    peak_abs_a[r, i] = abs(a[i])
            v_lead = _kinematics(H, v, a, a_next, v_lead, a_lead[step], dt, semi_implicit, speed_floor)
            t = (step + 1) * dt
            stop = False
            for i in range(n_veh):
                if not (np.isfinite(H[i]) and np.isfinite(v[i]) and np.isfinite(a[i])):
                    status[r] = STATUS_DIVERGED
                    event_time[r] = t
                    event_vehicle[r] = i
                    stop = True
                    break
                if H[i] < min_headway[r, i]:
                    min_headway[r, i] = H[i]
                    min_headway_time[r, i] = t
                if v[i] < min_speed[r, i]:
                    min_speed[r, i] = v[i]
                if v[i] > max_speed[r, i]:
                    max_speed[r, i] = v[i]
                if H[i] <= threshold and status[r] == STATUS_OK:
                    status[r] = STATUS_COLLIDED
                    event_time[r] = t
                    event_vehicle[r] = i
                    if stop_at_collision:
                        stop = True
            if stop:
                break
        final_speed[r, :] = v
        final_headway[r, :] = H


@njit(**JIT)
def _run_trajectory(params, delay_steps, H0, v0, a0, v_lead0, a_lead, dt, semi_implicit, speed_floor,
                    history_initial, every, out_H, out_v, out_a, out_v_lead, out_x_lead):
    """One run; record H, v, a of every follower and the leader's speed and position (x_lead(0) = 0)
    every `every` steps, t = 0 first. Followers' positions follow from H (Eq. 4.14)."""
    n_veh = H0.shape[0]
    n_steps = a_lead.shape[0]
    p = np.empty(N_PARAMS + 1)
    p[:N_PARAMS] = params
    p[N_PARAMS] = dt  # see `_commands`
    H = H0.copy()
    v = v0.copy()
    a = a0.copy()
    a_next = np.empty(n_veh)
    ring = np.empty((delay_steps + 1, n_veh))
    v_lead = v_lead0
    x_lead = 0.0
    _init_ring(H, v, a, v_lead, ring, p, delay_steps, history_initial, a_next)
    row = 0
    for step in range(n_steps + 1):
        _commands(H, v, a, v_lead, ring, step, p, delay_steps, a_next)
        if step % every == 0:
            # Record the state at t = step * dt, with the acceleration acting during [t, t + dt).
            out_H[row, :] = H
            out_v[row, :] = v
            out_a[row, :] = a
            out_v_lead[row] = v_lead
            out_x_lead[row] = x_lead
            row += 1
        if step < n_steps:
            old_lead = v_lead
            v_lead = _kinematics(H, v, a, a_next, v_lead, a_lead[step], dt, semi_implicit, speed_floor)
            x_lead += (v_lead if semi_implicit else old_lead) * dt
    return row
