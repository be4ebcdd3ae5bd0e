"""accplat.stability's ring analysis (docs/ring-analysis.md): the linear stability of a ring's uniform flow, in
continuous time and as the kernel's explicit Euler map, against Bando's criterion (M. Bando, K. Hasebe,
A. Nakayama, A. Shibata and Y. Sugiyama, Phys. Rev. E 51, 1035 (1995)), against itself mode by mode, and against
the kernel's time domain on a ring (accplat.kernel._run_one, on_ring)."""

import dataclasses

import numpy as np
import pytest

from accplat import config, road, simulate
from accplat import stability as st
from accplat.config import vehicle_models

DT = 0.01
D = 5.0
SUGIYAMA = 230.0 / 22  # m of ring per vehicle: 22 vehicles of D = 5 m on 230 m (Sugiyama et al. 2008)


def model(**kw):
    """The default Model with some fields changed (a_max = 10 so that no clip acts on a small perturbation)."""
    return dataclasses.replace(config.Model(), **{"a_max": 10.0, "b_max": 10.0, **kw})


def flow_speed(models, length):
    """The common speed of the ring's uniform flow (accplat.road.ring_flow)."""
    return float(road.ring_flow(models, length, D)[1][0])


def kernel_ring(law: dict, n: int, length: float, duration: float, dx: float = 1e-6, vehicles=(), every: int = 10):
    """A kernel run on a ring from its uniform flow with vehicle 1 moved dx: (t, RMS over the vehicles of H - H_e,
    RMS of a, the vehicles' models, the flow's speed)."""
    raw = dict(kind="single", road=dict(kind="ring", length=length),
               model=dict(vehicles=n, a_max=10.0, D=D, **law),
               numerics=dict(dt=DT, duration=duration), perturbation=dict(vehicle=1, dx=dx))
    if vehicles:
        raw["vehicles"] = [dict(v) for v in vehicles]
    exp = config.resolve(raw, "ring")
    models = vehicle_models(exp.model, exp.vehicles) if exp.vehicles else [exp.model] * n
    H_e, v_e = road.ring_flow(models, length, D)
    p = simulate.platoon(exp)
    _, a_lead = simulate.leader(exp)
    tr = simulate.run_trajectory(p, a_lead, exp.numerics, every=every, D=D)
    assert not tr["collided"] and not tr["diverged"]
    rms_H = np.sqrt(np.mean((tr["H"] - H_e) ** 2, axis=1))
    rms_a = np.sqrt(np.mean(tr["a"] ** 2, axis=1))
    return tr["t"], rms_H, rms_a, models, float(v_e[0])


def fitted_rate(t, y, t0, t1):
    """The slope of log y against t over [t0, t1]: the growth rate of the mode that dominates there."""
    k = (t >= t0) & (t <= t1)
    return float(np.polyfit(t[k], np.log(y[k]), 1)[0])


# --- Bando's criterion ------------------------------------------------------------------------------------------


@pytest.mark.parametrize("n", [22, 30, 40])
def test_ovm_ring_flips_at_bandos_critical_sensitivity(n):
    """OVM, continuous time, no actuator, at Sugiyama's density: the uniform flow of n vehicles is unstable iff
    V'(H_e) > a_ov / (1 + cos(2 pi / n)) (Bando et al., Phys. Rev. E 51, 1035 (1995)). ring_growth is > 0 at 1 %
    below the critical a_ov, < 0 at 1 % above, and its sign changes at the critical value to 1e-6 relative; the
    critical value is that of V' computed from H_e = L/n - D directly."""
    base = model(law="ovm")
    length = n * SUGIYAMA
    v = flow_speed([base] * n, length)
    a_c = st.bando_critical_sensitivity(base, v, n)
    H_e = length / n - D
    V_prime = base.V2 * base.C1 * (1 - np.tanh(base.C1 * H_e - base.C2) ** 2)
    assert a_c == pytest.approx(V_prime * (1 + np.cos(2 * np.pi / n)), rel=1e-12)

    def growth(a_ov):
        m = dataclasses.replace(base, a_ov=a_ov)
        return st.ring_growth([m] * n, v)

    assert growth(0.99 * a_c) > 0 and not st.ring_stable([dataclasses.replace(base, a_ov=0.99 * a_c)] * n, v)
    assert growth(1.01 * a_c) < 0 and st.ring_stable([dataclasses.replace(base, a_ov=1.01 * a_c)] * n, v)
    assert st.bando_unstable(dataclasses.replace(base, a_ov=0.99 * a_c), v, n)
    assert not st.bando_unstable(dataclasses.replace(base, a_ov=1.01 * a_c), v, n)
    lo, hi = 0.9 * a_c, 1.1 * a_c  # growth > 0 at lo, < 0 at hi
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if growth(mid) > 0 else (lo, mid)
    assert 0.5 * (lo + hi) == pytest.approx(a_c, rel=1e-6)


def test_bandos_most_unstable_mode_is_the_longest_wave():
    """Per mode, Bando's neutral curve is V' = a_ov / (1 + cos(2 pi j / n)): just below the critical a_ov only
    modes j = 1 and n - 1 grow."""
    n = 22
    base = model(law="ovm")
    v = flow_speed([base] * n, n * SUGIYAMA)
    a_c = st.bando_critical_sensitivity(base, v, n)
    g = st.ring_mode_growth(dataclasses.replace(base, a_ov=0.995 * a_c), v, n, per_mode=True)
    assert set(np.flatnonzero(g > 0)) == {1, n - 1}


# --- the full matrix against the modes ----------------------------------------------------------------------------


LAWS = [dict(law="davis"), dict(law="davis", alpha=0.5, k=0.2), dict(law="cacc", kappa=0.5, theta=0.0),
        dict(law="idm"), dict(law="ovm", a_ov=0.85), dict(law="ovm", a_ov=1.5)]


@pytest.mark.parametrize("law", LAWS, ids=lambda d: "-".join(f"{k}={v}" for k, v in d.items()))
@pytest.mark.parametrize("actuator", [dict(), dict(model="general", tau=0.3), dict(model="general", xi=0.4),
                                      dict(model="general", tau=0.2, xi=0.3)], ids=["none", "tau", "xi", "tau+xi"])
@pytest.mark.parametrize("n", [7, 22])
def test_full_matrix_agrees_with_the_modes(law, actuator, n):
    """Uniform rings: the largest growth of the full (2N or 3N state) ring matrix equals the largest over the
    Fourier modes' 2x2 / 3x3 systems (ring_mode_growth), and every mode's eigenvalues are among the matrix's."""
    m = model(**law, **actuator)
    v = flow_speed([m] * n, n * SUGIYAMA)
    g = st.ring_growth([m] * n, v)
    assert g == pytest.approx(st.ring_mode_growth(m, v, n), abs=1e-10)
    lam = st.ring_eigenvalues([m] * n, v)
    assert lam.size == (3 if m.tau > 0 else 2) * n - 1  # the conserved total headway's 0 is left out
    per_mode = st.ring_mode_growth(m, v, n, per_mode=True)
    for gj in per_mode:
        assert np.min(np.abs(lam.real - gj)) < 1e-9


def test_zero_mode_is_the_conserved_total_headway():
    """The ring's matrix has exactly one eigenvalue 0 (continuous) / 1 (Euler map) more than ring_eigenvalues, with
    the sum of the headways as its left eigenvector: ring_eigenvalues drops that one and no other."""
    n = 12
    for models in ([model(law="ovm", a_ov=1.5)] * n, [model(law="davis")] + [model(law="idm")] * (n - 1)):
        v = flow_speed(models, n * 20.0)
        J = st.ring_matrix(models, v)
        ell = np.r_[np.ones(n), np.zeros(J.shape[0] - n)]
        np.testing.assert_allclose(ell @ J, 0.0, atol=1e-14)
        full = np.linalg.eigvals(J)
        rest = st.ring_eigenvalues(models, v)
        assert np.sort(np.abs(full))[0] < 1e-12 and np.sort(np.abs(rest))[0] > 1e-3
        M = st.ring_euler_map(models, v, DT)
        np.testing.assert_array_equal(ell @ M, ell)
        mu = st.ring_eigenvalues(models, v, DT)
        assert np.min(np.abs(np.linalg.eigvals(M) - 1)) < 1e-12 and np.min(np.abs(mu - 1)) > 1e-6


def test_continuous_time_refuses_delays_and_an_unbounded_feedforward_loop():
    """dt None needs t_d = theta = 0 (one-line ValueError); with no lag anywhere, a cacc loop gain
    prod kappa / (1 + xi) >= 1 around the ring is refused too. The Euler map takes all of them."""
    n = 10
    for m in (model(law="davis", model="general", tau=0.1, td=0.1), model(law="cacc", kappa=0.5, theta=0.1),
              model(law="cacc", kappa=1.0)):
        v = flow_speed([m] * n, 200.0)
        with pytest.raises(ValueError) as e:
            st.ring_growth([m] * n, v)
        assert "\n" not in str(e.value)
        assert np.isfinite(st.ring_growth([m] * n, v, dt=DT))
    with pytest.raises(ValueError):
        st.ring_mode_growth(model(law="cacc", kappa=0.5, theta=0.1), 10.0, n)


# --- the Euler map against continuous time ------------------------------------------------------------------------


@pytest.mark.parametrize("m", [model(law="davis"), model(law="davis", alpha=0.5, k=0.2),
                               model(law="cacc", kappa=0.5), model(law="idm"),
                               model(law="ovm", a_ov=0.85, model="general", tau=0.3, xi=0.2)],
                         ids=["davis", "davis-unstable", "cacc", "idm", "ovm-lag-xi"])
def test_euler_map_tends_to_continuous_time(m):
    """Without delays the Euler map's rate is within 5 % of the continuous one at dt = 0.01 and its error is first
    order in dt (ten times smaller at dt = 0.001, within a factor 2)."""
    n = 22
    v = flow_speed([m] * n, n * SUGIYAMA)
    g = st.ring_growth([m] * n, v)
    e1 = st.ring_growth([m] * n, v, dt=0.01) - g
    e2 = st.ring_growth([m] * n, v, dt=0.001) - g
    assert abs(e1) < 0.05 * abs(g)
    assert 5 < e1 / e2 < 20


# --- the Euler map against the kernel's time domain ---------------------------------------------------------------


TIME_DOMAIN = [
    # (id, law, n, length, duration, fit window, relative tolerance). The tolerances sit between the fit's own
    # error (measured: 3e-7 to 6e-4) and what one step more or less of t_d or theta changes (7e-4 for the cacc
    # cases, 6e-3 and 3e-2 for the two with t_d), so an off-by-one delay line fails.
    ("davis-decays", dict(law="davis"), 22, 230.0, 150.0, (45.0, 150.0), 1e-3),
    ("davis-grows", dict(law="davis", alpha=0.5, k=0.2), 10, 10 * SUGIYAMA, 200.0, (100.0, 200.0), 1e-3),
    ("ovm-decays", dict(law="ovm", a_ov=1.5), 10, 10 * SUGIYAMA, 200.0, (50.0, 200.0), 1e-3),
    ("ovm-grows", dict(law="ovm", a_ov=0.85), 10, 10 * SUGIYAMA, 400.0, (200.0, 400.0), 1e-3),
    ("idm-decays", dict(law="idm"), 8, 160.0, 150.0, (40.0, 150.0), 1e-3),
    ("cacc-theta0", dict(law="cacc", kappa=0.5, theta=0.0), 22, 230.0, 150.0, (45.0, 150.0), 2.5e-4),
    ("cacc-theta0.1", dict(law="cacc", kappa=0.5, theta=0.1), 22, 230.0, 150.0, (45.0, 150.0), 2.5e-4),
    ("davis-lag-delay", dict(law="davis", model="general", alpha=1.0, k=0.3, tau=0.1, td=0.1), 10, 10 * SUGIYAMA,
     200.0, (80.0, 200.0), 1e-3),
    ("ovm-delay-xi", dict(law="ovm", model="general", a_ov=1.5, td=0.1, xi=0.3), 10, 10 * SUGIYAMA, 200.0,
     (50.0, 200.0), 2e-3),
]


@pytest.mark.parametrize("name, law, n, length, duration, window, rel", TIME_DOMAIN, ids=[c[0] for c in TIME_DOMAIN])
def test_euler_map_agrees_with_the_kernel(name, law, n, length, duration, window, rel):
    """The kernel on a ring, vehicle 1 moved 1e-6 m (no clip acts: a_max = 10): the growth rate of the RMS headway
    deviation over a late window, where the leading mode dominates, is ring_growth(..., dt=0.01) within 0.1 % (0.2 %,
    0.025 %: `TIME_DOMAIN`); the cases are chosen with |rate| >= 0.008 1/s and the next mode well below. Where
    continuous time applies, its rate differs from the Euler map's by more than the fit's error, so the check tells
    the two apart."""
    t, rms_H, _, models, v = kernel_ring(law, n, length, duration)
    measured = fitted_rate(t, rms_H, *window)
    predicted = st.ring_growth(models, v, dt=DT)
    assert abs(predicted) > 0.008
    assert measured == pytest.approx(predicted, rel=rel)
    if models[0].td == 0 and models[0].theta == 0:
        assert abs(measured - predicted) < 0.5 * abs(st.ring_growth(models, v) - predicted)


def test_mixed_ring_agrees_with_the_kernel():
    """A mixed ring, vehicle 1 a Davis ACC (alpha = 2, k = 1, h = 1) and seven IDM drivers, on 160 m: the kernel's
    decay rate is ring_growth(..., dt=0.01) within 0.1 %, and differs from that of the all-IDM ring."""
    vehicles = [dict(index=1, law="davis", alpha=2.0, k=1.0, h=1.0)]
    t, rms_H, _, models, v = kernel_ring(dict(law="idm"), 8, 160.0, 150.0, vehicles=vehicles)
    assert [m.law for m in models] == ["davis"] + ["idm"] * 7
    measured = fitted_rate(t, rms_H, 40.0, 150.0)
    predicted = st.ring_growth(models, v, dt=DT)
    assert predicted < -0.03
    assert measured == pytest.approx(predicted, rel=1e-3)
    idm = [models[1]] * 8
    assert abs(st.ring_growth(idm, flow_speed(idm, 160.0), dt=DT) - predicted) > 0.1 * abs(predicted)


def test_cacc_at_theta_0_with_unit_loop_gain_follows_vehicle_1s_rule():
    """cacc with kappa = 1, theta = 0 (the defaults): on a ring the feed-forward closes a loop whose only delay is
    vehicle 1 reading vehicle N's acceleration of the previous step. The Euler map predicts a fast growth (about
    10 1/s at dt = 0.01, barely changing at dt = 0.001: no continuous-time limit), and the kernel's accelerations
    grow at that rate (within 1 %) from 0.5 s, once the slow modes' share has been left behind, until their RMS is
    1 m/s^2, well below the clip at 10 m/s^2."""
    n = 22
    t, _, rms_a, models, v = kernel_ring(dict(law="cacc", kappa=1.0, theta=0.0), n, 230.0, 2.0, every=1)
    predicted = st.ring_growth(models, v, dt=DT)
    assert 5 < predicted < 20
    assert st.ring_growth(models, v, dt=0.001) == pytest.approx(predicted, rel=0.1)
    t1 = t[np.argmax(rms_a > 1.0)]
    assert 1.2 < t1 < 1.6
    assert fitted_rate(t, rms_a, 0.5, t1) == pytest.approx(predicted, rel=0.01)


# --- sanity: nonlinear runs --------------------------------------------------------------------------------------


@pytest.mark.parametrize("a_ov, stable", [(1.5, True), (0.9, False)])
def test_ring_returns_to_uniform_flow_iff_linearly_stable(a_ov, stable):
    """OVM at Sugiyama's density, 22 vehicles on 230 m, vehicle 1 moved 0.5 m, 600 s: where ring_growth < 0 the
    ring returns to uniform flow (the RMS headway deviation falls 100-fold), where > 0 the perturbation grows (after
    the stable modes have decayed, the RMS rises 10-fold from its lowest, above its start). (Lower a_ov grows
    faster, but this OVM's jam then ends in a collision, H < 0, within 600 s: at a_ov = 0.6, 0.8, 0.85.)"""
    n = 22
    t, rms_H, _, models, v = kernel_ring(dict(law="ovm", a_ov=a_ov), n, 230.0, 600.0, dx=0.5, every=100)
    g = st.ring_growth(models, v)
    assert (g < 0) == stable == st.ring_stable(models, v) == st.ring_stable(models, v, dt=DT)
    if stable:
        assert rms_H[-1] < 1e-2 * rms_H[0]
    else:
        assert rms_H[-1] > 10 * rms_H.min() and rms_H[-1] > 2 * rms_H[0]
