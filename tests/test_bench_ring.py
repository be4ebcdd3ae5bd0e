"""`accplat bench`'s ring case: it runs the ring (ring_length > 0, no leader, the open road's equilibrium), the
numbers it times are simulate.run_batch's on those platoons, it is timed interleaved with the open road's batch,
and it reaches bench.json and the table with the ratio ring / open road. Behaviour only, never timings."""

import dataclasses
import json

import numpy as np
import pytest

from accplat import bench, config, kernel, simulate

STEPS = 300


@pytest.mark.parametrize("model", list(bench.MODELS))
def test_the_ring_case_is_a_ring_of_ten_at_the_open_roads_equilibrium(model):
    steps = 2000  # long enough for the disturbance to go round the ring, delays (general model) and all
    plats, a_ring, num = bench.ring_batch(model, 8, steps)
    assert len(plats) == 8 and a_ring.shape == (steps,) and not a_ring.any()  # no leader: zeros that count steps
    assert bench.RING_LENGTH == 210.0
    for p in plats:
        assert p.ring_length == 210.0 and p.H0.size == bench.VEHICLES
        assert p.H0.sum() + bench.VEHICLES * bench.RING_D == pytest.approx(210.0)
        assert np.all(p.v0 == 16.0) and np.all(p.a0 == 0.0)
        assert np.all(p.H0[2:] == 16.0) and p.H0[0] > 16.0 > p.H0[1]  # vehicle 1 moved back: not steady
    assert [p.H0[0] for p in (plats[0], plats[-1])] == [17.0, 16.5]  # dx from -1 to -0.5 m

    # The same platoon as a ring experiment written out by hand (kind single, [road] kind = "ring").
    raw = dict(kind="single", road=dict(kind="ring", length=210.0),
               model=dict(bench.MODELS[model], vehicles=10, D=5.0),
               numerics=dict(dt=0.01, duration=steps * 0.01), perturbation=dict(vehicle=1, dx=-1.0))
    by_hand = simulate.platoon(config.resolve(raw, "ring-by-hand"))
    assert np.array_equal(by_hand.H0, plats[0].H0) and np.array_equal(by_hand.params, plats[0].params)
    assert by_hand.ring_length == plats[0].ring_length and by_hand.delay_steps == plats[0].delay_steps

    batch = simulate.run_batch(plats, a_ring, num)
    assert np.all(batch["status"] == kernel.STATUS_OK)  # stable: nothing collides or stops early
    tr = simulate.run_trajectory(plats[0], a_ring, num)
    assert np.array_equal(batch["final_headway"][0], tr["final_headway"])  # the ring in both time loops
    # and it is the ring that runs: the same start on the open road behind a steady leader ends elsewhere
    open_road = dataclasses.replace(plats[0], ring_length=0.0, v_lead0=16.0)
    assert not np.array_equal(simulate.run_batch([open_road], a_ring, num)["final_headway"][0],
                              batch["final_headway"][0])


def test_timed_each_interleaves_round_by_round():
    log = []
    out = bench._timed_each({"open": lambda: log.append("open"), "ring": lambda: log.append("ring")}, 3,
                            warmup=True)
    assert log == ["open", "ring"] * 4  # the warm-ups, then three rounds of one timing each
    assert set(out) == {"open", "ring"}
    assert all(secs > 0 and spread >= 0 for secs, spread in out.values())


def test_the_bench_times_the_ring_beside_the_open_road(tmp_path, monkeypatch):
    """run_bench with the baselines, laws and subprocesses stubbed out: every ring call is simulate.run_batch on
    the ring case's platoons and gives its numbers, the ring is timed in blocks interleaved with the open road's,
    and the ring row and the ratio are in bench.json and the table."""
    calls = []
    run_batch = simulate.run_batch

    def recording(platoons, a_lead, num, *args, **kwargs):
        out = run_batch(platoons, a_lead, num, *args, **kwargs)
        calls.append((platoons, a_lead, out))
        return out

    monkeypatch.setattr(simulate, "run_batch", recording)
    monkeypatch.setattr(bench, "check_baselines", lambda *a: 0.0)
    monkeypatch.setattr(bench, "_single_run", lambda *a: {})
    monkeypatch.setattr(bench, "_baselines", lambda *a: dict(numpy_one_platoon=None, numpy_batch=None,
                                                             python_one_platoon=None, sumo_one_platoon=None))
    monkeypatch.setattr(bench, "_jit", lambda *a: dict(cold_compile_s=None, help_s=None, list_s=None, laws_s=None,
                                                      simulate_warm_s=None))
    small = dict(batch=8, batch_steps=STEPS, min_time=0.0, lanes_min_time=0.0)
    result = bench.run_bench(quick=True, repeats=1, results_dir=tmp_path, sizes=small)

    ring_calls = [c for c in calls if c[0][0].ring_length > 0]
    assert ring_calls and all(len(p) == 8 and all(q.ring_length == 210.0 for q in p) and a.size == STEPS
                              for p, a, _ in ring_calls)
    for model in bench.MODELS:
        plats, a_ring, num = bench.ring_batch(model, 8, STEPS)
        want = run_batch(plats, a_ring, num)
        got = [out for p, _, out in ring_calls if np.array_equal(p[0].params, plats[0].params)]
        assert got
        for out in got:
            assert set(out) == set(want)
            for key in want:
                np.testing.assert_array_equal(out[key], want[key])  # bit for bit (NaN where no collision)
    # per model: the ring's warm-up and its three timings, each a block of its own between open-road calls
    lanes = [c[0][0].ring_length > 0 for c in calls if len(c[0]) == 8]
    blocks = sum(1 for i, ring in enumerate(lanes) if ring and (i == 0 or not lanes[i - 1]))
    assert blocks == len(bench.MODELS) * (1 + 3)

    on_disk = json.loads((tmp_path / "bench.json").read_text())
    assert on_disk == result
    assert set(result["kernel"]["ring"]) == set(bench.MODELS)
    for model in bench.MODELS:
        row = result["kernel"]["ring"][model]
        assert set(row) == {"batch_one_core", "batch_one_core_spread"}
        assert row["batch_one_core"] > 0 and row["batch_one_core_spread"] >= 0
        assert result["ratios"][f"ring_vs_open_{model}"] == pytest.approx(
            row["batch_one_core"] / result["kernel"][model]["batch_one_core"])
    table = bench.format_table(result)
    assert "kernel, ring batch (lanes), 1 core" in table and "ring / open road, batch (lanes), 1 core" in table
    assert any(n.startswith("ring: ") for n in result["notes"])
