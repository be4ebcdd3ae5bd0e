"""The calibration experiments (ext16, ext17): the findings, asserted on the tables through accplat.claims, and
what each table must hold beyond the claim."""

import copy

import numpy as np

from accplat import claims, config


def verdict(name, table, meta, others=None):
    """The claim's verdict on a stored table."""
    return claims.verdict(name, config.from_dict(meta["config"]), table, meta, others)


def test_ext16_idm_recovers_the_truth_and_fits_best(figure_table):
    table, meta, png = figure_table("ext16_idm")
    assert png.stat().st_size > 10_000
    others = {name: figure_table(name)[:2] for name in claims.EXT16_OTHERS}
    v = verdict("ext16_idm", table, copy.deepcopy(meta), others)
    assert v["holds"], v["evidence"]
    # the trace's content is in the key: its sha256 in the config, the report, and the file shipped
    assert meta["trace_sha256"] == meta["config"]["trace_sha256"] and len(meta["trace_sha256"]) == 64
    # the table: the leader as recorded and as driven, the three followers measured and fitted at every sample
    assert sorted(set(table["vehicle"])) == [0, 1, 2, 3]
    followers = table[table["vehicle"] > 0]
    assert len(followers) == 3 * 6001 and followers["validation"].sum() == 3 * 1800
    assert np.isnan(table[table["vehicle"] == 0]["gap_measured"]).all()
    # the stated uncertainty is no wider than the error it should cover, and not vacuous
    for name, se in meta["uncertainty"].items():
        assert 0 < se < 0.01 * claims.EXT16_TRUTH[name]


def test_ext16_misspecified_laws_cannot_fit(figure_table):
    for name in claims.EXT16_OTHERS:
        table, meta, png = figure_table(name)
        assert png.stat().st_size > 10_000
        v = verdict(name, table, meta)
        assert v["holds"], v["evidence"]


def test_ext17_reaches_sugiyamas_wave(figure_table):
    table, meta, png = figure_table("ext17")
    assert png.stat().st_size > 10_000
    v = verdict("ext17", table, meta)
    assert v["holds"], v["evidence"]
    # the table is the best parameters' ring run, and its readings are the ones the search reached
    assert set(table.columns) == {"t", "vehicle", "x", "v", "H", "a"}
    assert meta["ring"]["wave_speed_kmh"] == meta["readings"]["wave_speed_kmh"]
    assert meta["ring"]["jam"] and not meta["ring"]["collided"]
