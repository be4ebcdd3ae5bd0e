"""Figs. 7-8: the tau-t_d plane for several xi, leader braking to a stop (7) and square wave (8)."""

import numpy as np


def region(table, xi):
    sub = table[np.isclose(table["xi"], xi)]
    return sub.set_index(["tau", "td"])["string_stable"] & ~sub.set_index(["tau", "td"])["collided"]


def test_fig07_xi_075_region_is_small_and_closed(figure_table):
    table, meta, png = figure_table("fig07")
    assert png.stat().st_size > 10_000
    ok = region(table, 0.75)
    assert 0 < ok.sum() < 0.1 * ok.size
    taus, tds = (np.array([i[k] for i in ok[ok].index]) for k in (0, 1))
    sw = meta["config"]["sweep"]
    # enclosed by a closed curve: it touches no edge of the map
    assert taus.min() > sw["x_start"] and taus.max() < sw["x_stop"]
    assert tds.min() > sw["y_start"] and tds.max() < sw["y_stop"]


def test_fig07_xi_0_stable_collision_free_region_does_not_overlap_xi_075(figure_table):
    table, _, _ = figure_table("fig07")
    assert not (region(table, 0.75) & region(table, 0.0)).any()
    assert region(table, 0.0).any()


def test_fig08_square_wave_xi_075_region_is_larger_than_with_braking(figure_table):
    """"If the leading vehicle has the velocity profile of Fig. 1 ... the region for xi = 0.75 is larger"."""
    t7, _, _ = figure_table("fig07")
    t8, _, png = figure_table("fig08")
    assert png.stat().st_size > 10_000
    assert region(t8, 0.75).sum() > region(t7, 0.75).sum()
