"""`accplat simulate` stops at the first collision unless --after-collision; run_trajectory's stop_at_collision."""

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from accplat import config, simulate
from accplat.cli import app
from accplat.kinds import KINDS

# Davis's low-gain case of the issue: vehicle 1 collides at t = 40.41 s behind the square-wave leader.
CRASH = ["--alpha", "0.5", "--k", "0.5"]
DT = 0.01  # the simulate default


def simulate_json(*args):
    r = CliRunner().invoke(app, ["simulate", "--json", *CRASH, *args])
    assert r.exit_code == 0, r.output
    return json.loads(r.output)


def single(**model):
    return config.resolve({"kind": "single", "model": model}, "s")


def test_simulate_stops_at_the_first_collision_by_default():
    out = simulate_json()
    assert out["collided"] is True and out["stopped_at_collision"] is True and out["collision_vehicle"] == 1
    # The minimum headway is the colliding vehicle's at the collision step: at or below the threshold (0), by no
    # more than one step's travel towards the vehicle ahead.
    n = out["collision_vehicle"] - 1
    assert out["min_headway"] == out["min_headway_per_vehicle"][n]
    assert -max(out["max_speed"]) * DT <= out["min_headway"] <= 0.0
    # Nothing after the crash: every other vehicle keeps a positive headway.
    assert all(h > 0 for i, h in enumerate(out["min_headway_per_vehicle"]) if i != n)


def test_after_collision_gives_the_old_numbers_and_says_so():
    stopped = simulate_json()
    out = simulate_json("--after-collision")
    assert out["collided"] is True and out["stopped_at_collision"] is False
    assert out["collision_time"] == stopped["collision_time"] and out["collision_vehicle"] == 1
    assert out["min_headway"] == pytest.approx(-89.16887563074232, abs=1e-9)  # vehicles pass through each other
    # The old numbers: the whole run, as the `single` kind's table (accplat run) has it.
    table, info = KINDS["single"].run(single(alpha=0.5, k=0.5))
    assert out["min_headway_per_vehicle"] == table["min_headway"].tolist()
    assert out["min_speed"] == table["min_speed"].tolist() and out["max_speed"] == table["max_speed"].tolist()
    r = CliRunner().invoke(app, ["simulate", *CRASH, "--after-collision"])
    assert r.exit_code == 0 and "ran on after the collision (--after-collision)" in r.output
    r = CliRunner().invoke(app, ["simulate", *CRASH])
    assert r.exit_code == 0 and "COLLISION at t = 40.41 s" in r.output and "stopped at the collision" in r.output


def test_no_collision_reads_the_same_either_way():
    args = ["--vehicles", "3", "--duration", "30"]
    a, b = simulate_json(*args, "--alpha", "2", "--k", "1"), simulate_json(*args, "--alpha", "2", "--k", "1",
                                                                          "--after-collision")
    assert a["collided"] is False and a["stopped_at_collision"] is False
    assert a == b


def test_run_trajectory_stop_matches_the_batch_and_cuts_the_rows():
    exp = single(alpha=0.5, k=0.5, vehicles=4)
    p = simulate.platoon(exp)
    _, a_lead = simulate.leader(exp)
    num = exp.numerics
    full = simulate.run_trajectory(p, a_lead, num, every=7)
    cut = simulate.run_trajectory(p, a_lead, num, every=7, stop_at_collision=True)
    assert full["stopped"] is False and full["rows"] == a_lead.size // 7 + 1 == full["t"].size
    assert cut["stopped"] is True and cut["collided"] and cut["collision_time"] == full["collision_time"]
    # the summaries are the batch's with the same stop, bit for bit
    batch = simulate.run_batch([p], a_lead, num, stop_at_collision=True)
    for name in simulate.SWEEP_FIELDS:
        np.testing.assert_array_equal(cut[name], batch[name][0], err_msg=name)
    assert cut["collision_time"] == batch["collision_time"][0]
    n = int(cut["collision_vehicle"]) - 1
    assert cut["min_headway_time"][n] == cut["collision_time"]  # the minimum is the stop's
    # rows: those recorded before the collision, the same numbers as the full run's first rows, then the state at
    # the collision (t = collision_time), where the colliding vehicle's headway is its minimum
    rows = cut["rows"]
    assert rows == cut["t"].size == cut["H"].shape[0] == cut["x"].shape[0] == cut["v_lead"].size
    assert cut["t"][-1] == cut["collision_time"] and cut["t"][-2] < cut["collision_time"] <= cut["t"][-2] + 7 * num.dt
    for key in ("t", "H", "v", "a", "x", "v_lead", "x_lead"):
        np.testing.assert_array_equal(cut[key][:-1], full[key][:rows - 1], err_msg=key)
    assert cut["H"][-1, n] == cut["min_headway"][n] <= num.collision_threshold
    every_step = simulate.run_trajectory(p, a_lead, num)
    step = round(cut["collision_time"] / num.dt)
    for key in ("H", "v", "a", "x", "v_lead", "x_lead"):  # davis reads no acceleration ahead: `a` agrees too
        np.testing.assert_array_equal(cut[key][-1], every_step[key][step], err_msg=key)


def test_simulate_rrd_shows_the_run_up_to_the_collision(tmp_path):
    from accplat import recording

    path = tmp_path / "crash.rrd"
    args = ["--results-dir", str(tmp_path), "simulate", "--json", *CRASH, "--vehicles", "3", "--rrd", "crash.rrd",
            "--rrd-every", "1"]
    r = CliRunner().invoke(app, args)
    assert r.exit_code == 0, r.output
    out = json.loads(r.output)
    t, v = recording.read_series(path, "runs/run/velocity")
    assert out["stopped_at_collision"] is True
    assert t[-1] == pytest.approx(out["collision_time"], abs=1e-9) and t.size == round(out["collision_time"] / DT) + 1
    assert v.min(axis=0).tolist() == pytest.approx(out["min_speed"], abs=1e-12)
    args[args.index("crash.rrd")] = "all.rrd"
    r = CliRunner().invoke(app, [*args, "--after-collision"])
    assert r.exit_code == 0, r.output
    t_all, _ = recording.read_series(tmp_path / "all.rrd", "runs/run/velocity")
    assert t_all.size == round(300 / DT) + 1 and t_all.size > t.size


@pytest.mark.parametrize("ring", [False, True])
def test_a_collision_in_the_initial_state_records_that_state_as_its_one_row(ring):
    """A platoon that starts with a headway at the collision threshold stops before any step: its one row is the
    initial state, positions (Eq. 4.14, with the vehicle length D; on a ring modulo the circumference) included."""
    import dataclasses

    raw = {"kind": "single", "model": {"vehicles": 4, "D": 5.0}}
    if ring:
        raw.update(road={"kind": "ring", "length": 120.0}, perturbation={"vehicle": 1, "dx": 0.0})
    exp = config.resolve(raw, "s")
    p = simulate.platoon(exp)
    H0 = p.H0.copy()
    H0[2] = exp.numerics.collision_threshold
    p = dataclasses.replace(p, H0=H0)
    _, a_lead = simulate.leader(exp)
    tr = simulate.run_trajectory(p, a_lead, exp.numerics, D=5.0, stop_at_collision=True)
    assert tr["rows"] == 1 and tr["collision_time"] == 0.0 and tr["collision_vehicle"] == 3
    np.testing.assert_array_equal(tr["H"][0], H0)
    np.testing.assert_array_equal(tr["v"][0], p.v0)
    np.testing.assert_array_equal(tr["a"][0], p.a0)
    assert tr["x_lead"][0] == 0.0
    if ring:  # vehicle 1 at 0, each one behind it D + H further back
        want = np.mod(-np.r_[0.0, np.cumsum(H0[1:] + 5.0)], 120.0)
    else:
        want = -np.cumsum(H0 + 5.0)
    np.testing.assert_allclose(tr["x"][0], want, rtol=0, atol=1e-12)
