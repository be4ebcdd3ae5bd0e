"""Beyond the paper: the braking limit b_max and mixed platoons (per-vehicle overrides), from the config to the
kernel and the linear analysis."""

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from accplat import config, stability
from accplat.cli import app
from accplat.config import ConfigError

from conftest import REPO
from test_cli import TINY


def resolve(**raw):
    return config.resolve({"kind": "single", **raw}, "t")


TRUCK = [{"index": 3, "tau": 0.5, "td": 0.3}]


def test_b_max_defaults_to_a_max_and_is_stated_in_the_resolved_config():
    assert resolve().model.b_max == 1.0
    assert resolve(model=dict(a_max=2.5)).model.b_max == 2.5
    exp = resolve(model=dict(a_max=2.5, b_max=6.0))
    assert exp.model.b_max == 6.0 and exp.to_dict()["model"]["b_max"] == 6.0
    # stating the default changes nothing but the key: the same config written out in full hashes the same
    assert config.config_hash(resolve(model=dict(b_max=1.0)), "v") == config.config_hash(resolve(), "v")
    assert config.config_hash(resolve(model=dict(b_max=2.0)), "v") != config.config_hash(resolve(), "v")


def test_an_override_of_a_max_brings_its_own_default_braking_limit():
    exp = resolve(vehicles=[{"index": 2, "a_max": 3.0}])
    assert dict(exp.vehicles[0].values) == {"a_max": 3.0, "b_max": 3.0}
    exp = resolve(model=dict(b_max=5.0), vehicles=[{"index": 2, "a_max": 3.0}])
    assert dict(exp.vehicles[0].values) == {"a_max": 3.0}  # the platoon's stated b_max holds for vehicle 2 too


def test_vehicle_overrides_resolve_to_per_vehicle_models_and_round_trip():
    exp = resolve(model=dict(model="general"), vehicles=[*TRUCK, {"from": 6, "to": 8, "k": 0.5}])
    models = config.vehicle_models(exp.model, exp.vehicles)
    assert [m.tau for m in models] == [0, 0, 0.5, 0, 0, 0, 0, 0, 0, 0]
    assert [m.td for m in models] == [0, 0, 0.3, 0, 0, 0, 0, 0, 0, 0]
    assert [m.k for m in models] == [1, 1, 1, 1, 1, 0.5, 0.5, 0.5, 1, 1]
    assert exp.to_dict()["vehicles"] == [{"from": 3, "to": 3, "tau": 0.5, "td": 0.3}, {"from": 6, "to": 8, "k": 0.5}]
    assert config.from_dict(json.loads(json.dumps(exp.to_dict()))) == exp
    assert config.config_hash(exp, "v") != config.config_hash(resolve(model=dict(model="general")), "v")


def test_set_gives_a_mixed_platoon():
    path = REPO / "experiments" / "fig02.toml"
    exp = config.load(path, overrides=["model.model='general'", "vehicles=[{index=3, tau=0.5, td=0.3}]"])
    assert exp.vehicles == (config.Vehicles(3, 3, (("tau", 0.5), ("td", 0.3))),)


@pytest.mark.parametrize("vehicles,start", [
    ("nope", "vehicles: must be an array"),
    ([{"index": 3, "colour": 1}], "vehicles[0].colour: unknown key"),
    ([{"index": 3, "v_max": 20.0}], "vehicles[0].v_max: unknown key"),
    ([{"index": 11, "k": 0.5}], "vehicles[0].index = 11 is out of range: allowed 1 to model.vehicles = 10"),
    ([{"index": 0, "k": 0.5}], "vehicles[0].index = 0 is out of range"),
    ([{"index": 2.5, "k": 0.5}], "vehicles[0].index = 2.5: must be an integer"),
    ([{"from": 2, "k": 0.5}], "vehicles[0]: needs index, or from and to"),
    ([{"index": 2, "from": 2, "to": 3, "k": 0.5}], "vehicles[0]: give index or from and to, not both"),
    ([{"from": 5, "to": 3, "k": 0.5}], "vehicles[0].to = 3: allowed >= vehicles[0].from = 5"),
    ([{"index": 3}], "vehicles[0]: sets no model key"),
    ([{"index": 3, "k": 200.0}], "vehicles[0].k = 200.0 is out of range"),
    ([{"index": 3, "b_max": 0.0}], "vehicles[0].b_max = 0.0 is out of range: allowed > 0"),
    ([{"from": 2, "to": 4, "k": 0.5}, {"index": 4, "alpha": 1.0}], "vehicles[1]: vehicles 4-4 overlap vehicles[0]"),
    (TRUCK, "vehicles[0]: model.model = 'simple' needs tau = td = xi = 0"),
    ([{"index": 3, "alpha": 150.0}], "vehicles[0]: numerics.dt = 0.01 is too coarse"),
])
def test_bad_overrides_give_one_line_naming_the_field(vehicles, start):
    with pytest.raises(ConfigError) as e:
        resolve(vehicles=vehicles)
    assert "\n" not in str(e.value) and str(e.value).startswith(start), str(e.value)


def test_an_override_past_a_shortened_platoon_is_refused():
    with pytest.raises(ConfigError, match=r"vehicles\[0\].index = 3 is out of range: allowed 1 to model.vehicles = 2"):
        resolve(model=dict(model="general", vehicles=2), vehicles=TRUCK)


def test_a_sweep_is_checked_for_every_overridden_vehicle():
    """The truck's delay must be a multiple of dt, and dt must resolve its time constants, wherever the sweep
    goes: an overridden k of the truck keeps it valid, a swept alpha of 150 makes every vehicle too fast."""
    raw = {"kind": "collision_map", "model": {"model": "general"}, "vehicles": TRUCK,
           "sweep": {"x": "alpha", "x_start": 0.1, "x_stop": 150.0, "y": "k"}}
    with pytest.raises(ConfigError, match=r"sweep reaches .*too coarse"):
        config.resolve(raw, "t")


@pytest.mark.parametrize("args,field", [
    (["simulate", "--b-max", "0"], "model.b_max = 0.0 is out of range"),
    (["simulate", "--b-max", "-2"], "model.b_max"),
    (["simulate", "--set", "vehicles=[{index=12, tau=0.5}]"], "vehicles[0].index = 12"),
    (["simulate", "--set", "vehicles=[{index=3, bogus=1}]"], "vehicles[0].bogus: unknown key"),
    (["simulate", "--model", "simple", "--set", "vehicles=[{index=3, tau=0.5}]"], "vehicles[0]: model.model"),
    (["simulate", "--set", "vehicles=[{from=2, to=5, k=0.5}, {index=5, k=0.2}]"], "overlap"),
    (["simulate", "--rrd", "x.rrd", "--set", "vehicles=[{index=30, k=0.5}]"], "vehicles[0].index = 30"),
    (["run", "tiny", "--set", "vehicles=[{index=4, k=0.5}]"], "vehicles[0].index = 4"),
    (["run", "tiny", "--set", "vehicles=3"], "vehicles: must be an array"),
])
def test_bad_b_max_or_overrides_on_the_command_line_exit_2_and_write_nothing(tmp_path, monkeypatch, args, field):
    exps = tmp_path / "experiments"
    exps.mkdir()
    (exps / "tiny.toml").write_text(TINY)
    monkeypatch.setenv("ACCPLAT_EXPERIMENTS", str(exps))
    results = tmp_path / "results"
    r = CliRunner().invoke(app, ["--results-dir", str(results), *args])
    assert r.exit_code == 2, r.output
    lines = [line for line in r.output.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("error:") and field in lines[0], r.output
    assert not results.exists() or not any(results.rglob("*"))


def test_platoon_analysis_of_a_uniform_platoon_is_the_single_vehicle_analysis_to_the_nth_power():
    one = stability.analyse(1.5, 0.6, 1.0, 0.2, 0.1, 0.3)
    many = stability.platoon_analysis(1.5, 0.6, 1.0, [0.2] * 5, 0.1, 0.3)
    assert many["internally_stable"].all() and many["internally_stable_all"]
    np.testing.assert_allclose(many["peak_gain"], one["peak_gain"])
    # sup |G^n| = (sup |G|)^n, to the grid's resolution of the peak
    np.testing.assert_allclose(many["gain_to"], float(one["peak_gain"]) ** np.arange(1, 6), rtol=1e-4)


def test_cascade_peak_gain_is_the_platoon_analysis_of_a_two_type_platoon():
    tau = np.array([0.0, 0.0, 0.2, 0.0, 0.0])
    td = np.array([0.0, 0.0, 0.1, 0.0, 0.0])
    full = stability.platoon_analysis(2.0, 1.0, 1.0, tau, td, 0.0)
    peak, _ = stability.cascade_peak_gain([[2.0], [2.0]], [[1.0], [1.0]], 1.0, [[0.0], [0.2]], [[0.0], [0.1]], 0.0,
                                          np.array([4.0, 1.0]), n_omega=20000)
    assert peak[0] == pytest.approx(full["gain_to_last"], rel=1e-9)


def test_a_sluggish_vehicle_can_lose_internal_stability_that_the_others_keep():
    """ext03's truck (tau = 0.5 s, t_d = 0.3 s, xi = 0) at alpha = 2, k = 1: its own loop has roots in Re s > 0."""
    r = stability.platoon_analysis(2.0, 1.0, 1.0, [0, 0, 0.5, 0, 0], [0, 0, 0.3, 0, 0], 0.0)
    assert r["internally_stable"].tolist() == [True, True, False, True, True] and not r["internally_stable_all"]
