"""The road's geometry: the ring's uniform flow, its perturbation, and what a ring run's rows tell (the kernel records
the positions, accplat.kernel._run_one).

On the open road (the default) the platoon follows a scripted leader and starts at the leader's speed with each
follower at its law's equilibrium headway (accplat.simulate.equilibrium). On a ring of circumference L nobody is
scripted: vehicle 1 follows vehicle N, H_1 = x_N + L - x_1 - D, and the headways always sum to L - N D. Its uniform
flow is every vehicle at one speed v_e with its law's equilibrium headway for v_e, the headways filling the ring:
for a uniform platoon H_e = L / N - D, the flow Sugiyama et al. (2008) start from. NumPy only (no numba), so that
config can check a ring before anything runs.
"""

from __future__ import annotations

import numpy as np

from .config import ConfigError

SPEED_CEILING = 1000.0  # m/s: no equilibrium speed is sought above the configs' largest speed


def _command(m):
    """The law's command as a plain Python function of (H, v, v_front, a_front), at model m's coefficients."""
    from . import laws

    law = laws.LAWS[m.law]
    command = getattr(law.command, "py_func", law.command)  # the Python source, where the kernel compiled it
    c = laws.coefficient_row(m)
    return lambda H, v, v_front, a_front: command(*c, H, v, v_front, a_front)


def _bisect(below, lo: float, hi: float) -> float:
    """The point in [lo, hi] where `below` (True at lo, False at hi) turns False, to the last bit."""
    while True:
        mid = 0.5 * (lo + hi)
        if mid <= lo or mid >= hi:
            return lo
        if below(mid):
            lo = mid
        else:
            hi = mid


def top_speed(m) -> float:
    """The speed a vehicle of model m settles at with nothing ahead (davis: v_max; idm: v0; ovm: V1 + V2): where
    its command at a headway of 1e9 m, behind a vehicle at its own speed, turns negative."""
    command = _command(m)
    return _bisect(lambda v: command(1e9, v, v, 0.0) > 0.0, 0.0, SPEED_CEILING)


def ring_flow(models: list, length: float, D: float) -> tuple[np.ndarray, np.ndarray]:
    """The uniform flow on a ring of circumference `length` [m] of vehicles of length D, `models` vehicle 1 first:
    (headways, speeds). The common speed v_e is where the vehicles' equilibrium headways sum to length - N D
    (bisection to the last bit); a uniform platoon's headways are then exactly length / N - D. ConfigError, one
    line, where the ring is too short for the vehicles, or too long for an equilibrium below every vehicle's top
    speed (a mixed ring; a uniform one then runs at the top speed, every vehicle free)."""
    n = len(models)
    gaps = length - n * D
    if gaps <= 0.0:
        raise ConfigError(f"road.length = {length!r} is too short: allowed > model.vehicles * model.D = {n * D!r} m "
                          f"({n} vehicles of length {D!r} m)")
    from . import laws

    # Vehicles alike in their law and its coefficients have one equilibrium (their other fields, e.g. the actuator's
    # limits, do not enter it): each kind of vehicle once, by its first vehicle, in the order they first appear; the
    # ring is uniform when there is one kind, whatever else differs.
    first = {}
    for m in models:
        first.setdefault((m.law, laws.coefficient_row(m)), m)
    counts = {m: sum((o.law, laws.coefficient_row(o)) == key for o in models) for key, m in first.items()}
    laws_of = {m: laws.LAWS[m.law] for m in counts}
    uniform = len(first) == 1

    def total(v):
        return sum(c * float(laws_of[m].equilibrium_headway(m, v)) for m, c in counts.items())

    standstill = total(0.0)
    if not np.isfinite(standstill):
        raise ConfigError(f"road.length = {length!r}: no uniform flow from standstill up: a vehicle's law has no "
                          "equilibrium headway at speed 0 (e.g. ovm with V1 > V2, which never stops)")
    if not standstill < gaps:
        raise ConfigError(f"road.length = {length!r} is too short: the vehicles' headways at standstill alone fill "
                          f"{standstill + n * D:.6g} m")
    top = min(top_speed(m) for m in set(models))
    if uniform:  # one law call per step of the bisection
        law, m, per_vehicle = laws_of[models[0]], models[0], length / n - D
        below = lambda v: np.isfinite(h := float(law.equilibrium_headway(m, v))) and h <= per_vehicle  # noqa: E731
    else:
        below = lambda v: np.isfinite(total(v)) and total(v) <= gaps  # noqa: E731
    if below(top):
        if not uniform:
            raise ConfigError(f"road.length = {length!r} is too long: a mixed ring has no uniform flow below its "
                              f"slowest top speed ({top:.6g} m/s)")
        return np.full(n, length / n - D), np.full(n, top)
    v = _bisect(below, 0.0, top)
    if uniform:
        return np.full(n, length / n - D), np.full(n, v)
    H = np.array([float(laws.LAWS[m.law].equilibrium_headway(m, v)) for m in models])
    return H * (gaps / H.sum()), np.full(n, v)


def perturb_ring(H: np.ndarray, v: np.ndarray, vehicle: int, dx: float, dv: float) -> tuple[np.ndarray, np.ndarray]:
    """Vehicle `vehicle` (1-based) moved dx forward (dx < 0: back) and its speed raised by dv: its headway shrinks
    by dx and the next one's (vehicle 1's for vehicle N: the ring closes) grows by dx. ConfigError, one line, where
    that puts two vehicles on top of each other or a speed below 0."""
    H, v = H.copy(), v.copy()
    j = vehicle - 1
    after = (j + 1) % H.size
    H[j] -= dx
    H[after] += dx
    v[j] += dv
    if H[j] <= 0.0 or H[after] <= 0.0:
        raise ConfigError(f"perturbation.dx = {dx!r} is out of range: on this ring allowed {-(H[after] - dx):.6g} < dx "
                          f"< {H[j] + dx:.6g} m (beyond, vehicle {vehicle} overlaps a neighbour)")
    if v[j] < 0.0:
        raise ConfigError(f"perturbation.dv = {dv!r} is out of range: allowed >= {-(v[j] - dv):.6g} m/s (no vehicle "
                          "starts with a negative speed)")
    return H, v


# ----------------------------------------------------------------------------------------------------------
# What a traffic scientist reads off a ring run (all from the recorded rows; t in s, x wrapped in [0, L)).


def spread(values: np.ndarray) -> np.ndarray:
    """Per row, the largest minus the smallest value over the vehicles (headway or speed spread)."""
    return values.max(axis=1) - values.min(axis=1)


def slowdowns(t: np.ndarray, x: np.ndarray, v: np.ndarray, length: float) -> list[tuple[np.ndarray, np.ndarray]]:
    """Per vehicle, where and when it enters a jam: the moments its speed falls through the level halfway between
    the slowest and the fastest speed of the rows, interpolated between rows, and its (unwrapped) position then."""
    level = 0.5 * (v.min() + v.max())
    out = []
    for n in range(v.shape[1]):
        vn, xn = v[:, n], np.unwrap(x[:, n], period=length)
        i = np.flatnonzero((vn[:-1] >= level) & (vn[1:] < level))
        w = (vn[i] - level) / (vn[i] - vn[i + 1])
        out.append((t[i] + w * (t[i + 1] - t[i]), xn[i] + w * (xn[i + 1] - xn[i])))
    return out


def wave_speed(t: np.ndarray, x: np.ndarray, v: np.ndarray, length: float) -> float:
    """The jams' speed [m/s] in the ground frame (negative: backwards, against the traffic), NaN without a jam:
    the median, over every slowdown of a vehicle, of the jam's displacement by the time the vehicle behind enters
    the same jam (its next slowdown), divided by that time. Vehicles are numbered front to back, vehicle 1 behind
    vehicle N, so every pair of neighbours on the ring counts, however many jams travel at once."""
    events = slowdowns(t, x, v, length)
    speeds = []
    for n in range(len(events)):
        (t_front, x_front), (t_back, x_back) = events[n], events[(n + 1) % len(events)]
        for ta, xa in zip(t_front, x_front):
            later = np.flatnonzero(t_back > ta)
            if later.size:
                j = later[0]
                dx = (x_back[j] - xa + length / 2) % length - length / 2  # the shorter way round
                speeds.append(dx / (t_back[j] - ta))
    return float(np.median(speeds)) if speeds else float("nan")


def period(t: np.ndarray, v: np.ndarray) -> float:
    """The stop-and-go period [s] one vehicle sees: the mean time between its slowdowns (falls through the level
    halfway between its slowest and fastest speed), NaN with fewer than two."""
    level = 0.5 * (v.min() + v.max())
    down = np.flatnonzero((v[:-1] >= level) & (v[1:] < level)) + 1
    return float((t[down[-1]] - t[down[0]]) / (down.size - 1)) if down.size >= 2 else float("nan")


def stops(v: np.ndarray, stop_speed: float) -> int:
    """How many times, over all vehicles, a speed falls from at or above `stop_speed` to below it."""
    slow = v < stop_speed
    return int((~slow[:-1] & slow[1:]).sum())


# ----------------------------------------------------------------------------------------------------------
# What a wave-dampening study reads off a window of a ring run (Stern et al. 2018 report the speed standard
# deviation, braking and fuel before and after their vehicle engages): all from the recorded rows, so an event
# shorter than a row apart (sweep.every steps) can fall between two rows.

BRAKE_THRESHOLD = -0.5  # [m/s^2]: a braking event is an acceleration below this


def speed_std(v: np.ndarray) -> np.ndarray:
    """Each vehicle's speed standard deviation over the rows (population: divided by the number of rows)."""
    return v.std(axis=0)


def braking_events(a: np.ndarray, threshold: float = BRAKE_THRESHOLD) -> np.ndarray:
    """Per vehicle, how many times its acceleration falls below `threshold`: each event counted once, where it
    starts (a vehicle already braking in the first row counts one)."""
    hard = a < threshold
    return hard[0].astype(int) + (~hard[:-1] & hard[1:]).sum(axis=0)


def throughput(t: np.ndarray, x: np.ndarray, length: float, point: float = 0.0) -> float:
    """Vehicles per hour past `point` of the ring: crossings between consecutive rows (x wrapped into [0, length);
    a vehicle moves forward, less than a lap between rows), per hour of the rows' span."""
    s = np.mod(x - point, length)
    crossings = int((s[1:] < s[:-1]).sum())
    return crossings / (t[-1] - t[0]) * 3600.0


def positive_work_per_km(t: np.ndarray, v: np.ndarray, a: np.ndarray) -> float:
    """An energy proxy [J per kg and km]: the positive part of the inertial power a v per unit mass, integrated over
    the rows (each row's value held for its interval) and summed over the vehicles, per km they travel. It is the
    kinetic energy the drivetrain supplies that braking then destroys: the inertial term of the power demand
    P = m v (a + g mu + c_w rho A v^2 / (2 m)) of Treiber and Kesting's physics-based consumption model
    ("Traffic Flow Dynamics", 2013, Ch. 20), without the rolling and air resistance, which at a ring's few m/s do not
    change with the oscillations to first order. NaN if nobody moves."""
    dt = np.diff(t)[:, None]
    work = (np.maximum(a[:-1] * v[:-1], 0.0) * dt).sum()
    km = (v[:-1] * dt).sum() / 1000.0
    return float(work / km) if km > 0 else float("nan")


DAMPENING_READINGS = ("speed_std", "speed_std_max", "braking_events_per_vehicle_hour", "mean_speed",
                      "throughput_veh_h", "positive_work_j_kg_km")


def dampening(t: np.ndarray, x: np.ndarray, v: np.ndarray, a: np.ndarray, length: float) -> dict:
    """The DAMPENING_READINGS of a window's rows: the mean and the largest of the vehicles' speed standard
    deviations [m/s], braking events per vehicle and hour, the mean speed [m/s], the throughput past x = 0
    [vehicles/h] and the energy proxy [J/(kg km)]."""
    hours = (t[-1] - t[0]) / 3600.0
    std = speed_std(v)
    return dict(speed_std=float(std.mean()), speed_std_max=float(std.max()),
                braking_events_per_vehicle_hour=float(braking_events(a).sum() / v.shape[1] / hours),
                mean_speed=float(v.mean()), throughput_veh_h=throughput(t, x, length),
                positive_work_j_kg_km=positive_work_per_km(t, v, a))
