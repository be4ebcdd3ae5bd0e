"""Figs. 5-6: the xi-tau plane (brake to stop): string stability from G, collisions from the kernel."""

import numpy as np

from accplat import stability


def cells(table, x, y, value):
    return table[np.isclose(table[x], value)].sort_values(y)


def test_fig06_stability_boundary_is_tau_max_of_xi(figure_table):
    """At t_d = 0 the map's largest string-stable tau in each xi row is tau_max(xi) within one grid step."""
    table, meta, png = figure_table("fig06")
    assert png.stat().st_size > 10_000
    taus = np.sort(table["tau"].unique())
    step = taus[1] - taus[0]
    for xi in np.sort(table["xi"].unique()):
        if xi > 0.95:  # alpha + 2k >= 2(1 + xi)/h caps xi at 1: the row is (nearly) all unstable
            continue
        row = table[np.isclose(table["xi"], xi)]
        tmax = float(stability.tau_max(2.0, 1.0, 1.0, xi))
        stable_taus = row["tau"][row["string_stable"]]
        assert abs(stable_taus.max() - min(tmax, taus.max())) <= step + 1e-9, (xi, stable_taus.max(), tmax)


def test_fig06_no_single_xi_is_collision_free_for_every_tau(figure_table):
    table, _, _ = figure_table("fig06")
    stable_taus = table["tau"][table["string_stable"]]
    span = table[table["tau"] <= stable_taus.max()]
    ok = span["string_stable"] & ~span["collided"]
    assert not ok.groupby(span["xi"]).all().any()


def test_fig05_xi_075_collides_for_small_tau_but_not_everywhere(figure_table):
    """The caption's statement: xi = 0.75, typical for tau = t_d = 0.3 s, is too large for small tau."""
    table, meta, png = figure_table("fig05")
    assert png.stat().st_size > 10_000
    row = table[np.isclose(table["xi"], 0.75)].sort_values("tau")
    assert row["collided"].iloc[0]  # tau = 0
    assert (row["string_stable"] & ~row["collided"]).any()
    at_03 = row[np.isclose(row["tau"], 0.3)].iloc[0]
    assert at_03["string_stable"] and not at_03["collided"] and not at_03["oscillatory"]


def test_fig05_markers_bracket_the_first_stable_collision(figure_table):
    table, meta, _ = figure_table("fig05")
    cols = table.groupby("tau").first()
    b = cols[cols["boundary_status"] == "boundary"]
    assert len(b) >= 10
    assert np.all(b["boundary_collision"] - b["boundary_safe"] <= meta["resolution"] + 1e-9)
    for tau, col in b.iterrows():
        row = table[np.isclose(table["tau"], tau)].sort_values("xi")
        first = row[row["string_stable"] & row["collided"]]["xi"].min()
        assert b.loc[tau, "boundary_collision"] <= first + 1e-9
