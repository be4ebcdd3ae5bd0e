"""The acc_share kind (ext05): where the ACC vehicles go, and its one-line errors."""

import pytest

from accplat import config, experiments
from accplat.config import ConfigError
from accplat.kinds.acc_share import placed

BASE = {"kind": "acc_share", "model": dict(law="idm", vehicles=10, b_max=9.0),
        "vehicles": [dict(index=1, law="davis", alpha=2.0)], "leader": dict(profile="steady", v0=20.0),
        "perturbation": dict(dv=2.0), "numerics": dict(duration=20.0), "sweep": dict(spacing=[0, 5, 2])}


def test_the_template_goes_to_every_mth_vehicle():
    exp = config.resolve(BASE, "t")
    assert [o.first for o in placed(exp, 5)] == [5, 10] and [o.first for o in placed(exp, 2)] == [2, 4, 6, 8, 10]
    assert placed(exp, 0) == () and all(o.first == o.last and o.values == exp.vehicles[0].values
                                        for o in placed(exp, 3))


def test_the_table_has_one_row_per_spacing(tmp_path, monkeypatch):
    exp = config.resolve(BASE, "t")
    res = experiments.run(exp, tmp_path, record=False)
    table, _ = res.stored.read()
    assert list(table["acc_vehicles"]) == [0, 2, 5] and list(table["acc_share"]) == [0.0, 0.2, 0.5]


@pytest.mark.parametrize("change, message", [
    (dict(vehicles=[dict(index=2, law="davis")]), r"^vehicles: an acc_share experiment has exactly one"),
    (dict(vehicles=[]), r"^vehicles: an acc_share experiment has exactly one"),
    (dict(sweep=dict(spacing=[0, 11])), r"^sweep.spacing = 11.0: allowed whole numbers from 0"),
    (dict(sweep=dict(spacing=[2.5])), r"^sweep.spacing = 2.5: allowed whole numbers"),
    (dict(sweep=dict(spacing=[2, 2])), r"^sweep.spacing = \[2.0, 2.0\]: values must differ"),
])
def test_bad_input_is_one_line(change, message):
    with pytest.raises(ConfigError, match=message):
        config.resolve(dict(BASE, **change), "t")
