"""The one search module on its own: scan reading, bisection in both step rules, snapping, step counts."""

import numpy as np
import pytest

from accplat import search


def test_scan_points_include_the_end_within_rounding():
    np.testing.assert_allclose(search.scan_points(0.0, 2.0, 0.05), np.arange(41) * 0.05)
    assert search.scan_points(0.0, 0.29, 0.1).size == 3


@pytest.mark.parametrize("width, resolution, steps", [(0.05, 0.005, 4), (0.04, 0.005, 3), (0.01, 0.01, 0), (1, 0.3, 2)])
def test_bisection_steps_reach_the_resolution(width, resolution, steps):
    n = search.bisection_steps(width, resolution)
    assert n == steps and width / 2 ** n <= resolution * (1 + 1e-12)
    assert n == 0 or width / 2 ** (n - 1) > resolution


def test_first_failure_and_monotonicity():
    bad = np.array([[0, 0, 1, 1], [0, 1, 0, 1], [0, 0, 0, 0], [1, 1, 1, 1]], dtype=bool)
    j, mono = search.first_failure(bad)
    assert j.tolist() == [2, 1, -1, 0] and mono.tolist() == [True, False, True, True]
    # a point that does not count neither starts the failure nor breaks monotonicity
    counts = np.array([[1, 1, 1, 1], [1, 0, 0, 1], [1, 1, 1, 1], [0, 1, 1, 1]], dtype=bool)
    j, mono = search.first_failure(bad, counts)
    assert j.tolist() == [2, 3, -1, 1] and mono.tolist() == [True, True, True, True]


def threshold_fails(thresholds, calls):
    """A verdict that fails above a per-line threshold, counting the evaluations it is asked for."""

    def fails(lines, values):
        calls.append(len(lines))
        return values >= thresholds[lines]

    return fails


def test_bisect_finds_each_lines_threshold_to_the_resolution():
    thresholds = np.array([0.123, 0.71, 0.5])
    calls = []
    good, bad, runs = search.bisect(np.zeros(3), np.ones(3), threshold_fails(thresholds, calls), resolution=1e-3)
    assert np.all(good < thresholds) and np.all(bad >= thresholds) and np.all(bad - good <= 1e-3)
    assert runs == sum(calls) == 3 * search.bisection_steps(1.0, 1e-3)


def test_bisect_with_a_fixed_step_count_and_a_reversed_bracket():
    """good above bad (a collision below, safe above) halves just as well; `steps` fixes the number of halvings."""
    ticks = []
    good, bad, runs = search.bisect(np.array([2.0, np.nan]), np.array([1.0, 1.0]),
                                    lambda lines, v: v <= 1.3, steps=5, on_step=lambda: ticks.append(1))
    assert bad[0] <= 1.3 < good[0] and good[0] - bad[0] == pytest.approx(1 / 32)
    assert np.isnan(good[1]) and bad[1] == 1.0  # no bracket: left alone
    assert runs == 5 and len(ticks) == 5


def test_bisect_skips_midpoints_that_snap_onto_a_bracket_end():
    calls = []
    dt = 0.1
    snap = lambda v: np.round(v / dt) * dt  # noqa: E731
    good, bad, runs = search.bisect(np.array([0.0]), np.array([0.4]), threshold_fails(np.array([0.25]), calls),
                                    steps=10, snap=snap)
    assert good[0] == pytest.approx(0.2) and bad[0] == pytest.approx(0.3)
    assert runs == len(calls) == 2  # 0.2, then 0.3; then the midpoint 0.25 snaps onto an end and is not run


def test_bisect_needs_a_stopping_rule():
    with pytest.raises(ValueError):
        search.bisect(np.zeros(1), np.ones(1), lambda lines, v: v > 0)
