"""The closed ring from fitted drivers (accplat.closed_ring, `accplat closed-ring`, docs/closed-ring.md): the
recording's numbers against a plain computation, a synthetic ring of known drivers reproduced from its recorded
state, every driver's own parameters, the real Arizona ring against its recording, and one-line errors."""

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from accplat import closed_ring as cr
from accplat import ring_fits, road, simulate, traces
from accplat.cli import app
from accplat.config import Model, Numerics, build_section

import naive
from realdata import real

L = 260.0
N = 20
D = 4.5  # not the model's default 5 m: the closed ring must place each car by its recorded length
DT = 0.01
EVERY = 10  # the synthetic recording's samples: every 10th step, 0.1 s
SYNTH_SECONDS = 40.0
SYNTH_START = 20.0


def idm_drivers(n: int = N) -> list[dict]:
    """n IDM drivers with known, different parameters (each one's a, b, T, s0 its own)."""
    k = np.arange(n)
    return [dict(law="idm", a_idm=0.8 + 0.03 * i, b_idm=1.5 + 0.025 * ((7 * i) % n), T=1.0 + 0.03 * ((3 * i) % n),
                 s0=1.5 + 0.05 * ((11 * i) % n), v0=12.0, delta=4.0, a_max=3.0, b_max=9.0, D=D)
            for i in k.tolist()]


def synthetic_ring(folder, drivers: list[dict]) -> None:
    """The obvious reference simulator (tests/naive.py) on a ring of L m from the uniform spacing with vehicle 1
    set back 2 m and at 0.5 m/s, recorded every EVERY steps into ARED-like car files: time, speed, position
    (vehicle 1 ahead of everyone in one frame), spacing (car 1's lacking one circumference, as ARED's frame
    wraps)."""
    n = len(drivers)
    laws = [naive.idm(a=d["a_idm"], b=d["b_idm"], v0=d["v0"], T=d["T"], s0=d["s0"], delta=d["delta"])
            for d in drivers]
    spacing = L / n
    x0 = [-i * spacing for i in range(n)]
    x0[0] -= 2.0
    v0 = [4.0] * n
    v0[0] = 0.5  # vehicle 1 brakes hard: a jam that the window holds
    steps = int(round(SYNTH_SECONDS / DT))
    H, v, _ = naive.simulate(0.0, 0.0, 1.0, [d["a_max"] for d in drivers], 1e9, 0.0, 0, 0.0, x0, v0,
                             [0.0] * n, 0.0, 0.0, [0.0] * steps, DT, D=D, b_max=[d["b_max"] for d in drivers],
                             law=laws, ring_length=L)
    H, v = np.array(H), np.array(v)
    x_first = x0[0] + np.r_[0.0, np.cumsum(v[:-1, 0] * DT)]  # vehicle 1 moves as the explicit update moves it
    x = x_first[:, None] - np.c_[np.zeros(H.shape[0]), np.cumsum(H[:, 1:] + D, axis=1)]
    rows = np.arange(0, steps + 1, EVERY)
    t = rows * DT
    folder.mkdir()
    for i in range(n):
        gap = H[rows, i] - (L if i == 0 else 0.0)
        np.savetxt(folder / f"Vehicle_{i + 1}_Experiment_A.csv", np.c_[t, v[rows, i], x[rows, i], gap],
                   delimiter=",", fmt="%.17g")


def fit_file(path, trace, drivers: list[dict], numerics: dict | None = None) -> None:
    """A FIT.json with each car's true model."""
    cars = [dict(number=n, label=f"Vehicle_{n}", leader=trace.vehicles[trace.ahead_index(c)].number,
                 law=d["law"], model=d, parameters={}, numerics=numerics or dict(dt=DT))
            for c, (n, d) in enumerate(zip(trace.numbers, drivers))]
    cr.write_json(path, cr.fits_document(trace, cars, ["idm"]))


@pytest.fixture(scope="module")
def synthetic(tmp_path_factory):
    """The synthetic ring's folder, trace, fit file and drivers."""
    base = tmp_path_factory.mktemp("closed_ring")
    drivers = idm_drivers()
    synthetic_ring(base / "ring", drivers)
    trace = traces.read(base / "ring")
    fit_file(base / "FIT.json", trace, drivers)
    return base / "ring", trace, base / "FIT.json", drivers


def test_closed_ring_of_the_true_drivers_reproduces_the_synthetic_run(synthetic):
    """Same models, same start: the closed ring from the recorded state at SYNTH_START is the rest of the naive
    run, so its mean speed and speed standard deviation are the recording's to round-off (and so is the wave
    speed, read off the same positions)."""
    folder, trace, fit, drivers = synthetic
    assert trace.road == "ring" and len(trace.vehicles) == N
    assert all(abs(v.length - D) < 1e-9 for v in trace.vehicles)
    models, num, _ = cr.read_fits(fit, trace)
    out = cr.closed_ring(trace, models, num, start=SYNTH_START)
    rec, ring = out["recording"], out["closed_ring"]
    assert out["start"] == pytest.approx(SYNTH_START) and out["duration"] == pytest.approx(SYNTH_SECONDS - SYNTH_START)
    assert out["sharing"] == "per_driver" and out["law"] == "idm" and out["collisions"] == 0
    assert rec["speed_std"] > 0.5 and rec["wave_speed_kmh"] < 0  # a jam travelling backwards, to be reproduced
    v = trace.speed[(trace.time >= SYNTH_START - 1e-9)]  # the recording's numbers, plainly
    assert rec["mean_speed"] == pytest.approx(float(np.mean(v)), rel=1e-12)
    assert rec["speed_std"] == pytest.approx(float(np.sqrt(np.mean((v - np.mean(v)) ** 2))), rel=1e-12)
    assert ring["mean_speed"] == pytest.approx(rec["mean_speed"], rel=1e-12)
    assert ring["speed_std"] == pytest.approx(rec["speed_std"], rel=1e-10)
    assert ring["wave_speed_kmh"] == pytest.approx(rec["wave_speed_kmh"], rel=1e-9)
    np.testing.assert_allclose(out["members"][0]["speed_std_per_vehicle"], rec["speed_std_per_vehicle"], rtol=1e-10)


def test_positions_are_the_recordings_frame(synthetic):
    """The closed ring's positions around the ring are the recording's: each car placed behind its leader by the
    leader's recorded length (4.5 m here, not the model's 5 m), in the recording's frame, at the start and, the
    run being the naive run's continuation, throughout."""
    folder, trace, fit, drivers = synthetic
    models, num, _ = cr.read_fits(fit, trace)
    first, last = cr.window(trace, SYNTH_START, None)
    got = cr.run(trace, models, num, first, last)
    rec = cr.recorded(trace, first, last)
    assert got["x"].shape == rec["x"].shape
    diff = (got["x"] - rec["x"] + L / 2) % L - L / 2
    assert np.abs(diff).max() < 1e-8


def test_every_driver_runs_with_its_own_parameters(synthetic):
    """The ring's parameter rows are each car's own model's, in ring order (car 1 first, its follower next), not
    one driver's for all."""
    folder, trace, fit, drivers = synthetic
    models, num, _ = cr.read_fits(fit, trace)
    first, _ = cr.window(trace, SYNTH_START, None)
    p = cr.platoon(trace, models, num, first)
    expected = np.array([simulate.param_row(build_section(Model, "model", d), num) for d in drivers])
    np.testing.assert_array_equal(p.vehicle_params, expected)
    assert len({tuple(r) for r in p.vehicle_params}) == N
    np.testing.assert_array_equal(p.H0, trace.gap[first])
    np.testing.assert_array_equal(p.v0, trace.speed[first])


def test_one_drivers_parameters_for_all_is_another_ring(synthetic):
    """Every vehicle with car 1's parameters (the shared case) changes the run: the reproduction above rests on
    each driver keeping its own."""
    folder, trace, fit, drivers = synthetic
    models, num, _ = cr.read_fits(fit, trace)
    own = cr.closed_ring(trace, models, num, start=SYNTH_START)
    one = cr.closed_ring(trace, [models[0]] * N, num, start=SYNTH_START)
    assert one["sharing"] == "shared"
    assert abs(one["closed_ring"]["mean_speed"] - own["recording"]["mean_speed"]) > 1e-3


def test_noise_is_an_ensemble_of_distinct_members(synthetic):
    """With acceleration noise the members differ (common random numbers per member), none collide here, and the
    ensemble mean is the members' mean with its standard error."""
    folder, trace, fit, drivers = synthetic
    models, num, _ = cr.read_fits(fit, trace)
    out = cr.closed_ring(trace, models, num, start=SYNTH_START, sigma_a=0.2, seed=3, members=4)
    speeds = [m["mean_speed"] for m in out["members"]]
    assert len(set(speeds)) == 4 and out["collisions"] == 0
    assert out["closed_ring"]["mean_speed"] == pytest.approx(np.mean(speeds), rel=1e-12)
    assert out["closed_ring_se"]["mean_speed"] == pytest.approx(np.std(speeds, ddof=1) / 2.0, rel=1e-12)
    again = cr.closed_ring(trace, models, num, start=SYNTH_START, sigma_a=0.2, seed=3, members=4)
    assert again["closed_ring"] == out["closed_ring"]


def ared_window(trace, start):
    """The plain computation: every sample from `start` on where every car is recorded, speeds and positions."""
    t, v, x = trace.time, trace.speed, trace.position
    ok = ~np.isnan(v).any(axis=1) & ~np.isnan(x).any(axis=1) & (t >= start - 1e-9)
    last = np.flatnonzero(~np.isnan(v).any(axis=1))[-1]
    ok &= np.arange(t.size) <= last
    return t[ok], v[ok], np.mod(x[ok], trace.circumference)


@pytest.mark.slow
def test_the_recordings_numbers_are_the_plain_ones(synthetic):
    """The recording's mean speed, speed standard deviation (all cars and samples, and each car's) and wave speed
    over the default window, computed here from `traces.read` with numpy (and road.wave_speed on the positions
    around the ring), are what the closed ring reports as the recording's."""
    trace = traces.read(real("ared_ring_expA"))
    t, v, x = ared_window(trace, cr.DEFAULT_START)
    drivers = synthetic[3]
    # any models: the recording's numbers do not depend on them
    models = [build_section(Model, "model", drivers[0])] * len(trace.vehicles)
    out = cr.closed_ring(trace, models, Numerics())
    rec = out["recording"]
    assert out["start"] == pytest.approx(cr.DEFAULT_START, abs=trace.dt) and out["start"] == t[0]
    assert out["duration"] == pytest.approx(t[-1] - t[0], rel=1e-12)
    assert rec["mean_speed"] == pytest.approx(float(np.mean(v)), rel=1e-12)
    assert rec["speed_std"] == pytest.approx(float(np.sqrt(np.mean((v - v.mean()) ** 2))), rel=1e-12)
    np.testing.assert_allclose(rec["speed_std_per_vehicle"], v.std(axis=0), rtol=1e-12)
    assert rec["speed_std_second_half"] == pytest.approx(float(v[t - t[0] >= (t[-1] - t[0]) / 2].std()), rel=1e-12)
    wave = road.wave_speed(t - t[0], x, v, trace.circumference) * 3.6
    assert rec["wave_speed_kmh"] == pytest.approx(wave, rel=1e-12) and wave < 0


def invoke(*args):
    """`accplat closed-ring ...` in-process: exit code, stdout, stderr."""
    got = CliRunner().invoke(app, ["closed-ring", *map(str, args)])
    return got.exit_code, got.stdout, got.stderr


def test_cli_json_is_the_comparison(synthetic):
    """--json prints the comparison: start, duration, the recording's and the closed ring's readings, the law,
    the sharing and the collisions, as closed_ring computes them."""
    folder, trace, fit, drivers = synthetic
    code, out, err = invoke(folder, "--fit", fit, "--start", SYNTH_START, "--json")
    assert code == 0, err
    got = json.loads(out)
    assert {"start", "duration", "recording", "closed_ring", "law", "sharing", "collisions"} <= set(got)
    assert got["law"] == "idm" and got["sharing"] == "per_driver" and got["collisions"] == 0
    for key in cr.READINGS:
        assert got["closed_ring"][key] == pytest.approx(got["recording"][key], rel=1e-9)
    code, text, _ = invoke(folder, "--fit", fit, "--start", SYNTH_START, "--noise", 0.1, "--members", 3)
    assert code == 0 and "3 members" in text and "wave speed" in text


@pytest.mark.parametrize("change, option", [
    ("no cars", "--fit"), ("car 7 missing", "--fit"), ("no file", "--fit"), ("start before", "--start"),
    ("start after", "--start"), ("negative noise", "--noise"), ("duration past the end", "--duration")])
def test_user_mistakes_are_one_line_exit_2(synthetic, tmp_path, change, option):
    """A fit file without cars or without one of the trace's cars, a missing fit file, a start outside the record,
    negative noise and a window past the record's end: one line naming the option, exit 2, no traceback."""
    folder, trace, fit, drivers = synthetic
    doc = json.loads(fit.read_text())
    bad = tmp_path / "FIT.json"
    args = ["--fit", bad]
    if change == "no cars":
        doc.pop("cars")
    elif change == "car 7 missing":
        doc["cars"] = [c for c in doc["cars"] if c["number"] != 7]
    cr.write_json(bad, doc)
    if change == "no file":
        args = ["--fit", tmp_path / "absent.json"]
    extra = {"start before": ["--start", -1], "start after": ["--start", SYNTH_SECONDS + 1],
             "negative noise": ["--noise", -0.1], "duration past the end": ["--start", SYNTH_START, "--duration",
                                                                            SYNTH_SECONDS]}.get(change, [])
    code, out, err = invoke(folder, *args, *extra)
    assert code == 2 and out == ""
    assert err.count("\n") == 1 and err.startswith("error: ") and option in err and "Traceback" not in err
    if change == "car 7 missing":
        assert "vehicle(s) 7 " in err


# The real ring's margins (docs/closed-ring.md, "The study"): the noiseless closed ring of the per-driver
# linear_acc fits keeps the recorded mean speed within MEAN_MARGIN (the study: +1.3 %), and, as every fitted law
# and sharing of the study, does not make the recorded wave: its speed standard deviation stays below
# STD_BELOW of the recording's (the study: 0.06 against 0.81 m/s) and dies out (the second half's below
# DIES_OUT; the recording's is 0.89 m/s).
MEAN_MARGIN = 0.05
STD_BELOW = 0.25
DIES_OUT = 0.05  # [m/s]


@pytest.mark.slow
def test_the_arizona_rings_fitted_drivers_keep_its_speed_but_not_its_wave(shipped_results, tmp_path):
    """ARED experiment A's 20 drivers, each fitted with linear_acc behind its recorded leader, on the closed ring
    from the recorded state at 60 s for the record's remaining 356 s: the mean speed is the recording's within
    MEAN_MARGIN, the stop-and-go wave is not reproduced (what the study finds for every law and sharing)."""
    path = real("ared_ring_expA")
    trace = traces.read(path)
    doc = ring_fits.build_fits(path, "linear_acc", "per_driver", shipped_results)
    cr.write_json(tmp_path / "FIT.json", doc)
    models, num, _ = cr.read_fits(tmp_path / "FIT.json", trace)
    out = cr.closed_ring(trace, models, num)
    rec, ring = out["recording"], out["closed_ring"]
    assert out["sharing"] == "per_driver" and out["collisions"] == 0
    assert abs(ring["mean_speed"] / rec["mean_speed"] - 1.0) < MEAN_MARGIN
    assert ring["speed_std"] < STD_BELOW * rec["speed_std"]
    assert ring["speed_std_second_half"] < DIES_OUT < rec["speed_std_second_half"]
