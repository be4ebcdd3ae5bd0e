"""accplat.stability against closed forms: Routh-Hurwitz, tau_max, the low-frequency condition, delay limit."""

import numpy as np
import pytest

from accplat import simulate, stability as st, config


def test_string_stability_line_of_the_simple_model():
    """tau = t_d = xi = 0: string stable iff alpha + 2k >= 2/h (Liang and Peng). The grid's own peak
    must see the violation (not only the analytic low-frequency check)."""
    rng = np.random.default_rng(0)
    alpha = rng.uniform(0.1, 4.0, 200)
    h = rng.uniform(0.5, 2.0, 200)
    margin = rng.choice([-1, 1], 200) * rng.uniform(0.02, 0.5, 200)
    k = (2 / h - alpha + margin) / 2
    r = st.analyse(alpha, k, h)
    np.testing.assert_array_equal(r["string_stable"], margin > 0)
    assert np.all(r["peak_gain"][margin < 0] > 1 + st.GAIN_TOL)
    assert np.all(r["internally_stable"])


@pytest.mark.parametrize("alpha,k,h,xi", [(2.0, 1.0, 1.0, 0.0), (2.0, 1.0, 1.0, 0.5), (2.0, 1.0, 1.0, 0.75),
                                          (1.0, 0.8, 1.0, 0.2), (3.0, 0.5, 2.0, 0.1), (0.5, 1.5, 0.7, 0.0)])
def test_tau_max_at_zero_delay(alpha, k, h, xi):
    """The numerical verdict flips at the closed-form tau_max (docs/model.md) within 0.5 %."""
    tm = float(st.tau_max(alpha, k, h, xi))
    r = st.analyse(alpha, k, h, np.array([tm * 0.995, tm * 1.005]), 0.0, xi)
    assert list(r["string_stable"]) == [True, False]


def test_tau_max_values_quoted_in_the_notes():
    assert st.tau_max(2, 1, 1, 0) == pytest.approx(0.5)
    assert st.tau_max(2, 1, 1, 0.5) == pytest.approx(0.709, abs=1e-3)
    assert st.tau_max(2, 1, 1, 0.75) == pytest.approx(0.766, abs=1e-3)


@pytest.mark.parametrize("alpha", [0.3, 1.0, 2.0, 5.0])
@pytest.mark.parametrize("h", [0.8, 1.0, 1.6])
def test_tau_max_is_h_over_2_at_k_1_over_h_and_no_feedback(alpha, h):
    """Ref. [20]: at k = 1/h, xi = 0, tau_max = h/2 whatever alpha; checked on the numerical map too."""
    assert st.tau_max(alpha, 1 / h, h, 0.0) == pytest.approx(h / 2)
    r = st.analyse(alpha, 1 / h, h, np.array([0.49 * h, 0.51 * h]), 0.0, 0.0)
    assert list(r["string_stable"]) == [True, False]


def test_low_frequency_condition_with_feedback_and_delay():
    """alpha + 2k >= 2(1 + xi)/h for any tau, t_d: just below it |G| exceeds 1 at small omega."""
    for tau, td, xi in [(0.1, 0.1, 0.5), (0.3, 0.3, 0.75), (0.0, 0.2, 0.25)]:
        alpha = 2.0
        k_edge = (2 * (1 + xi) - alpha) / 2 + 0.5  # h = 1; shifted into a range where the loop is stable
        alpha_edge = 2 * (1 + xi) - 2 * k_edge
        below = st.analyse(alpha_edge - 0.05, k_edge, 1.0, tau, td, xi)
        assert not below["low_frequency_stable"]
        assert below["peak_gain"] > 1 + st.GAIN_TOL  # seen by the frequency grid itself


def test_internal_stability_matches_routh_hurwitz_at_zero_delay():
    """t_d = 0: tau s^3 + (1 + xi) s^2 + (alpha + k) s + alpha/h is Hurwitz iff (1+xi)(alpha+k) > tau alpha/h."""
    rng = np.random.default_rng(1)
    n = 300
    alpha, k, h = rng.uniform(0.1, 5, n), rng.uniform(0.0, 3, n), rng.uniform(0.5, 2, n)
    xi, tau = rng.uniform(0, 1.5, n), rng.uniform(0.01, 4, n)
    lhs, rhs = (1 + xi) * (alpha + k), tau * alpha / h
    keep = np.abs(lhs - rhs) > 0.02 * rhs
    r = st.analyse(alpha[keep], k[keep], h[keep], tau[keep], 0.0, xi[keep])
    np.testing.assert_array_equal(r["internally_stable"], (lhs > rhs)[keep])


def test_internal_stability_with_delay_matches_the_roots_of_a_pade_free_check():
    """With t_d > 0, compare with the growth of a small perturbation in the kernel (linear regime):
    a single follower behind a steady leader decays iff the loop is internally stable."""
    cases = [(2.0, 1.0, 0.3, 0.3, 0.75), (2.0, 1.0, 0.3, 1.2, 0.75), (2.0, 1.0, 0.1, 0.5, 0.0),
             (2.0, 1.0, 0.5, 1.0, 0.0)]
    for alpha, k, tau, td, xi in cases:
        exp = config.resolve({"kind": "single", "model": dict(model="general", alpha=alpha, k=k, tau=tau, td=td, xi=xi,
                              vehicles=1, a_max=100.0, v_max=1000.0), "leader": dict(profile="steady", v0=20.0),
                              "numerics": dict(duration=120.0, dt=0.005), "perturbation": dict(dv=1e-3)}, "t")
        tr = simulate.run_trajectory(simulate.platoon(exp), simulate.leader(exp)[1], exp.numerics)
        late = np.abs(tr["v"][-2000:, 0] - 20.0).max()
        r = st.analyse(alpha, k, 1.0, tau, td, xi)
        assert bool(r["internally_stable"]) == (late < 1e-4), (alpha, k, tau, td, xi, late)


def test_small_alpha_delay_limit_tau_plus_td_le_h_over_2():
    """xi = 0, k = 1/h, small alpha: string stable iff tau + t_d <= h/2 (approximately)."""
    for tau in (0.0, 0.1, 0.25):
        td = np.array([0.5 - tau - 0.04, 0.5 - tau + 0.04])
        r = st.analyse(0.05, 1.0, 1.0, tau, td, 0.0)
        assert list(r["string_stable"]) == [True, False]


def test_k_min_is_the_larger_of_string_stability_and_real_omega():
    alpha = np.linspace(0.05, 12, 200)
    km = st.k_min(alpha, 1.0)
    assert np.all(alpha + 2 * km >= 2 - 1e-12)
    assert np.all((alpha + km) ** 2 - 4 * alpha >= -1e-9)
    # and it is the smallest such k: a little less violates one of the two
    less = km - 1e-3
    assert np.all((alpha + 2 * less < 2) | ((alpha + less) ** 2 < 4 * alpha))


def test_brake_closed_form_is_continuous_through_omega_zero():
    """At k = k_min the root omega of Eq. 4.13 vanishes; the omega -> 0 limit joins both sides."""
    alpha = 2.0
    k0 = float(st.k_min(alpha))
    vals = [st.brake_closed_form(alpha, k) for k in (k0 - 1e-6, k0, k0 + 1e-6)]
    for key in ("H_t0", "v_t0"):
        assert vals[0][key] == pytest.approx(vals[1][key], abs=1e-5)
        assert vals[2][key] == pytest.approx(vals[1][key], abs=1e-5)
    # Sec. 4: H(t0) -> (h a_max/alpha)(h(alpha + k) - 1) once the transient has decayed
    assert vals[1]["H_t0"] == pytest.approx((alpha + k0 - 1) / alpha, rel=1e-6)


def test_refining_the_frequency_grid_changes_no_verdict_of_a_map():
    """The Fig. 5 map (t_d = 0.3 s) and a tau-t_d map: four times the grid points, the same cells."""
    tau, xi = np.meshgrid(np.linspace(0.0, 0.8, 21), np.linspace(0.0, 1.2, 21))
    tau2, td2 = np.meshgrid(np.linspace(0.0, 0.8, 21), np.linspace(0.0, 0.4, 21))
    for args in ((2.0, 1.0, 1.0, tau, 0.3, xi), (2.0, 1.0, 1.0, tau2, td2, 0.5)):
        base, fine = st.analyse(*args), st.analyse(*args, density=4.0)
        for key in ("string_stable", "internally_stable", "oscillatory"):
            np.testing.assert_array_equal(base[key], fine[key])
        np.testing.assert_allclose(base["peak_gain"], fine["peak_gain"], rtol=1e-6)


@pytest.mark.parametrize("xi,stable", [(0.5, False), (0.55, False), (0.8, True), (0.9, True)])
def test_string_stability_verdict_matches_a_long_linear_platoon(xi, stable):
    """tau = t_d = 0.3 s: a small speed pulse of vehicle 1 grows down 60 vehicles iff G says string unstable
    (no clip reached: a_max is large and the pulse small)."""
    r = st.analyse(2.0, 1.0, 1.0, 0.3, 0.3, xi)
    assert bool(r["string_stable"]) == stable
    exp = config.resolve({"kind": "single", "model": dict(model="general", alpha=2.0, k=1.0, tau=0.3, td=0.3, xi=xi,
                          vehicles=60, a_max=100.0, v_max=1000.0), "leader": dict(profile="steady", v0=20.0),
                          "numerics": dict(duration=120.0), "perturbation": dict(dv=0.01)}, "t")
    res = simulate.run_trajectory(simulate.platoon(exp), simulate.leader(exp)[1], exp.numerics, every=12000)
    dev = np.maximum(res["max_speed"] - 20.0, 20.0 - res["min_speed"])
    grows = dev[59] > dev[9]
    assert grows == (not stable), dev[[9, 59]]


@pytest.mark.parametrize("tau,td,xi,oscillatory", [(0.1, 0.3, 0.25, True), (0.3, 0.3, 0.65, True),
                                                   (0.1, 0.3, 0.75, False), (0.3, 0.3, 0.75, False),
                                                   (0.3, 0.0, 0.5, False)])
def test_oscillatory_class_is_a_resonant_peak_above_the_threshold(tau, td, xi, oscillatory):
    """Resonant peaks of |G| found independently on a dense grid: 0.996 at (0.1, 0.3, 0.25), 0.93 at
    (0.3, 0.3, 0.65); 0.49 at (0.1, 0.3, 0.75) is below the threshold; none at (0.3, 0.3, 0.75)."""
    r = st.analyse(2.0, 1.0, 1.0, tau, td, xi)
    assert bool(r["string_stable"])
    assert bool(r["oscillatory"]) == oscillatory
    w = np.linspace(1e-3, 60, 600_000)
    g = np.abs(st.transfer(w, 2.0, 1.0, 1.0, tau, td, xi))
    local_max = (g[1:-1] > g[:-2]) & (g[1:-1] >= g[2:])
    dense_peak = g[1:-1][local_max].max() if local_max.any() else 0.0
    assert (dense_peak >= st.RESONANCE_THRESHOLD) == oscillatory


def test_the_analysis_in_threads_gives_the_one_thread_numbers(monkeypatch):
    """The chunks of the frequency grid run in threads; every verdict and number is the one a single thread
    computes, bit for bit (a map's stored columns depend on it)."""
    alpha, k = np.meshgrid(np.linspace(0.1, 3.0, 23), np.linspace(0.0, 2.0, 19), indexing="ij")
    got = {}
    for threads in ("1", "2", "3"):
        monkeypatch.setenv("NUMBA_NUM_THREADS", threads)
        got[threads] = st.analyse(alpha, k, 1.0, 0.3, 0.2, 0.5, chunk_elems=50_000)
    assert st._threads() == 3
    for threads in ("2", "3"):
        for name, value in got["1"].items():
            np.testing.assert_array_equal(got[threads][name], value, err_msg=f"{name}, {threads} threads")
