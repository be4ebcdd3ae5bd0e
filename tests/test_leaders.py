import numpy as np
import pytest

from accplat import leaders
from accplat.config import ConfigError


def test_square_wave_matches_fig_1():
    v0, a = leaders.square_wave(16.0, 1.0, 20.0, 0.01, 30000)
    v = v0 + np.concatenate([[0], np.cumsum(a) * 0.01])
    assert a[0] == 1.0 and a[999] == 1.0 and a[1000] == -1.0 and a[1999] == -1.0 and a[2000] == 1.0
    assert v.max() == pytest.approx(26.0) and v.min() == pytest.approx(16.0)


def test_brake_to_stop_reaches_zero_at_t0_and_stays():
    v0, a = leaders.brake_to_stop(32.0, 1.0, 0.01, 5000)
    v = v0 + np.concatenate([[0], np.cumsum(a) * 0.01])
    assert v[3200] == pytest.approx(0.0, abs=1e-9) and np.all(a[3200:] == 0) and v[1600] == pytest.approx(16.0)
    v0, a = leaders.brake_to_stop(10.005, 1.0, 0.01, 2000)  # t0 not on the grid: lands exactly on 0
    assert 10.005 + a.sum() * 0.01 == pytest.approx(0.0, abs=1e-9)


def test_csv_trace(tmp_path):
    p = tmp_path / "t.csv"
    p.write_text("time,speed\n0,10\n10,20\n20,20\n")
    v0, a = leaders.csv_trace(str(p), 0.01, 2000)
    assert v0 == 10.0
    np.testing.assert_allclose(a[:1000], 1.0)
    np.testing.assert_allclose(a[1000:], 0.0, atol=1e-9)
    p.write_text("time,speed\n0,10\n0,20\n")
    with pytest.raises(ConfigError, match="increasing"):
        leaders.csv_trace(str(p), 0.01, 10)
    p.write_text("time,speed\n0,10\nx,y\n")
    with pytest.raises(ConfigError, match="line 3"):
        leaders.csv_trace(str(p), 0.01, 10)


def test_a_csv_trace_sets_the_initial_speed_of_leader_and_platoon(tmp_path):
    from accplat import config, simulate

    p = tmp_path / "down.csv"
    p.write_text("time,speed\n0,25\n25,0\n100,0\n")
    exp = config.resolve({"kind": "single", "model": {"vehicles": 2}, "leader": {"profile": "csv", "trace": str(p)},
                          "numerics": {"duration": 30.0}}, "t")
    assert exp.leader.v0 == 25.0
    tr = simulate.run_trajectory(simulate.platoon(exp), simulate.leader(exp)[1], exp.numerics, every=500)
    np.testing.assert_allclose(tr["v_lead"][:6], [25, 20, 15, 10, 5, 0], atol=1e-9)
    np.testing.assert_allclose(tr["v"][0], 25.0)
    np.testing.assert_allclose(tr["H"][0], 25.0 * exp.model.h)


def test_a_binary_trace_is_a_clean_error(tmp_path):
    p = tmp_path / "bin.csv"
    p.write_bytes(b"\xff\xfe\x00\x81garbage")
    with pytest.raises(ConfigError, match="not UTF-8"):
        leaders.csv_trace(str(p), 0.01, 10)
