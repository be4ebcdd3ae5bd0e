"""The kernel against the naive platoon, and against the paper's analytic results (Sec. 2, Sec. 4)."""

import dataclasses

import numpy as np
import pytest

import naive
from accplat import config, kernel, simulate, stability


def experiment(**sections):
    raw = {"kind": "single", **sections}
    return config.resolve(raw, "t")


def trajectory(exp, every=1):
    _, a_lead = simulate.leader(exp)
    return simulate.run_trajectory(simulate.platoon(exp), a_lead, exp.numerics, every=every, D=exp.model.D)


CASES = [
    dict(model=dict(model="simple", alpha=0.8, k=0.4), leader=dict(profile="square-wave", v0=16.0)),
    dict(model=dict(model="simple", alpha=1.5, k=0.6), leader=dict(profile="brake-to-stop", v0=12.0)),
    dict(model=dict(model="general", alpha=2.0, k=1.0, tau=0.3, td=0.3, xi=0.75), leader=dict(profile="square-wave")),
    dict(model=dict(model="general", alpha=2.0, k=1.0, tau=0.0, td=0.2, xi=0.5), leader=dict(profile="square-wave")),
    dict(model=dict(model="general", alpha=2.0, k=1.0, tau=0.5, td=0.0, xi=0.25),
         leader=dict(profile="brake-to-stop", v0=10.0)),
    dict(model=dict(model="general", alpha=3.0, k=0.2, tau=0.0, td=0.0, xi=0.5), leader=dict(profile="square-wave")),
]


@pytest.mark.parametrize("case", CASES)
@pytest.mark.parametrize("order", ["explicit", "semi_implicit"])
def test_kernel_matches_naive_platoon(case, order):
    exp = experiment(**case, numerics=dict(duration=25.0, update_order=order),
                     perturbation=dict(dx=1.0, dv=2.0))
    exp = dataclasses.replace(exp, model=dataclasses.replace(exp.model, vehicles=4))
    tr = trajectory(exp)
    m, num = exp.model, exp.numerics
    p = simulate.platoon(exp)
    _, a_lead = simulate.leader(exp)
    x_lead0 = 0.0
    x0 = x_lead0 - np.cumsum(p.H0 + m.D)
    H, v, a = naive.simulate(m.alpha, m.k, m.h, m.a_max, m.v_max, m.tau, p.delay_steps, m.xi, list(x0),
                             list(p.v0), list(p.a0), x_lead0, p.v_lead0, list(a_lead), num.dt,
                             semi_implicit=order == "semi_implicit", D=m.D)
    np.testing.assert_allclose(tr["H"], H, atol=1e-8)
    np.testing.assert_allclose(tr["v"], v, atol=1e-9)
    np.testing.assert_allclose(tr["a"], a, atol=1e-9)
    x_lead = naive.leader_positions(p.v_lead0, list(a_lead), num.dt, semi_implicit=order == "semi_implicit")
    np.testing.assert_allclose(tr["x_lead"], x_lead, atol=1e-9)
    np.testing.assert_allclose(tr["x"], np.array(x_lead)[:, None] - np.cumsum(np.array(H) + m.D, axis=1), atol=1e-8)


def random_leader(rng, steps, dt, v0, a_max):
    """Piecewise-constant accelerations within +-a_max (mostly exactly +-a_max), turned round before the speed
    can reach 0."""
    a = np.empty(steps)
    v, i = v0, 0
    while i < steps:
        n = int(rng.integers(20, 600))
        level = a_max * rng.choice([-1.0, 1.0]) * (1.0 if rng.random() < 0.7 else rng.random())
        for j in range(i, min(i + n, steps)):
            if v + level * dt < 2.0:
                level = abs(level)
            a[j] = level
            v += level * dt
        i += n
    return a


@pytest.mark.parametrize("seed", range(4))
def test_eq_2_22_followers_stay_within_the_leaders_limit_when_k_is_1_over_h(seed):
    """Eq. 2.22: with k = 1/h and an equilibrium start, |a_n| <= a_max for every n, for any alpha,
    when the leader stays within +-a_max. Run the followers with no clip at all (a_max huge) and check
    that the unconstrained acceleration A_n never leaves +-1 m/s^2 (the leader's limit)."""
    rng = np.random.default_rng(seed)
    h = float(rng.uniform(0.5, 2.0))
    alpha = float(rng.uniform(0.05, 8.0))
    exp = experiment(model=dict(alpha=alpha, k=1 / h, h=h, a_max=100.0, v_max=1000.0, vehicles=8),
                     leader=dict(profile="steady", v0=20.0), numerics=dict(duration=120.0))
    a_lead = random_leader(rng, 12000, exp.numerics.dt, 20.0, 1.0)
    res = simulate.run_batch([simulate.platoon(exp)], a_lead, exp.numerics)
    assert res["peak_abs_a"].max() <= 1.0 + 1e-9
    # Without k = 1/h (here an underdamped alpha = 1/h, k = 0.2/h) the same leader drives some follower
    # beyond the limit: the test has teeth.
    other = dataclasses.replace(exp.model, alpha=1 / h, k=0.2 / h)
    res = simulate.run_batch([simulate.platoon(exp, other)], a_lead, exp.numerics)
    assert res["peak_abs_a"].max() > 1.0


def test_eqs_2_20_2_21_headway_equals_h_times_speed_when_k_is_1_over_h():
    """With k = 1/h from equilibrium, H_n(t) = h v_n(t) exactly (Eqs. 2.20-2.21); Euler preserves it too."""
    exp = experiment(model=dict(alpha=0.4, k=1 / 1.5, h=1.5, vehicles=6), leader=dict(profile="brake-to-stop", v0=30.0),
                     numerics=dict(duration=120.0))
    tr = trajectory(exp)
    np.testing.assert_allclose(tr["H"], exp.model.h * tr["v"], atol=1e-9)
    assert tr["H"].min() >= 0.0  # creeping to H = 0 behind the stopped leader, never past it


def brake_state_at_t0(alpha, k, dt):
    exp = experiment(model=dict(alpha=alpha, k=k, vehicles=1), leader=dict(profile="brake-to-stop", v0=32.0),
                     numerics=dict(dt=dt, duration=32.0))
    res = simulate.run_batch([simulate.platoon(exp)], simulate.leader(exp)[1], exp.numerics)
    return res["final_headway"][0, 0], res["final_speed"][0, 0], res["peak_abs_a"][0, 0]


@pytest.mark.parametrize("alpha,k", [(2.0, 1.0), (1.5, stability.k_min(1.5)), (3.0, 0.8), (0.5, 1.2), (1.0, 1.0)])
def test_eqs_4_15_4_17_vehicle_1_at_t0_converges_to_the_closed_form(alpha, k):
    """Where omega is real and the deceleration stays within a_max, the kernel's H(t0), v(t0) approach
    Eq. 4.15 and the corrected Eq. 4.17 (see stability.brake_closed_form) at first order in dt."""
    cf = stability.brake_closed_form(alpha, k, 1.0, 1.0, 32.0)
    errors = []
    for dt in (0.02, 0.01, 0.005):
        H, v, peak = brake_state_at_t0(alpha, k, dt)
        assert peak <= 1.0
        errors.append((abs(H - cf["H_t0"]), abs(v - cf["v_t0"])))
    errors = np.array(errors)
    assert errors[-1, 0] < 0.02 and errors[-1, 1] < 0.02
    ratio = errors[:-1] / np.maximum(errors[1:], 1e-14)
    assert np.all((ratio > 1.6) | (errors[:-1] < 1e-9))


def test_vehicle_1_saturates_when_alpha_lt_k_lt_1_over_h_although_omega_is_real():
    """A finding against Sec. 4's text: with omega real (Eq. 4.13) the linear deceleration of vehicle 1
    (Eq. 4.11) overshoots a_max whenever alpha < k < 1/h, so Eqs. 4.15/4.17 do not hold there. Check that
    the unclipped kernel's deceleration indeed passes a_max."""
    alpha, k = 0.5, float(stability.k_min(0.5))
    assert alpha < k < 1.0
    assert stability.brake_closed_form(alpha, k)["omega_real"] or abs((alpha + k) ** 2 - 4 * alpha) < 1e-12
    exp = experiment(model=dict(alpha=alpha, k=k, a_max=1.0, vehicles=1), leader=dict(profile="brake-to-stop", v0=32.0),
                     numerics=dict(duration=32.0))
    unclipped = dataclasses.replace(exp.model, a_max=100.0, b_max=100.0)
    res = simulate.run_batch([simulate.platoon(exp, unclipped)], simulate.leader(exp)[1], exp.numerics)
    assert res["peak_abs_a"][0, 0] > 1.001


def test_collision_is_first_step_with_nonpositive_headway_and_early_stop_agrees():
    exp = experiment(model=dict(alpha=0.5, k=0.3), leader=dict(profile="brake-to-stop", v0=32.0),
                     numerics=dict(duration=100.0))
    tr = trajectory(exp)
    hit = np.argwhere(tr["H"] <= 0.0)
    step, vehicle = hit[np.argmin(hit[:, 0])]
    _, a_lead = simulate.leader(exp)
    full = simulate.run_batch([simulate.platoon(exp)], a_lead, exp.numerics)
    early = simulate.run_batch([simulate.platoon(exp)], a_lead, exp.numerics, stop_at_collision=True)
    for res in (full, early):
        assert res["collided"][0]
        assert res["collision_time"][0] == pytest.approx(tr["t"][step])
        assert res["collision_vehicle"][0] == vehicle + 1


def test_non_finite_state_is_a_numerical_failure_not_a_collision():
    exp = experiment(model=dict(alpha=5.0, k=0.0), leader=dict(profile="steady", v0=20.0),
                     numerics=dict(duration=20.0, speed_floor=False), perturbation=dict(dv=1.0))
    p = simulate.platoon(exp)
    p = dataclasses.replace(p, params=p.params.copy())
    # Past what the config accepts (dt < 1/(alpha + |k|)): alpha dt = 5 and no acceleration limit, so
    # explicit Euler blows up.
    p.params[kernel.PARAM_C0] = 500.0  # davis's alpha
    p.params[kernel.PARAM_A_MAX] = p.params[kernel.PARAM_B_MAX] = np.inf  # no braking limit either
    res = simulate.run_batch([p], simulate.leader(exp)[1], exp.numerics)
    assert res["diverged"][0] and not res["collided"][0]


def test_speed_floor_stops_vehicles_instead_of_reversing():
    exp = experiment(model=dict(alpha=0.5, k=0.3), leader=dict(profile="brake-to-stop", v0=32.0),
                     numerics=dict(duration=150.0))
    assert trajectory(exp)["v"].min() >= 0.0
    off = dataclasses.replace(exp, numerics=dataclasses.replace(exp.numerics, speed_floor=False))
    assert trajectory(off)["v"].min() < 0.0


def test_decimated_trajectory_is_a_subsample():
    exp = experiment(model=dict(model="general", tau=0.3, td=0.3, xi=0.75), numerics=dict(duration=30.0))
    full, dec = trajectory(exp), trajectory(exp, every=10)
    np.testing.assert_array_equal(dec["v"], full["v"][::10])
    np.testing.assert_array_equal(dec["t"], full["t"][::10])


def test_batch_runs_are_independent_of_their_neighbours():
    exp = experiment(model=dict(model="general", tau=0.2, td=0.1, xi=0.5), numerics=dict(duration=40.0))
    _, a_lead = simulate.leader(exp)
    models = [dataclasses.replace(exp.model, alpha=a) for a in (0.5, 1.0, 2.0, 4.0)]
    batch = simulate.run_batch([simulate.platoon(exp, m) for m in models], a_lead, exp.numerics)
    alone = simulate.run_batch([simulate.platoon(exp, models[2])], a_lead, exp.numerics)
    np.testing.assert_array_equal(batch["final_speed"][2], alone["final_speed"][0])


def test_eq_4_17_as_printed_misses_the_kernel_where_the_transient_survives_to_t0():
    """At alpha = 0.5, k = 1.2 the slow mode decays as e^{-0.38 t}: Eq. 4.17 as printed is off by ~3e-6,
    more than 10 times the kernel's distance to the corrected form at dt = 0.005."""
    cf = stability.brake_closed_form(0.5, 1.2)
    _, v, _ = brake_state_at_t0(0.5, 1.2, 0.005)
    assert abs(v - cf["v_t0"]) * 10 < abs(v - cf["v_t0_eq417"])


def test_delay_history_initial_holds_the_initial_command_before_t0():
    """With a perturbed start, 'zero' history leaves vehicle 1 coasting for t_d; 'initial' applies the
    command of the initial state from t = 0 (both settle to the same equilibrium)."""
    raw = dict(model=dict(model="general", tau=0.0, td=0.2, xi=0.0, vehicles=2), leader=dict(profile="steady", v0=20.0),
               perturbation=dict(dv=2.0), numerics=dict(duration=60.0))
    zero = trajectory(experiment(**raw))
    init = trajectory(config.resolve({"kind": "single", **raw,
                                      "numerics": dict(duration=60.0, delay_history="initial")},
                                     "t"))
    assert np.all(zero["a"][:20, 0] == 0.0)  # nothing commanded before t_d = 0.2 s
    assert np.all(init["a"][:20, 0] < 0.0)  # the initial (braking) command acts from t = 0
    assert abs(zero["v"][-1, 0] - 20.0) < 1e-3 and abs(init["v"][-1, 0] - 20.0) < 1e-3
