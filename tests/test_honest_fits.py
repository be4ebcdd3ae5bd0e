"""Fits that say what the data cannot tell (accplat.calibrate): limits the trace exceeds raised and reported, the
bootstrap's correlations and confounded pairs, and a verdict on string stability that is "undetermined" where the
bootstrap's replicates or a bound's profile disagree."""

import math
from pathlib import Path

import numpy as np
import pytest

from accplat import api, calibrate as cal, config
from accplat.kinds import calibration
from realdata import real


def ramp_trace(path: Path, a_up=1.5, a_down=-2.5) -> Path:
    """A tidy trace at 10 Hz, 60 s: the leader at 15 m/s; the follower 30 m behind, at 10 m/s for 10 s, then
    accelerating at a_up for 4 s, cruising 16 s, braking at a_down for 2 s, cruising: its recorded accelerations'
    extremes are a_up and a_down exactly (a Savitzky-Golay quadratic is exact on the linear parts)."""
    t = np.round(np.arange(0, 60.0001, 0.1), 10)
    v = 10 + a_up * np.clip(t - 10, 0, 4) + a_down * np.clip(t - 30, 0, 2)
    x = -30 + np.concatenate([[0], np.cumsum((v[1:] + v[:-1]) / 2 * 0.1)])
    rows = ["time,vehicle,position,speed"]
    for k in range(t.size):
        tk = float(t[k])
        rows += [f"{tk!r},0,{15 * tk + 200!r},15.0", f"{tk!r},1,{float(x[k])!r},{float(v[k])!r}"]
    path.write_text("\n".join(rows) + "\n")
    return path


def trace_fit(trace, fit="alpha,k,h", **options):
    raw = api.calibration_config(trace, "davis", fit, options=options)
    exp = config.resolve(config.apply_overrides(raw, []), "honest", base_dir=Path(trace).parent)
    return exp, calibration.trace_fit(exp)


def test_a_limit_the_trace_exceeds_is_raised_for_the_fit(tmp_path):
    trace = ramp_trace(tmp_path / "ramp.csv")
    exp, tf = trace_fit(trace)  # the default model: a_max = b_max = 1
    assert exp.sweep.keep_limits == ""
    r = tf.limits_raised
    assert set(r) == {"a_max", "b_max"}
    assert r["a_max"]["recorded"] == pytest.approx(1.5, rel=1e-9) and r["b_max"]["recorded"] == pytest.approx(2.5)
    assert r["a_max"]["model"] == 1.0 and r["a_max"]["fit"] == pytest.approx(cal.RAISE_LIMIT * 1.5)
    assert tf.model.a_max == pytest.approx(1.8) and tf.model.b_max == pytest.approx(3.0)
    # a limit the trace does not reach stays
    _, tf = trace_fit(trace, a_max=1.6, b_max=2.6, sweep__keep_limits="")
    assert tf.model.a_max == 1.6 and tf.limits_raised == {}


def test_a_limit_given_or_fitted_is_the_users(tmp_path):
    trace = ramp_trace(tmp_path / "ramp.csv")
    exp, tf = trace_fit(trace, a_max=1.0)  # given: kept, though the trace exceeds it; b_max not given: raised
    assert exp.sweep.keep_limits == "a_max"
    assert set(tf.limits_raised) == {"b_max"} and tf.model.a_max == 1.0
    _, tf = trace_fit(trace, fit="alpha,k,h,a_max")
    assert set(tf.limits_raised) == {"b_max"}
    _, tf = trace_fit(trace, sweep__limits="model")
    assert tf.limits_raised == {} and tf.model.a_max == 1.0 and tf.model.b_max == 1.0


def test_keep_limits_names_only_limits(tmp_path):
    with pytest.raises(config.ConfigError, match="sweep.keep_limits: 'alpha' is not a limit; allowed a_max, b_max"):
        trace_fit(ramp_trace(tmp_path / "ramp.csv"), sweep__keep_limits="alpha")


def test_correlation_is_the_bootstraps_and_names_the_confounded_pairs():
    """The matrix is np.corrcoef of the shifts; a pair above CONFOUNDED is named; a parameter that never moves
    correlates with none; one parameter, or too few replicates, give none."""
    rng = np.random.default_rng(2)
    a = rng.normal(size=400)
    steps = np.c_[a, -a + 0.05 * rng.normal(size=400), rng.normal(size=400), np.zeros(400)]
    steps[7] = np.nan  # a singular replicate: left out
    names = ("alpha", "k", "h", "tau")
    matrix, pairs = cal.correlation(names, steps)
    ok = np.isfinite(steps).all(axis=1)
    expected = np.corrcoef(steps[ok][:, :3], rowvar=False)
    assert matrix["alpha"]["k"] == pytest.approx(expected[0, 1]) and matrix["alpha"]["h"] == pytest.approx(
        expected[0, 2])
    assert matrix["alpha"]["k"] < -0.99 and pairs == [["alpha", "k"]]
    assert matrix["tau"]["alpha"] is None and matrix["alpha"]["tau"] is None
    assert cal.correlation(("alpha",), steps[:, :1]) == (None, [])
    assert cal.correlation(names, steps[:2]) == (None, [])


def davis_fit(tmp_path):
    return trace_fit(ramp_trace(tmp_path / "ramp.csv"))[1]


def replicate_verdicts(tf, xs):
    """Each parameter set's verdict, one api.stability call per speed: the independent computation."""
    speeds = np.percentile(tf.speed[tf.fit_samples], cal.VERDICT_PERCENTILES)
    return np.array([all(api.stability(law="davis", v=float(v), **dict(zip(tf.names, x)))
                         ["string_stable"] for v in speeds) for x in xs])


@pytest.mark.parametrize("spread,expected", [(0.0, True), (0.25, "undetermined")])
def test_the_verdict_stands_only_where_the_replicates_agree(tmp_path, spread, expected):
    """davis at alpha = 0.8, h = 1.2 with k near its string-stability threshold (Eq. 4.10's low-frequency
    condition, k >= 1/h - alpha/2 = 0.433): replicates spread by `spread` in k fall on both sides. The agreement
    is the share of replicates whose own analysis gives the fitted verdict (checked one by one with
    api.stability), and below AGREEMENT the verdict is undetermined."""
    tf = davis_fit(tmp_path)
    bounds = [tf.bounds[n] for n in tf.names]
    x = np.array([dict(alpha=0.8, k=0.5, h=1.2)[n] for n in tf.names])
    rng = np.random.default_rng(0)
    steps = np.zeros((200, x.size))
    steps[:, tf.names.index("k")] = rng.normal(0.0, spread, 200) if spread else 0.0
    got = tf.verdict(x, steps, bounds, [], cal.Search())
    point = replicate_verdicts(tf, [x])[0]
    reps = np.clip(x + steps, [b[0] for b in bounds], [b[1] for b in bounds])
    agreement = float(np.mean(replicate_verdicts(tf, reps) == point))
    assert got["string_agreement"] == pytest.approx(agreement)
    assert got["string_stable"] == expected and (expected == "undetermined") == (agreement < cal.AGREEMENT)
    assert point and len(got["string_speeds"]) == 3 and got["profiles"] == {}
    if spread:
        assert 0.3 < agreement < 0.9


def test_a_parameter_at_a_bound_makes_the_verdict_wait_for_its_profile(tmp_path, monkeypatch):
    """A parameter at a bound: the verdict stands only if it holds all along that parameter's profile; one flip
    makes it undetermined, although every replicate agrees."""
    tf = davis_fit(tmp_path)
    bounds = [tf.bounds[n] for n in tf.names]
    x = np.array([dict(alpha=0.8, k=0.5, h=1.2)[n] for n in tf.names])  # stable
    asked = []

    def profile(verdicts):
        def fake(i, x, bounds):
            asked.append(tf.names[i])
            return [dict(value=float(j), objective=1.0, string_stable=v) for j, v in enumerate(verdicts)]
        return fake

    monkeypatch.setattr(tf, "profile", profile([True, True, True]))
    got = tf.verdict(x, np.zeros((50, x.size)), bounds, ["k"], cal.Search())
    assert got["string_stable"] is True and asked == ["k"] and got["string_agreement"] == 1.0
    monkeypatch.setattr(tf, "profile", profile([True, False, True]))
    got = tf.verdict(x, np.zeros((50, x.size)), bounds, ["k"], cal.Search())
    assert got["string_stable"] == "undetermined" and got["profiles"]["k"][1]["string_stable"] is False


@pytest.mark.slow
def test_a_profile_holds_its_parameter_and_refits_the_others(tmp_path):
    """k held at PROFILE_POINTS values across its range, alpha and h re-fitted from x: each point's objective is
    at most that of x with only k moved (the re-fit never makes it worse than where it starts), and its verdict is
    that point's own linear analysis."""
    tf = davis_fit(tmp_path)
    tf._fit_windows = tf.windows(tf.fit_samples)
    bounds = [tf.bounds[n] for n in tf.names]
    x = np.array([dict(alpha=0.8, k=0.0, h=1.2)[n] for n in tf.names])
    rows = tf.profile(tf.names.index("k"), x, bounds)
    assert [r["value"] for r in rows] == pytest.approx(np.linspace(*tf.bounds["k"], cal.PROFILE_POINTS))
    for r in rows:
        moved = x.copy()
        moved[tf.names.index("k")] = r["value"]
        assert r["objective"] <= math.sqrt(float(tf.squared(moved[:, None])[0])) + 1e-12
        assert r["string_stable"] in (True, False)


def test_at_bounds_is_a_small_share_of_the_range():
    bounds = [(0.0, 5.0), (0.3, 3.0), (0.05, 5.0)]
    x = np.array([0.02, 3.0 - 0.01, 2.0])
    assert cal.at_bounds(("k", "h", "alpha"), x, bounds) == ["k", "h"]
    assert cal.at_bounds(("k", "h", "alpha"), np.array([0.03, 2.98, 2.0]), bounds) == []


def test_the_verdict_in_words():
    speeds = [dict(speed=10.0, peak_gain=1.08, string_stable=False)]
    base = dict(string_speeds=speeds, string_agreement=0.56, profiles={"k": [dict(string_stable=True),
                                                                            dict(string_stable=False)]})
    text = cal.verdict_text(dict(base, string_stable="undetermined"))
    assert "UNDETERMINED" in text and "56%" in text and "k's profile" in text
    assert "string UNSTABLE" in cal.verdict_text(dict(base, string_stable=False, string_agreement=0.95, profiles={}))
    assert "is string stable" in cal.verdict_text(dict(base, string_stable=True, string_agreement=1.0, profiles={}))
    assert "no linear analysis" in cal.verdict_text(dict(string_stable=None))


@pytest.mark.slow
def test_the_tesla_of_part10_is_not_given_a_confident_verdict(tmp_path):
    """The fit that once read "string_stable": true on OpenACC part10's Tesla (vehicle 3), davis with the default
    model: the limits the car exceeds are raised (it accelerates to 1.9 m/s^2 and brakes at 4.8 m/s^2), k ends at
    its bound 0, alpha and k are confounded, and the verdict is undetermined."""
    path = real("openacc_zalazone", "short_setting__dynamic_part10.csv")
    got = api.calibrate(str(path), law="davis", fit="alpha,k,h", follower=3, results_dir=tmp_path, record=False)
    r = got.report
    assert set(r["limits_raised"]) == {"a_max", "b_max"}
    assert r["limits_raised"]["a_max"]["recorded"] > 1.5 and r["limits_raised"]["b_max"]["recorded"] > 4.0
    assert "k" in r["at_bounds"] and ["alpha", "k"] in r["confounded"]
    assert r["string_stable"] == "undetermined"
    assert r["rmse_gap"] < 1.35  # the raised limits fit better than the binding ones' 1.65 m


@pytest.mark.slow
def test_td_is_fitted_by_profiling_its_grid(tmp_path):
    """A noiseless davis trace made with a delay td = 0.3 s (the kernel's, api.simulate): fitting alpha,k,h,td
    profiles td over 0, 0.1, ..., 0.6 s, one search per delay (quick settings: measured 2.4 mm at 0.3 s, 7.4 mm and
    8.3 mm at its neighbours); the least objective is at 0.3 s, under half of any other delay's, and the report holds
    the profile and td among the parameters."""
    import sys

    sys.path.insert(0, str(Path(__file__).parent))
    from test_calibrate import TRUTH, leader_csv

    traj = api.simulate(law="davis", vehicles=1, duration=120.0, leader="csv", model="general", td=0.3,
                        trace=str(leader_csv(tmp_path / "leader.csv")), a_max=2.0, every=10, **TRUTH)
    trace = tmp_path / "trace.csv"
    traj.table[["time", "vehicle", "position", "speed"]].to_csv(trace, index=False)
    r = api.calibrate(str(trace), law="davis", fit="alpha,k,h,td", bounds="td=0:0.6", a_max=2.0, model="general",
                      results_dir=tmp_path / "results", popsize=8, maxiter=40, bootstrap=20, record=False).report
    rows = r["td_profile"]
    assert [row["td"] for row in rows] == pytest.approx([0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6])
    best = min(rows, key=lambda row: row["objective"])
    assert best["td"] == pytest.approx(0.3) and r["parameters"]["td"] == pytest.approx(0.3)
    assert best["objective"] < 1e-2 and all(row["objective"] > 2 * best["objective"] for row in rows
                                            if row is not best)
    assert r["bounds"]["td"] == [0.0, 0.6] and r["td_profile"] is rows
