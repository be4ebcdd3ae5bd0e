"""Calibration (accplat.calibrate) recovers known parameters from synthetic traces that tests/naive.py made: the
plain-Python reference platoon (positions as the state), not accplat's kernel, so a fit that recovers the truth
also checks that the fit's simulation is the same scheme as the one that made the trace.

The leader's acceleration is constant between knots every KNOT = 2 s, and the trace is sampled every EVERY = 10
steps of dt = 0.01 s (10 Hz), a whole number of samples per knot: the fit's leader (its recorded speed, linear
between samples, differenced per step) is then the leader naive.py integrated, up to rounding. Its speed goes
through cruising, braking to a crawl, stop-and-go at 1.5-6 m/s (where IDM's s0 shows), free acceleration, swings
between 14 and 26 m/s and driving near IDM's v0 (where (v/v0)^delta shows), 300 s in all; two followers start at
the law's equilibrium gap for the leader's initial speed and are fitted with one parameter set (follower = 0).
The accelerations stay below 1.7 m/s^2 in magnitude, inside the actuator's clip [-9, 3] m/s^2, which both sides
apply.
"""

import csv
import math

import numpy as np
import pytest

import naive
from accplat import api, config
from accplat.kinds import calibration

DT = 0.01
EVERY = 10  # a sample every 10 steps: 10 Hz, 0.1 s
KNOT = 2.0  # [s] the leader's acceleration is constant between knots; 20 samples per knot
D = 5.0
LIMITS = dict(a_max=3.0, b_max=9.0)  # the actuator's clip, the same on both sides (never reached here)
# (seconds, lowest, highest knot speed [m/s]) of the leader's phases
PHASES = ((30, 18, 22), (20, 3, 6), (40, 1.5, 6), (20, 22, 27), (40, 14, 26), (20, 4, 10), (30, 20, 27),
          (30, 8, 14), (40, 2, 8), (30, 20, 26))
V_LEAD0 = 20.0
FOLLOWERS = 2
SIGMA_POSITION, SIGMA_SPEED = 0.1, 0.05  # [m], [m/s]: the measurement noise of the noisy traces

DAVIS = dict(alpha=0.8, k=0.6, h=1.2)
IDM = dict(a_idm=1.2, b_idm=1.8, T=1.3, s0=2.5, v0=28.0)  # delta fixed at IDM_DELTA: not fitted
IDM_DELTA = 4.0
TRUTH = dict(davis=DAVIS, idm=IDM)
# What each fit is told besides the trace: the limits and D as naive.py had them; the law's parameters that are not
# fitted at their true values (davis's v_max, never reached: H/h stays below 25 m/s; IDM's delta).
FIXED = dict(davis=dict(v_max=32.0, D=D, dt=DT, **LIMITS), idm=dict(delta=IDM_DELTA, D=D, dt=DT, **LIMITS))


def leader_knots(seed=7):
    """The leader's speed at t = 0, KNOT, 2 KNOT, ...: within each phase a knot drawn in the phase's band, the step
    from the knot before at most 1.5 m/s^2 times KNOT."""
    rng = np.random.default_rng(seed)
    v = [V_LEAD0]
    for seconds, lo, hi in PHASES:
        for _ in range(round(seconds / KNOT)):
            step = float(np.clip(rng.uniform(lo, hi) - v[-1], -1.5 * KNOT, 1.5 * KNOT))
            v.append(round(v[-1] + step, 3))
    return v


def equilibrium_gap(law, v):
    """The law's equilibrium gap at speed v (davis: h v, Eq. 3.3; IDM: s*(v) / sqrt(1 - (v/v0)^delta))."""
    if law == "davis":
        return DAVIS["h"] * v
    p = IDM
    return (p["s0"] + p["T"] * v) / math.sqrt(1.0 - (v / p["v0"]) ** IDM_DELTA)


_RUNS = {}


def naive_run(law):
    """naive.py's platoon behind the knotted leader, every step: (leader position, leader speed, follower positions
    (steps, followers), follower speeds, gaps); computed once per session and law."""
    if law in _RUNS:
        return _RUNS[law]
    knots = leader_knots()
    per_knot = round(KNOT / DT)
    a_lead = [(v2 - v1) / KNOT for v1, v2 in zip(knots[:-1], knots[1:]) for _ in range(per_knot)]
    H0 = [equilibrium_gap(law, V_LEAD0)] * FOLLOWERS
    x0 = list(-np.cumsum(np.array(H0) + D))
    if law == "davis":
        gains, law_fn = DAVIS, None
    else:
        gains, law_fn = dict(alpha=0.0, k=0.0, h=1.0), naive.idm(a=IDM["a_idm"], b=IDM["b_idm"], v0=IDM["v0"],
                                                                  T=IDM["T"], s0=IDM["s0"], delta=IDM_DELTA)
    H, v, _ = naive.simulate(gains["alpha"], gains["k"], gains["h"], LIMITS["a_max"], FIXED["davis"]["v_max"], 0.0,
                             0, 0.0, x0, [V_LEAD0] * FOLLOWERS, [0.0] * FOLLOWERS, 0.0, V_LEAD0, a_lead, DT, D=D,
                             b_max=LIMITS["b_max"], law=law_fn)
    x_lead = np.array(naive.leader_positions(V_LEAD0, a_lead, DT))
    v_lead = [V_LEAD0]
    for a in a_lead:  # as naive.simulate advances the leader's speed
        v_lead.append(max(v_lead[-1] + a * DT, 0.0))
    H, v, v_lead = np.array(H), np.array(v), np.array(v_lead)
    assert v_lead.min() > 1.0  # the speed floor never acts: the interpolated recorded speed is the leader's
    x = x_lead[:, None] - np.cumsum(H + D, axis=1)  # x_n = x_{n-1} - D - H_n
    _RUNS[law] = (x_lead, v_lead, x, v, H)
    return _RUNS[law]


def write_trace(path, law, noise_seed=None):
    """The trace at 10 Hz as CSV (time, vehicle, position, speed); with noise_seed, Gaussian measurement noise
    (SIGMA_POSITION on every position, SIGMA_SPEED on every speed, clipped at 0) from that seed."""
    x_lead, v_lead, x, v, _ = naive_run(law)
    rows = np.arange(0, x_lead.size, EVERY)
    X, V = np.c_[x_lead, x][rows], np.c_[v_lead, v][rows]
    if noise_seed is not None:
        rng = np.random.default_rng(noise_seed)
        X = X + rng.normal(0.0, SIGMA_POSITION, X.shape)
        V = np.maximum(V + rng.normal(0.0, SIGMA_SPEED, V.shape), 0.0)
    with open(path, "w", newline="") as fh:
        out = csv.writer(fh)
        out.writerow(["time", "vehicle", "position", "speed"])
        for i, step in enumerate(rows):
            for n in range(X.shape[1]):
                out.writerow([repr(round(float(step * DT), 10)), n, repr(float(X[i, n])), repr(float(V[i, n]))])
    return path


def fit(tmp_path, law, noise_seed=None):
    """The calibration's report of `law`'s TRUTH names, from the default search ranges, 10 s bootstrap segments
    (30 of them, over the 300 s)."""
    trace = write_trace(tmp_path / f"{law}.csv", law, noise_seed)
    got = api.calibrate(trace, law=law, fit=",".join(TRUTH[law]), results_dir=tmp_path / "results", segment=10.0,
                        record=False, **FIXED[law])
    return got.report


@pytest.mark.slow
@pytest.mark.parametrize("law", ["davis", "idm"])
def test_a_noiseless_trace_gives_back_the_parameters_that_made_it(tmp_path, law):
    """Without noise the truth is an exact optimum (the gap RMSE is round-off there: the alignment test below), so
    the search from the parameters' default ranges ends at it: every fitted parameter within 1 % of the truth.
    Measured when written: davis within 3e-5, IDM (a_idm, b_idm, T, s0, v0) within 2e-5 relative, the gap RMSE
    2e-5 and 1e-4 m; what is left is the search's stopping tolerance, not a bias."""
    report = fit(tmp_path, law)
    assert not report["at_bounds"]
    for name, truth in TRUTH[law].items():
        assert report["parameters"][name] == pytest.approx(truth, rel=0.01), name
    assert report["rmse_gap"] < 1e-3


# The noisy fits' tolerance: |fitted - truth| <= Z * (the fit's own bootstrap standard error) + BIAS * |truth|. The
# linearised segment bootstrap covers the noise on the followers' gaps (the residuals); it does not cover the noise
# on the LEADER's recorded speed and on the first sample, which the fit takes as exact inputs (errors in variables):
# they may bias the fit slightly, hence a small allowance. Measured over noise seeds 1-20 (davis) and 1-15 (IDM)
# when this was written, |error| / se at most: alpha 1.6, k 1.5, h 3.1; a_idm 3.4, b_idm 2.1, T 2.4, s0 2.5, v0 1.4
# (no seed beyond 4 se); relative errors at most alpha 3.3 %, k 1.2 %, h 0.03 %; a_idm 0.11 %, b_idm 0.26 %,
# T 0.15 %, s0 0.61 %, v0 0.06 %. BIAS = 0.2 % is twice the largest error of a parameter whose se is tiny (h, a_idm).
# The bound says something: the test checks every standard error below 5 % of its value (measured at most: alpha
# 2.7 %, k 1.0 %, h 0.012 %; IDM's 0.3 %, s0's).
Z = 4.0
BIAS = 0.002
NOISE_SEED = 1


@pytest.mark.slow
@pytest.mark.parametrize("law", ["davis", "idm"])
def test_a_noisy_trace_gives_the_parameters_within_the_fits_own_uncertainty(tmp_path, law):
    """With Gaussian noise on every position (0.1 m) and speed (0.05 m/s), each fitted parameter within Z = 4 of
    the fit's stated bootstrap standard errors plus a 0.2 % allowance for the errors-in-variables bias (the comment
    above: what was measured over 15-20 seeds), and each standard error a number below 5 % of the value, so that the
    bound is not vacuous. The gap RMSE is then about the noise's, sqrt(2) x 0.1 m (two positions per gap): measured
    0.140-0.156 m, a little above it where the leader's speed noise, integrated, moves the simulated gap."""
    report = fit(tmp_path, law, NOISE_SEED)
    assert not report["at_bounds"]
    for name, truth in TRUTH[law].items():
        got, se = report["parameters"][name], report["uncertainty"][name]
        assert se is not None and 0.0 < se < 0.05 * abs(truth), (name, se)
        assert abs(got - truth) <= Z * se + BIAS * abs(truth), (name, got, truth, se)
    noise = math.sqrt(2.0) * SIGMA_POSITION
    assert 0.95 * noise < report["rmse_gap"] < 1.2 * noise


@pytest.mark.parametrize("law", ["davis", "idm"])
def test_the_objective_is_aligned_with_the_samples(tmp_path, law):
    """At the true parameters on a noiseless trace the fit's objective (TraceFit.squared, the search's) and its
    RMSEs are round-off, below 1e-6 m and 1e-6 m/s (measured: 2e-12 to 5e-12 m). An objective that compared each
    sample with the run one step (0.01 s) or one sample (0.1 s) off would leave the gap's change over that time:
    the naive run's is 0.01-0.02 m RMS over a step, 0.1-0.17 m over a sample, which the test checks to be far above
    the bound (a leader one step early or late would shift the gap by about v dt, 0.2 m, more still)."""
    trace = write_trace(tmp_path / f"{law}.csv", law)
    raw = api.calibration_config(trace, law, ",".join(TRUTH[law]), options=dict(FIXED[law], **TRUTH[law]))
    exp = config.resolve(config.apply_overrides(raw, []), "alignment", base_dir=tmp_path)
    tf = calibration.trace_fit(exp)
    x = np.array([TRUTH[law][n] for n in tf.names])
    squared = tf.squared(x[:, None], tf.windows(tf.fit_samples))
    assert squared.shape == (1,) and math.sqrt(squared[0]) < 1e-6
    got = tf.rmse(x, tf.fit_samples)
    assert got["rmse_gap"] < 1e-6 and got["rmse_speed"] < 1e-6
    assert tf.fit_samples.size == naive_run(law)[0].size // EVERY + 1  # every sample compared, the first included
    H = naive_run(law)[4]
    at = np.arange(0, H.shape[0] - EVERY, EVERY)
    one_step = np.sqrt(np.mean((H[at + 1] - H[at]) ** 2))
    one_sample = np.sqrt(np.mean((H[at + EVERY] - H[at]) ** 2))
    assert one_step > 1e-3 and one_sample > 1e-2, (one_step, one_sample)


def test_a_stretch_restarts_from_its_recorded_state(tmp_path):
    """A second of missing samples (the leader and the first follower, over the second around the knot where the
    leader's acceleration changes most) splits the trace into two stretches that end and start on the samples
    either side of the hole, exactly; each is simulated from its own first recorded state, so at the true
    parameters the objective is round-off again (below 1e-6 m). A fit that ran on through the hole (the leader's
    speed bridged linearly across its kink, which shifts its position for good) or restarted one sample off would
    be off by far more (the gap changes 0.1-0.17 m RMS over one sample)."""
    law = "davis"
    slopes = np.diff(leader_knots()) / KNOT
    knot = int(np.argmax(np.abs(np.diff(slopes))[20:120])) + 21  # a knot between 40 s and 240 s
    T = knot * KNOT
    assert abs(slopes[knot] - slopes[knot - 1]) > 0.5  # [m/s^2]: bridging it moves the leader by centimetres
    full = write_trace(tmp_path / "full.csv", law)
    rows = full.read_text().splitlines()
    kept = [rows[0]] + [r for r in rows[1:] if not (r.split(",")[1] in ("0", "1") and
                                                     T - 0.5 - 1e-9 <= float(r.split(",")[0]) <= T + 0.5 + 1e-9)]
    assert len(rows) - len(kept) == 2 * 11
    trace = tmp_path / "holed.csv"
    trace.write_text("\n".join(kept) + "\n")
    raw = api.calibration_config(trace, law, ",".join(TRUTH[law]), options=dict(FIXED[law], **TRUTH[law]))
    exp = config.resolve(config.apply_overrides(raw, []), "holed", base_dir=tmp_path)
    tf = calibration.trace_fit(exp)
    t = tf.trace.time
    assert [(float(t[s.first]), float(t[s.last])) for s in tf.stretches] == \
        [pytest.approx((0.0, T - 0.6)), pytest.approx((T + 0.6, 300.0))]
    x = np.array([TRUTH[law][n] for n in tf.names])
    squared = tf.squared(x[:, None], tf.windows(tf.fit_samples))
    assert math.sqrt(squared[0]) < 1e-6
    got = tf.rmse(x, tf.fit_samples)
    assert got["rmse_gap"] < 1e-6 and got["rmse_speed"] < 1e-6
    assert tf.fit_samples.size == naive_run(law)[0].size // EVERY + 1 - 11  # every recorded sample compared
