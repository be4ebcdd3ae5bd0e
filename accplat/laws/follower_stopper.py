"""follower_stopper: Stern et al.'s FollowerStopper, a speed command from three switching curves, tracked.

R. E. Stern et al., "Dissipation of stop-and-go waves via control of autonomous vehicles: Field experiments",
Transportation Research Part C 89, 205-221 (2018), Sec. 3.2. With the gap dx = H_n, the speed difference
dv = v_{n-1} - v_n and its negative part dv_- = min(dv, 0), three curves of the gap

    dx_j = dx_j^0 + dv_-^2 / (2 d_j),    j = 1, 2, 3,

split the (dv, dx) plane; with the speed it follows v = min(max(v_{n-1}, 0), U), the commanded speed is

    v_cmd = 0                                            dx <= dx_1          (stop)
            v (dx - dx_1) / (dx_2 - dx_1)                dx_1 < dx <= dx_2   (adapt, slower than the leader)
            v + (U - v) (dx - dx_2) / (dx_3 - dx_2)      dx_2 < dx <= dx_3   (adapt, towards U)
            U                                            dx_3 < dx           (free: the desired speed U).

The paper's vehicle tracks v_cmd with its own low-level speed controller, which the paper does not model (FLOW's
implementation of the law returns (v_cmd - v) / dt, the command reached in one step of its simulator). Here the
tracking is first order with a named time t_v, A = (v_cmd - v_n) / t_v, so that the law does not change with dt;
the shared actuator's clip [-b_max, a_max] then applies (docs/laws/follower_stopper.md).
"""

from __future__ import annotations

import numpy as np

from ..parameter import Param

PARAMS = (
    Param("U", "U", "m/s", "FollowerStopper desired speed U", 15.0, gt=0.0, le=1000.0),
    Param("dx1_0", r"\Delta x_1^0", "m", "FollowerStopper stop curve's gap at dv = 0", 4.5, gt=0.0, le=1000.0),
    Param("dx2_0", r"\Delta x_2^0", "m", "FollowerStopper second curve's gap at dv = 0", 5.25, gt=0.0, le=1000.0),
    Param("dx3_0", r"\Delta x_3^0", "m", "FollowerStopper free curve's gap at dv = 0", 6.0, gt=0.0, le=1000.0),
    Param("d1", "d_1", "m/s^2", "FollowerStopper stop curve's deceleration d_1", 1.5, gt=0.0, le=100.0),
    Param("d2", "d_2", "m/s^2", "FollowerStopper second curve's deceleration d_2", 1.0, gt=0.0, le=100.0),
    Param("d3", "d_3", "m/s^2", "FollowerStopper free curve's deceleration d_3", 0.5, gt=0.0, le=100.0),
    Param("t_v", "t_v", "s", "FollowerStopper speed-tracking time t_v", 0.1, gt=0.0, le=100.0, sweepable=True),
)


def coefficients(m):
    """(U, dx_1^0, dx_2^0, dx_3^0, 1/(2 d_1), 1/(2 d_2), 1/(2 d_3), 1/t_v)."""
    return m.U, m.dx1_0, m.dx2_0, m.dx3_0, 0.5 / m.d1, 0.5 / m.d2, 0.5 / m.d3, 1.0 / m.t_v


def commanded_speed(U, dx1_0, dx2_0, dx3_0, inv_2d1, inv_2d2, inv_2d3, H, v, v_front):
    """Stern et al. (2018), Sec. 3.2: v_cmd from the gap H and the speeds."""
    dv_minus = min(v_front - v, 0.0)
    q = dv_minus * dv_minus
    dx1, dx2, dx3 = dx1_0 + q * inv_2d1, dx2_0 + q * inv_2d2, dx3_0 + q * inv_2d3
    w = min(max(v_front, 0.0), U)
    if H <= dx1:
        return 0.0
    if H <= dx2:
        return w * (H - dx1) / (dx2 - dx1)
    if H <= dx3:
        return w + (U - w) * (H - dx2) / (dx3 - dx2)
    return U


def command(U, dx1_0, dx2_0, dx3_0, inv_2d1, inv_2d2, inv_2d3, inv_tv, H, v, v_front, a_front):
    """A = (v_cmd - v) / t_v."""
    return (commanded_speed(U, dx1_0, dx2_0, dx3_0, inv_2d1, inv_2d2, inv_2d3, H, v, v_front) - v) * inv_tv


INLINED = ("commanded_speed",)


def check(m):
    """The curves in order at every dv: dx_1^0 < dx_2^0 < dx_3^0 and d_1 >= d_2 >= d_3 (the paper's 1.5, 1, 0.5)."""
    if not m.dx1_0 < m.dx2_0 < m.dx3_0:
        return (f"model.dx2_0 = {m.dx2_0!r} is out of range: the curves need dx1_0 < dx2_0 < dx3_0 (here "
                f"{m.dx1_0!r}, {m.dx2_0!r}, {m.dx3_0!r} m)")
    if not m.d1 >= m.d2 >= m.d3:
        return (f"model.d2 = {m.d2!r} is out of range: the curves need d1 >= d2 >= d3 (here {m.d1!r}, {m.d2!r}, "
                f"{m.d3!r} m/s^2), or they cross")
    return None


def equilibrium_headway(m, v):
    """Behind a vehicle at its own speed v < U the command is v only at dx = dx_2^0, whatever v: the law keeps one
    gap at every speed below U. At v = U every gap from dx_2^0 up is an equilibrium and above U there is none (the
    command is at most U); both give dx_3^0, where the free region starts."""
    v = np.asarray(v, dtype=float)
    return np.where(v < m.U, m.dx2_0, m.dx3_0) + 0.0 * v


def dt_bound(m):
    """The speed-tracking time t_v."""
    return m.t_v


def linearise(m, v):
    """The branch dx_1 < dx <= dx_2 that holds the equilibrium dx = dx_2^0 (0 < v < U; a switching law, its other
    side has the slope (U - v) / (dx_3^0 - dx_2^0) in dx): v_cmd = v_front (dx - dx_1) / (dx_2 - dx_1), and dv_-^2
    has no first-order term at dv = 0, so dA/dH = v / ((dx_2^0 - dx_1^0) t_v), dA/dv = -1 / t_v,
    dA/dv_front = 1 / t_v."""
    dx1, dx2, tv = (np.asarray(x, dtype=float) for x in (m.dx1_0, m.dx2_0, m.t_v))
    v = np.asarray(v, dtype=float)
    f_H = v / ((dx2 - dx1) * tv)
    return f_H, -1.0 / tv + 0.0 * f_H, 1.0 / tv + 0.0 * f_H, np.zeros_like(f_H)
