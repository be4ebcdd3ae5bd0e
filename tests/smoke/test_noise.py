"""The noise experiments (ext10, ext13): the findings, asserted on the tables through accplat.claims, and what each
table must hold beyond the claim."""

import numpy as np

from accplat import claims, config


def test_ext10_noise_moves_the_boundary_up(figure_table):
    table, meta, png = figure_table("ext10")
    assert png.stat().st_size > 10_000
    v = claims.verdict("ext10", config.from_dict(meta["config"]), table, meta)
    assert v["holds"], v["evidence"]
    members = int(table["members"].iloc[0])
    assert members == 40 and meta["members"] == members
    # each member is counted once per column, whatever its status
    counted = table[["members_with_boundary", "members_without_collision", "members_colliding_to_row_max"]].sum(axis=1)
    assert (counted == members).all()
    q = table[["boundary_q05", "boundary_q50", "boundary_q95"]].dropna()
    assert (q["boundary_q05"] <= q["boundary_q50"]).all() and (q["boundary_q50"] <= q["boundary_q95"]).all()


def test_ext13_noise_alone_jams_the_ring(figure_table):
    table, meta, png = figure_table("ext13")
    ref = figure_table("ext07_idm")
    assert png.stat().st_size > 10_000
    v = claims.verdict("ext13", config.from_dict(meta["config"]), table, meta, {"ext07_idm": ref[:2]})
    assert v["holds"], v["evidence"]
    assert meta["config"]["noise"]["sigma_a"] > 0 and meta["config"]["perturbation"]["dx"] == 0
    assert np.ptp(table[table["t"] == 0]["v"]) == 0  # the run starts in the exactly uniform flow


def test_ext12_oscillations_grow_concavely_for_idm(figure_table):
    table, meta, png = figure_table("ext12")
    assert png.stat().st_size > 10_000
    v = claims.verdict("ext12", config.from_dict(meta["config"]), table, meta)
    assert v["holds"], v["evidence"]
    assert list(table["law"].unique()) == ["idm", "davis"] and (table.groupby("law").size() == 25).all()
    assert meta["runs_collided"] == 0 and meta["members"] == 20


def test_ext11_hold_and_degrade(figure_table):
    for name in ("ext11_hold", "ext11_degrade"):
        table, meta, png = figure_table(name)
        assert png.stat().st_size > 10_000
        v = claims.verdict(name, config.from_dict(meta["config"]), table, meta)
        assert v["holds"], (name, v["evidence"])
        assert sorted(table["loss"].unique()) == [0.0, 0.2, 0.5, 0.8, 1.0]
        perfect, dead = (table[np.isclose(table["loss"], x)] for x in (0.0, 1.0))
        # a perfect link's members are all the noiseless boundary; a dead one's all one boundary (Davis's law)
        assert np.array_equal(perfect["boundary_q05"].dropna(), perfect["boundary"].dropna())
        assert np.array_equal(dead["boundary_q05"].to_numpy(), dead["boundary_q95"].to_numpy(), equal_nan=True)
