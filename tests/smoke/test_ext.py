"""Beyond the paper (ext01-ext05): the findings, asserted on the tables through the claims in accplat.claims."""

import numpy as np

from .conftest import claim


def test_ext01_a_larger_braking_limit_only_removes_collisions(figure_table):
    table, meta, png = figure_table("ext01_square")
    assert png.stat().st_size > 10_000 and claim("ext01_square", table, meta)["holds"]
    tops = table.pivot(index="alpha", columns="b_max", values="k_collision").fillna(-1.0)  # -1: no collision
    # the boundary never rises with b_max, and b_max = a_max is Fig. 2's boundary
    assert np.all(np.diff(tops.to_numpy(), axis=1) <= meta["resolution"])
    assert (table[table["b_max"] == 1.0]["status"] == "boundary").all()
    assert (table[table["b_max"] == 8.0]["status"] == "no_collision").sum() >= 15
    # with the symmetric limit vehicle 1 collides first over most of the plane; with more braking, the last one
    first = table.groupby("b_max")["first_collision_vehicle"].agg(lambda v: v[v > 0].mode().iloc[0])
    assert first[1.0] == 1 and (first[[2.0, 4.0, 8.0]] == table["first_collision_vehicle"].max()).all()


def test_ext01_behind_a_stopping_leader_the_braking_limit_changes_nothing(figure_table):
    table, meta, _ = figure_table("ext01_brake")
    assert claim("ext01_brake", table, meta)["holds"]
    tops = table.pivot(index="alpha", columns="b_max", values="boundary")
    assert np.allclose(tops.to_numpy(), tops[[1.0]].to_numpy(), equal_nan=True)


def test_ext02_the_band_above_the_string_line_stays_with_platoon_length(figure_table):
    table, meta, _ = figure_table("ext02")
    assert claim("ext02", table, meta)["holds"]
    tops = table.pivot(index="alpha", columns="vehicles", values="k_collision")
    # below the string line (small alpha) the boundary rises with N and the last vehicles collide first
    assert np.all(np.diff(tops.loc[0.2].to_numpy()) > 0)
    low = table[np.isclose(table["alpha"], 0.2)]
    assert (low["first_collision_vehicle"] >= 0.9 * low["vehicles"]).all()
    # at large alpha vehicle 1 collides first whatever N
    assert (table[table["alpha"] >= 1.0]["first_collision_vehicle"] == 1).all()


def test_ext03_one_sluggish_vehicle_collides_where_the_uniform_platoon_is_safe(figure_table):
    table, meta, png = figure_table("ext03")
    assert png.stat().st_size > 10_000 and claim("ext03", table, meta)["holds"]
    u = table[table["variant"] == "uniform"].set_index(["alpha", "k"])
    m = table[table["variant"] == "mixed"].set_index(["alpha", "k"])
    only = m["unsafe"] & ~u["unsafe"]
    assert only.sum() > 100 and (m.loc[only, "collision_vehicle"] == 3).mean() > 0.9
    assert u["internally_stable"].all() and not m["internally_stable"].all()



def test_ext04_feedforward_shrinks_but_does_not_remove_the_collisions(figure_table):
    table, meta, png = figure_table("ext04_kappa")
    assert png.stat().st_size > 10_000 and claim("ext04_kappa", table, meta)["holds"]
    # kappa = 0 is Fig. 2 (davis, bit for bit): the same boundary as Fig. 2's own table
    fig02, _, _ = figure_table("fig02")
    davis = table[table["kappa"] == 0.0].reset_index(drop=True)
    assert davis["k_collision"].equals(fig02["k_collision"])


def test_ext04_a_delay_costs_string_stability_and_shrinks_the_collisions(figure_table):
    table, meta, png = figure_table("ext04_theta")
    assert png.stat().st_size > 10_000 and claim("ext04_theta", table, meta)["holds"]


def test_ext05_the_share_of_acc_vehicles(figure_table):
    table, meta, png = figure_table("ext05")
    assert png.stat().st_size > 10_000 and claim("ext05", table, meta)["holds"]
    assert list(table["acc_vehicles"]) == [0, 4, 10, 20] and not table["collided"].any()
