"""Leader acceleration arrays, one value per update step (the kernel integrates the leader with them).

Built-in profiles: square wave (Fig. 1, Eq. 3.2), brake to stop (Eq. 4.1), steady (Sec. 6), and a CSV trace of
time and speed. Each returns (v_lead at t = 0, acceleration per step).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .config import ConfigError, Leader, read_trace


def n_steps(duration: float, dt: float) -> int:
    """Steps of dt in a duration (rounded)."""
    return int(round(duration / dt))


def square_wave(v0: float, a_max: float, period: float, dt: float, steps: int) -> tuple[float, np.ndarray]:
    """Eq. 3.2: +a_max for the first half of each period, -a_max for the second half.

    The phase is counted in whole steps (half a period rounded to the nearest step), so the switch
    happens on the same step every period, with no floating-point drift over a long run.
    """
    half = max(1, round(period / (2 * dt)))
    return v0, np.where((np.arange(steps) // half) % 2 == 0, a_max, -a_max).astype(np.float64)


def brake_to_stop(v0: float, a_max: float, dt: float, steps: int) -> tuple[float, np.ndarray]:
    """Eq. 4.1: v_l = v0 - a_max t until it reaches 0 (at t0 = v0 / a_max), then stopped."""
    braking_steps = int(np.ceil(v0 / (a_max * dt) - 1e-9))
    a = np.zeros(steps)
    a[: min(braking_steps, steps)] = -a_max
    if 0 < braking_steps <= steps:
        # The last braking step is a partial one when t0 is not a multiple of dt: land exactly on 0.
        a[braking_steps - 1] = -(v0 - a_max * dt * (braking_steps - 1)) / dt
    return v0, a


def steady(v0: float, steps: int) -> tuple[float, np.ndarray]:
    """A leader at constant speed."""
    return v0, np.zeros(steps)


def csv_trace(path: str, dt: float, steps: int) -> tuple[float, np.ndarray]:
    """A recorded leader (config.read_trace): linearly interpolated onto the update grid."""
    t, v = np.array(read_trace(Path(path))).T
    speed = np.interp(np.arange(steps + 1) * dt, t, v)
    return float(speed[0]), np.diff(speed) / dt


def leader_arrays(leader: Leader, a_max: float, duration: float, dt: float) -> tuple[float, np.ndarray]:
    """The leader's initial speed and per-step accelerations for a profile."""
    steps = n_steps(duration, dt)
    if leader.profile == "square-wave":
        return square_wave(leader.v0, a_max, leader.period, dt, steps)
    if leader.profile == "brake-to-stop":
        return brake_to_stop(leader.v0, a_max, dt, steps)
    if leader.profile == "steady":
        return steady(leader.v0, steps)
    if leader.profile == "csv":
        return csv_trace(leader.trace, dt, steps)
    raise ConfigError(f"leader.profile = {leader.profile!r}: unknown")
