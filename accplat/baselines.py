"""Hand-written reference implementations of the kernel's numerics, for benchmarks and cross-checks.

What a researcher would write without numba: the same model and the same numerics as `accplat.kernel`
(forward Euler at a fixed update time, headways integrated as dH_n/dt = v_{n-1} - v_n, speeds floored at 0,
a delay ring buffer of t_d/dt steps holding zeros before t = 0), with the operations in the kernel's order
(commands from the state at t, then the kinematics; see `kernel._run_one`), so the results agree with the kernel
to round-off:

    simple model (tau = t_d = 0):  a_n = clip(A_n / (1 + xi), -a_max, a_max)           (Eq. 2.1, xi = 0)
    general model:                 a_dn(t) = clip(A_n(t) - xi a_n(t), -a_max, a_max)   (Eq. 5.2)
                                   tau > 0:  a_n += (a_dn(t - t_d) - a_n) dt / tau     (Eq. 5.1, Euler)
                                   tau = 0:  a_n(t) = a_dn(t - t_d)
    with A_n = alpha (V_op(H_n) - v_n) + k (v_{n-1} - v_n),  V_op(H) = clip(H / h, 0, v_max)  (Eqs. 2.2-2.3)

* `numpy_platoons`: NumPy, vectorised across vehicles and platoons, a Python loop over time.
* `python_platoon`: one platoon in plain Python floats and lists, loops over time and vehicles.

Only the kernel's defaults are mirrored: explicit update order (semi-implicit is offered as an option too),
a zero delay history ("zero"), and the speed floor (on by default, as in `Numerics`), for Davis's law only: these
are independent re-implementations by design (the benchmark's plain references), so they write the law out again
rather than call accplat.laws.davis. Parameter rows are the kernel's (`kernel.PARAM_*`, davis's coefficients
alpha, k, 1/h, v_max from `kernel.PARAM_C0`); a row of another law is refused.

Both return the final state (H, v, a and the leader's speed after the last step) and, with `record=True`,
the trajectories in the layout of `accplat.simulate.run_trajectory` (every step, t = 0 first; the
acceleration recorded at step t is the one acting during [t, t + dt), so the commands are also evaluated
once at the final step for the recorded rows, exactly as `kernel._run_trajectory` does).
"""

from __future__ import annotations

import numpy as np

from .kernel import N_PARAMS, PARAM_A_MAX, PARAM_C0, PARAM_LAW, PARAM_TAU, PARAM_XI
from .laws import LAW_ID

PARAM_ALPHA, PARAM_K, PARAM_INV_H, PARAM_V_MAX = PARAM_C0, PARAM_C0 + 1, PARAM_C0 + 2, PARAM_C0 + 3


def _davis_only(params: np.ndarray) -> None:
    """Refuse parameter rows of another law than davis."""
    if np.any(params[..., PARAM_LAW] != LAW_ID["davis"]):
        raise ValueError("the baselines implement Davis's law only")


def numpy_platoons(params, delay_steps, H0, v0, a0, v_lead0, a_lead, dt, *, record: bool = False,
                   semi_implicit: bool = False, speed_floor: bool = True) -> dict:
    """R platoons of N followers behind leaders driven by one acceleration array a_lead (S,).

    params (R, 7), delay_steps (R,) int, H0 / v0 / a0 (R, N), v_lead0 (R,). Returns dict(H, v, a) (R, N)
    and v_lead (R,) after S steps; with record=True also H_t, v_t, a_t (S + 1, R, N) and v_lead_t (S + 1, R).
    """
    params = np.asarray(params, dtype=np.float64).reshape(-1, N_PARAMS)
    _davis_only(params)
    R = params.shape[0]
    nd = np.asarray(delay_steps, dtype=np.int64).reshape(R)
    H = np.array(H0, dtype=np.float64).reshape(R, -1)
    v = np.array(v0, dtype=np.float64).reshape(R, -1)
    a = np.array(a0, dtype=np.float64).reshape(R, -1)
    N = H.shape[1]
    v_lead = np.array(v_lead0, dtype=np.float64).reshape(R)
    a_lead = np.asarray(a_lead, dtype=np.float64)
    S = a_lead.shape[0]
    dt = float(dt)

    col = lambda j: params[:, j:j + 1].copy()  # noqa: E731 - (R, 1), broadcasts across vehicles
    alpha, k, inv_h = col(PARAM_ALPHA), col(PARAM_K), col(PARAM_INV_H)
    a_max, v_max, tau, xi = col(PARAM_A_MAX), col(PARAM_V_MAX), col(PARAM_TAU), col(PARAM_XI)
    neg_a_max, one_plus_xi = -a_max, 1.0 + xi
    # Per-run branch of the command step, as masks (R, 1): instantaneous (simple / xi only), pure delay, lag.
    inst = (tau == 0.0) & (nd[:, None] == 0)
    pure_delay = (tau == 0.0) & ~inst
    lag = tau != 0.0
    all_inst, all_lag, all_delay = bool(inst.all()), bool(lag.all()), bool(pure_delay.all())
    dt_over_tau = np.where(lag, dt / np.where(lag, tau, 1.0), 0.0)  # the kernel's p[N_PARAMS] / tau

    # Delay ring: slot `step % (nd + 1)` is written at `step`; slot `(step + 1) % (nd + 1)` holds a_d(t - t_d).
    n_ring = nd + 1
    uniform = bool((nd == nd[0]).all()) if R else True
    ring = None if all_inst else np.zeros((int(n_ring.max()), R, N))
    rows = np.arange(R)

    front = np.empty((R, N))
    a_next = np.empty((R, N))
    if record:
        H_t, v_t, a_t = np.empty((S + 1, R, N)), np.empty((S + 1, R, N)), np.empty((S + 1, R, N))
        v_lead_t = np.empty((S + 1, R))

    for step in range(S + 1 if record else S):
        # ---- commands: everything from the state at `step`, before any update ----
        front[:, 0] = v_lead
        front[:, 1:] = v[:, :-1]
        v_op = np.minimum(np.maximum(H * inv_h, 0.0), v_max)  # Eq. 2.3
        A = alpha * (v_op - v) + k * (front - v)  # Eq. 2.2
        if all_inst:
            a = np.minimum(np.maximum(A / one_plus_xi, neg_a_max), a_max)
            a_next = a
        else:
            if uniform:
                write, read = step % int(n_ring[0]), (step + 1) % int(n_ring[0])
                delayed = ring[read]
            else:
                write, read = step % n_ring, (step + 1) % n_ring
                delayed = ring[read, rows]
            if not all_lag:
                a = np.where(pure_delay, delayed, a)  # Eq. 5.1 with tau = 0 (copy: `delayed` is a view)
            a_d = np.minimum(np.maximum(A - xi * a, neg_a_max), a_max)  # Eq. 5.2
            if uniform:
                ring[write] = a_d
                delayed = ring[read]  # nd = 0: read == write, the command just written
            else:
                ring[write, rows] = a_d
                delayed = ring[read, rows]
            if all_lag:
                a_next = a + (delayed - a) * dt_over_tau  # Eq. 5.1, forward Euler
            elif all_delay:
                a_next = a
            else:
                a_inst = np.minimum(np.maximum(A / one_plus_xi, neg_a_max), a_max)
                a = np.where(inst, a_inst, a)
                a_next = np.where(lag, a + (delayed - a) * dt_over_tau, a)
        if record:
            H_t[step], v_t[step], a_t[step], v_lead_t[step] = H, v, a, v_lead
        if step == S:
            break
        # ---- kinematics ----
        if semi_implicit:
            v_lead = v_lead + a_lead[step] * dt
            if speed_floor:
                v_lead = np.maximum(v_lead, 0.0)
            v = v + a * dt
            if speed_floor:
                v = np.maximum(v, 0.0)
            front[:, 0] = v_lead
            front[:, 1:] = v[:, :-1]
            H = H + (front - v) * dt
        else:
            H = H + (front - v) * dt
            v_lead = v_lead + a_lead[step] * dt
            v = v + a * dt
            if speed_floor:
                v_lead = np.maximum(v_lead, 0.0)
                v = np.maximum(v, 0.0)
        a = a_next

    out = dict(H=H, v=v, a=a, v_lead=v_lead)
    if record:
        out.update(H_t=H_t, v_t=v_t, a_t=a_t, v_lead_t=v_lead_t)
    return out


def _clip(x, lo, hi):
    """x limited to [lo, hi]."""
    return min(max(x, lo), hi)


def python_platoon(params, delay_steps, H0, v0, a0, v_lead0, a_lead, dt, *, record: bool = False,
                   semi_implicit: bool = False, speed_floor: bool = True) -> dict:
    """One platoon in plain Python: params (7,), delay_steps int, H0 / v0 / a0 (N,), v_lead0 float, a_lead (S,).

    Returns dict(H, v, a) as lists (N) and v_lead after S steps; with record=True also H_t, v_t, a_t
    (lists of S + 1 lists of N) and v_lead_t (S + 1).
    """
    _davis_only(np.asarray(params))
    p = [float(x) for x in params]
    alpha, k, inv_h = p[PARAM_ALPHA], p[PARAM_K], p[PARAM_INV_H]
    a_max, v_max, tau, xi = p[PARAM_A_MAX], p[PARAM_V_MAX], p[PARAM_TAU], p[PARAM_XI]
    nd = int(delay_steps)
    H, v, a = [float(x) for x in H0], [float(x) for x in v0], [float(x) for x in a0]
    n = len(H)
    v_lead = float(v_lead0)
    a_lead = [float(x) for x in a_lead]
    S = len(a_lead)
    dt = float(dt)
    dt_over_tau = dt / tau if tau != 0.0 else 0.0
    n_ring = nd + 1
    ring = [[0.0] * n for _ in range(n_ring)]
    a_next = [0.0] * n
    H_t, v_t, a_t, v_lead_t = [], [], [], []

    for step in range(S + 1 if record else S):
        # commands
        write = step % n_ring
        read = (step + 1) % n_ring
        ring_w, ring_r = ring[write], ring[read]
        for i in range(n):
            v_front = v_lead if i == 0 else v[i - 1]
            v_op = _clip(H[i] * inv_h, 0.0, v_max)  # Eq. 2.3
            A = alpha * (v_op - v[i]) + k * (v_front - v[i])  # Eq. 2.2
            if tau == 0.0 and nd == 0:
                a[i] = _clip(A / (1.0 + xi), -a_max, a_max)
                a_next[i] = a[i]
                continue
            if tau == 0.0:
                a[i] = ring_r[i]
            ring_w[i] = _clip(A - xi * a[i], -a_max, a_max)  # Eq. 5.2
            if tau == 0.0:
                a_next[i] = a[i]
            else:
                a_next[i] = a[i] + (ring_r[i] - a[i]) * dt_over_tau  # Eq. 5.1
        if record:
            H_t.append(list(H))
            v_t.append(list(v))
            a_t.append(list(a))
            v_lead_t.append(v_lead)
        if step == S:
            break
        # kinematics
        new_lead = v_lead + a_lead[step] * dt
        if speed_floor and new_lead < 0.0:
            new_lead = 0.0
        old_v = list(v)
        for i in range(n):
            v_i = v[i] + a[i] * dt
            if speed_floor and v_i < 0.0:
                v_i = 0.0
            v[i] = v_i
        # explicit: headways advance with the speeds at t; semi-implicit: with the new speeds
        front = [new_lead] + v[:-1] if semi_implicit else [v_lead] + old_v[:-1]
        own = v if semi_implicit else old_v
        for i in range(n):
            H[i] += (front[i] - own[i]) * dt
        v_lead = new_lead
        a, a_next = a_next, a

    out = dict(H=H, v=v, a=a, v_lead=v_lead)
    if record:
        out.update(H_t=H_t, v_t=v_t, a_t=a_t, v_lead_t=v_lead_t)
    return out
