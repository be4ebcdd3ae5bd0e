"""accplat's fits of measured ACC cars (JRC OpenACC) against an independent fit (tests/independent_fit.py: a plain
Euler loop and SciPy's global search, nothing of accplat): on a follower's longest gap-free stretch, with no --set,
accplat's gap RMSE is within 1 % of the independent one's, or below. docs/real-acc-fits.md does every follower of
part10, part8, part2 and part12 (docs/real_acc_fits.py); here a few."""

import pytest

import independent_fit
from accplat import api, traces
from realdata import real

pytestmark = pytest.mark.slow


@pytest.mark.parametrize("name,follower,law,fit", [
    ("short_setting__dynamic_part12.csv", 9, "davis", "alpha,k,h"),
    ("short_setting__dynamic_part12.csv", 11, "linear_acc", "k1,k2,eta,h"),
    ("medium_setting__dynamic_part8.csv", 3, "linear_acc", "k1,k2,eta,h"),
])
def test_the_fit_of_a_real_acc_car_is_as_good_as_an_independent_one(tmp_path, name, follower, law, fit):
    path = real("openacc_zalazone", name)
    tr = traces.read(path)
    c, gap = tr.index(follower), tr.following_gap(5.0)
    longest = max(traces.stretches(tr, [c], gap, 60.0), key=lambda st: st.seconds(tr))
    t0, t1 = float(tr.time[longest.first]), float(tr.time[longest.last])
    r = api.calibrate(str(path), law=law, fit=fit, follower=follower, span=f"{t0!r}:{t1!r}", results_dir=tmp_path,
                      record=False).report
    assert r["stretches"] == [[t0, t1]]
    limits = {n: r["limits_raised"][n]["fit"] if n in r["limits_raised"] else 1.0 for n in ("a_max", "b_max")}
    rows = slice(longest.first, longest.last + 1)
    lead = tr.ahead_index(c)
    _, rmse = independent_fit.fit(law, {n: tuple(b) for n, b in r["bounds"].items()}, tr.time[rows],
                                  tr.speed[rows, lead], gap[rows, c], tr.speed[rows, c], limits["a_max"],
                                  limits["b_max"])
    assert r["rmse_gap"] <= 1.01 * rmse, (r["rmse_gap"], rmse)
    assert r["string_stable"] in (True, False, "undetermined") and 0.0 <= r["string_agreement"] <= 1.0
