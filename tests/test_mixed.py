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


# --- the kernel ------------------------------------------------------------------------------------------------

import dataclasses  # noqa: E402

import naive  # noqa: E402
from accplat import kernel, simulate  # noqa: E402


def run_both(exp, every=1):
    """The kernel's trajectory and batch summaries of one experiment."""
    _, a_lead = simulate.leader(exp)
    p = simulate.platoon(exp)
    return (simulate.run_trajectory(p, a_lead, exp.numerics, every=every, D=exp.model.D),
            simulate.run_batch([p], a_lead, exp.numerics))


def same_bits(x, y):
    """Every array of two result dicts equal bit for bit."""
    assert x.keys() == y.keys()
    for key in x:
        assert np.asarray(x[key]).tobytes() == np.asarray(y[key]).tobytes(), key


PLATOONS = [
    dict(model=dict(model="simple", alpha=0.8, k=0.4), leader=dict(profile="square-wave")),
    dict(model=dict(model="simple", alpha=1.5, k=0.6), leader=dict(profile="brake-to-stop", v0=32.0)),
    dict(model=dict(model="general", alpha=2.0, k=1.0, tau=0.3, td=0.3, xi=0.75), leader=dict(profile="square-wave")),
    dict(model=dict(model="general", alpha=2.0, k=1.0, td=0.2, xi=0.5), leader=dict(profile="square-wave"),
         numerics=dict(delay_history="initial"), perturbation=dict(dv=3.0)),
]


@pytest.mark.parametrize("case", PLATOONS)
def test_b_max_equal_to_a_max_is_the_symmetric_kernel_bit_for_bit(case):
    """Stating b_max = a_max, or giving a_max and b_max as per-vehicle overrides equal to the platoon's (a "mixed"
    platoon that is not), changes no bit of the kernel's output: the same clip, the same delay line."""
    raw = {"kind": "single", **case, "numerics": dict(case.get("numerics", {}), duration=120.0)}
    base = run_both(config.resolve(raw, "t"))
    stated = run_both(config.resolve({**raw, "model": dict(raw["model"], b_max=1.0)}, "t"))
    m = raw["model"]
    same = {key: m.get(key, getattr(config.Model, key)) for key in ("alpha", "k", "h", "a_max", "tau", "td", "xi")}
    overrides = [dict(index=2, **same), {"from": 4, "to": 6, **same, "b_max": 1.0}]
    fake_mixed = config.resolve({**raw, "vehicles": overrides}, "t")
    assert simulate.platoon(fake_mixed).vehicle_params is not None  # it really goes through the per-vehicle rows
    for other in (stated, run_both(fake_mixed)):
        same_bits(base[0], other[0])
        same_bits(base[1], other[1])


def naive_run(exp):
    """tests/naive.py on an experiment's (possibly mixed) platoon: per-vehicle lists of every parameter."""
    models = config.vehicle_models(exp.model, exp.vehicles)
    p = simulate.platoon(exp)
    _, a_lead = simulate.leader(exp)
    x0 = -np.cumsum(p.H0 + exp.model.D)
    per = {key: [getattr(m, key) for m in models] for key in ("alpha", "k", "h", "a_max", "b_max", "tau", "xi")}
    nd = [config.check_timing(m.tau, m.td, exp.numerics.dt) for m in models]
    return naive.simulate(per["alpha"], per["k"], per["h"], per["a_max"], exp.model.v_max, per["tau"], nd, per["xi"],
                          list(x0), list(p.v0), list(p.a0), 0.0, p.v_lead0, list(a_lead), exp.numerics.dt,
                          semi_implicit=exp.numerics.update_order == "semi_implicit", D=exp.model.D,
                          b_max=per["b_max"])


@pytest.mark.parametrize("order", ["explicit", "semi_implicit"])
@pytest.mark.parametrize("raw", [
    dict(model=dict(model="simple", alpha=0.6, k=0.3, b_max=3.0), leader=dict(profile="brake-to-stop", v0=20.0)),
    dict(model=dict(model="simple", alpha=1.0, k=0.2, a_max=0.8, b_max=2.5), leader=dict(profile="square-wave")),
    dict(model=dict(model="general", alpha=1.5, k=0.6), leader=dict(profile="square-wave"),
         vehicles=[{"index": 2, "tau": 0.5, "td": 0.3}, {"from": 3, "to": 4, "alpha": 2.5, "k": 0.9, "h": 1.3},
                   {"index": 5, "td": 0.1, "xi": 0.4, "b_max": 4.0}, {"index": 6, "tau": 0.2, "a_max": 2.0}]),
])
def test_kernel_matches_the_naive_platoon_with_a_braking_limit_and_per_vehicle_parameters(raw, order):
    exp = config.resolve({"kind": "single", **raw, "model": dict(raw["model"], vehicles=6),
                          "numerics": dict(duration=40.0, update_order=order), "perturbation": dict(dx=1.0, dv=2.0)},
                         "t")
    tr, _ = run_both(exp)
    H, v, a = naive_run(exp)
    np.testing.assert_allclose(tr["H"], H, atol=1e-8)
    np.testing.assert_allclose(tr["v"], v, atol=1e-9)
    np.testing.assert_allclose(tr["a"], a, atol=1e-9)
    # the braking limit is reached and respected: decelerations go past a_max but never past b_max
    limits = np.array([m.b_max for m in config.vehicle_models(exp.model, exp.vehicles)])
    assert np.all(tr["a"] >= -limits - 1e-12)


def test_a_larger_braking_limit_lets_followers_brake_harder_than_they_accelerate():
    raw = dict(kind="single", model=dict(alpha=0.5, k=0.3, b_max=4.0), leader=dict(profile="brake-to-stop"),
               numerics=dict(duration=100.0))
    tr, res = run_both(config.resolve(raw, "t"))
    assert tr["a"].min() < -1.5 and tr["a"].max() <= 1.0
    sym, _ = run_both(config.resolve(dict(raw, model=dict(alpha=0.5, k=0.3)), "t"))
    assert sym["a"].min() >= -1.0


def test_linear_analysis_of_a_mixed_platoon_agrees_with_a_small_perturbation_in_time():
    """A leader oscillating by 0.05 m/s at omega (far below every clip): the last vehicle's steady amplitude over
    the leader's is |prod G_n(i omega)| of the mixed platoon, to the O(omega dt) error of forward Euler."""
    vehicles = [{"index": 2, "tau": 0.3, "td": 0.2}, {"from": 4, "to": 5, "alpha": 1.2, "k": 0.8, "xi": 0.3}]
    exp = config.resolve({"kind": "single", "model": dict(model="general", alpha=2.0, k=1.0, vehicles=6),
                          "vehicles": vehicles, "leader": dict(profile="steady", v0=20.0),
                          "numerics": dict(duration=400.0)}, "t")
    models = config.vehicle_models(exp.model, exp.vehicles)
    lin = stability.platoon_analysis(*([getattr(m, key) for m in models]
                                       for key in ("alpha", "k", "h", "tau", "td", "xi")))
    assert lin["internally_stable_all"]
    dt, steps = exp.numerics.dt, 40000
    t = np.arange(steps) * dt
    amps = {}
    for omega in (0.3, 1.0, 2.0):
        a_lead = 0.05 * omega * np.cos(omega * t)  # v_lead = 20 + 0.05 sin(omega t)
        tr = simulate.run_trajectory(simulate.platoon(exp), a_lead, exp.numerics)
        tail = t >= 250.0
        tail = np.r_[tail, True]
        amp = (tr["v"][tail, -1].max() - tr["v"][tail, -1].min()) / 2 / 0.05
        gain = np.prod([abs(stability.transfer(omega, m.alpha, m.k, m.h, m.tau, m.td, m.xi)) for m in models])
        assert amp == pytest.approx(gain, rel=0.02, abs=2e-3), omega
        amps[omega] = amp
    # the uniform platoon's gain misses the same measurement: the test tells the vehicles apart
    for omega in (1.0, 2.0):
        assert abs(stability.transfer(omega, 2.0, 1.0, 1.0)) ** 6 != pytest.approx(amps[omega], rel=0.1)


def test_the_kernel_columns_are_the_declared_ones():
    exp = config.resolve({"kind": "single", "model": dict(a_max=1.5, b_max=4.0)}, "t")
    row = simulate.param_row(exp.model, exp.numerics)
    assert row[kernel.PARAM_A_MAX] == 1.5 and row[kernel.PARAM_B_MAX] == 4.0 and row.size == kernel.N_PARAMS


def mixed_batch(rng, R, patterns=3):
    """R random mixed platoons of test_lanes' size: every vehicle its own gains, limits (b_max >= a_max or not),
    lag and feedback, and runs drawn from a few per-vehicle patterns of delay steps and lag-or-not (so that the
    lanes path gets full chunks of mixed platoons)."""
    from test_lanes import ALPHA, INV_H, K, N_VEH, random_batch

    params, _, H0, v0, a0, v_lead0 = random_batch(rng, R, general=True, huge_gain_share=0.1, bad_start_share=0.05)
    per = np.repeat(params[:, None, :], N_VEH, axis=1)
    shape = (R, N_VEH)
    per[:, :, ALPHA] = rng.uniform(0.2, 4.0, shape)
    per[:, :, K] = rng.uniform(0.0, 2.0, shape)
    per[:, :, INV_H] = 1.0 / rng.uniform(0.5, 2.0, shape)
    per[:, :, kernel.PARAM_A_MAX] = rng.choice([0.5, 1.0, 3.0], shape)
    per[:, :, kernel.PARAM_B_MAX] = per[:, :, kernel.PARAM_A_MAX] * rng.choice([0.5, 1.0, 2.0, 8.0], shape)
    per[:, :, kernel.PARAM_XI] = rng.choice([0.0, 0.5, 0.75], shape)
    nd_patterns = rng.integers(0, 5, (patterns, N_VEH))
    lag_patterns = rng.random((patterns, N_VEH)) < 0.5
    which = rng.integers(0, patterns, R)
    nd = nd_patterns[which]
    per[:, :, kernel.PARAM_TAU] = np.where(lag_patterns[which], rng.choice([0.05, 0.3, 0.5], shape), 0.0)
    huge = params[:, ALPHA] == 500.0  # test_lanes' diverging runs stay diverging
    per[huge, :, ALPHA] = 500.0
    per[huge, :, kernel.PARAM_A_MAX] = per[huge, :, kernel.PARAM_B_MAX] = np.inf
    return np.ascontiguousarray(per), np.ascontiguousarray(nd, dtype=np.int64), H0, v0, a0, v_lead0


@pytest.mark.parametrize("options", [dict(), dict(semi=True, hist=True), dict(stop=True, threshold=0.5),
                                     dict(floor=False, hist=True)], ids=["defaults", "semi,hist", "stop", "nofloor"])
def test_lanes_match_scalar_bit_for_bit_on_mixed_platoons(options):
    """Random mixed platoons (per-vehicle gains, limits, lags and delays): the lanes path gives the scalar
    kernel's every output, bit for bit."""
    from test_lanes import assert_same, random_leader, run

    rng = np.random.default_rng(sum(map(ord, str(options))))
    batch = mixed_batch(rng, 90)
    a_lead = random_leader(rng, 2000)
    want = run("scalar", batch, a_lead, **options)
    assert_same(run("lanes", batch, a_lead, **options), want)
    order, lo, hi = kernel.lane_chunks(batch[0], batch[1])
    assert (hi - lo).max() >= 16  # full chunks of mixed platoons went through the lanes
    assert (want["status"] == kernel.STATUS_COLLIDED).any() and (want["status"] == kernel.STATUS_OK).any()


def test_run_batch_of_mixed_platoons_agrees_with_their_trajectories():
    """simulate.run_batch (lanes path for full chunks) and run_trajectory (scalar) on ext03's mixed platoon over a
    row of gains: the same collisions and summaries."""
    exp = config.load(REPO / "experiments" / "ext03.toml", overrides=["numerics.duration=80.0"])
    _, a_lead = simulate.leader(exp)
    plats = [simulate.platoon(exp, dataclasses.replace(exp.model, alpha=float(a), k=0.9))
             for a in np.linspace(0.3, 3.0, 40)]
    batch = simulate.run_batch(plats, a_lead, exp.numerics)
    for r in (0, 13, 39):
        tr = simulate.run_trajectory(plats[r], a_lead, exp.numerics)
        assert tr["collided"] == batch["collided"][r] and tr["collision_vehicle"] == batch["collision_vehicle"][r]
        for name in simulate.SWEEP_FIELDS:
            assert tr[name].tobytes() == batch[name][r].tobytes(), name
    assert batch["collided"].any() and not batch["collided"].all()


def test_sec4_closed_forms_hold_up_to_the_braking_limit():
    """Finding 2's case (alpha < k < 1/h): the linear deceleration of Eq. 4.11 overshoots a_max, so with the
    symmetric limit Eqs. 4.15/4.17 do not describe vehicle 1; with b_max above that overshoot they do again, and
    the kernel (which then never clips) converges to them."""
    alpha, k = 0.5, float(stability.k_min(0.5))
    sym = stability.brake_closed_form(alpha, k, 1.0, 1.0, 32.0)
    assert sym["peak_deceleration"] > 1.0 and not sym["within_braking_limit"]
    wide = stability.brake_closed_form(alpha, k, 1.0, 1.0, 32.0, b_max=1.5)
    assert wide["within_braking_limit"] and wide["H_t0"] == sym["H_t0"]
    exp = config.resolve({"kind": "single", "model": dict(alpha=alpha, k=k, b_max=1.5, vehicles=1),
                          "leader": dict(profile="brake-to-stop", v0=32.0),
                          "numerics": dict(duration=32.0, dt=0.0025)}, "t")
    res = simulate.run_batch([simulate.platoon(exp)], simulate.leader(exp)[1], exp.numerics)
    assert res["peak_abs_a"][0, 0] == pytest.approx(float(wide["peak_deceleration"]), rel=2e-4)
    # Eq. 4.12 as printed, with twice Eq. 4.11's sinh term, would put the peak at 1.039 instead
    assert res["peak_abs_a"][0, 0] < 1.01
    assert res["final_headway"][0, 0] == pytest.approx(float(wide["H_t0"]), abs=0.01)
    assert res["final_speed"][0, 0] == pytest.approx(float(wide["v_t0"]), abs=0.01)
