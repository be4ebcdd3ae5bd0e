"""Fig. 2: square-wave leader, simple model: collisions inside the string-stable region."""

import numpy as np


def test_fig02_collisions_reach_into_the_string_stable_region(figure_table):
    table, meta, png = figure_table("fig02")
    h = meta["config"]["model"]["h"]
    assert png.stat().st_size > 10_000
    assert (table["status"] == "boundary").all() and table["monotone"].all()
    alpha = table["alpha"].to_numpy()
    string_line = 1 / h - alpha / 2  # alpha + 2k = 2/h
    practical = alpha >= 0.5
    # The paper's point: above the string-stability line, there is still a band of k with collisions.
    assert np.all(table["k_collision"][practical] > string_line[practical])
    # Bracket width is the stated resolution.
    width = table["k_safe"] - table["k_collision"]
    assert np.all(width <= meta["resolution"] + 1e-12)


def test_fig02_k_equal_1_over_h_never_collides(figure_table):
    """Eq. 2.22 (k = 1/h keeps every follower within +-a_max) and H_n = h v_n: no collision at k = 1/h."""
    table, meta, _ = figure_table("fig02")
    assert np.all(table["k_safe"] <= 1 / meta["config"]["model"]["h"])


def test_fig02_halving_dt_moves_the_boundary_less_than_its_grid_step(figure_table):
    cols = ["sweep.column_start=0.5", "sweep.column_stop=2.5", "sweep.column_num=5"]
    coarse, meta, _ = figure_table("fig02", *cols)
    fine, _, _ = figure_table("fig02", *cols, "numerics.dt=0.005")
    assert np.all(np.abs(coarse["boundary"] - fine["boundary"]) < meta["scan_step"])
