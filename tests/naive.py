"""A slow, obviously correct platoon in plain Python, written from the paper's equations for comparison.

Positions, not headways, are the state here (x_n, with H_n = x_{n-1} - x_n - D), so it also checks that the
kernel's headway formulation is the same scheme. Forward Euler; the delay line is a plain list.
"""



def clip(x, lo, hi):
    return min(max(x, lo), hi)


def simulate(alpha, k, h, a_max, v_max, tau, td_steps, xi, x0, v0, a0, x_lead0, v_lead0, a_lead, dt,
             semi_implicit=False, speed_floor=True, D=5.0):
    """Returns lists per step (t = 0 first) of H, v, a for every follower."""
    n = len(x0)
    x, v, a = list(x0), list(v0), list(a0)
    xl, vl = x_lead0, v_lead0
    history = [[0.0] * n for _ in range(td_steps)]  # a_d at t - t_d ... t - dt, zeros before t = 0
    out_H, out_v, out_a = [], [], []
    for step in range(len(a_lead) + 1):
        front_x = [xl] + x[:-1]
        front_v = [vl] + v[:-1]
        H = [front_x[i] - x[i] - D for i in range(n)]
        A = [alpha * (clip(H[i] / h, 0.0, v_max) - v[i]) + k * (front_v[i] - v[i]) for i in range(n)]  # Eq. 2.2
        if tau == 0 and td_steps == 0:
            a = [clip(A[i] / (1 + xi), -a_max, a_max) for i in range(n)]  # a = clip(A - xi a)
            a_d = a
        else:
            if tau == 0:
                a = list(history[0]) if td_steps else a
            a_d = [clip(A[i] - xi * a[i], -a_max, a_max) for i in range(n)]  # Eq. 5.2
        history.append(a_d)
        delayed = history.pop(0) if td_steps else a_d  # a_d(t - t_d)
        if tau == 0:
            a_new = list(history[0]) if td_steps else a
        else:
            a_new = [a[i] + dt / tau * (delayed[i] - a[i]) for i in range(n)]  # Eq. 5.1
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
