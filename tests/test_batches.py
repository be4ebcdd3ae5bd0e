"""executors.run_batches: independent batches at once on the local cores, each the same bits as alone."""

import threading

import numba
import numpy as np
import pytest

from accplat import config, executors, simulate

RING = {"kind": "single", "road": {"kind": "ring", "length": 120.0}, "model": {"vehicles": 6, "D": 5.0},
        "perturbation": {"vehicle": 1, "dx": -1.0}, "numerics": {"duration": 20.0}}
OPEN = {"kind": "single", "model": {"vehicles": 4, "model": "general", "tau": 0.2, "td": 0.1, "xi": 0.5},
        "leader": {"profile": "square-wave", "v0": 16.0, "period": 10.0}, "numerics": {"duration": 30.0}}


def batches():
    """Three batches of different roads, sizes and lengths."""
    out = []
    for raw, count, dx in ((RING, 40, -1.0), (OPEN, 9, 0.5), (RING, 3, -2.0)):
        exp = config.resolve(raw, "b")
        _, a_lead = simulate.leader(exp)
        plats = [simulate.platoon(exp, exp.model, config.Perturbation(vehicle=1, dx=dx * (1 + j / count)))
                 for j in range(count)]
        out.append((plats, a_lead, exp.numerics))
    return out


def test_each_batch_is_the_same_bits_as_alone_and_reported_once():
    todo = batches()
    done = []
    got = executors.run_batches(todo, stop_at_collision=True, on_done=done.append)
    assert sorted(done) == [0, 1, 2]
    for (plats, a_lead, num), out in zip(todo, got):
        want = simulate.run_batch(plats, a_lead, num, stop_at_collision=True)
        assert set(out) == set(want)
        for key in want:
            np.testing.assert_array_equal(out[key], want[key], err_msg=key)


@pytest.mark.skipif(numba.get_num_threads() < 2, reason="needs two kernel threads")
def test_batches_run_at_once_and_see_the_callers_context(monkeypatch):
    """Two batches are in flight together (each waits at a barrier for the other: one after another would break
    it), and each sees the executor context of the caller (the Ctrl-C check)."""
    barrier = threading.Barrier(2, timeout=60)
    seen = []

    def run_batch(platoons, a_lead, num, stop_at_collision=False):
        seen.append(executors._between_calls.get())
        barrier.wait()
        return {"n": len(platoons)}

    monkeypatch.setattr(executors, "run_batch", run_batch)
    check = lambda: None  # noqa: E731
    with executors.checking(check):
        got = executors.run_batches(batches()[:2])
    assert got == [{"n": 40}, {"n": 9}]
    assert seen == [check, check]


def test_another_executor_gets_the_batches_one_after_another_in_order():
    calls = []

    class Recorder:
        def run_batch(self, platoons, a_lead, num, stop_at_collision):
            calls.append((len(platoons), stop_at_collision, threading.current_thread() is threading.main_thread()))
            return {"n": len(platoons)}

    with executors.use(Recorder()):
        got = executors.run_batches(batches(), stop_at_collision=True)
    assert got == [{"n": 40}, {"n": 9}, {"n": 3}]
    assert calls == [(40, True, True), (9, True, True), (3, True, True)]
