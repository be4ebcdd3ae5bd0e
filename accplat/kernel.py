"""The numba platoon kernel: forward Euler at a fixed update time, for both of the paper's models.

One fused time loop (`_run_one`) serves both models: the simple model (Eqs. 2.1-2.3) is the general
model (Eqs. 5.1-5.2) with tau = t_d = xi = 0. Two entry points call it: `_run_batch` (summaries of many
parameter sets, `prange` across independent runs, never across vehicles) and `_run_trajectory` (full,
decimated time series of one run), so both see exactly the same numbers. Nothing here allocates inside a
time loop, touches a Python object, or does I/O: the public wrappers in `accplat.simulate` validate, cast
and allocate. (With a helper call per step it ran at 1.1e8 vehicle-steps/s per core; fused, 1.5-1.7e8. Of what is
left, the per-step summaries (min/max speed, peak |a|, NaN check) take about a quarter.)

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
KERNEL_VERSION = "2"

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
def _run_one(p, nd, H, v, a, v_lead, a_lead, dt, semi_implicit, speed_floor, threshold, history_initial,
             stop_at_collision, stats, every, out_H, out_v, out_a, out_v_lead, out_x_lead):
    """Advance one platoon from (H, v, a, v_lead) through the leader's accelerations, in place.

    One fused time loop (no calls, no allocation inside it) serves both models and both entry points:
    summaries go into `stats` (rows: min H, time of min H, peak |a|, min v, max v); when every > 0 the state
    at every `every`-th step (t = 0 first) is also recorded into the out_* arrays. Returns
    (status, event time, 0-based event vehicle).

    Per step, in this order: (1) every follower's command from the state at t (Eqs. 2.2-2.3, 5.2), the
    acceleration acting during [t, t + dt) and, with a lag, a(t + dt) by Euler on Eq. 5.1; (2) the
    kinematics; (3) the checks on the new state.
    """
    alpha, k, a_max, v_max, tau, xi = (p[PARAM_ALPHA], p[PARAM_K], p[PARAM_A_MAX], p[PARAM_V_MAX],
                                       p[PARAM_TAU], p[PARAM_XI])
    inv_h = 1.0 / p[PARAM_H]
    inv_1xi = 1.0 / (1.0 + xi)
    lag = tau > 0.0
    dt_tau = dt / tau if lag else 0.0
    n_veh = H.shape[0]
    n_steps = a_lead.shape[0]
    n_ring = nd + 1
    ring = np.zeros((n_ring, n_veh))  # delay line of commands a_d; zero history = equilibrium
    acting = np.empty(n_veh)  # the acceleration acting during the current step
    if history_initial and nd > 0:
        v_front = v_lead
        for i in range(n_veh):
            A = alpha * (_clip(H[i] * inv_h, 0.0, v_max) - v[i]) + k * (v_front - v[i])
            ring[:, i] = _clip(A - xi * a[i], -a_max, a_max)
            v_front = v[i]
    status, event_t, event_n = STATUS_OK, -1.0, -1
    for i in range(n_veh):
        stats[0, i], stats[1, i], stats[2, i], stats[3, i], stats[4, i] = H[i], 0.0, abs(a[i]), v[i], v[i]
        if H[i] <= threshold and status == STATUS_OK:
            status, event_t, event_n = STATUS_COLLIDED, 0.0, i
    if status != STATUS_OK and stop_at_collision:
        return status, event_t, event_n
    x_lead = 0.0
    row = 0
    for step in range(n_steps + 1):
        write = step % n_ring
        read = (step + 1) % n_ring  # the slot written nd steps ago: a_d(t - t_d); = write when nd = 0
        v_front = v_lead
        for i in range(n_veh):
            v_i = v[i]
            A = alpha * (_clip(H[i] * inv_h, 0.0, v_max) - v_i) + k * (v_front - v_i)  # Eqs. 2.2, 2.3
            v_front = v_i
            if not lag and nd == 0:
                # a = clip(A - xi a) solved exactly: a = clip(A / (1 + xi)); xi = 0 is Eq. 2.1.
                a_i = _clip(A * inv_1xi, -a_max, a_max)
                a[i] = a_i
            elif not lag:
                a_i = ring[read, i]  # Eq. 5.1 with tau = 0: a_n(t) = a_dn(t - t_d)
                ring[write, i] = _clip(A - xi * a_i, -a_max, a_max)  # Eq. 5.2
                a[i] = a_i
            else:
                a_i = a[i]
                ring[write, i] = _clip(A - xi * a_i, -a_max, a_max)  # Eq. 5.2
                a[i] = a_i + (ring[read, i] - a_i) * dt_tau  # Eq. 5.1, Euler: tau da/dt = a_d(t - t_d) - a
            acting[i] = a_i
        if every > 0 and step % every == 0:
            out_H[row, :] = H
            out_v[row, :] = v
            out_a[row, :] = acting
            out_v_lead[row] = v_lead
            out_x_lead[row] = x_lead
            row += 1
        if step == n_steps:
            break
        new_lead = v_lead + a_lead[step] * dt
        if speed_floor and new_lead < 0.0:
            new_lead = 0.0
        v_front = new_lead if semi_implicit else v_lead
        x_lead += v_front * dt
        t = (step + 1) * dt
        for i in range(n_veh):
            v_old = v[i]
            v_new = v_old + acting[i] * dt
            if speed_floor and v_new < 0.0:
                v_new = 0.0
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
            if h_i <= threshold and status == STATUS_OK:
                status, event_t, event_n = STATUS_COLLIDED, t, i
                if stop_at_collision:
                    return status, event_t, event_n
        v_lead = new_lead
    return status, event_t, event_n


@njit(parallel=True, **JIT)
def _run_batch(params, delay_steps, H0, v0, a0, v_lead0, a_lead, dt, semi_implicit, speed_floor,
               threshold, history_initial, stop_at_collision,
               status, event_time, event_vehicle, min_headway, min_headway_time, peak_abs_a,
               min_speed, max_speed, final_speed, final_headway):
    """Run R independent platoons (prange across runs, never across vehicles); write per-run and
    per-vehicle summaries into the output arrays. event_time / event_vehicle: first collision (or
    divergence) time and 0-based vehicle, -1 if none."""
    n_runs, n_veh = H0.shape
    for r in prange(n_runs):
        H = H0[r].copy()
        v = v0[r].copy()
        a = a0[r].copy()
        stats = np.empty((5, n_veh))
        no_rows = np.empty((0, n_veh))
        no_row = np.empty(0)
        st, t, n = _run_one(params[r], delay_steps[r], H, v, a, v_lead0[r], a_lead, dt, semi_implicit, speed_floor,
                            threshold, history_initial, stop_at_collision, stats, 0, no_rows, no_rows, no_rows,
                            no_row, no_row)
        status[r], event_time[r], event_vehicle[r] = st, t, n
        min_headway[r, :] = stats[0]
        min_headway_time[r, :] = stats[1]
        peak_abs_a[r, :] = stats[2]
        min_speed[r, :] = stats[3]
        max_speed[r, :] = stats[4]
        final_speed[r, :] = v
        final_headway[r, :] = H


@njit(**JIT)
def _run_trajectory(params, delay_steps, H0, v0, a0, v_lead0, a_lead, dt, semi_implicit, speed_floor,
                    history_initial, every, out_H, out_v, out_a, out_v_lead, out_x_lead):
    """One run; record H, v, a of every follower and the leader's speed and position (x_lead(0) = 0)
    every `every` steps, t = 0 first, through the same `_run_one` as the batch (no collision stop).
    Followers' positions follow from H (Eq. 4.14). Returns the number of rows written."""
    stats = np.empty((5, H0.shape[0]))
    _run_one(params, delay_steps, H0.copy(), v0.copy(), a0.copy(), v_lead0, a_lead, dt, semi_implicit,
             speed_floor, -np.inf, history_initial, False, stats, every, out_H, out_v, out_a, out_v_lead, out_x_lead)
    return a_lead.shape[0] // every + 1
