"""A slow, obviously correct platoon in plain Python, written from the paper's equations for comparison.

Positions, not headways, are the state here (x_n, with H_n = x_{n-1} - x_n - D), so it also checks that the
kernel's headway formulation is the same scheme. Forward Euler; the delay line is a plain list.
"""



def clip(x, lo, hi):
    return min(max(x, lo), hi)


def simulate(alpha, k, h, a_max, v_max, tau, td_steps, xi, x0, v0, a0, x_lead0, v_lead0, a_lead, dt,
             semi_implicit=False, speed_floor=True, D=5.0, b_max=None):
    """Returns lists per step (t = 0 first) of H, v, a for every follower.

    alpha, k, h, a_max, b_max, tau, td_steps and xi are each one number for the whole platoon or a list with one
    value per follower (a mixed platoon). The command is clipped to [-b_max, a_max] (Eqs. 2.1, 5.2); b_max None
    means b_max = a_max, the paper's symmetric limit."""
    n = len(x0)

    def per_vehicle(p):
        """One value per follower."""
        return list(p) if isinstance(p, (list, tuple)) else [p] * n

    alpha, k, h, a_max, tau, td_steps, xi = map(per_vehicle, (alpha, k, h, a_max, tau, td_steps, xi))
    b_max = a_max if b_max is None else per_vehicle(b_max)
    x, v, a = list(x0), list(v0), list(a0)
    xl, vl = x_lead0, v_lead0
    history = [[0.0] * td_steps[i] for i in range(n)]  # vehicle i's a_d at t - t_d ... t - dt, zeros before t = 0
    out_H, out_v, out_a = [], [], []
    for step in range(len(a_lead) + 1):
        front_x = [xl] + x[:-1]
        front_v = [vl] + v[:-1]
        H = [front_x[i] - x[i] - D for i in range(n)]
        A = [alpha[i] * (clip(H[i] / h[i], 0.0, v_max) - v[i]) + k[i] * (front_v[i] - v[i]) for i in range(n)]  # 2.2
        a_new = list(a)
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
