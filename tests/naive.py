"""A slow, obviously correct platoon in plain Python, written from the paper's equations for comparison.

Positions, not headways, are the state here (x_n, with H_n = x_{n-1} - x_n - D), so it also checks that the
kernel's headway formulation is the same scheme. Forward Euler; the delay line is a plain list. The control laws
other than Davis's are written out again below from their sources (not imported from accplat.laws), as plain
functions A(H, v, v_front, a_front).
"""

import math


def idm(a=0.73, b=1.67, v0=120 / 3.6, T=1.6, s0=2.0, delta=4.0):
    """Treiber, Hennecke and Helbing (2000), Eqs. (4)-(5), with the gap H and the approaching rate v - v_front."""
    def A(H, v, v_front, a_front):
        s_star = s0 + max(0.0, v * T + v * (v - v_front) / (2 * math.sqrt(a * b)))
        return a * (1 - (v / v0) ** delta - (s_star / H) ** 2)
    return A


def ovm(a=2.0, V1=6.75, V2=7.91, C1=0.13, C2=1.57):
    """Bando et al. (1995) with Helbing and Tilch's V of the gap."""
    return lambda H, v, v_front, a_front: a * (V1 + V2 * math.tanh(C1 * H - C2) - v)


def cacc(alpha, k, h, v_max, kappa):
    """Davis's law plus kappa times the predecessor's (received) acceleration."""
    return lambda H, v, v_front, a_front: (alpha * (clip(H / h, 0.0, v_max) - v) + k * (v_front - v)
                                           + kappa * a_front)



def linear_acc(k1=0.23, k2=0.07, eta=2.0, h=1.0):
    """Milanes and Shladover (2014), Eq. 1: the gap's error from eta + h v and the relative speed."""
    return lambda H, v, v_front, a_front: k1 * (H - eta - h * v) + k2 * (v_front - v)


def follower_stopper(U=15.0, dx1_0=4.5, dx2_0=5.25, dx3_0=6.0, d1=1.5, d2=1.0, d3=0.5, t_v=0.1):
    """Stern et al. (2018), Sec. 3.2: the commanded speed from the three curves dx_j = dx_j^0 + dv_-^2 / (2 d_j),
    tracked as (v_cmd - v) / t_v."""
    def A(H, v, v_front, a_front):
        dv = min(v_front - v, 0.0)
        dx1, dx2, dx3 = (x0 + dv ** 2 / (2 * d) for x0, d in ((dx1_0, d1), (dx2_0, d2), (dx3_0, d3)))
        w = min(max(v_front, 0.0), U)
        if H <= dx1:
            v_cmd = 0.0
        elif H <= dx2:
            v_cmd = w * (H - dx1) / (dx2 - dx1)
        elif H <= dx3:
            v_cmd = w + (U - w) * (H - dx2) / (dx3 - dx2)
        else:
            v_cmd = U
        return (v_cmd - v) / t_v
    return A


class PISaturation:
    """Stern et al. (2018), Sec. 3.3, as a stateful law: called once per step with the step's inputs. U is the mean
    of the own speed over the last W_U / dt calls (those there are since the first call); v_cmd follows the paper's
    update v_cmd <- beta (alpha v_target + (1 - alpha) v_lead) + (1 - beta) v_cmd at the sample period t_s, carried
    over dt as the factor (1 - beta)^(dt / t_s) on the old v_cmd; the speed tracked as (v_cmd - v) / t_v. v_cmd
    starts at the own speed the first time the law is called."""

    def __init__(self, dt, g_l=7.0, g_u=30.0, v_catch=1.0, gamma=2.0, dx_s0=4.0, W_U=38.0, t_s=0.1, t_v=0.1):
        self.dt, self.g_l, self.g_u, self.v_catch, self.gamma, self.dx_s0 = dt, g_l, g_u, v_catch, gamma, dx_s0
        self.window, self.t_s, self.t_v = max(1, round(W_U / dt)), t_s, t_v
        self.history, self.v_cmd = [], None

    def __call__(self, H, v, v_front, a_front):
        if self.v_cmd is None:
            self.v_cmd = v
        self.history = (self.history + [v])[-self.window:]
        U = math.fsum(self.history) / len(self.history)
        v_target = U + self.v_catch * min(max((H - self.g_l) / (self.g_u - self.g_l), 0.0), 1.0)
        alpha = min(max((H - max(2.0 * (v_front - v), self.dx_s0)) / self.gamma, 0.0), 1.0)
        beta = 1.0 - 0.5 * alpha
        if self.dt == self.t_s:  # the paper's update as printed
            self.v_cmd = beta * (alpha * v_target + (1 - alpha) * v_front) + (1 - beta) * self.v_cmd
        else:
            x = alpha * v_target + (1 - alpha) * v_front
            self.v_cmd = x + (self.v_cmd - x) * (1 - beta) ** (self.dt / self.t_s)
        return (self.v_cmd - v) / self.t_v


def clip(x, lo, hi):
    return min(max(x, lo), hi)


def simulate(alpha, k, h, a_max, v_max, tau, td_steps, xi, x0, v0, a0, x_lead0, v_lead0, a_lead, dt,
             semi_implicit=False, speed_floor=True, D=5.0, b_max=None, law=None, ff_steps=0, history_initial=False,
             ring_length=None, engage=None, law_before=None):
    """Returns lists per step (t = 0 first) of H, v, a for every follower.

    alpha, k, h, a_max, b_max, tau, td_steps and xi are each one number for the whole platoon or a list with one
    value per follower (a mixed platoon). The command is clipped to [-b_max, a_max] (Eqs. 2.1, 5.2); b_max None
    means b_max = a_max, the paper's symmetric limit. `law`: None for Davis's (Eq. 2.2), else a function
    A(H, v, v_front, a_front) (above), or a list of them per follower; a_front is what the vehicle ahead applied
    during the step `ff_steps` before (the leader's a_lead; 0 before t = 0). history_initial: the delay line
    before t = 0 holds the clipped command of the initial state (A - xi a(0), with a_front the predecessor's a(0),
    0 for the leader's) instead of zeros.

    ring_length: a ring of that circumference instead of the open road (either order): follower 1 follows
    follower N, whose front is at x_N + ring_length; the leader's arguments are then unused. Follower 1 reads what
    follower N applied during the step ff_steps before, or during the previous step when ff_steps = 0 (follower N's
    command of the step comes after follower 1's). With semi_implicit on a ring every speed advances first, then
    every position with the new speeds (SUMO's order).

    engage: per follower, the step from which it runs `law`; before it, `law_before` (a function or a list)."""
    n = len(x0)

    def per_vehicle(p):
        """One value per follower."""
        return list(p) if isinstance(p, (list, tuple)) else [p] * n

    alpha, k, h, a_max, tau, td_steps, xi, ff_steps = map(per_vehicle, (alpha, k, h, a_max, tau, td_steps, xi,
                                                                         ff_steps))
    b_max = a_max if b_max is None else per_vehicle(b_max)
    davis = [lambda H, v, v_front, a_front, i=i: alpha[i] * (clip(H / h[i], 0.0, v_max) - v) +
             k[i] * (v_front - v) for i in range(n)]  # Eq. 2.2
    law = davis if law is None else per_vehicle(law)
    engage = per_vehicle(engage or 0)
    law_before = per_vehicle(law_before) if law_before is not None else law

    def law_at(i, step):
        """Follower i's law in this step."""
        return law[i] if step >= engage[i] else law_before[i]
    x, v, a = list(x0), list(v0), list(a0)
    xl, vl = x_lead0, v_lead0
    applied = []  # per step, the accelerations [leader, follower 1, ...] applied during it
    def fronts():
        """Each follower's vehicle ahead: its position (front bumper, for the headway) and speed."""
        if ring_length is None:
            return [xl] + x[:-1], [vl] + v[:-1]
        return [x[-1] + ring_length] + x[:-1], [v[-1]] + v[:-1]

    if history_initial:
        (front_x, front_v), front_a = fronts(), [0.0] + a[:-1]
        first = [clip(law_at(i, 0)(front_x[i] - x[i] - D, v[i], front_v[i], front_a[i]) - xi[i] * a[i], -b_max[i],
                      a_max[i]) for i in range(n)]
        history = [[first[i]] * td_steps[i] for i in range(n)]
    else:
        history = [[0.0] * td_steps[i] for i in range(n)]  # vehicle i's a_d at t - t_d ... t - dt, zeros before t = 0
    out_H, out_v, out_a = [], [], []
    for step in range(len(a_lead) + 1):
        front_x, front_v = fronts()
        H = [front_x[i] - x[i] - D for i in range(n)]
        a_new = list(a)
        now = [a_lead[step] if step < len(a_lead) else 0.0]  # what each vehicle applies during this step
        A = []
        for i in range(n):
            lag_ff = ff_steps[i]
            if ring_length is not None and i == 0:  # follower N's applied acceleration, a step or ff steps old
                back = max(lag_ff, 1)
                a_front = applied[step - back][n] if step >= back else 0.0
            else:
                a_front = now[i] if lag_ff == 0 else (applied[step - lag_ff][i] if step >= lag_ff else 0.0)
            A.append(law_at(i, step)(H[i], v[i], front_v[i], a_front))
            now.append(a[i] if (tau[i] != 0 or td_steps[i] != 0) else
                       clip(A[i] / (1 + xi[i]), -b_max[i], a_max[i]))
            if tau[i] == 0 and td_steps[i] > 0:
                now[-1] = history[i][0]
        applied.append(now)
        for i in range(n):
            lo, hi = -b_max[i], a_max[i]
            if tau[i] == 0 and td_steps[i] == 0:
                a[i] = clip(A[i] / (1 + xi[i]), lo, hi)  # a = clip(A - xi a), solved
                a_new[i] = a[i]
                continue
            if tau[i] == 0:
                a[i] = history[i][0]  # Eq. 5.1 with tau = 0: a(t) = a_d(t - t_d)
            a_d = clip(A[i] - xi[i] * a[i], lo, hi)  # Eq. 5.2
            history[i].append(a_d)
            delayed = history[i].pop(0)  # a_d(t - t_d); a_d itself when t_d = 0
            if tau[i] == 0:
                a_new[i] = history[i][0]
            else:
                a_new[i] = a[i] + dt / tau[i] * (delayed - a[i])  # Eq. 5.1
        out_H.append(H)
        out_v.append(list(v))
        out_a.append(list(a))
        if step == len(a_lead):
            break
        if semi_implicit:
            vl = max(vl + a_lead[step] * dt, 0.0) if speed_floor else vl + a_lead[step] * dt
            v = [v[i] + a[i] * dt for i in range(n)]
            if speed_floor:
                v = [max(0.0, s) for s in v]
            xl += vl * dt
            x = [x[i] + v[i] * dt for i in range(n)]
        else:
            xl += vl * dt
            x = [x[i] + v[i] * dt for i in range(n)]
            vl = vl + a_lead[step] * dt
            if speed_floor:
                vl = max(vl, 0.0)
            v = [v[i] + a[i] * dt for i in range(n)]
            if speed_floor:
                v = [max(0.0, s) for s in v]
        a = a_new
    return out_H, out_v, out_a


def leader_positions(v_lead0, a_lead, dt, semi_implicit=False, speed_floor=True):
    """x_lead at every step (x_lead(0) = 0), Euler as in `simulate`: explicit uses the speed at t."""
    xs, x, v = [0.0], 0.0, v_lead0
    for a in a_lead:
        new_v = v + a * dt
        if speed_floor:
            new_v = max(new_v, 0.0)
        x += (new_v if semi_implicit else v) * dt
        v = new_v
        xs.append(x)
    return xs
