"""accplat replay (accplat.replay, docs/replay.md): a measured platoon replayed in closed loop from its fits.

The exactness tests build a mixed platoon with tests/naive.py (plain Python, positions as the state, each law
written out again from its source), write it as a tidy trace and a fit file of the TRUE models, and ask the replay
to give the naive platoon back. The leader's acceleration is constant between knots every KNOT = 2 s and the
trace is sampled every EVERY = 10 steps of dt = 0.01 s, so that the replay's leader (its recorded speed linear
between samples, differenced per step) is the leader naive.py integrated, up to rounding (as in
tests/test_calibrate_recovery.py). The tolerances are the kernel-against-naive ones of tests/test_kernel.py and
tests/test_mixed.py (1e-8 m on a gap, 1e-9 m/s on a speed).
"""

import csv
import dataclasses
import json
import math

import numpy as np
import pytest
from typer.testing import CliRunner

import naive
from accplat import config, recording, replay as rp, traces
from accplat.cli import app
from realdata import real

DT = 0.01
EVERY = 10  # a sample every 10 steps: 10 Hz
KNOT = 2.0  # [s] the leader's acceleration is constant between knots
D = 5.0
DURATION = 120.0
V_LEAD0 = 16.0
# The followers, vehicle 1 behind the leader (vehicle 0) first: four laws or parameter sets, a lag, a delay and
# limits that differ per car, so that a replay that took one car's value for another's would show.
CARS = (
    dict(law="linear_acc", model="simple", k1=0.25, k2=0.45, eta=3.0, h=1.1, a_max=1.2, b_max=3.0),
    dict(law="davis", model="general", alpha=0.9, k=0.7, h=1.3, v_max=40.0, tau=0.3, a_max=2.0, b_max=4.0),
    dict(law="idm", model="simple", a_idm=1.3, b_idm=2.0, v0=30.0, T=1.2, s0=2.5, delta=4.0, a_max=3.0,
         b_max=8.0),
    dict(law="linear_acc", model="general", k1=0.3, k2=0.6, eta=2.0, h=0.9, td=0.2, a_max=1.5, b_max=5.0),
)
# Gaps [m] and speeds [m/s] that the replay must match the naive platoon within (tests/test_kernel.py's).
ATOL_GAP, ATOL_SPEED = 1e-8, 1e-9


def models(cars=CARS):
    """The followers' config.Models."""
    return [config.build_section(config.Model, "model", dict(c, D=D)) for c in cars]


def leader_accelerations(seed=3):
    """Per step: knots every KNOT seconds, each within +-1.2 m/s^2 of the one before and between 4 and 24 m/s."""
    rng = np.random.default_rng(seed)
    v, a = V_LEAD0, []
    for _ in range(round(DURATION / KNOT)):
        nxt = float(np.clip(v + rng.uniform(-1.2, 1.2) * KNOT, 4.0, 24.0))
        a += [(nxt - v) / KNOT] * round(KNOT / DT)
        v = nxt
    return a


def naive_law(m):
    """tests/naive.py's law of a model (None: Davis's, which naive.simulate writes itself)."""
    if m.law == "linear_acc":
        return naive.linear_acc(m.k1, m.k2, m.eta, m.h)
    if m.law == "idm":
        return naive.idm(a=m.a_idm, b=m.b_idm, v0=m.v0, T=m.T, s0=m.s0, delta=m.delta)
    return lambda H, v, vf, af, m=m: m.alpha * (naive.clip(H / m.h, 0.0, m.v_max) - v) + m.k * (vf - v)


def naive_platoon(ms):
    """The naive platoon behind the knotted leader, every step: leader speed (steps,), gaps, speeds (steps, n);
    the followers start at the leader's speed with gaps of 30, 32, 34, ... m, at rest in acceleration."""
    a_lead = leader_accelerations()
    n = len(ms)
    H0 = [30.0 + 2.0 * i for i in range(n)]
    x0 = list(-np.cumsum(np.array(H0) + D))
    per = {key: [getattr(m, key) for m in ms] for key in ("a_max", "b_max", "tau", "xi")}
    H, v, _ = naive.simulate(0.0, 0.0, 1.0, per["a_max"], 40.0, per["tau"],
                             [config.check_timing(m.tau, m.td, DT) for m in ms], per["xi"], x0, [V_LEAD0] * n,
                             [0.0] * n, 0.0, V_LEAD0, a_lead, DT, D=D, b_max=per["b_max"],
                             law=[naive_law(m) for m in ms])
    v_lead = [V_LEAD0]
    for a in a_lead:  # as naive.simulate advances the leader's speed (never near the floor here)
        v_lead.append(max(v_lead[-1] + a * DT, 0.0))
    return np.array(v_lead), np.array(H), np.array(v)


def write_trace(path, v_lead, H, v, missing=None):
    """A tidy CSV of the platoon every EVERY steps: time, vehicle (0 the leader), speed, gap; `missing`: {vehicle:
    (quantity, until)} leaves that vehicle's speed (its whole row) or gap out before time `until`."""
    missing = missing or {}
    with open(path, "w", newline="") as fh:
        out = csv.writer(fh)
        out.writerow(["time", "vehicle", "speed", "gap"])
        for step in range(0, v_lead.size, EVERY):
            t = round(step * DT, 10)
            out.writerow([repr(t), 0, repr(float(v_lead[step])), ""])
            for i in range(v.shape[1]):
                what, until = missing.get(i + 1, ("", -1.0))
                if what == "speed" and t < until - 1e-9:
                    continue
                gap = "" if what == "gap" and t < until - 1e-9 else repr(float(H[step, i]))
                out.writerow([repr(t), i + 1, repr(float(v[step, i])), gap])
    return path


def fit_document(trace_path, ms, numbers=None, numerics=None):
    """A fit file of `ms` as accplat calibrate --follower all --json writes one (the keys a replay reads)."""
    numbers = numbers or list(range(1, len(ms) + 1))
    return dict(trace=str(trace_path), trace_sha256=traces.content_sha256(trace_path), format="tidy",
                laws=sorted({m.law for m in ms}), cars=[
                    dict(number=n, label=f"vehicle {n}", leader=n - 1, law=m.law, model=dataclasses.asdict(m),
                         numerics=dict(numerics or {"dt": DT}), rmse_gap=0.0, rmse_speed=0.0)
                    for n, m in zip(numbers, ms)])


@pytest.fixture(scope="module")
def platoon():
    """The naive platoon of CARS (computed once)."""
    return naive_platoon(models())


def replay_of(tmp_path, platoon, ms=None, missing=None, name="p"):
    """Write the platoon as a trace and the fit file of `ms` (default: the truth); replay them."""
    v_lead, H, v = platoon
    path = write_trace(tmp_path / f"{name}.csv", v_lead, H, v, missing)
    fit = fit_document(path, ms or models())
    fit_path = tmp_path / f"{name}.fit.json"
    fit_path.write_text(json.dumps(fit))
    return rp.replay(traces.read(path), fit, fit_path)


def test_the_replay_of_true_models_is_the_naive_platoon(tmp_path, platoon):
    """Four followers of three laws, a lag, a delay and each its own limits, replayed from a fit file of their true
    models: every gap and speed at every sample is the naive platoon's within the kernel-against-naive tolerance,
    and the report's RMSEs are round-off. Car 1's acceleration limit binds (it accelerates at its 1.2 m/s^2 for
    over half a second at the start, where car 4 may reach 1.5): a replay that gave one car another's limits
    would be off."""
    v_lead, H, v = platoon
    rep = replay_of(tmp_path, platoon)
    s = rep.series
    rows = np.arange(0, v_lead.size, EVERY)
    assert rep.report["t_start"] == 0.0 and rep.report["t_end"] == pytest.approx(DURATION)
    np.testing.assert_allclose(s["gap_replayed"], H[rows], rtol=0, atol=ATOL_GAP)
    np.testing.assert_allclose(s["speed_replayed"], v[rows], rtol=0, atol=ATOL_SPEED)
    assert rep.report["collision"] is None
    for car in rep.report["vehicles"]:
        assert car["rmse_gap"] < ATOL_GAP and car["rmse_speed"] < ATOL_SPEED, car
        assert car["samples_speed"] == rows.size == car["samples_gap"]
    assert [c["law"] for c in rep.report["vehicles"]] == [c["law"] for c in CARS]
    a = np.diff(v[:, 0]) / DT
    assert np.sum(a > 1.2 - 1e-9) > 50  # car 1 accelerates at its own a_max for over half a second ...
    assert a.max() <= 1.2 + 1e-9  # ... and never beyond it, though the others may


def test_a_wrong_middle_car_makes_every_car_behind_it_differ(tmp_path, platoon):
    """Closed loop: car 2's time gap h 20 % off moves car 2 and, through it, cars 3 and 4, by far more than
    round-off (measured: gap RMSE 3.6, 0.48, 0.18 m), while car 1, ahead of it, stays exact. Each car alone behind
    the RECORDED car ahead (the open loop) stays within what drawing that car's smooth speed linear between its
    10 Hz samples costs (measured: 4e-4 and 1.4e-4 m, 1e-4 m/s) for cars 3 and 4: what moves them in the closed
    loop, over 300 times more, is the error of the car ahead, propagated. A replay that fed a middle car the
    recorded speed of the car ahead (the mutant replay-fed-recorded-middle-car) would give car 3 its open-loop
    numbers."""
    ms = models()
    ms[1] = dataclasses.replace(ms[1], h=1.2 * ms[1].h)
    rep = replay_of(tmp_path, platoon, ms)
    cars = rep.report["vehicles"]
    assert cars[0]["rmse_gap"] < ATOL_GAP and cars[0]["rmse_speed"] < ATOL_SPEED
    for car in cars[1:]:
        assert car["rmse_gap"] > 0.1 and car["rmse_speed"] > 0.05, car
    for car in cars[2:]:
        assert car["open_loop_rmse_gap"] < 2e-3 and car["open_loop_rmse_speed"] < 5e-4, car
        assert car["rmse_gap"] > 300 * car["open_loop_rmse_gap"], car
    assert cars[1]["open_loop_rmse_gap"] == pytest.approx(cars[1]["rmse_gap"], rel=1e-3)  # the same car 1 ahead


def test_t_start_is_the_first_sample_where_every_car_has_its_data(tmp_path, platoon):
    """Car 3's whole record is missing before 5 s and car 2's gap (its speed recorded) before 7.3 s: the replay
    starts at 7.3 s, from the recorded state there; with every car instantaneous (no lag, no delay: the state is
    the recorded gap and speed) it is then exact again. A start where every speed but not every gap is there (5 s,
    the mutant replay-t-start-ignores-gaps) would start car 2 from no gap."""
    ms = [dataclasses.replace(m, tau=0.0, td=0.0, model="simple") for m in models()]
    plat = naive_platoon(ms)
    rep = replay_of(tmp_path, plat, ms, missing={3: ("speed", 5.0), 2: ("gap", 7.3)})
    assert rep.report["t_start"] == pytest.approx(7.3)
    assert rep.series["time"][0] == pytest.approx(7.3)
    for car in rep.report["vehicles"]:
        assert car["rmse_gap"] < ATOL_GAP and car["rmse_speed"] < ATOL_SPEED, car
    rows = np.arange(round(7.3 / DT), plat[0].size, EVERY)
    np.testing.assert_allclose(rep.series["gap_replayed"], plat[1][rows], rtol=0, atol=ATOL_GAP)


def test_a_collision_stops_the_replay_and_says_where(tmp_path, platoon):
    """Car 3 given a linear_acc whose equilibrium gap is below 0 (eta = -40 m): it runs into car 2; the report
    names car 3 and a time within the run, the replay's series end there (NaN after it), and the scores cover the
    run before."""
    ms = models()
    ms[2] = config.build_section(config.Model, "model", dict(law="linear_acc", k1=0.5, k2=0.5, eta=-40.0, h=0.5,
                                                             a_max=3.0, b_max=8.0, D=D))
    rep = replay_of(tmp_path, platoon, ms)
    c = rep.report["collision"]
    assert c is not None and c["vehicle"] == 3
    t = rep.series["time"]
    assert 0.0 < c["time"] < DURATION
    assert np.all(np.isnan(rep.series["speed_replayed"][t > c["time"] + 1e-9]))
    assert np.all(np.isfinite(rep.series["speed_replayed"][t < c["time"] - 1e-9]))
    assert rep.report["vehicles"][2]["samples_speed"] == int(np.sum(t < c["time"] - 1e-9))


def test_growth_is_the_least_squares_slope_and_the_ratio():
    """The growth along the platoon: slope of a straight line through (1, 1), (2, 3), (3, 5) is 2; ratio 5."""
    g = rp.growth([1.0, 3.0, 5.0])
    assert g["slope"] == pytest.approx(2.0) and g["ratio_last_first"] == pytest.approx(5.0)
    assert rp.growth([2.0]) == dict(slope=None, ratio_last_first=None)
    assert rp.growth([0.0, 1.0])["ratio_last_first"] is None


# ---------------------------------------------------------------------------------------------- the command


@pytest.fixture
def files(tmp_path, platoon):
    """A trace, its fit file of the true models, and the CLI runner with results under tmp_path."""
    v_lead, H, v = platoon
    path = write_trace(tmp_path / "platoon.csv", v_lead, H, v)
    fit_path = tmp_path / "fit.json"
    fit_path.write_text(json.dumps(fit_document(path, models())))
    runner = CliRunner()
    results = tmp_path / "results"

    def invoke(*args):
        return runner.invoke(app, ["--results-dir", str(results), "replay", *map(str, args)])

    return path, fit_path, results, invoke


def test_the_command_prints_json_and_writes_the_figure(files):
    """--json: the report's keys, the figure under the results directory by default, no recording with
    --no-record."""
    path, fit_path, results, invoke = files
    r = invoke(path, "--fit", fit_path, "--json", "--no-record")
    assert r.exit_code == 0, r.output
    out = json.loads(r.output)
    for key in ("t_start", "t_end", "vehicles", "collision", "seconds", "growth", "figure", "recording"):
        assert key in out
    assert [v["number"] for v in out["vehicles"]] == [1, 2, 3, 4]
    assert out["figure"] == str(results / "figures" / "replay-platoon.png") and out["recording"] is None
    assert (results / "figures" / "replay-platoon.png").stat().st_size > 10000
    assert [p.name for p in (results / "figures").iterdir()] == ["replay-platoon.png"]  # no temp left, no .rrd


@pytest.mark.slow
def test_the_recording_holds_both_platoons(files):
    """The recording, by default beside the figure: both trees, the replayed speeds equal to the naive platoon's,
    the recorded ones the trace's, the property naming the two trees and holding the report (about 8 s here, most
    of it importing rerun and scipy.signal)."""
    path, fit_path, results, invoke = files
    r = invoke(path, "--fit", fit_path, "--json")
    assert r.exit_code == 0, r.output
    rrd = results / "figures" / "replay-platoon.rrd"
    assert json.loads(r.output)["recording"] == str(rrd)
    t, got = recording.read_series(rrd, "replayed/velocity")
    _, rec = recording.read_series(rrd, "recorded/velocity")
    v_lead, _, v = naive_platoon(models())
    rows = np.arange(0, v_lead.size, EVERY)
    np.testing.assert_allclose(t, rows * DT, atol=1e-9)
    np.testing.assert_allclose(got, v[rows], atol=ATOL_SPEED)
    np.testing.assert_allclose(rec, np.c_[v_lead, v][rows], atol=1e-12)
    _, err = recording.read_series(rrd, "error/velocity")
    assert np.max(np.abs(err)) < ATOL_SPEED
    props = recording.read_properties(rrd)
    assert [run["label"] for run in props["runs"]] == ["recorded", "replayed"]
    assert json.loads(props["replay"])["t_start"] == 0.0
    assert sorted(p.name for p in (results / "figures").iterdir()) == ["replay-platoon.png", "replay-platoon.rrd"]


def test_the_road_view_puts_both_platoons_side_by_side(files, tmp_path):
    """The road view's two lanes: at the replay's exact models, each follower's box sits at the same x in both
    lanes (the fronts from the gaps and the lengths ahead), one lane width step apart in y."""
    path, fit_path, results, invoke = files
    rep = rp.replay(traces.read(path), json.loads(fit_path.read_text()), fit_path)
    from accplat import replay_recording

    geo = replay_recording.lanes(rep)
    np.testing.assert_allclose(geo["replayed"]["x"], geo["recorded"]["x"], atol=1e-7)
    assert geo["recorded"]["x"][0, 0] == pytest.approx(-(30.0 + D))  # follower 1: its gap and the leader's length
    assert np.all(np.diff(geo["recorded"]["x"], axis=1) < 0)  # each behind the one ahead


def test_the_text_output_is_a_table(files):
    path, fit_path, _, invoke = files
    r = invoke(path, "--fit", fit_path, "--no-record")
    assert r.exit_code == 0, r.output
    assert "t_start = 0 s" in r.output and "no collision" in r.output
    for n, c in zip(range(1, 5), CARS):
        assert any(line.split()[:1] == [str(n)] and c["law"] in line for line in r.output.splitlines())
    assert "recording ->" not in r.output


def one_line_error(r, *words):
    """Exit 2 with one line on stderr holding every word, no traceback."""
    assert r.exit_code == 2, r.output
    lines = [ln for ln in r.output.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: "), r.output
    for w in words:
        assert w in lines[0], (w, lines[0])


def test_a_fit_of_another_file_is_refused(files, tmp_path):
    path, fit_path, _, invoke = files
    other = tmp_path / "other.csv"
    other.write_text(path.read_text().replace("\n0.1,0,", "\n0.1,0,1", 1))  # another leader speed at 0.1 s
    one_line_error(invoke(other, "--fit", fit_path), "a fit of another file", "accplat calibrate")


def test_a_follower_missing_from_the_fit_is_refused(files):
    path, fit_path, _, invoke = files
    fit = json.loads(fit_path.read_text())
    fit["cars"] = [c for c in fit["cars"] if c["number"] != 3]
    fit_path.write_text(json.dumps(fit))
    one_line_error(invoke(path, "--fit", fit_path), "vehicle 3", "--follower all --json > FIT.json")


@pytest.mark.parametrize("text, words", [
    (None, ("file not found",)),
    ("{not json", ("not JSON",)),
    ('{"cars": 3}', ("no list of fitted cars",)),
    ('{"cars": [{"number": 1}]}', ("cars[0]",)),
])
def test_a_bad_fit_file_is_refused(files, text, words):
    path, fit_path, _, invoke = files
    if text is None:
        fit_path.unlink()
    else:
        fit_path.write_text(text)
    one_line_error(invoke(path, "--fit", fit_path), *words)


def test_a_bad_trace_and_mixed_numerics_are_refused(files, tmp_path):
    path, fit_path, _, invoke = files
    bad = tmp_path / "bad.csv"
    bad.write_text("time,vehicle,speed,gap\n0,0,1,\n0.1,0,x,\n")
    one_line_error(invoke(bad, "--fit", fit_path), "bad.csv")
    one_line_error(invoke(tmp_path / "nowhere.csv", "--fit", fit_path), "nowhere.csv", "not found")
    fit = json.loads(fit_path.read_text())
    fit["cars"][2]["numerics"] = {"dt": 0.02}
    fit_path.write_text(json.dumps(fit))
    one_line_error(invoke(path, "--fit", fit_path), "numerics.dt", "cars 1 and 3")
    fit["cars"][2]["numerics"] = {"dt": DT}
    fit["cars"][2]["model"]["k1"] = -1.0
    fit_path.write_text(json.dumps(fit))
    one_line_error(invoke(path, "--fit", fit_path), "car 3", "model.k1")


def test_output_paths_outside_the_results_directory_are_refused(files, tmp_path):
    path, fit_path, _, invoke = files
    one_line_error(invoke(path, "--fit", fit_path, "--figure", tmp_path / "elsewhere" / "f.png"),
                   "outside the results directory")
    one_line_error(invoke(path, "--fit", fit_path, "--record", "r.txt"), "must end in .rrd")


# ---------------------------------------------------------------------------------------------- real data

PART12 = ("openacc_zalazone", "short_setting__dynamic_part12.csv")


def fit_file_of(path, results_dir, law="linear_acc", fit="k1,k2,eta,h"):
    """A fit file of every follower of the trace's chain, each fitted alone behind its recorded leader
    (api.calibrate with follower = its number), in the cars format accplat calibrate --follower all writes: the
    fitted model (the fit's config, its parameters, the limits it raised) per car."""
    from accplat import api

    trace = traces.read(path)
    cars = []
    for col in trace.chain()[1:]:
        v = trace.vehicles[col]
        got = api.calibrate(path, law=law, fit=fit, follower=v.number, record=False, results_dir=results_dir)
        model = dict(got.config["model"], **got.report["parameters"])
        for name, r in (got.report.get("limits_raised") or {}).items():
            model[name] = r["fit"]
        cars.append(dict(number=v.number, label=v.label, leader=v.ahead, law=law, model=model,
                         parameters=got.report["parameters"], rmse_gap=got.report["rmse_gap"],
                         rmse_speed=got.report["rmse_speed"], numerics=got.config["numerics"]))
    return dict(trace=str(path), trace_sha256=trace.sha256, format=trace.format, laws=[law], cars=cars)


@pytest.mark.slow
def test_part12_replayed_from_fits_of_each_car(tmp_path):
    """OpenACC part12's ten followers, each fitted alone with linear_acc (k1, k2, eta, h; about 12 s a fit here),
    replayed in closed loop: it starts where car 5 and 6's gaps begin, no car collides, and the replay's speed
    error grows along the platoon (docs/replay.md has the numbers of one run). The replay itself takes under a
    second."""
    path = real(*PART12)
    fit = fit_file_of(path, tmp_path / "results")
    fit_path = tmp_path / "fit.json"
    fit_path.write_text(json.dumps(fit))
    rep = rp.replay(traces.read(path), fit, fit_path)
    r = rep.report
    assert [v["number"] for v in r["vehicles"]] == list(range(2, 12))
    assert r["collision"] is None
    assert r["t_start"] > 570.1 and r["t_end"] == pytest.approx(699.9)
    assert r["growth"]["rmse_speed"]["slope"] > 0
    for v in r["vehicles"]:
        assert v["rmse_speed"] >= v["open_loop_rmse_speed"] * 0.5, v
    assert math.isfinite(r["seconds"]) and r["seconds"] < 5.0
