"""Independent oracles where comparing the code with itself is blind: for accplat.stability the closed forms of
Sec. 4 against a numerical solution of the same linear ODE, Eq. 4.24's crossover at alpha = 1/h, string
stability on internally unstable cells whose |G| stays <= 1, and the neutral-delay rule; for accplat.search a
scan end that floating-point division puts just below an integer (mutants that tests/test_search.py missed).

Each tolerance says why it is what it is: far above the oracle's own error, far below what a 1 % error in a gain
or a bound moves.
"""

import numpy as np
import pytest

from accplat import stability

H_, A_MAX, V0 = 1.0, 1.0, 32.0  # Fig. 3's h, a_max, v0


def vehicle1_rk4(alpha, k, h=H_, a_max=A_MAX, v0=V0, dt=1e-3):
    """Vehicle 1 of the simple model, linear (no clip), behind a leader braking at a_max from v0, from uniform
    flow (H = h v0, v = v0) to t0 = v0/a_max: classical RK4 of H' = v_lead - v, v' = alpha (H/h - v) +
    k (v_lead - v). Returns H(t0), v(t0)."""
    alpha, k = np.broadcast_arrays(np.asarray(alpha, float), np.asarray(k, float))
    t0 = v0 / a_max
    n = int(round(t0 / dt))
    lead = lambda t: v0 - a_max * t  # noqa: E731

    def f(t, H, v):
        vl = lead(t)
        return vl - v, alpha * (H / h - v) + k * (vl - v)

    H, v = np.full(alpha.shape, h * v0), np.full(alpha.shape, v0)
    for i in range(n):
        t = i * dt
        k1 = f(t, H, v)
        k2 = f(t + dt / 2, H + dt / 2 * k1[0], v + dt / 2 * k1[1])
        k3 = f(t + dt / 2, H + dt / 2 * k2[0], v + dt / 2 * k2[1])
        k4 = f(t + dt, H + dt * k3[0], v + dt * k3[1])
        H = H + dt / 6 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
        v = v + dt / 6 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
    return H, v


ALPHAS = np.array([0.3, 0.9, 1.0, 1.1, 2.0, 3.5])


@pytest.fixture(scope="module")
def closed_and_oracle():
    k = stability.k_min(ALPHAS, H_)
    return stability.brake_closed_form(ALPHAS, k, H_, A_MAX, V0), vehicle1_rk4(ALPHAS, k), k


def test_eq_4_15_and_v_t0_match_the_linear_ode(closed_and_oracle):
    """RK4 at dt = 1e-3 s over 32 s has a global error ~1e-11 m here; a 1 % error in k moves H(t0) by ~1e-2 m
    (the issue's measurement). 1e-7 m sits between the two by four orders of magnitude each way."""
    cf, (H, v), _ = closed_and_oracle
    np.testing.assert_allclose(cf["H_t0"], H, rtol=0, atol=1e-7)
    np.testing.assert_allclose(cf["v_t0"], v, rtol=0, atol=1e-7)


def test_eq_4_24_bound_is_alpha_H_over_h_gamma_of_the_ode_solution(closed_and_oracle):
    """Eq. 4.24's bound alpha H(t0) / (h gamma), gamma = (alpha + k)/2, from the ODE's H(t0): relative 1e-8
    (the oracle's H is good to ~1e-11 m of a few metres), where a 1 % high bound is off by 1e-2."""
    cf, (H, _), k = closed_and_oracle
    np.testing.assert_allclose(cf["v_bound"], ALPHAS * H / (H_ * (ALPHAS + k) / 2), rtol=1e-8)


def test_eq_4_24_crossover_is_at_alpha_1_over_h_to_the_tolerance_fig03_needs():
    """Fig. 3's claim: no collision predicted exactly for alpha > 1/h. Near alpha = 1 the relative margin
    v_bound / v(t0) - 1 grows by ~0.5 per unit alpha (Fig. 3's grid cells at alpha = 0.9 and 1.1 have -5.4 %
    and +4.7 %, which is why a 1 % error in the bound passes the claim on that grid). Here the verdict is
    taken 1e-4 either side of 1/h (margin ~5e-5), so a bound wrong by more than ~5e-5 relative moves the
    crossover past one side and fails; a 1 % high bound moves it to alpha ~ 0.98."""
    for h in (1.0, 1.5):
        alpha = np.array([1 / h - 1e-4, 1 / h + 1e-4])
        cf = stability.brake_closed_form(alpha, stability.k_min(alpha, h), h, A_MAX, V0)
        predicted = cf["v_t0"] < cf["v_bound"]
        assert predicted.tolist() == [False, True], (h, cf["v_bound"] / cf["v_t0"] - 1)


def test_k_min_at_h_other_than_1():
    """k_min = max(1/h - alpha/2, 2 sqrt(alpha/h) - alpha): at h = 2, alpha = 0.5 the second term is
    2 sqrt(0.25) - 0.5 = 0.5 and the first 0.25; at alpha = 0.02, 0.49 and 0.18 (exact to round-off)."""
    np.testing.assert_allclose(stability.k_min([0.5, 0.02], 2.0), [0.5, 0.49], rtol=1e-12)


def linear_follower_growth(alpha, k, h, tau, td, xi, dt=1e-3, t_end=60.0):
    """The linearised single-follower loop (Eqs. 5.1-5.2 without clips) behind a leader at constant speed,
    forward Euler with an exact delay line, from a 0.01 m headway error: max |H error| over the last 10 s
    divided by the initial error. Grows without bound iff the loop is internally unstable."""
    nd = int(round(td / dt))
    hist = [0.0] * nd
    e, v, a = 0.01, 0.0, 0.0  # headway error, speed and acceleration deviations
    late = 0.0
    for i in range(int(t_end / dt)):
        A = alpha * (e / h - v) + k * (0.0 - v)
        ad = A - xi * a
        hist.append(ad)
        delayed = hist.pop(0)
        a_next = a + dt / tau * (delayed - a) if tau > 0 else delayed
        e, v, a = e - v * dt, v + a * dt, a_next
        if i * dt > t_end - 10:
            late = max(late, abs(e))
    return late / 0.01


# (alpha, k, tau, td, xi) where analyse finds 2 roots in Re s > 0 and sup |G(i omega)| <= 1 (|G| = 1 only at
# omega -> 0): a loop that diverges although its frequency response never amplifies.
UNSTABLE_FLAT = [(3.807, 2.636, 0.452, 0.493, 0.145), (3.129, 2.874, 0.312, 0.497, 0.418),
                 (3.77, 0.181, 0.775, 0.414, 0.149)]


@pytest.mark.parametrize("alpha, k, tau, td, xi", UNSTABLE_FLAT)
def test_internally_unstable_cell_with_peak_gain_1_is_not_string_stable(alpha, k, tau, td, xi):
    r = stability.analyse(alpha, k, 1.0, tau, td, xi)
    assert r["peak_gain"] <= 1 + stability.GAIN_TOL and r["low_frequency_stable"]
    assert not r["internally_stable"]
    # the oracle: the time-domain loop grows by orders of magnitude (a stable one decays to ~0)
    assert linear_follower_growth(alpha, k, 1.0, tau, td, xi) > 1e3
    assert not r["string_stable"]


def test_a_stable_cell_decays_in_the_time_domain_oracle():
    """The oracle above tells the two apart: Fig. 5's stable corner decays."""
    r = stability.analyse(2.0, 1.0, 1.0, 0.3, 0.1, 0.5)
    assert r["internally_stable"]
    assert linear_follower_growth(2.0, 1.0, 1.0, 0.3, 0.1, 0.5) < 1e-3


@pytest.mark.parametrize("td", [0.1, 0.2, 0.3])
@pytest.mark.parametrize("xi", [1.0, 1.2, -1.0, 2.0])
def test_neutral_delay_with_xi_at_least_1_is_unstable(td, xi):
    """tau = 0, t_d > 0: D(s) = s^2 (1 + xi e^{-s t_d}) + ..., a neutral equation whose roots approach those of
    1 + xi e^{-s t_d} = 0, Re s = ln|xi| / t_d. |xi| >= 1 puts infinitely many on or right of the imaginary
    axis: never asymptotically stable, whatever the winding on a finite grid says (at xi = 1, t_d = 0.1 and
    0.2 it counts no root)."""
    r = stability.analyse(2.0, 1.0, 1.0, 0.0, td, xi)
    assert not r["internally_stable"] and not r["string_stable"] and r["unstable_roots"] >= 1


def test_scan_points_keep_an_end_that_division_puts_just_below_an_integer():
    """accplat.search: (0.3 - 0) / 0.1 is 2.9999999999999996 in floating point; the scan must still end at 0.3
    (the 1e-9-of-a-step slack in scan_points). The existing scan test's ratios (40.000000000000001, 2.9) round
    the lucky way, so they pass without the slack."""
    from accplat import search

    np.testing.assert_allclose(search.scan_points(0.0, 0.3, 0.1), [0.0, 0.1, 0.2, 0.3])
    np.testing.assert_allclose(search.scan_points(0.0, 0.7, 0.1), np.arange(8) * 0.1)


def test_a_headway_reaching_the_threshold_exactly_is_a_collision_in_both_loops():
    """Eq. 3.1 is H <= threshold: a follower closing at 0.5 m/s on a stopped leader from 0.25 m, with no command
    (alpha = k = 0), reaches H = 0 exactly after four steps of 0.125 s (every number is a binary fraction, so the
    arithmetic is exact). Both time loops must call that step the collision; with H < threshold they would call
    the next one."""
    import numpy as np

    from accplat import kernel, laws, simulate
    from accplat.config import Numerics

    row = np.zeros(kernel.N_PARAMS)
    row[kernel.PARAM_LAW] = laws.LAW_ID["davis"]
    row[kernel.PARAM_A_MAX] = row[kernel.PARAM_B_MAX] = 1.0
    row[kernel.PARAM_C0 + 2], row[kernel.PARAM_C0 + 3] = 1.0, 32.0  # 1/h, v_max; alpha = k = 0
    p = simulate.Platoon(row, 0, np.array([0.25]), np.array([0.5]), np.zeros(1), 0.0)
    num = Numerics(dt=0.125, duration=2.0, collision_threshold=0.0)
    a_lead = np.zeros(16)
    for runs in (1, kernel.LANES):  # the scalar path for one run, the lanes for a full chunk
        res = simulate.run_batch([p] * runs, a_lead, num, stop_at_collision=True)
        assert res["collided"].all() and (res["collision_time"] == 0.5).all(), runs
    tr = simulate.run_trajectory(p, a_lead, num)
    assert tr["collided"] and tr["collision_time"] == 0.5 and tr["H"][4, 0] == 0.0
