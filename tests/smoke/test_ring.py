"""The ring road's experiments (ext06-ext09): the findings, asserted on the tables through accplat.claims, and what
each table must hold beyond the claim."""

import numpy as np

from .conftest import claim


def test_ext06_bandos_criterion(figure_table):
    table, meta, png = figure_table("ext06")
    assert png.stat().st_size > 10_000 and claim("ext06", table, meta)["holds"]
    assert sorted(table["vehicles"].unique()) == [22, 30, 40]
    assert np.allclose(table["length"] / table["vehicles"], 230 / 22)  # Sugiyama's density for every ring
    crit = table.groupby("vehicles")["ring_critical"].first()
    assert crit.is_monotonic_increasing  # 1 + cos(2 pi / N) grows with N


def test_ext07_ovm_collides_and_idm_jams(figure_table):
    for name in ("ext07_ovm", "ext07_idm"):
        table, meta, png = figure_table(name)
        assert png.stat().st_size > 10_000 and claim(name, table, meta)["holds"], name
        assert set(table["vehicle"]) == set(range(1, 23))
        assert ((table["x"] >= 0) & (table["x"] < 230)).all()
    _, idm, _ = figure_table("ext07_idm")
    assert idm["stops"] > 22 and idm["period_s"] > 10  # a stop-and-go wave, every vehicle stopping


def test_ext08_one_acc_vehicle(figure_table):
    table, meta, png = figure_table("ext08")
    assert png.stat().st_size > 10_000 and claim("ext08", table, meta)["holds"]
    assert (table["outcome"] == "decays").any() and (table["outcome"] == "stop_and_go").any()


def test_ext09_the_acc_ring(figure_table):
    table, meta, png = figure_table("ext09")
    assert png.stat().st_size > 10_000 and claim("ext09", table, meta)["holds"]
    assert set(table["outcome"]) == {"decays", "stop_and_go", "collision"}
