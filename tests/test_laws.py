"""The control laws (accplat.laws): each one's declared parts against its command, its closed forms, a plain
implementation (tests/naive.py) and the time domain."""

import dataclasses
import math

import numpy as np
import pytest

import naive
from accplat import config, laws, simulate, stability
from accplat.config import ConfigError

# equilibrium speeds inside each law's range (follower_stopper's default U is 15 m/s)
V_EQ = {"davis": 16.0, "cacc": 16.0, "idm": 16.0, "ovm": 10.0, "follower_stopper": 10.0, "pi_saturation": 10.0,
        "linear_acc": 16.0}
SWITCHING = ("follower_stopper",)  # laws whose equilibrium lies on the switch between two branches
STATEFUL = tuple(laws.KERNEL_COMMANDS[i][0] for i in laws.STATEFUL)  # laws with a state: no four partials


def model(law, **values):
    """The default Model of a law with some values changed."""
    return dataclasses.replace(config.Model(), law=law, **values)


def command(m, H, v, v_front, a_front=0.0):
    """The law's command, called as the kernel calls it (through its coefficients)."""
    return laws.LAWS[m.law].command(*laws.coefficient_row(m), H, v, v_front, a_front)


def test_the_registry_has_every_law_with_every_part():
    assert set(laws.NAMES) == {"davis", "cacc", "idm", "ovm", "follower_stopper", "pi_saturation", "linear_acc"}
    assert STATEFUL == ("pi_saturation",)
    for name, module in laws.LAWS.items():
        assert all(hasattr(module, part) for part in laws.PARTS), name
        assert module.__doc__.splitlines()[0].startswith(name)


@pytest.mark.parametrize("law", laws.NAMES)
@pytest.mark.parametrize("v", [4.0, 10.0, 14.0])
def test_equilibrium_headway_is_where_the_command_vanishes(law, v):
    m = model(law)
    H = float(laws.LAWS[law].equilibrium_headway(m, v))
    assert H > 0 and abs(command(m, H, v, v)) < 1e-9


@pytest.mark.parametrize("law", [name for name in laws.NAMES if name not in STATEFUL])
@pytest.mark.parametrize("v", [4.0, 10.0, 14.0])
def test_linearisation_matches_finite_differences_of_the_command(law, v):
    """Central differences with step 1e-5: their error is O(1e-10) for these smooth commands, far below the 1e-6
    asked; a sign or factor error in any partial derivative is O(1). A switching law's equilibrium lies where two
    branches meet (follower_stopper: dx = dx_2^0): in H the difference is one-sided, on the branch the law
    linearises (dx <= dx_2, exact there: the command is linear in H), and the other side's slope differs; its
    dv_-^2 = min(dv, 0)^2 has a first derivative (0) but no second at dv = 0, which leaves the central difference
    an O(e) error (3e-4 at e = 1e-5, seen): e = 1e-7 there."""
    m = model(law, kappa=0.7) if law == "cacc" else model(law)
    H = float(laws.LAWS[law].equilibrium_headway(m, v))
    f_H, f_v, f_f, f_a = (float(x) for x in laws.LAWS[law].linearise(m, v))
    e = 1e-7 if law in SWITCHING else 1e-5
    d_H = ((command(m, H, v, v) - command(m, H - e, v, v)) / e if law in SWITCHING else
           (command(m, H + e, v, v) - command(m, H - e, v, v)) / (2 * e))
    if law in SWITCHING:  # the other branch's slope is not the one linearised
        assert abs((command(m, H + e, v, v) - command(m, H, v, v)) / e - f_H) > 0.1 * abs(f_H)
    fd = [d_H,
          (command(m, H, v + e, v) - command(m, H, v - e, v)) / (2 * e),
          (command(m, H, v, v + e) - command(m, H, v, v - e)) / (2 * e),
          (command(m, H, v, v, e) - command(m, H, v, v, -e)) / (2 * e)]
    np.testing.assert_allclose([f_H, f_v, f_f, f_a], fd, rtol=1e-6, atol=1e-7)


def test_cacc_with_kappa_0_is_davis_bit_for_bit():
    exp = config.resolve({"kind": "single", "model": dict(alpha=0.5, k=0.5), "numerics": dict(duration=60.0)}, "t")
    cacc = dataclasses.replace(exp, model=dataclasses.replace(exp.model, law="cacc", kappa=0.0, theta=0.3))
    _, a_lead = simulate.leader(exp)
    a = simulate.run_trajectory(simulate.platoon(exp), a_lead, exp.numerics)
    b = simulate.run_trajectory(simulate.platoon(cacc), a_lead, cacc.numerics)
    assert a["collided"]  # the run reaches the clips and a collision: the comparison covers them
    for key in ("H", "v", "a"):
        assert np.array_equal(a[key], b[key])


def test_cacc_string_stability_closed_form():
    """tau = t_d = theta = 0, 0 <= kappa <= 1: string stable iff alpha + 2k >= 2 (1 - kappa) / h (cells at least
    0.02 from the line, so that the grid's resolution of the peak cannot decide)."""
    rng = np.random.default_rng(4)
    alpha, k, kappa, h = rng.uniform(0.1, 3.0, 4000), rng.uniform(0.0, 1.5, 4000), rng.uniform(0, 1, 4000), \
        rng.uniform(0.5, 2.0, 4000)
    margin = alpha + 2 * k - 2 * (1 - kappa) / h
    keep = np.abs(margin) > 0.02
    m = model("cacc", alpha=alpha[keep], k=k[keep], h=h[keep], kappa=kappa[keep], theta=0.0)
    res = stability.analyse_linear(*stability.linear_coefficients(m, 16.0))
    assert np.array_equal(res["string_stable"], margin[keep] > 0)
    assert 0.03 < res["string_stable"].mean() < 0.97  # both classes well represented


def test_linear_acc_string_stability_closed_form():
    """tau = t_d = 0: G(s) = (k2 s + k1) / (s^2 + (k1 h + k2) s + k1), and |G(i w)|^2 <= 1 for every w reduces to
    w^2 + k1^2 h^2 + 2 k1 k2 h - 2 k1 >= 0, i.e. k1 h^2 + 2 k2 h >= 2 (docs/laws/linear_acc.md); cells at least
    0.02 from the line. With a lag the general |G(i w)| decides, which the time-domain test below checks."""
    rng = np.random.default_rng(6)
    n = 4000
    k1, k2, h = rng.uniform(0.01, 1.5, n), rng.uniform(0.0, 1.5, n), rng.uniform(0.1, 3.0, n)
    margin = laws.LAWS["linear_acc"].string_margin(model("linear_acc", k1=k1, k2=k2, h=h))
    keep = np.abs(margin) > 0.02
    m = model("linear_acc", k1=k1[keep], k2=k2[keep], h=h[keep])
    res = stability.analyse_model(m, {}, 16.0)
    assert np.array_equal(res["string_stable"], margin[keep] > 0)
    assert np.all(res["internally_stable"])
    assert 0.1 < res["string_stable"].mean() < 0.9
    # Milanes and Shladover's ACC gains at a 1 s time gap: string unstable, as they found
    assert not stability.analyse_model(model("linear_acc", h=1.0), {}, 20.0)["string_stable"]


def test_cacc_kappa_0_is_davis_in_the_linear_analysis():
    alpha, k = np.meshgrid(np.linspace(0.2, 3, 15), np.linspace(0, 1.5, 12))
    for tau, td, xi in ((0.0, 0.0, 0.0), (0.3, 0.2, 0.5), (0.0, 0.3, 0.75)):
        m = model("cacc", alpha=alpha, k=k, kappa=0.0, theta=0.0, tau=tau, td=td, xi=xi)
        lin = stability.analyse_linear(*stability.linear_coefficients(m, 16.0), tau=tau, td=td, xi=xi)
        dav = stability.analyse(alpha, k, 1.0, tau, td, xi)
        for key in ("string_stable", "internally_stable", "peak_gain"):
            np.testing.assert_allclose(lin[key], dav[key], rtol=1e-12, err_msg=key)


def test_ovm_string_stability_is_bandos_condition():
    """The chain is string stable iff V'(H) <= a_ov / 2 (Bando et al. 1995), over speeds and sensitivities."""
    v, a_ov = np.meshgrid(np.linspace(1.0, 12.5, 40), np.linspace(0.3, 3.0, 30))
    m = model("ovm", a_ov=a_ov)
    c = stability.linear_coefficients(m, v)
    V_prime = m.V2 * m.C1 * (1 - ((v - m.V1) / m.V2) ** 2)
    margin = a_ov / 2 - V_prime
    keep = np.abs(margin) > 1e-3
    res = stability.analyse_linear(*(np.asarray(x)[keep] for x in c))
    assert np.array_equal(res["string_stable"], margin[keep] > 0)
    assert 0.1 < res["string_stable"].mean() < 0.9


def test_idm_string_stability_follows_the_general_criterion():
    """For a law a = f(H, v, dv) with dv = v_front - v: string stable iff f_v^2/2 - f_dv f_v - f_H >= 0 (Wilson and
    Ward 2011), the long-wave condition; f_v here is at fixed dv, i.e. our dA/dv + dA/dv_front. Checked over speeds
    and time headways, with the criterion computed from finite differences of the command, not from linearise."""
    rows = []
    for v in np.linspace(2.0, 30.0, 15):
        for T in (0.6, 1.0, 1.6):
            m = model("idm", T=T)
            H = float(laws.LAWS["idm"].equilibrium_headway(m, v))
            e = 1e-5
            f_H = (command(m, H + e, v, v) - command(m, H - e, v, v)) / (2 * e)
            f_dv = (command(m, H, v, v + e) - command(m, H, v, v - e)) / (2 * e)
            f_v = (command(m, H, v + e, v + e) - command(m, H, v - e, v - e)) / (2 * e)
            crit = f_v**2 / 2 - f_dv * f_v - f_H
            res = stability.analyse_linear(*stability.linear_coefficients(m, v))
            rows.append((crit, bool(res["string_stable"])))
    crit, stable = np.array(rows).T
    assert np.array_equal(stable.astype(bool), crit > 0)
    assert 0 < stable.mean() < 1


@pytest.mark.parametrize("law", [name for name in laws.NAMES if name not in (*SWITCHING, *STATEFUL)])
def test_transfer_function_agrees_with_a_small_perturbation_in_time(law):
    """A leader oscillating by 0.05 m/s at omega: each follower's steady amplitude ratio to the one ahead is
    |G(i omega)| from the law's declared linearisation, to the O(omega dt) error of forward Euler: 1.5 % at
    omega dt <= 0.01 (seen: up to 0.8 %, shrinking in proportion to dt; a 1 % error in a gain moves |G| by more
    at these frequencies only together with the others, so the four vehicles' ratios are checked one by one).
    Not for a switching law: an oscillation about an equilibrium on the switch sees both branches' slopes."""
    values = dict(cacc=dict(kappa=0.6), ovm=dict(a_ov=1.5)).get(law, {})
    v0 = V_EQ[law]
    exp = config.resolve({"kind": "single", "model": dict(law=law, model="general", tau=0.2, vehicles=4, **values),
                          "leader": dict(profile="steady", v0=v0), "numerics": dict(duration=400.0)}, "t")
    c = stability.linear_coefficients(exp.model, v0)
    dt, steps = exp.numerics.dt, 40000
    t = np.arange(steps) * dt
    for omega in (0.3, 1.0):
        a_lead = 0.05 * omega * np.cos(omega * t)
        tr = simulate.run_trajectory(simulate.platoon(exp), a_lead, exp.numerics)
        tail = np.r_[t >= 250.0, True]
        amp = np.r_[0.05, (tr["v"][tail].max(axis=0) - tr["v"][tail].min(axis=0)) / 2]
        gain = abs(stability.transfer_linear(omega, *c, tau=0.2))
        np.testing.assert_allclose(amp[1:] / amp[:-1], gain, rtol=0.015, err_msg=str(omega))


@pytest.mark.parametrize("law, values", [("davis", {}), ("cacc", dict(kappa=0.8, theta=0.03)), ("idm", {}),
                                         ("idm", dict(delta=2.0)), ("idm", dict(delta=3.5)),
                                         ("ovm", dict(a_ov=1.5)), ("follower_stopper", dict(U=12.0)),
                                         ("follower_stopper", dict(U=10.5, t_v=0.3)), ("pi_saturation", {}),
                                         ("pi_saturation", dict(W_U=5.0, t_s=0.05, t_v=0.2, g_l=5.0, g_u=12.0)),
                                         ("linear_acc", dict(k1=0.4, k2=0.5, eta=3.0, h=1.4))])
def test_each_law_agrees_with_the_naive_platoon(law, values):
    """The kernel's trajectory against tests/naive.py's independent formulas (positions as the state), with a lag,
    a delay and feedback, and for cacc a feed-forward delay of 3 steps; idm with both of its commands (a product
    for the integer delta = 4 or 2, pow for 3.5)."""
    v0 = V_EQ[law]
    exp = config.resolve({"kind": "single", "model": dict(law=law, model="general", tau=0.1, td=0.05, xi=0.3,
                                                          vehicles=4, **values),
                          "leader": dict(profile="square-wave", v0=v0), "numerics": dict(duration=40.0),
                          "perturbation": dict(dx=0.5)}, "t")
    m = exp.model
    p = simulate.platoon(exp)
    _, a_lead = simulate.leader(exp)
    tr = simulate.run_trajectory(p, a_lead, exp.numerics)
    formulas = dict(davis=None, cacc=naive.cacc(m.alpha, m.k, m.h, m.v_max, m.kappa),
                    idm=naive.idm(m.a_idm, m.b_idm, m.v0, m.T, m.s0, m.delta),
                    ovm=naive.ovm(m.a_ov, m.V1, m.V2, m.C1, m.C2), linear_acc=naive.linear_acc(m.k1, m.k2, m.eta, m.h),
                    follower_stopper=naive.follower_stopper(m.U, m.dx1_0, m.dx2_0, m.dx3_0, m.d1, m.d2, m.d3, m.t_v),
                    pi_saturation=[pi_saturation(m, exp.numerics.dt) for _ in range(m.vehicles)])
    x0 = -np.cumsum(p.H0 + m.D)
    H, v, a = naive.simulate(m.alpha, m.k, m.h, m.a_max, m.v_max, m.tau, 5, m.xi, list(x0), list(p.v0),
                             list(p.a0), 0.0, p.v_lead0, list(a_lead), exp.numerics.dt, D=m.D, law=formulas[law],
                             ff_steps=3 if law == "cacc" else 0)
    assert np.abs(tr["a"]).max() > 0.1  # the leader moves the platoon
    if law == "follower_stopper":  # through its branches: below dx_2 (adapt) and above dx_3 (free)
        assert tr["H"].min() < m.dx2_0 and tr["H"].max() > m.dx3_0
    np.testing.assert_allclose(tr["H"], H, atol=1e-8)
    np.testing.assert_allclose(tr["v"], v, atol=1e-9)
    np.testing.assert_allclose(tr["a"], a, atol=1e-9)


def pi_saturation(m, dt):
    """tests/naive.py's PI controller with saturation (a law object with its own state) at model m's parameters."""
    return naive.PISaturation(dt, m.g_l, m.g_u, m.v_catch, m.gamma_pi, m.dx_s0, m.W_U, m.t_s, m.t_v)


def test_pi_saturation_at_its_sample_period_is_the_papers_update():
    """At dt = t_s = 0.1 s the kernel's relaxation over a step, (alpha/2)^(dt/t_s), is the paper's update
    v_cmd <- beta (alpha v_target + (1 - alpha) v_lead) + (1 - beta) v_cmd as printed (tests/naive.py's branch for
    dt = t_s), behind a leader braking to a stop (Eq. 4.1); the vehicles pass through every blend (alpha from 1 at
    the start's 7 m gaps to 0 at the stop)."""
    exp = config.resolve({"kind": "single", "model": dict(law="pi_saturation", vehicles=4, t_v=0.3, a_max=3.0,
                                                          b_max=9.0),
                          "leader": dict(profile="brake-to-stop", v0=10.0), "perturbation": dict(dx=0.5),
                          "numerics": dict(dt=0.1, duration=60.0)}, "t")
    m, p = exp.model, simulate.platoon(exp)
    _, a_lead = simulate.leader(exp)
    tr = simulate.run_trajectory(p, a_lead, exp.numerics)
    x0 = -np.cumsum(p.H0 + m.D)
    H, v, a = naive.simulate(0.0, 0.0, 1.0, m.a_max, 32.0, 0.0, 0, 0.0, list(x0), list(p.v0), list(p.a0), 0.0,
                             p.v_lead0, list(a_lead), 0.1, D=m.D, b_max=m.b_max,
                             law=[pi_saturation(m, 0.1) for _ in range(4)])
    assert tr["H"].min() < m.dx_s0 < m.dx_s0 + m.gamma_pi < tr["H"].max()
    np.testing.assert_allclose(tr["H"], H, atol=1e-8)
    np.testing.assert_allclose(tr["v"], v, atol=1e-9)


def test_a_law_with_a_state_has_no_four_partials():
    assert all(np.isnan(float(x)) for x in laws.LAWS["pi_saturation"].linearise(model("pi_saturation"), 5.0))


def test_history_initial_agrees_with_the_naive_platoon():
    """delay_history = "initial": the delay line starts with the clipped command of the initial state, in both
    the kernel and the naive platoon (a perturbed start, so that the initial command is not 0)."""
    exp = config.resolve({"kind": "single", "model": dict(model="general", td=0.3, xi=0.5, vehicles=3),
                          "leader": dict(profile="steady", v0=16.0), "perturbation": dict(dx=3.0),
                          "numerics": dict(duration=20.0, delay_history="initial")}, "t")
    m, p = exp.model, simulate.platoon(exp)
    _, a_lead = simulate.leader(exp)
    tr = simulate.run_trajectory(p, a_lead, exp.numerics)
    x0 = -np.cumsum(p.H0 + m.D)
    args = (m.alpha, m.k, m.h, m.a_max, m.v_max, m.tau, 30, m.xi, list(x0), list(p.v0), list(p.a0), 0.0, p.v_lead0,
            list(a_lead), exp.numerics.dt)
    H, v, a = naive.simulate(*args, D=m.D, history_initial=True)
    np.testing.assert_allclose(tr["a"], a, atol=1e-9)
    np.testing.assert_allclose(tr["H"], H, atol=1e-8)
    assert abs(a[1][0]) > 0.1  # the initial command acts from the first step
    H0, _, a_zero = naive.simulate(*args, D=m.D)
    assert not np.allclose(a_zero, a, atol=1e-3)  # and the zero history is a different run


def test_a_parameter_of_another_law_is_refused_in_one_line():
    with pytest.raises(ConfigError, match=r"^model.kappa: law 'davis' has no parameter kappa; its parameters are "
                                          r"alpha, k, h, v_max"):
        config.resolve({"kind": "single", "model": dict(kappa=0.5)}, "t")
    with pytest.raises(ConfigError, match=r"^vehicles\[0\].alpha: law 'idm' has no parameter alpha"):
        config.resolve({"kind": "single", "vehicles": [dict(index=2, law="idm", alpha=2.0)]}, "t")
    with pytest.raises(ConfigError, match=r"^model.theta = 0.015: must be a multiple of numerics.dt"):
        config.resolve({"kind": "single", "model": dict(law="cacc", theta=0.015)}, "t")
    with pytest.raises(ConfigError, match=r"^sweep.kappa: law 'davis' has no parameter kappa"):
        config.resolve({"kind": "collision_boundary", "sweep": dict(column="kappa", column_start=0.0,
                                                                    column_stop=1.0)}, "t")


def test_the_stored_config_holds_only_the_laws_in_use():
    exp = config.resolve({"kind": "single"}, "t")
    assert {"alpha", "k", "h", "v_max", "a_max", "tau", "law"} <= set(exp.to_dict()["model"])
    assert not {"kappa", "a_idm", "a_ov"} & set(exp.to_dict()["model"])
    mixed = config.resolve({"kind": "single", "vehicles": [dict(index=2, law="idm", T=1.2)]}, "t")
    assert {"a_idm", "T", "alpha"} <= set(mixed.to_dict()["model"]) and "a_ov" not in mixed.to_dict()["model"]
    assert config.from_dict(mixed.to_dict()) == mixed


def test_a_mixed_platoon_of_laws_runs_in_both_loops_alike():
    """Every other vehicle an IDM driver behind davis vehicles: run_batch (lanes) equals run_trajectory (scalar)."""
    exp = config.resolve({"kind": "single", "model": dict(vehicles=8, b_max=3.0),
                          "vehicles": [dict(index=i, law="idm") for i in (2, 4, 6, 8)],
                          "numerics": dict(duration=120.0)}, "t")
    _, a_lead = simulate.leader(exp)
    plats = [simulate.platoon(exp, dataclasses.replace(exp.model, alpha=float(a))) for a in np.linspace(0.5, 3, 40)]
    batch = simulate.run_batch(plats, a_lead, exp.numerics)
    for r in (0, 17, 39):
        tr = simulate.run_trajectory(plats[r], a_lead, exp.numerics)
        for key in ("status", *simulate.SWEEP_FIELDS):
            assert np.array_equal(batch[key][r], tr[key], equal_nan=True), key
    assert math.isfinite(batch["min_headway"].min())


@pytest.mark.parametrize("theta,k", [(0.1, 0.5), (0.5, 0.5), (0.3, 1.2)])
def test_feedforward_without_lag_peak_gain_agrees_with_a_dense_grid(theta, k):
    """kappa = 1 with a communication delay and no lag: |G| tends to 1 at high frequency and exceeds it on the way
    (terms of relative size k / omega oscillating with e^{-i omega theta}); the analysis finds the peak a brute-force
    grid of 400,000 points up to 200 rad/s (FEEDFORWARD_OMEGA_END) finds, and calls the cell string unstable."""
    m = model("cacc", alpha=1.0, k=k, kappa=1.0, theta=theta)
    c = stability.linear_coefficients(m, 16.0)
    res = stability.analyse_linear(*c)
    w = np.linspace(1e-3, 200.0, 400_001)
    brute = np.abs(stability.transfer_linear(w, *c)).max()
    assert brute > 1.01 and not res["string_stable"]
    assert float(res["peak_gain"]) == pytest.approx(brute, rel=1e-6)


def test_a_feedforward_gain_just_above_1_is_string_unstable_past_the_grid():
    """kappa = 1 + 1e-6 without lag or delays: |G| crosses 1 only near omega = sqrt((alpha^2 + 2 alpha k) / (2e-6)),
    about 1000 rad/s, past the grid's end (FEEDFORWARD_OMEGA_END), and tends to kappa > 1: the high-frequency
    limit (stability._feedforward_limit) is what calls the cell unstable."""
    m = model("cacc", alpha=1.0, k=0.5, kappa=1.0 + 1e-6, theta=0.0)
    res = stability.analyse_linear(*stability.linear_coefficients(m, 16.0))
    assert float(res["peak_gain"]) >= 1.0 + 1e-6 and not res["string_stable"]
    assert np.abs(stability.transfer_linear(np.linspace(1e-3, stability.FEEDFORWARD_OMEGA_END, 20001),
                                            *stability.linear_coefficients(m, 16.0))).max() < 1.0
