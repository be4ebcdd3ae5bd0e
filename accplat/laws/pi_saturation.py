"""pi_saturation: Stern et al.'s PI controller with saturation, a law with a state of its own.

R. E. Stern et al., "Dissipation of stop-and-go waves via control of autonomous vehicles: Field experiments",
Transportation Research Part C 89, 205-221 (2018), Sec. 3.3. The vehicle drives at U, the mean of its own recent
speed (the speed the traffic sustains), a little faster when the gap is large, and blends in the leader's speed when
the gap is small. With the gap dx = H_n and dv = v_{n-1} - v_n, each update of the command at the controller's
sample period t_s is

    v_target = U + v_catch min(max((dx - g_l) / (g_u - g_l), 0), 1),
    alpha = min(max((dx - dx_s) / gamma, 0), 1),    dx_s = max(2 s dv, dx_s^0),    beta = 1 - alpha / 2,
    v_cmd <- beta (alpha v_target + (1 - alpha) v_{n-1}) + (1 - beta) v_cmd.

The update relaxes v_cmd geometrically towards alpha v_target + (1 - alpha) v_{n-1}, by the factor 1 - beta =
alpha / 2 per sample; over a kernel step dt it relaxes by (alpha / 2)^(dt / t_s), so that the law does not change
with dt, and at dt = t_s it is the paper's update exactly. U is the mean of the vehicle's own speed over the last
W_U seconds (FLOW's implementation: 38 s), over the samples there are while the window fills; the kernel keeps it
(`mean_window`: a running sum over a delay line of the speed, every step). The command is tracked as
FollowerStopper's, A = (v_cmd - v_n) / t_v (t_v declared there), and the shared actuator's clip applies. v_cmd
starts at the vehicle's speed, and the window empty, when the law starts (t = 0, or when it engages).
docs/laws/pi_saturation.md.
"""

from __future__ import annotations

import numpy as np

from .. import elementary
from ..parameter import Param
from .follower_stopper import PARAMS as _FOLLOWER_STOPPER

T_V = next(p for p in _FOLLOWER_STOPPER if p.name == "t_v")  # the tracking time, declared once
DX_S_TIME = 2.0  # [s]: the paper's dx_s = max(2 dv, 4 m)

PARAMS = (
    Param("g_l", "g_l", "m", "PI with saturation: the gap below which it drives at U", 7.0, gt=0.0, le=1000.0),
    Param("g_u", "g_u", "m", "PI with saturation: the gap from which it drives at U + v_catch", 30.0, gt=0.0,
          le=1000.0),
    Param("v_catch", "v_{catch}", "m/s", "PI with saturation: the catch-up speed above U", 1.0, ge=0.0, le=100.0),
    Param("gamma_pi", r"\gamma", "m", "PI with saturation: the gap over which alpha goes from 0 to 1", 2.0, gt=0.0,
          le=1000.0),
    Param("dx_s0", r"\Delta x_s^0", "m", "PI with saturation: the smallest safety gap dx_s", 4.0, ge=0.0, le=1000.0),
    Param("W_U", "W_U", "s", "PI with saturation: the window of its own mean speed U", 38.0, gt=0.0, le=1e4),
    Param("t_s", "t_s", "s", "PI with saturation: the controller's sample period", 0.1, gt=0.0, le=100.0),
    T_V,
)

STATE = ("v_cmd",)  # the law's own state, per vehicle: the kernel keeps it (accplat.laws: laws with a state)


def coefficients(m):
    """(g_l, 1/(g_u - g_l), v_catch, 1/gamma, dx_s^0, 1/t_s, 1/t_v)."""
    return m.g_l, 1.0 / (m.g_u - m.g_l), m.v_catch, 1.0 / m.gamma_pi, m.dx_s0, 1.0 / m.t_s, 1.0 / m.t_v


def mean_window(m):
    """W_U [s]: the window of the mean of its own speed (U) that the kernel keeps for it."""
    return m.W_U


def check(m):
    """g_l < g_u."""
    if not m.g_l < m.g_u:
        return f"model.g_u = {m.g_u!r} is out of range: allowed > model.g_l = {m.g_l!r} m"
    return None


def start_state(g_l, inv_gap, v_catch, inv_gamma, dx_s0, inv_ts, inv_tv, c7, H, v, v_front):
    """v_cmd when the law starts: the vehicle's own speed (and the unused second state variable)."""
    return v, 0.0


def command_state(g_l, inv_gap, v_catch, inv_gamma, dx_s0, inv_ts, inv_tv, c7, H, v, v_front, a_front, U, v_cmd,
                  unused, dt):
    """(A, v_cmd, 0) one step on, from U (the mean of its own speed, this step's included): Sec. 3.3's update of
    v_cmd over dt, then its tracking."""
    v_target = U + v_catch * min(max((H - g_l) * inv_gap, 0.0), 1.0)
    dx_s = max(DX_S_TIME * (v_front - v), dx_s0)
    alpha = min(max((H - dx_s) * inv_gamma, 0.0), 1.0)
    towards = alpha * v_target + (1.0 - alpha) * v_front
    kept = elementary.pow(0.5 * alpha, dt * inv_ts)  # (1 - beta)^(dt / t_s); pow(0, y > 0) = 0
    v_cmd = towards + (v_cmd - towards) * kept
    return (v_cmd - v) * inv_tv, v_cmd, 0.0


def command(g_l, inv_gap, v_catch, inv_gamma, dx_s0, inv_ts, inv_tv, c7, H, v, v_front, a_front):
    """The command from the state at its start (U = v_cmd = v) with no time passed: v_cmd is the vehicle's speed,
    so A = 0. What the parts of accplat that read a law without its state see (the delay line's initial history,
    the ring's top speed): the law holds its own speed until its state moves."""
    return command_state(g_l, inv_gap, v_catch, inv_gamma, dx_s0, inv_ts, inv_tv, c7, H, v, v_front, a_front, v, v,
                         0.0, 0.0)[0]


def equilibrium_headway(m, v):
    """Behind a vehicle at its own speed v, with U = v_cmd = v: every gap up to g_l holds (v_target = U there, and
    the blend is v), a continuum; g_l, the largest, is returned."""
    v = np.asarray(v, dtype=float)
    return m.g_l + 0.0 * v


def dt_bound(m):
    """The tracking time t_v (the sample period t_s is a parameter of the update, not a time constant)."""
    return m.t_v


def linearise(m, v):
    """None in the four partials: A depends on the law's state (U, v_cmd), so G(s) is not of the form
    accplat.stability builds from them. NaN: a stability analysis of a platoon with this law says nothing."""
    v = np.asarray(v, dtype=float)
    nan = np.full_like(v, np.nan)
    return nan, nan, nan, nan
