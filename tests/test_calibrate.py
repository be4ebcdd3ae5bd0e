"""Calibration (accplat.calibrate, the calibration kind, `accplat calibrate`): the lanes' recorded samples against the
scalar loop's, the bootstrap against theory, what the fit may and may not see, bad traces, the stored fit.

The recovery of known parameters from traces made by tests/naive.py is in tests/test_calibrate_recovery.py."""

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from accplat import api, calibrate as cal, config, simulate as sim, store
from accplat.config import ConfigError

CLI = [sys.executable, "-m", "accplat"]
RING_REPORT = ("targets", "readings", "distance", "reached", "tolerance")  # a ring fit's own report keys
# what every stored table's metadata holds besides its kind's info (accplat.experiments.run)
STORE_KEYS = {"config", "hash", "package_version", "code_version", "git_commit", "timings", "environment",
              "data_sha256"}
TRUTH = dict(alpha=0.8, k=0.6, h=1.3)


def leader_csv(path: Path, duration: float = 120.0, seed: int = 1) -> Path:
    """A leader's speed (time, speed), linear between knots every 10 s: accelerating, braking, slow, fast."""
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, duration + 10.0, 10.0)
    v = np.clip(15.0 + np.cumsum(rng.uniform(-8, 8, t.size)) * 0.8, 2.0, 28.0)
    v[0] = 15.0
    np.savetxt(path, np.c_[t, v], delimiter=",", header="time,speed", comments="", fmt="%.6f")
    return path


@pytest.fixture(scope="module")
def trace(tmp_path_factory) -> Path:
    """A noiseless 120 s trace of davis (TRUTH, a_max = 2) behind a leader, 2 followers, at 10 Hz, made by the
    kernel (api.simulate); this file tests the machinery, tests/test_calibrate_recovery.py the recovery."""
    folder = tmp_path_factory.mktemp("trace")
    traj = api.simulate(law="davis", vehicles=2, duration=120.0, leader="csv",
                        trace=str(leader_csv(folder / "leader.csv")), a_max=2.0, every=10, **TRUTH)
    out = folder / "trace.csv"
    traj.table[["time", "vehicle", "position", "speed"]].to_csv(out, index=False)
    return out


def fit(trace_path, tmp_path, **kw):
    """api.calibrate of davis on a trace, quick search settings, results in tmp_path."""
    options = dict(law="davis", fit="alpha,k,h", a_max=2.0, results_dir=tmp_path / "results", popsize=8,
                   maxiter=30, bootstrap=50)
    options.update(kw)
    return api.calibrate(str(trace_path), **options)


def run_cli(args, cwd):
    """`accplat ARGS` in a subprocess: (returncode, stdout, stderr)."""
    p = subprocess.run(CLI + list(args), cwd=cwd, capture_output=True, text=True, timeout=600)
    return p.returncode, p.stdout, p.stderr


# ---------------------------------------------------------------------------------------------- the lanes' samples


def test_run_sampled_is_the_scalar_loops_recording_bit_for_bit():
    """simulate.run_sampled (the lanes, recording every `every` steps) gives run_trajectory's H and v at every row,
    for a batch wide enough for the lanes (and its remainder through the scalar loop), mixed laws and lags."""
    num = config.Numerics(dt=0.01, duration=30.0)
    steps = 3000
    rng = np.random.default_rng(4)
    a_lead = np.where((np.arange(steps) // 500) % 2 == 0, 0.8, -0.8)
    platoons = []
    for j in range(37):  # a chunk of 32 and 5 through the scalar loop, for each law group below
        law = ("davis", "idm")[j % 2]
        m = config.Model(law=law, vehicles=3, a_max=2.0, b_max=4.0, model="general",
                         tau=0.2 if j % 3 == 0 else 0.0, **(dict(alpha=rng.uniform(0.3, 2), k=rng.uniform(0, 1))
                                                            if law == "davis" else dict(T=rng.uniform(0.8, 2))))
        H, v, a = sim.equilibrium([m] * 3, 15.0)
        platoons.append(sim.Platoon(sim.param_row(m, num), 0, H, v, a, 15.0))
    got = sim.run_sampled(platoons, a_lead, num, every=10)
    assert got["complete"].all()
    assert np.isfinite(got["H"]).all()
    for j, p in enumerate(platoons):
        tr = sim.run_trajectory(p, a_lead, num, every=10)
        assert np.array_equal(got["H"][j], tr["H"]) and np.array_equal(got["v"][j], tr["v"]), j


def test_run_sampled_marks_a_diverged_run_incomplete():
    """A run whose state goes non-finite stops (an infinite gain: inf * 0 in its first command); run_sampled says
    so, through the lanes and through the scalar loop (the fit then penalises it)."""
    num = config.Numerics(dt=0.01, duration=10.0)
    good = config.Model(law="davis", vehicles=1, a_max=2.0)
    bad = config.Model(law="davis", vehicles=1, a_max=2.0, alpha=np.inf)
    rows = [sim.Platoon(sim.param_row(m, num), 0, np.array([15.0]), np.array([15.0]), np.zeros(1), 20.0)
            for m in [good] * 9 + [bad]]
    got = sim.run_sampled(rows, np.full(1000, 0.5), num, every=10)
    assert got["complete"].tolist() == [True] * 9 + [False]
    got = sim.run_sampled(rows[-3:], np.full(1000, 0.5), num, every=10)  # too few for the lanes
    assert got["complete"].tolist() == [True, True, False]


# ---------------------------------------------------------------------------------------------- the bootstrap


def test_block_bootstrap_matches_the_sandwich_standard_error_of_a_linear_fit():
    """For a linear model the linearised bootstrap of single samples is the case bootstrap exactly, whose standard
    error is the heteroscedasticity-consistent sandwich one, sqrt(diag((X'X)^-1 X' diag(r^2) X (X'X)^-1)); its
    estimate from B replicates has a relative sampling error of about 1/sqrt(2 B): within 4 of those."""
    rng = np.random.default_rng(11)
    n, B = 400, 4000
    X = np.c_[np.ones(n), rng.uniform(-1, 1, n), rng.normal(0, 1, n)]
    y = X @ np.array([1.0, -2.0, 0.5]) + rng.normal(0, 0.3, n) * (1 + np.abs(X[:, 1]))  # heteroscedastic
    theta, *_ = np.linalg.lstsq(X, y, rcond=None)
    r = X @ theta - y
    inv = np.linalg.inv(X.T @ X)
    sandwich = np.sqrt(np.diag(inv @ X.T @ (r[:, None] ** 2 * X) @ inv))
    se = cal.bootstrap_spread(cal.block_bootstrap(X, r, np.arange(n), B, seed=3))
    assert np.all(np.abs(se / sandwich - 1) < 4 / math.sqrt(2 * B)), se / sandwich


def test_block_bootstrap_of_segments_sees_correlated_residuals():
    """Residuals correlated over a segment make single-sample resampling too confident; resampling whole segments
    (of about the correlation length) gives a standard error several times larger, as it should for the mean of
    an AR(1) series with rho = 0.95 (its variance is about (1 + rho) / (1 - rho) = 39 times the white one's)."""
    rng = np.random.default_rng(5)
    n, rho = 4000, 0.95
    e = np.empty(n)
    e[0] = rng.normal()
    for i in range(1, n):
        e[i] = rho * e[i - 1] + math.sqrt(1 - rho * rho) * rng.normal()
    X = np.ones((n, 1))
    r = e - e.mean()
    single = cal.bootstrap_spread(cal.block_bootstrap(X, r, np.arange(n), 500, seed=1))[0]
    segments = cal.bootstrap_spread(cal.block_bootstrap(X, r, np.arange(n) // 200, 500, seed=1))[0]
    assert 3.5 < segments / single < 9.0, segments / single


# ---------------------------------------------------------------------------------------------- the fit


def test_fit_recovers_the_kernels_own_trace_and_reports_everything(trace, tmp_path):
    """A noiseless trace of the same kernel: the parameters within 1e-3, the RMSEs tiny, the report complete, the
    trace's sha256 in the stored config and report, the fitted law's stability at the trace's mean speed."""
    c = fit(trace, tmp_path, validate=0.3)
    r = c.report
    for name, value in TRUTH.items():
        assert abs(r["parameters"][name] / value - 1) < 1e-3, r["parameters"]
    assert r["rmse_gap"] < 1e-3 and r["validation"]["rmse_gap"] < 1e-3
    assert r["evaluations"] > 100 and r["seconds"] > 0
    sha = __import__("hashlib").sha256(Path(trace).read_bytes()).hexdigest()
    assert r["trace_sha256"] == sha == c.config["trace_sha256"]
    expected = api.stability(law="davis", v=r["mean_speed"], **TRUTH)
    assert r["string_stable"] == expected["string_stable"]
    assert r["peak_gain"] == pytest.approx(expected["peak_gain"], rel=1e-3)
    assert set(c.table["vehicle"]) == {0, 1, 2}
    assert set(c.report) == set(cal.REPORT) - set(RING_REPORT)  # every key the fit reports, and only those
    _, meta = store.read_table(c.path)
    assert set(meta) - STORE_KEYS - {"kernel_runs"} <= set(cal.REPORT)  # nothing reported outside the report
    fitted = c.table[c.table["vehicle"] > 0]
    assert np.abs(fitted["gap_fitted"] - fitted["gap_measured"]).max() < 1e-2
    assert fitted["validation"].any() and not fitted["validation"].all()


def test_the_same_fit_is_a_cache_hit_and_an_edited_trace_is_not(trace, tmp_path):
    """The fit is stored under the hash of its config, the trace's content included (not its path)."""
    first = fit(trace, tmp_path)
    again = fit(trace, tmp_path)
    assert again.cache_hit and again.hash == first.hash and again.report == first.report
    copy = tmp_path / "elsewhere.csv"
    copy.write_bytes(Path(trace).read_bytes())
    assert fit(copy, tmp_path).hash == first.hash  # the same content elsewhere: the same fit
    edited = tmp_path / "edited.csv"
    edited.write_text(Path(trace).read_text() + "\n")
    assert fit(edited, tmp_path).hash != first.hash


def test_validation_part_does_not_leak_into_the_fit(trace, tmp_path):
    """Changing the trace after the split (the followers' positions and speeds there) leaves the fitted parameters
    and the fit's RMSE the same bits; only the validation RMSE moves."""
    table = pd.read_csv(trace)
    t_split = 0.7 * table["time"].max()
    late = (table["time"] > t_split + 1e-9) & (table["vehicle"] > 0)
    doctored = table.copy()
    doctored.loc[late, "position"] -= 3.0 * doctored.loc[late, "vehicle"]
    doctored.loc[late, "speed"] *= 1.05
    path = tmp_path / "doctored.csv"
    doctored.to_csv(path, index=False)
    a, b = fit(trace, tmp_path, validate=0.3), fit(path, tmp_path, validate=0.3)
    assert a.report["t_split"] == pytest.approx(t_split)
    assert a.report["parameters"] == b.report["parameters"]
    assert a.report["rmse_gap"] == b.report["rmse_gap"]
    assert b.report["validation"]["rmse_gap"] > 100 * a.report["validation"]["rmse_gap"]


def test_a_bound_is_respected_and_reported(trace, tmp_path):
    """With h's range below its true value the fit stays in the range, ends at the bound and says so."""
    r = fit(trace, tmp_path, bounds={"h": (0.5, 1.0)}).report
    assert 0.5 <= r["parameters"]["h"] <= 1.0
    assert r["parameters"]["h"] == pytest.approx(1.0, abs=1e-6)
    assert "h" in r["at_bounds"] and r["bounds"]["h"] == [0.5, 1.0]
    for name, (lo, hi) in r["bounds"].items():
        assert lo <= r["parameters"][name] <= hi


def test_one_follower_behind_its_recorded_predecessor(trace, tmp_path):
    """--follower 2 fits vehicle 2 alone behind the recorded vehicle 1: the truth again (vehicle 1's sampled speed,
    linear between 0.1 s samples, is not the kernel's exactly: within 1 %)."""
    r = fit(trace, tmp_path, follower=2).report
    assert r["followers"] == [2]
    for name, value in TRUTH.items():
        assert abs(r["parameters"][name] / value - 1) < 0.01, r["parameters"]


def test_speed_and_mixed_objectives(trace, tmp_path):
    """The speed and the mixed objective fit the same noiseless trace to the truth; the mixed one's value is the
    root of the mean of the two normalised mean squares."""
    for objective in ("speed", "mixed"):
        r = fit(trace, tmp_path, objective=objective).report
        assert r["objective"] == objective
        for name, value in TRUTH.items():
            assert abs(r["parameters"][name] / value - 1) < 1e-2, (objective, r["parameters"])
    table = pd.read_csv(trace)
    r = fit(trace, tmp_path, objective="mixed", bounds={"alpha": (0.3, 0.5)}).report  # a poor fit, both errors
    gap = table.pivot(index="time", columns="vehicle", values="position")
    speeds = table[table["vehicle"] > 0]["speed"]
    gaps = (gap[[0, 1]].to_numpy() - gap[[1, 2]].to_numpy() - 5.0).ravel()
    expected = math.sqrt(0.5 * (r["rmse_gap"] ** 2 / np.mean(gaps ** 2) + r["rmse_speed"] ** 2 / np.mean(speeds ** 2)))
    assert r["objective_value"] == pytest.approx(expected, rel=1e-9)


def test_the_same_result_on_one_and_two_threads(trace, tmp_path):
    """Every run is independent and every deviate of the search comes from its seed: the same bits either way."""
    import numba

    before = numba.get_num_threads()
    try:
        numba.set_num_threads(1)
        one = fit(trace, tmp_path / "one", seed=7).report
        numba.set_num_threads(min(2, numba.config.NUMBA_NUM_THREADS))
        two = fit(trace, tmp_path / "two", seed=7).report
    finally:
        numba.set_num_threads(before)
    assert one["parameters"] == two["parameters"] and one["uncertainty"] == two["uncertainty"]
    assert one["evaluations"] == two["evaluations"]


def test_samples_off_the_dt_grid_are_interpolated(tmp_path):
    """A trace sampled off the dt grid (every 0.1 s from t = 0, plus a third of a step after the first sample),
    read off a run recorded at every step by linear interpolation: the fit takes the simulated values linearly
    between the rows either side, so the truth fits to the interpolation's own error (~1e-6 m), where taking the
    row before would leave a gap error of the relative speed times dt / 3 (~1e-3 m)."""
    traj = api.simulate(law="davis", vehicles=1, duration=60.0, leader="csv",
                        trace=str(leader_csv(tmp_path / "leader.csv", 60.0)), a_max=2.0, every=1, **TRUTH)
    fine = traj.table
    t = np.r_[0.0, np.arange(0.1, 60.0 - 0.05, 0.1) + 0.01 / 3]
    rows = []
    for n in (0, 1):
        one = fine[fine["vehicle"] == n]
        rows.append(pd.DataFrame({"time": t, "vehicle": n, "position": np.interp(t, one["time"], one["position"]),
                                  "speed": np.interp(t, one["time"], one["speed"])}))
    path = tmp_path / "off.csv"
    pd.concat(rows).sort_values(["time", "vehicle"]).to_csv(path, index=False)
    r = fit(path, tmp_path, bounds={n: (0.999 * v, 1.001 * v) for n, v in TRUTH.items()}).report
    assert r["rmse_gap"] < 1e-4 and r["rmse_speed"] < 1e-4, (r["rmse_gap"], r["rmse_speed"])


def test_the_uncertainty_resamples_segments_of_the_stated_length(trace, tmp_path):
    """The bootstrap cuts the fitted part (the samples from 0 to 84 s) into equal segments of about `segment`
    seconds: 8 of 10.5 s for 10 s, 84 of 1 s for 1 s, 3 of 28 s for 30 s."""
    for segment, text in ((10.0, "8 segments of 10.5 s"), (1.0, "84 segments of 1 s"), (30.0, "3 segments of 28 s")):
        assert text in fit(trace, tmp_path, segment=segment, validate=0.3).report["uncertainty_method"]


def test_parquet_and_renamed_columns(trace, tmp_path):
    """A Parquet trace with other column names (--columns) is the same fit as the CSV."""
    table = pd.read_csv(trace).rename(columns={"time": "Time", "speed": "Speed1"})
    path = tmp_path / "trace.parquet"
    table.to_parquet(path)
    a = fit(trace, tmp_path)
    b = fit(path, tmp_path, columns={"time": "Time", "speed": "Speed1"})
    assert a.report["parameters"] == b.report["parameters"]


# ---------------------------------------------------------------------------------------------- bad input


def bad_trace(tmp_path, edit) -> Path:
    """A small valid trace, edited by `edit(rows)` (a list of [time, vehicle, position, speed] strings; rows cut
    short lose the header's last columns too)."""
    rows = [[f"{t:.1f}", str(n), f"{100.0 + 10 * t - 30 * n:.3f}", "10.0"] for t in np.arange(0, 5, 0.1)
            for n in range(3)]
    rows = edit(rows) or rows
    header = ["time", "vehicle", "position", "speed"][:len(rows[0])]
    path = tmp_path / "bad.csv"
    path.write_text("\n".join([",".join(header)] + [",".join(r) for r in rows]) + "\n")
    return path


def _nan(rows):
    rows[7][3] = "nan"


def _backwards(rows):
    rows[9][0], rows[12][0] = rows[12][0], rows[9][0]  # vehicle 0's samples 3 and 4 swap times


def _no_leader(rows):
    return [r for r in rows if not (r[1] == "0" and r[0] == "2.0")]


def _overlap(rows):
    rows[30 + 2][2] = rows[30 + 1][2]  # vehicle 2 on top of vehicle 1 at t = 1.0 s


BAD_TRACES = [
    ("missing column", lambda rows: [r[:3] for r in rows], ["--fit", "alpha"], "no column 'speed'"),
    ("NaN", _nan, ["--fit", "alpha"], "'speed' (the speed) at data row 8 is 'nan'"),
    ("time not increasing", _backwards, ["--fit", "alpha"], "vehicle 0's time does not increase"),
    # a missing sample or a gap <= 0 ends a stretch (tests/test_traces.py); this 5 s trace has none of 20 s
    ("no leader sample", _no_leader, ["--fit", "alpha"], "no stretch of at least 20 s where vehicle(s) 1, 2 and the "
     "leader are all recorded with gaps > 0 (the longest is 2.8 s)"),
    ("negative gap", _overlap, ["--fit", "alpha", "--set", "sweep.min_stretch=4"], "(the longest is 3.8 s)"),
    ("unknown fit name", None, ["--fit", "alpha,T"], "law 'davis' has no parameter 'T'"),
    ("bounds outside", None, ["--fit", "alpha", "--bounds", "alpha=-1:2"], "bounds.alpha = -1.0 is out of range: "
     "allowed > 0 and <= 1000"),
    ("bounds reversed", None, ["--fit", "alpha", "--bounds", "alpha=2:1"], "expected finite LO < HI"),
    ("a communication delay fitted", None, ["--fit", "theta"], "theta is a whole number of steps"),
    ("follower out of range", None, ["--fit", "alpha", "--follower", "3"], "the trace has no vehicle 3; the vehicles "
     "that can be fitted are 1, 2"),
]


@pytest.mark.parametrize("what, edit, args, message", BAD_TRACES, ids=[b[0] for b in BAD_TRACES])
def test_bad_traces_one_line_exit_2_nothing_written(tmp_path, what, edit, args, message):
    """Each mistake: exit 2, one line on stderr naming it, no traceback, nothing under the results folder."""
    path = bad_trace(tmp_path, edit or (lambda rows: None))
    code, out, err = run_cli(["--results-dir", str(tmp_path / "results"), "calibrate", str(path), *args], tmp_path)
    assert code == 2, (out, err)
    assert err.count("\n") == 1 and err.startswith("error: ") and message in err, err
    assert "Traceback" not in err
    assert not (tmp_path / "results").exists() or not any((tmp_path / "results").rglob("*.*"))


def test_a_missing_trace_and_an_unreadable_one(tmp_path):
    """A path that is not there (neither as given nor in the data directory: both places named), and a file that is
    neither CSV text nor Parquet."""
    code, _, err = run_cli(["calibrate", str(tmp_path / "none.csv"), "--fit", "alpha"], tmp_path)
    assert code == 2 and "none.csv: not found as given" in err and "nor in the data directory" in err
    assert err.count("\n") == 1
    junk = tmp_path / "junk.csv"
    junk.write_bytes(b"\xff\xfe\x00binary")
    code, _, err = run_cli(["calibrate", str(junk), "--fit", "alpha"], tmp_path)
    assert code == 2 and "not UTF-8" in err and err.count("\n") == 1


def test_api_errors_are_config_errors():
    """The API raises the CLI's one-line message."""
    with pytest.raises(ConfigError, match="give the measured trace"):
        api.calibrate(fit="alpha")
    with pytest.raises(ConfigError, match="a ring calibration needs a target"):
        api.calibrate(ring=230.0, law="idm", fit="T")
    with pytest.raises(ConfigError, match="sweep.validate: a trace fit's setting"):
        api.calibrate(ring=230.0, law="idm", fit="T", target="wave_speed_kmh=-20", validate=0.3)
    with pytest.raises(ConfigError, match="no default search range"):
        cal.parse_bounds("", ("v_max",))


# ---------------------------------------------------------------------------------------------- the CLI and a ring


@pytest.mark.slow
def test_cli_json_report_figure_and_recording(trace, tmp_path):
    """`accplat calibrate TRACE --json`: the report, the table and recording paths; the figure is drawn."""
    code, out, err = run_cli(["--results-dir", str(tmp_path / "results"), "calibrate", str(trace), "--fit",
                              "alpha,k,h", "--set", "model.a_max=2", "--set", "sweep.popsize=8", "--validate",
                              "0.3", "--json"], tmp_path)
    assert code == 0, err
    r = json.loads(out)
    assert set(api.CALIBRATION_REPORT) - set(r) <= set(RING_REPORT)
    assert Path(r["table"]).is_file() and Path(r["recording"]).stat().st_size > 10_000
    for name, value in TRUTH.items():
        assert abs(r["parameters"][name] / value - 1) < 1e-3
    code, out, err = run_cli(["--results-dir", str(tmp_path / "results"), "calibrate", str(trace), "--fit",
                              "alpha,k,h", "--set", "model.a_max=2", "--set", "sweep.popsize=8", "--validate",
                              "0.3"], tmp_path)
    assert code == 0 and "cache hit" in out and "string stable" in out
    assert (tmp_path / "results" / "figures" / "calibrate.png").stat().st_size > 10_000


@pytest.mark.slow
def test_a_ring_target_out_of_reach_is_said_so(tmp_path):
    """A wave speed no parameter in the ranges gives: not reached, with the best distance (a short ring run)."""
    c = api.calibrate(ring=230.0, vehicles=22, law="idm", fit="T", bounds={"T": (1.4, 1.8)},
                      target={"wave_speed_kmh": -80.0}, a_max=3.0, b_max=9.0, D=5.0, duration=400.0,
                      window=150.0, popsize=4, maxiter=2, results_dir=tmp_path)
    r = c.report
    assert r["reached"] is False and r["distance"] > 40
    assert r["distance"] == pytest.approx(abs(r["readings"]["wave_speed_kmh"] + 80.0))
    assert 1.4 <= r["parameters"]["T"] <= 1.8
    assert set(c.table.columns) == {"t", "vehicle", "x", "v", "H", "a"}
    _, meta = store.read_table(c.path)
    assert set(meta) - STORE_KEYS - {"kernel_runs", "ring"} <= set(cal.REPORT)
    assert meta["ring"]["wave_speed_kmh"] == r["readings"]["wave_speed_kmh"]  # the table's run is the reported one


def test_a_copied_calibration_finds_its_trace_and_keeps_its_hash(tmp_path):
    """`accplat new mine --from ext16_idm` names the shipped trace by its absolute path: the copy resolves from any
    folder, and its key is the shipped experiment's (the trace's content, not its path, is in the key)."""
    from accplat import catalog, experiments

    path = catalog.copy_shipped("ext16_idm", "mine", tmp_path / "mine")
    copy = config.load(path, "mine")
    assert Path(copy.sweep.trace).is_absolute() and Path(copy.sweep.trace).is_file()
    assert experiments.key(copy) == experiments.key(experiments.load_experiment("ext16_idm"))
