"""Every car of a platoon fitted on its own (`calibrate --follower all`, accplat.kinds.platoon_fit): the one-car
fit reused as it is, the laws ranked per car, the cars that cannot be fitted said so, the same report on any
number of threads."""

import json
from pathlib import Path

import numba
import numpy as np
import pytest
from typer.testing import CliRunner

from accplat import api
from accplat.cli import app
from accplat.config import ConfigError

from test_calibrate import leader_csv

# The platoon: two linear_acc cars of different gains, then an IDM driver (docs/laws/linear_acc.md, idm.md).
CARS = [dict(index=1, law="linear_acc", k1=0.25, k2=0.5, eta=1.0, h=1.2),
        dict(index=2, law="linear_acc", k1=0.1, k2=0.8, eta=0.5, h=1.6),
        dict(index=3, law="idm", a_idm=1.2, b_idm=2.0, T=1.3, s0=2.5, v0=28.0, delta=4.0)]
QUICK = dict(popsize=8, maxiter=40, bootstrap=30, a_max=3.0, b_max=6.0)


@pytest.fixture(scope="module")
def platoon(tmp_path_factory) -> Path:
    """A noiseless 100 s trace of the three cars behind a leader at 10 Hz, made by the kernel (api.simulate)."""
    folder = tmp_path_factory.mktemp("platoon")
    traj = api.simulate(law="linear_acc", vehicles=3, duration=100.0, leader="csv",
                        trace=str(leader_csv(folder / "leader.csv", 100.0, seed=4)), a_max=3.0, b_max=6.0,
                        every=10, per_vehicle=CARS)
    out = folder / "platoon.csv"
    traj.table[["time", "vehicle", "position", "speed"]].to_csv(out, index=False)
    return out


def fit_all(trace, tmp_path, **kw):
    """api.calibrate of every car, quick search settings, results in tmp_path."""
    return api.calibrate(str(trace), **dict(dict(law="linear_acc", follower="all", record=False,
                                                 results_dir=tmp_path / "results", **QUICK), **kw))


def test_every_car_is_the_one_car_fit_and_the_leader_is_left_out(platoon, tmp_path):
    got = fit_all(platoon, tmp_path)
    r = got.report
    assert [c["number"] for c in r["cars"]] == [1, 2, 3]
    assert [c["number"] for c in r["left_out"]] == [0] and "no vehicle ahead" in r["left_out"][0]["why"]
    assert r["laws"] == ["linear_acc"] and r["ranked_by"] == "rmse_gap"
    # a car of the platoon's report is exactly the fit of that car alone
    for number in (1, 3):
        alone = api.calibrate(str(platoon), law="linear_acc", follower=number, record=False,
                              results_dir=tmp_path / "results", **QUICK).report
        car = next(c for c in r["cars"] if c["number"] == number)
        assert car["parameters"] == alone["parameters"]
        assert car["rmse_gap"] == alone["rmse_gap"] and car["string_stable"] == alone["string_stable"]
        assert car["leader"] == number - 1
    # the true law is recovered for the linear_acc cars, each with its own gains, and its model is complete
    for car, truth in zip(r["cars"][:2], CARS[:2]):
        assert car["rmse_gap"] < 0.05
        assert car["parameters"]["k1"] == pytest.approx(truth["k1"], rel=0.05)
        assert car["model"]["law"] == "linear_acc" and car["model"]["a_max"] == 3.0
        assert car["model"]["k2"] == car["parameters"]["k2"]
    assert r["cars"][2]["rmse_gap"] > 5 * max(c["rmse_gap"] for c in r["cars"][:2])  # idm is not linear_acc
    table = got.table
    assert list(table["number"]) == [1, 2, 3] and set(table["rank"]) == {1}
    assert np.allclose(table["p_k1"], [c["parameters"]["k1"] for c in r["cars"]])


def test_the_same_report_in_one_process_as_in_workers(platoon, tmp_path, monkeypatch):
    two = fit_all(platoon, tmp_path).report
    monkeypatch.setattr(numba, "get_num_threads", lambda: 1)
    one = fit_all(platoon, tmp_path, force=True).report
    assert [c["parameters"] for c in one["cars"]] == [c["parameters"] for c in two["cars"]]
    assert [c["string_agreement"] for c in one["cars"]] == [c["string_agreement"] for c in two["cars"]]


@pytest.mark.slow
def test_laws_are_ranked_per_car_on_held_back_data(platoon, tmp_path):
    r = fit_all(platoon, tmp_path, law="idm,linear_acc", validate=0.3).report
    assert r["ranked_by"] == "validation rmse_gap"
    assert [c["law"] for c in r["cars"]] == ["linear_acc", "linear_acc", "idm"]
    for car in r["cars"]:
        scores = [f["validation"]["rmse_gap"] for f in car["fits"]]
        assert scores == sorted(scores) and [f["rank"] for f in car["fits"]] == [1, 2]
        assert car["fits"][0]["score"] == scores[0]


def test_one_car_by_several_laws(platoon, tmp_path):
    r = fit_all(platoon, tmp_path, law="linear_acc,davis", follower=2, popsize=6, maxiter=10, bootstrap=0).report
    assert [c["number"] for c in r["cars"]] == [2] and r["left_out"] == []
    assert {f["law"] for f in r["cars"][0]["fits"]} == {"linear_acc", "davis"}


def test_a_car_without_a_long_enough_stretch_is_left_out(platoon, tmp_path):
    with pytest.raises(ConfigError, match="no car can be fitted"):
        fit_all(platoon, tmp_path, min_stretch=500.0)


@pytest.mark.parametrize("args, message", [
    (["--law", "linear_acc,davis"], "several laws are ranked per car"),
    (["--follower", "some"], "follower = 'some': allowed 'all'"),
    (["--follower", "all", "--law", "linear_acc,linear_acc"], "a law is named twice"),
    (["--follower", "all", "--law", "linear_acc,nope"], "'nope' is not a law"),
    (["--follower", "all", "--set", "sweep.cars=\"9\""], "the trace has no vehicle 9"),
    (["--follower", "all", "--set", "sweep.cars=\"x\""], "allowed 'all' or car numbers"),
])
def test_bad_options_one_line_exit_2(platoon, tmp_path, args, message):
    got = CliRunner().invoke(app, ["--results-dir", str(tmp_path), "calibrate", str(platoon), *args])
    assert got.exit_code == 2, got.output
    assert message in got.output and "Traceback" not in got.output
    assert len(got.output.strip().splitlines()) == 1


def test_cli_json_and_table(platoon, tmp_path):
    args = ["--results-dir", str(tmp_path), "calibrate", str(platoon), "--law", "linear_acc", "--follower", "all",
            *[f"--set=sweep.{k}={v}" for k, v in QUICK.items() if k not in ("a_max", "b_max")],
            "--set=model.a_max=3", "--set=model.b_max=6"]
    got = CliRunner().invoke(app, args + ["--json"])
    assert got.exit_code == 0, got.output
    r = json.loads(got.output)
    assert {"cars", "left_out", "laws", "ranked_by", "seconds", "table", "hash"} <= set(r)
    assert {"number", "label", "parameters", "rmse_gap", "string_stable", "string_agreement", "model",
            "fits"} <= set(r["cars"][0])
    text = CliRunner().invoke(app, args)
    assert text.exit_code == 0 and "cache hit" in text.output
    assert "3 car(s) fitted" in text.output and "car 0 (" in text.output and "left out" in text.output
    assert (tmp_path / "figures" / "calibrate.png").is_file()


def test_each_car_gets_the_data_verdict_of_its_own_pair(platoon, tmp_path):
    import pandas as pd

    r = fit_all(platoon, tmp_path, transfer=True, bootstrap=0).report
    rows = pd.read_csv(platoon).pivot(index="time", columns="vehicle", values="speed")
    for car in r["cars"]:
        ratio = rows[car["number"]].std(ddof=0) / rows[car["leader"]].std(ddof=0)
        assert car["data"]["amplitude_ratio"] == pytest.approx(ratio, rel=1e-9), car["number"]
        assert len(car["data"]["model_gain"]) == len(car["data"]["kept_hz"]) > 0


def test_the_oscillation_along_a_platoon_and_its_linear_prediction():
    """oscillation(): the RMS deviations as recorded and replayed, the dominant frequency of the last car's speed
    on the Welch grid, and the first follower's deviation carried on by each later car's |G| there."""
    from accplat import config, stability
    from accplat.kinds.platoon_fit import oscillation

    fs, f0 = 10.0, 0.05  # 0.05 Hz lies on the grid of 40 s segments (0.025 Hz)
    t = np.arange(0.0, 200.0, 1.0 / fs)
    rng = np.random.default_rng(3)
    amplitude = np.array([0.01, 0.3, 0.5, 0.9])
    rec = 10.0 + amplitude * np.sin(2 * np.pi * f0 * t)[:, None] + 0.01 * rng.standard_normal((t.size, 4))
    rep = rec[:, 1:] * 0.5
    models = {n: (config.build_section(config.Model, "model", dict(law="linear_acc", k1=k1, k2=0.5, eta=1.0, h=1.2)),
                  10.0) for n, k1 in ((2, 0.2), (3, 0.1), (4, 0.05))}
    got = oscillation(dict(numbers=np.array([1, 2, 3, 4]), speed_recorded=rec, speed_replayed=rep), models, fs, 0.5)
    assert got["dominant_hz"] == pytest.approx(f0)
    assert got["recorded_rms"] == pytest.approx(list(np.std(rec, axis=0)))
    assert got["replayed_rms"][1:] == pytest.approx(list(np.std(rep, axis=0))) and got["replayed_rms"][0] is None

    def gain(m, v):
        c = stability.linear_coefficients(m, v)
        return abs(stability.transfer_linear(2 * np.pi * f0, *c, tau=m.tau, td=m.td, xi=m.xi))

    expected = got["recorded_rms"][1] * gain(*models[3]) * gain(*models[4])
    assert got["predicted_rms"][0] is None and got["predicted_rms"][1] == got["recorded_rms"][1]
    assert got["predicted_rms"][3] == pytest.approx(expected, rel=1e-12)
