"""Fig. 4: leader braking to a stop, simple model: the collision-free region's lower boundary."""

import numpy as np

from accplat import stability


def test_fig04_boundary_is_k_min_above_alpha_1_and_1_over_h_below(figure_table):
    table, meta, png = figure_table("fig04")
    assert png.stat().st_size > 10_000
    h = meta["config"]["model"]["h"]
    res = meta["resolution"]
    alpha = table["alpha"].to_numpy()
    ok = table["status"] == "boundary"
    expected = np.where(alpha * h >= 1.0, stability.k_min(alpha, h), 1 / h)
    assert table["monotone"].all()
    assert np.all(np.abs(table["boundary"] - expected)[ok] <= res)
    # where k_min <= row_min the whole column is collision-free
    assert np.all(stability.k_min(alpha[~ok], h) <= meta["config"]["sweep"]["row_min"] + res)


COLUMNS = ["sweep.column_start=0.5", "sweep.column_stop=3.5", "sweep.column_num=4"]


def test_fig04_halving_dt_moves_the_boundary_less_than_its_grid_step(figure_table):
    coarse, meta, _ = figure_table("fig04", *COLUMNS)
    fine, _, _ = figure_table("fig04", *COLUMNS, "numerics.dt=0.005")
    assert np.all(np.abs(coarse["boundary"] - fine["boundary"]) < meta["scan_step"])


def test_fig04_with_a_nanometre_tolerance_the_boundary_is_converged_in_dt(figure_table):
    """At threshold 0 the verdict next to k_min is decided by overshoots far below 1e-9 m (README). With
    overshoots under 1 um forgiven, dt and dt/2 give the same boundary to the resolution."""
    tol = "numerics.collision_threshold=-1e-6"
    coarse, meta, _ = figure_table("fig04", *COLUMNS, tol)
    fine, _, _ = figure_table("fig04", *COLUMNS, tol, "numerics.dt=0.005")
    assert np.all(np.abs(coarse["boundary"] - fine["boundary"]) <= meta["resolution"])
