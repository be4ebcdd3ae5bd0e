"""The wave-dampening experiments (ext14a, ext14b, ext15): the findings, asserted on the tables through
accplat.claims, and what each table must hold beyond the claim."""

import numpy as np

from accplat import claims, config


def test_ext14_follower_stopper_dissipates_the_jam(figure_table):
    table, meta, png = figure_table("ext14_follower_stopper")
    assert png.stat().st_size > 10_000
    v = claims.verdict("ext14_follower_stopper", config.from_dict(meta["config"]), table, meta)
    assert v["holds"], v["evidence"]
    assert meta["engage_at"] == 300.0 and len(meta["after_speed_std_per_vehicle"]) == 22
    # vehicle 1 (the controller) is the smoothest driver once engaged
    assert np.argmin(meta["after_speed_std_per_vehicle"]) == 0


def test_ext14_pi_saturation_dissipates_the_jam(figure_table):
    table, meta, png = figure_table("ext14_pi_saturation")
    assert png.stat().st_size > 10_000
    v = claims.verdict("ext14_pi_saturation", config.from_dict(meta["config"]), table, meta)
    assert v["holds"], v["evidence"]


def test_ext14_davis_damps_less_from_the_same_state(figure_table):
    table, meta, png = figure_table("ext14_davis")
    fs_table, fs_meta, _ = figure_table("ext14_follower_stopper")
    pi_table, pi_meta, _ = figure_table("ext14_pi_saturation")
    assert png.stat().st_size > 10_000
    v = claims.verdict("ext14_davis", config.from_dict(meta["config"]), table, meta,
                       {"ext14_follower_stopper": (fs_table, fs_meta), "ext14_pi_saturation": (pi_table, pi_meta)})
    assert v["holds"], v["evidence"]
    # the two runs are one run until t_on: the same rows, bit for bit (at t_on itself the state, not the acceleration
    # applied from t_on on, which is the engaged law's)
    t_on = meta["engage_at"]
    before, at = table["t"] < t_on, ["t", "vehicle", "x", "v", "H"]
    assert table[before].reset_index(drop=True).equals(fs_table[fs_table["t"] < t_on].reset_index(drop=True))
    assert table[table["t"] == t_on][at].reset_index(drop=True).equals(
        fs_table[fs_table["t"] == t_on][at].reset_index(drop=True))
    assert not table[~before].reset_index(drop=True).equals(fs_table[fs_table["t"] >= t_on].reset_index(drop=True))


def test_ext15_more_controlled_vehicles_smooth_the_ring(figure_table):
    table, meta, png = figure_table("ext15")
    assert png.stat().st_size > 10_000
    v = claims.verdict("ext15", config.from_dict(meta["config"]), table, meta)
    assert v["holds"], v["evidence"]
    assert table["controlled"].tolist() == [0, 1, 2, 4] and meta["kernel_runs"] == 4
