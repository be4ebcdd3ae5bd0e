"""Figs. 9-11: recovery from large perturbations of vehicle 1 (Sec. 6)."""

import numpy as np

from .conftest import claim


def test_fig09_first_two_vehicles_reach_a_max_the_rest_only_approach(figure_table):
    table, meta, png = figure_table("fig09")
    assert png.stat().st_size > 10_000
    s = table.groupby("vehicle").first()
    assert s.loc[1, "reaches_a_max"] and s.loc[2, "reaches_a_max"]
    assert not s.loc[3:, "reaches_a_max"].any()
    assert 0.99 < s.loc[3, "peak_abs_a"] < 1.0
    # the stored series is the kernel's: |a| never beyond a_max, speeds settle back to the leader's 20 m/s
    assert table["a"].abs().max() <= meta["config"]["model"]["a_max"]
    last = table[(table["t"] == table["t"].max()) & (table["vehicle"] <= 10)]
    assert np.all(np.abs(last["v"] - 20.0) < 0.01)


def test_fig09_24_m_s_is_almost_but_not_quite_critical(figure_table):
    table, meta, _ = figure_table("fig09")
    assert not meta["collided"]
    assert 24.0 < meta["critical_v1_above"] < 25.0
    assert meta["critical_v1_below"] < 20.0


def test_fig10_perturbation_shrinks_down_the_platoon(figure_table):
    table, meta, png = figure_table("fig10")
    assert png.stat().st_size > 10_000
    assert meta["config"]["model"]["vehicles"] >= 25
    assert claim("fig10", table, meta)["holds"]


def test_fig11_instantaneous_region_is_larger_and_both_contain_the_origin(figure_table):
    table, meta, png = figure_table("fig11")
    assert png.stat().st_size > 10_000
    assert (table["status"] == "boundary").all()
    assert (table["r_safe"] > 0).all()
    assert claim("fig11", table, meta)["holds"]
    # dx >= h v0 puts vehicle 1 on top of the leader at t = 0: no region can reach past it
    safe_dx = table["r_safe"] * np.cos(table["angle"]) * meta["config"]["sweep"]["x_scale"]
    assert safe_dx.max() < 20.0


def test_region_rays_with_no_failure_report_the_last_safe_radius():
    from accplat import config
    from accplat.kinds import KINDS

    exp = config.resolve({"kind": "perturbation_region", "model": {"model": "general", "vehicles": 3},
                          "leader": {"profile": "steady", "v0": 20.0}, "numerics": {"duration": 30.0},
                          "sweep": {"rays": 4, "r_max": 0.2, "scan_points": 4, "recover_tol": 0.1,
                                    "variant_tau": [0.0], "variant_td": [0.0], "variant_xi": [0.0]}}, "t")
    table, _ = KINDS["perturbation_region"].run(exp)
    assert (table["status"] == "beyond_search").all()
    np.testing.assert_allclose(table["r_safe"], 0.2)
