"""Config loading, validation (one-line errors naming field and range), overrides and the hash."""

import pytest

from accplat import config
from accplat.config import ConfigError

from conftest import REPO


def resolve(**raw):
    return config.resolve({"kind": "single", **raw}, "t")


def test_defaults_are_filled_in():
    exp = resolve()
    assert exp.model.h == 1.0 and exp.numerics.dt == 0.01 and exp.numerics.speed_floor is True
    assert exp.numerics.update_order == "explicit" and exp.numerics.collision_threshold == 0.0


@pytest.mark.parametrize("raw,field", [
    (dict(model=dict(h=0.0)), "model.h"),
    (dict(model=dict(h=-1.0)), "model.h"),
    (dict(numerics=dict(dt=0.0)), "numerics.dt"),
    (dict(numerics=dict(dt=-0.01)), "numerics.dt"),
    (dict(model=dict(a_max=-1.0)), "model.a_max"),
    (dict(model=dict(model="general", td=-0.1)), "model.td"),
    (dict(model=dict(vehicles=0)), "model.vehicles"),
    (dict(model=dict(vehicles=2.5)), "model.vehicles"),
    (dict(model=dict(alpha="fast")), "model.alpha"),
    (dict(model=dict(alpha=float("nan"))), "model.alpha"),
    (dict(model=dict(alpha=float("inf"))), "model.alpha"),
    (dict(model=dict(model="simple", tau=0.3)), "model.model"),
    (dict(model=dict(model="general", tau=0.004)), "model.tau"),
    (dict(model=dict(model="general", td=0.015)), "model.td"),
    (dict(leader=dict(v0=40.0)), "leader.v0"),
    (dict(leader=dict(profile="zigzag")), "leader.profile"),
    (dict(numerics=dict(speed_floor="yes")), "numerics.speed_floor"),
    (dict(numerics=dict(bogus=1)), "numerics.bogus"),
    (dict(colour="red"), "colour"),
])
def test_bad_values_give_one_line_naming_the_field(raw, field):
    with pytest.raises(ConfigError) as e:
        resolve(**raw)
    msg = str(e.value)
    assert "\n" not in msg and msg.startswith(field)


def test_range_is_stated():
    with pytest.raises(ConfigError, match=r"model.h = -1.0 is out of range: allowed > 0"):
        resolve(model=dict(h=-1.0))


def test_delay_rounding_round_accepts_off_grid_delay():
    exp = resolve(model=dict(model="general", td=0.015), numerics=dict(delay_rounding="round"))
    assert config.check_timing(exp.model.tau, exp.model.td, exp.numerics.dt, "round") == 2


def test_unknown_kind_and_bad_name():
    with pytest.raises(ConfigError, match="kind"):
        config.resolve({"kind": "nope"}, "t")
    with pytest.raises(ConfigError, match="name"):
        config.resolve({"kind": "single"}, "../etc")


def test_malformed_toml(tmp_path):
    p = tmp_path / "bad.toml"
    p.write_text("kind = 'single'\n[model\nalpha = 1")
    with pytest.raises(ConfigError, match="malformed TOML"):
        config.load(p)


def test_overrides_are_toml_literals_and_change_the_hash():
    base = config.load(REPO / "experiments" / "fig02.toml")
    other = config.load(REPO / "experiments" / "fig02.toml", overrides=["model.vehicles=12", "leader.profile=steady"])
    assert other.model.vehicles == 12 and other.leader.profile == "steady"
    assert config.config_hash(base, "v") != config.config_hash(other, "v")
    assert config.config_hash(base, "v") == config.config_hash(config.load(REPO / "experiments" / "fig02.toml"), "v")
    assert config.config_hash(base, "v") != config.config_hash(base, "w")  # code version is in the key


def test_override_errors():
    path = REPO / "experiments" / "fig02.toml"
    with pytest.raises(ConfigError, match="unknown key"):
        config.load(path, overrides=["model.nope=1"])
    with pytest.raises(ConfigError, match="unknown key"):
        config.load(path, overrides=["nope.alpha=1"])
    with pytest.raises(ConfigError, match="expected section.key=value"):
        config.load(path, overrides=["model.alpha"])
    with pytest.raises(ConfigError, match="model.alpha"):
        config.load(path, overrides=["model.alpha=__import__('os')"])  # a bare string, never evaluated


def test_presentation_fields_do_not_change_the_hash():
    a = resolve(model=dict(alpha=1.0))
    b = config.resolve({"kind": "single", "title": "other", "caption": "x", "model": dict(alpha=1.0)}, "t2")
    assert config.config_hash(a, "v") == config.config_hash(b, "v")


def test_every_shipped_experiment_loads():
    for path in sorted((REPO / "experiments").glob("*.toml")):
        exp = config.load(path)
        assert exp.title and exp.caption


def test_csv_trace_enters_the_hash(tmp_path):
    trace = tmp_path / "lead.csv"
    trace.write_text("time,speed\n0,10\n100,20\n")
    raw = {"kind": "single", "leader": dict(profile="csv", trace=str(trace))}
    h1 = config.config_hash(config.resolve(raw, "t"), "v")
    trace.write_text("time,speed\n0,10\n100,25\n")
    assert config.config_hash(config.resolve(raw, "t"), "v") != h1
    with pytest.raises(ConfigError, match="leader.trace"):
        config.resolve({"kind": "single", "leader": dict(profile="csv", trace=str(tmp_path / "missing.csv"))}, "t")


@pytest.mark.parametrize("sweep,match", [
    (dict(x="td", x_start=-0.2, x_stop=0.4, y="xi"), "model.td"),
    (dict(x="tau", x_start=-0.2, x_stop=0.4, y="xi"), "model.tau"),
    (dict(x="tau", y="xi", y_stop=150.0), "model.xi"),
])
def test_every_value_a_map_sweep_reaches_is_validated(sweep, match):
    with pytest.raises(ConfigError, match=match) as e:
        config.resolve({"kind": "stability_map", "model": {"model": "general"}, "sweep": sweep}, "t")
    assert str(e.value).startswith("sweep reaches")


def test_a_boundary_sweep_into_too_coarse_dt_is_refused_before_running():
    with pytest.raises(ConfigError, match="too coarse"):
        config.load(REPO / "experiments" / "fig04.toml",
                    overrides=["sweep.column_start=90", "sweep.column_stop=150"])


def test_swept_delays_and_lags_are_snapped_to_what_the_kernel_takes():
    assert config.legal_value("td", 0.3049, 0.01) == pytest.approx(0.3)
    assert config.legal_value("tau", 0.004, 0.01) == 0.01 and config.legal_value("tau", 0.0, 0.01) == 0.0
    exp = config.resolve({"kind": "collision_boundary", "model": {"model": "general", "vehicles": 2},
                          "sweep": {"column": "alpha", "column_start": 1.0, "column_stop": 2.0, "column_num": 2,
                                    "row": "tau", "row_min": 0.0, "row_max": 0.3, "scan_step": 0.1,
                                    "resolution": 0.005}, "numerics": {"duration": 5.0}}, "t")
    from accplat.kinds import KINDS

    table, _ = KINDS["collision_boundary"].run(exp)  # bisection midpoints below dt are taken as dt, not an error
    assert len(table) == 2


def test_negative_initial_speed_is_refused():
    with pytest.raises(ConfigError, match="perturbation.dv"):
        resolve(leader=dict(profile="steady", v0=20.0), perturbation=dict(dv=-30.0))


def test_every_shipped_experiment_round_trips_through_its_stored_form():
    """Views and claims get the typed Experiment back from a table's metadata (JSON): it must be the same one."""
    import json

    from accplat import experiments

    loaded = 0
    for name in experiments.available():
        try:
            exp = experiments.load_experiment(name)
        except config.NeedsData:  # a measured file not in the data directory here (tests/test_data.py)
            continue
        assert config.from_dict(json.loads(json.dumps(exp.to_dict()))) == exp, name
        loaded += 1
    assert loaded >= 36
