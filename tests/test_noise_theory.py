"""The kernel's noise tested as statistics: an ensemble's estimate against exact theory, within its sampling error.

The platoon is the paper's davis law (alpha = 2/s, k = 1/s, h = 1 s; string stable, |G(i w)| = 1/|1 + i w| <= 1)
behind a steady leader at v0 = 16 m/s, five followers, a_max = 50 m/s^2. Over the ensemble the speeds stay far
from 0 and v_max = 32 m/s, the headways far from 0 and the clip never binds (each ensemble checks the latter two),
so the law is linear and the kernel's Euler step is exactly the linear recursion x_{k+1} = F x_k + G w_k of
tests/noise_theory.py. Its stationary covariance solves the discrete Lyapunov equation P = F P F^T + G G^T: the
variances here are exact for the discrete scheme at any dt (not the continuous-time limit), to sampling error only.

Every tolerance is 4 standard errors (SE) of the estimate under the theory being checked (a false failure about 6e-5
per comparison for a normal estimate), and every ensemble is large enough that a 10 % error in the theory fails:
each test checks that too. Seeds are fixed, so the outcome is deterministic.
"""

import math

import numpy as np
import pytest

import noise_theory as nt
from accplat import config, simulate

V0 = 16.0  # the leader's speed [m/s]
N = 5  # followers
ALPHA, K, H_TIME, A_MAX = 2.0, 1.0, 1.0, 50.0
Z = 4.0  # the tolerance in standard errors


def experiment(dt, duration, order="explicit", seed=1, alpha=ALPHA, **noise):
    raw = dict(kind="single", model=dict(law="davis", vehicles=N, alpha=alpha, k=K, h=H_TIME, a_max=A_MAX),
               leader=dict(profile="steady", v0=V0),
               numerics=dict(duration=duration, dt=dt, update_order=order),
               noise=dict(seed=seed, **noise))
    return config.resolve(raw, "noise-theory")


def ensemble(exp, members):
    """run_batch over the given ensemble members; checks that the linearisation holds in every run."""
    _, a_lead = simulate.leader(exp)
    assert not a_lead.any()  # a steady leader
    out = simulate.run_batch([simulate.platoon(exp, member=m) for m in members], a_lead, exp.numerics)
    assert not out["status"].any()  # no collision, no divergence
    assert out["peak_abs_a"].max() < A_MAX  # the clip never bound
    assert out["min_headway"].min() > 0.5 * H_TIME * V0  # V_op = H/h, far from its limits 0 and v_max
    return out


def variance_within(sample_var, theory_var, m):
    """|sample variance - theory| <= Z SE, SE = theory sqrt(2 / (m - 1)): the sampling SE of the variance of m
    independent normal deviates (the state is Gaussian: a linear map of Gaussian noise)."""
    return np.abs(sample_var - theory_var) <= Z * theory_var * math.sqrt(2.0 / (m - 1))


def check_stationary_variances(exp, F, G, P0, members, rival=None):
    """The ensemble's final headway and speed deviations against the stationary covariance of (F, G), from the
    start covariance P0; `rival`, another (F, G) whose variances must fail the same check at some vehicle. Returns
    the numbers for the report in a failure message."""
    m = len(members)
    steps = round(exp.numerics.duration / exp.numerics.dt)
    assert nt.spectral_radius(F) < 1.0  # a stable map: P exists and is the limit of P_k
    P = nt.stationary_covariance(F, G)
    var_h, var_u = nt.headway_speed_variances(P, N)
    # the residual transient: the exact covariance at the final time from the equilibrium start, against P
    res_h, res_u = nt.headway_speed_variances(nt.covariance_after(F, G, P0, steps) - P, N)
    se_h, se_u = var_h * math.sqrt(2.0 / (m - 1)), var_u * math.sqrt(2.0 / (m - 1))
    assert np.all(np.abs(res_h) < 1e-6 * se_h) and np.all(np.abs(res_u) < 1e-6 * se_u)

    out = ensemble(exp, members)
    dh = out["final_headway"] - H_TIME * V0
    du = out["final_speed"] - V0
    s_h, s_u = dh.var(axis=0, ddof=1), du.var(axis=0, ddof=1)
    report = (f"speed var sim {np.round(s_u, 5)} theory {np.round(var_u, 5)} SE {np.round(se_u, 5)}; "
              f"headway var sim {np.round(s_h, 5)} theory {np.round(var_h, 5)} SE {np.round(se_h, 5)}")
    assert variance_within(s_u, var_u, m).all(), report
    assert variance_within(s_h, var_h, m).all(), report
    # the mean deviation is exactly 0 (E x_k = F^k x_0 = 0): within Z SE, SE = sqrt(var / m)
    assert np.all(np.abs(du.mean(axis=0)) <= Z * np.sqrt(var_u / m)), report
    assert np.all(np.abs(dh.mean(axis=0)) <= Z * np.sqrt(var_h / m)), report
    # sharp enough: a theory 10 % off (a wrong coefficient; a missing sqrt(dt) is far more) fails at every vehicle
    for wrong in (0.9, 1.1):
        assert not variance_within(s_u, wrong * var_u, m).any(), report
        assert not variance_within(s_h, wrong * var_h, m).any(), report
    if rival is not None:
        rival_h, rival_u = nt.headway_speed_variances(nt.stationary_covariance(*rival), N)
        assert not (variance_within(s_u, rival_u, m).all() and variance_within(s_h, rival_h, m).all()), report
    return report


M_STATIONARY = 16000  # SE of a variance 1.1 %: 4 SE is 4.5 %, a 10 % error is 9 SE


@pytest.mark.parametrize("dt, order", [(0.01, "explicit"), (0.1, "explicit"), (0.1, "semi_implicit")])
def test_acceleration_noise_stationary_variances(dt, order):
    """Acceleration noise (sigma_a = 0.5 m/s^1.5, Euler-Maruyama: sigma_a sqrt(dt) xi added to each speed step):
    each follower's headway and speed variance at t = 20 s over 16000 members against the diagonal of the
    stationary P of the discrete Lyapunov equation, within 4 SE (SE = P sqrt(2/(M-1)), a normal variance's), and
    the mean deviation within 4 SE of 0. The run starts at equilibrium (zero covariance); the exact covariance at
    t = 20 s differs from P by less than 1e-6 SE (slowest mode |eig F| about 1 - dt, in Jordan chains of length
    N), so the transient is negligible. At dt = 0.1 the discrete variances differ from the continuous-time ones by
    up to 25 % and the two update orders' by 6 to 13 %: each order is checked against its own F, and at dt = 0.1
    the other order's F must fail (the test sees the kernel's update order)."""
    exp = experiment(dt, 20.0, order, sigma_a=0.5)
    F, G = nt.linear_map(N, ALPHA, K, H_TIME, dt, sigma_a=0.5, order=order)
    other = "semi_implicit" if order == "explicit" else "explicit"
    rival = nt.linear_map(N, ALPHA, K, H_TIME, dt, sigma_a=0.5, order=other) if dt >= 0.1 else None
    check_stationary_variances(exp, F, G, nt.initial_covariance(N), range(M_STATIONARY), rival)


@pytest.mark.parametrize("tau_c", [0.5, 0.0])
def test_sensing_errors_stationary_variances(tau_c):
    """Ornstein-Uhlenbeck sensing errors of the headway (sigma 0.5 m) and of the speed ahead (sigma 0.2 m/s),
    correlation time tau_c = 0.5 s, or white (tau_c = 0: a fresh error each step), no acceleration noise: the
    augmented state (h, u, e_H, e_dv) has the exact OU discretisation e <- rho e + sigma sqrt(1 - rho^2) z,
    rho = exp(-dt/tau_c), and the errors start from their stationary law. Each follower's headway and speed
    variance at t = 20 s over 16000 members against the augmented Lyapunov equation's P, within 4 SE, as in the
    acceleration-noise test (the residual transient again below 1e-6 SE)."""
    dt = 0.01
    noise = dict(sigma_headway=0.5, sigma_dv=0.2, tau_c=tau_c)
    exp = experiment(dt, 20.0, **noise)
    F, G = nt.linear_map(N, ALPHA, K, H_TIME, dt, **noise)
    P0 = nt.initial_covariance(N, noise["sigma_headway"], noise["sigma_dv"])
    check_stationary_variances(exp, F, G, P0, range(M_STATIONARY))


def recovered_error(tr, which):
    """The sensing error each follower saw at each recorded step, backed out of a trajectory (sigma_a = 0, one
    kind of error on): the applied a is the command A (no clip binds), and for davis
    A - (alpha (H/h - v) + k (v_front - v)) = alpha/h e_H, or = k e_dv."""
    H, v, a = tr["H"], tr["v"], tr["a"]
    v_front = np.column_stack([tr["v_lead"], v[:, :-1]])
    residual = a - (ALPHA * (H / H_TIME - v) + K * (v_front - v))
    return residual * (H_TIME / ALPHA) if which == "headway" else residual / K


M_ERRORS = 6000  # members; with N = 5 independent followers each, 30000 samples per step


@pytest.mark.parametrize("which, sigma, tau_c", [("headway", 0.5, 0.5), ("speed", 0.2, 0.5), ("headway", 0.5, 0.0)])
def test_sensing_error_variance_and_autocorrelation(which, sigma, tau_c):
    """The OU sensing error itself, backed out of each follower's command (recovered_error) in run_trajectory's
    rows, over 6000 members x 5 followers (independent deviates per vehicle and member: 30000 independent samples
    per step). At steps 0 (the stationary initial draw), 1, 60 and 150: variance sigma^2 within 4 SE
    (SE = sigma^2 sqrt(2/(n-1))) and mean 0 within 4 sigma/sqrt(n). Autocorrelation from steps 0 and 50 at lags L
    of 1, 10, 30, 50 and 100 steps: the ensemble's Pearson r against rho^L = exp(-L dt/tau_c) (0 for white errors)
    by Fisher's z, atanh r ~ N(atanh rho^L, 1/(n-3)) for normal pairs, within 4/sqrt(n-3). Sharp: a correlation
    time 10 % off fails at some lag, and so does a variance 10 % off. Neighbouring followers' errors are
    uncorrelated (Fisher's z over the members, within 4/sqrt(M-3))."""
    dt = 0.01
    noise = dict(sigma_headway=sigma if which == "headway" else 0.0, sigma_dv=sigma if which == "speed" else 0.0,
                 tau_c=tau_c)
    exp = experiment(dt, 1.5, **noise)
    _, a_lead = simulate.leader(exp)
    e = np.empty((M_ERRORS, a_lead.size + 1, N))
    for m in range(M_ERRORS):
        tr = simulate.run_trajectory(simulate.platoon(exp, member=m), a_lead, exp.numerics, every=1)
        assert tr["rows"] == a_lead.size + 1 and np.abs(tr["a"]).max() < A_MAX
        e[m] = recovered_error(tr, which)
    # independent deviates per vehicle (vehicles 2j and 2j + 1 share a Philox block): neighbours uncorrelated,
    # Fisher's z within 4/sqrt(M - 3)
    for step in (0, 60):
        for i in range(N - 1):
            r = np.corrcoef(e[:, step, i], e[:, step, i + 1])[0, 1]
            assert abs(math.atanh(r)) <= Z / math.sqrt(M_ERRORS - 3), (step, i, r)
    e = e.transpose(1, 0, 2).reshape(a_lead.size + 1, M_ERRORS * N)  # (step, sample)
    n = e.shape[1]
    for step in (0, 1, 60, 150):
        s = e[step].var(ddof=1)
        assert abs(s - sigma ** 2) <= Z * sigma ** 2 * math.sqrt(2.0 / (n - 1)), (step, s, sigma ** 2)
        assert abs(e[step].mean()) <= Z * sigma / math.sqrt(n), (step, e[step].mean())
        assert abs(s - 1.1 * sigma ** 2) > Z * 1.1 * sigma ** 2 * math.sqrt(2.0 / (n - 1))
    fisher_tol = Z / math.sqrt(n - 3)
    caught = False
    for origin in (0, 50):
        for lag in (1, 10, 30, 50, 100):
            r = np.corrcoef(e[origin], e[origin + lag])[0, 1]
            theory = math.exp(-lag * dt / tau_c) if tau_c > 0.0 else 0.0
            assert abs(math.atanh(r) - math.atanh(theory)) <= fisher_tol, (origin, lag, r, theory)
            if tau_c > 0.0:
                wrong = math.exp(-lag * dt / (1.1 * tau_c))
                caught = caught or abs(math.atanh(r) - math.atanh(wrong)) > fisher_tol
    assert caught or tau_c == 0.0


def final_speeds(exp, members):
    _, a_lead = simulate.leader(exp)
    return simulate.run_batch([simulate.platoon(exp, member=m) for m in members], a_lead,
                              exp.numerics)["final_speed"]


def test_member_and_seed_semantics():
    """The noise is a pure function of (seed, member, vehicle, step, stream): the same (seed, member) gives the
    same bits twice, in a batch of any size (lanes or scalar path) and in run_trajectory; two members or two seeds
    differ by O(1) of the noise; and a sweep cell (alpha changed by 1e-6 relative) sees the same noise (common
    random numbers), so its final speed deviations move by O(1e-6) relative, far within 1e-3. With every sigma 0
    the equilibrium is kept exactly."""
    exp = experiment(0.01, 20.0, sigma_a=0.5, sigma_headway=0.3, sigma_dv=0.1, tau_c=0.5)
    members = range(64)  # the lanes path
    base = final_speeds(exp, members)
    assert np.array_equal(base, final_speeds(exp, members))
    alone = final_speeds(exp, [7])  # one run: the scalar path
    assert np.array_equal(alone[0], base[7])
    _, a_lead = simulate.leader(exp)
    tr = simulate.run_trajectory(simulate.platoon(exp, member=7), a_lead, exp.numerics, every=1)
    assert np.array_equal(tr["v"][-1], base[7]) and np.array_equal(tr["final_speed"], base[7])

    du = base - V0
    scale = np.sqrt((du ** 2).mean())  # the noise's typical speed deviation
    assert scale > 0.05
    # two members, two seeds: independent noise, differences of the order of the deviations themselves
    assert np.sqrt(((du[0] - du[1]) ** 2).mean()) > 0.3 * scale
    other_seed = final_speeds(experiment(0.01, 20.0, seed=2, sigma_a=0.5, sigma_headway=0.3, sigma_dv=0.1,
                                         tau_c=0.5), members) - V0
    assert np.sqrt(((other_seed - du) ** 2).mean()) > 0.3 * scale
    # common random numbers across a sweep
    nudged = final_speeds(experiment(0.01, 20.0, alpha=ALPHA * (1 + 1e-6), sigma_a=0.5, sigma_headway=0.3,
                                     sigma_dv=0.1, tau_c=0.5), members) - V0
    assert not np.array_equal(nudged, du)
    assert np.abs(nudged - du).max() <= 1e-3 * scale
    # no noise: the deterministic equilibrium, exactly
    quiet = final_speeds(experiment(0.01, 20.0), range(2))
    assert np.all(quiet == V0)
