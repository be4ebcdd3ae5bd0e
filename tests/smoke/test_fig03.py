"""Fig. 3: vehicle 1 at t0 at k = k_min(alpha): kernel against Eqs. 4.15/4.17 and Eq. 4.24."""

import numpy as np


def test_fig03_kernel_matches_closed_forms_where_they_apply(figure_table):
    table, meta, png = figure_table("fig03")
    assert png.stat().st_size > 10_000
    valid = table["alpha"] >= 1.0  # alpha >= k_min: vehicle 1's deceleration stays within a_max
    assert np.all(np.abs(table["H_t0_sim"] - table["H_t0_closed"])[valid] < 0.01)
    assert np.all(np.abs(table["v_t0_sim"] - table["v_t0_closed"])[valid] < 0.01)
    # below alpha = 1 the clip is active before t0, so the closed forms do not describe the kernel
    saturated = table["alpha"] <= 0.6
    assert np.all(np.abs(table["H_t0_sim"] - table["H_t0_closed"])[saturated] > 0.05)


def test_fig03_no_collision_only_for_alpha_above_1(figure_table):
    """The caption's claim: the condition v(t0) < alpha H(t0)/(h gamma) holds only for alpha > 1/h."""
    table, meta, _ = figure_table("fig03")
    above = table["alpha"] > 1.0 + 1e-9
    below = table["alpha"] < 1.0 - 1e-9
    assert table["no_collision_predicted"][above].all() and not table["no_collision_predicted"][below].any()
    # Eq. 4.24 is sufficient: where it predicts no collision the kernel sees none.
    assert not table["vehicle1_collided_sim"][table["no_collision_predicted"]].any()
    assert table["vehicle1_collided_sim"][below].all()
