"""The ring road: the kernel's ring in both time loops (bit for bit against each other, and against the plain
implementation in tests/naive.py), the uniform flow and its perturbation (accplat.road), what is read off a run
(wave speed, period, stops), and the one-line refusals of a ring that cannot be."""

import dataclasses
import json

import numpy as np
import pytest
from typer.testing import CliRunner

from accplat import config, kernel, road, simulate
from accplat.cli import app

import naive

DT = 0.01


def ring_exp(model=None, length=420.0, vehicles=None, **sections):
    """A resolved ring experiment of kind single (vehicles: raw [[vehicles]] tables)."""
    raw = dict(kind="single", road=dict(kind="ring", length=length),
               model=dict(law="davis", vehicles=20, a_max=1.0, **(model or {})),
               numerics=dict(dt=DT, duration=60.0), perturbation=dict(vehicle=1, dx=-5.0))
    raw.update(sections)
    if vehicles:
        raw["vehicles"] = vehicles
    return config.resolve(raw, "ring-test")


def test_a_stable_ring_returns_to_its_uniform_flow_the_same_in_both_time_loops():
    """Fig. 2's equilibrium on a ring of 20 Davis vehicles (alpha + 2k >= 2/h): vehicle 1 set 5 m back, and after
    600 s every headway is back at 16 m; the trajectory (scalar loop) and a batch (lanes) agree bit for bit."""
    exp = ring_exp(dict(alpha=2.0, k=1.0, h=1.0), numerics=dict(dt=DT, duration=600.0))
    p = simulate.platoon(exp)
    assert np.array_equal(p.H0[:3], [21.0, 11.0, 16.0]) and np.all(p.v0 == 16.0)
    _, a_lead = simulate.leader(exp)
    tr = simulate.run_trajectory(p, a_lead, exp.numerics, every=1000, D=exp.model.D)
    assert not tr["collided"] and road.spread(tr["H"][-1:])[0] < 1e-9
    assert np.abs(tr["H"][-1] - 16.0).max() < 1e-9 and np.abs(tr["v"][-1] - 16.0).max() < 1e-9
    assert road.spread(tr["H"][:1])[0] == 10.0
    assert abs(tr["H"][-1].sum() + 20 * exp.model.D - 420.0) < 1e-9  # the ring stays closed
    batch = simulate.run_batch([p] * kernel.LANES, a_lead, exp.numerics)
    assert np.array_equal(batch["final_headway"][0], tr["final_headway"])
    assert np.array_equal(batch["min_headway"][0], tr["min_headway"])


def test_the_ring_closes_vehicle_1_follows_vehicle_n():
    """Only vehicle N ahead of vehicle 1: slowing vehicle N (a speed kick of -2 m/s) shrinks vehicle 1's headway
    first, and the ring's positions wrap round its circumference."""
    exp = ring_exp(dict(alpha=2.0, k=1.0), perturbation=dict(vehicle=20, dv=-2.0))
    p = simulate.platoon(exp)
    _, a_lead = simulate.leader(exp)
    tr = simulate.run_trajectory(p, a_lead[:100], exp.numerics, every=1, D=exp.model.D)
    assert tr["H"][1, 0] < 16.0 and tr["H"][1, 1] == 16.0  # after one step only vehicle 1's headway moved
    assert ((tr["x"] >= 0) & (tr["x"] < 420.0)).all()
    gap = (tr["x"][:, 19] + 420.0 - tr["x"][:, 0]) % 420.0 - exp.model.D  # x_N + L - x_1 - D
    assert np.allclose((gap + 420.0) % 420.0, tr["H"][:, 0] % 420.0)


def law_rows(rng, law, n):
    """Random parameter rows of one law for a ring of n vehicles: (models, nd) with the actuator on some."""
    base = dict(davis=dict(alpha=rng.uniform(0.3, 3.0), k=rng.uniform(0.0, 2.0), h=rng.uniform(0.8, 2.0)),
                cacc=dict(alpha=rng.uniform(0.3, 3.0), k=rng.uniform(0.0, 2.0), kappa=rng.uniform(0.0, 0.9),
                          theta=DT * rng.integers(0, 4)),
                idm=dict(T=rng.uniform(1.0, 2.0), a_idm=rng.uniform(0.5, 1.5)),
                ovm=dict(a_ov=rng.uniform(0.6, 3.0)))[law]
    lag = rng.random() < 0.5
    actuator = dict(model="general", tau=DT * rng.integers(1, 30), td=DT * rng.integers(0, 20),
                    xi=rng.uniform(0.0, 1.0)) if lag else dict(model="simple")
    return dataclasses.replace(config.Model(), law=law, vehicles=n, a_max=rng.uniform(0.5, 3.0), b_max=None,
                               **base, **actuator)


def ring_platoons(rng, n_runs, n=7, mixed=False):
    """Random ring platoons (each with its own law, or with mixed laws per vehicle), perturbed."""
    out = []
    for _ in range(n_runs):
        if mixed:
            models = [config.with_b_max(law_rows(rng, str(rng.choice(["davis", "cacc", "idm", "ovm"])), n))
                      for _ in range(n)]
        else:
            models = [config.with_b_max(law_rows(rng, str(rng.choice(["davis", "cacc", "idm", "ovm"])), n))] * n
        spacing = rng.uniform(12.0, 30.0)
        H, v = road.ring_flow(models, n * spacing, 5.0)
        H, v = road.perturb_ring(H, v, 1, rng.uniform(-3.0, 3.0), rng.uniform(-1.0, 1.0))
        num = config.Numerics(dt=DT, delay_rounding="round")
        rows = np.array([simulate.param_row(m, num) for m in models])
        nd = np.array([round(m.td / DT) for m in models], dtype=np.int64)
        out.append((rows, nd, H, v, models))
    return out


def both_loops(platoons, steps, stop=False):
    """Every output of the scalar loop (_run_batch) and of the lanes (_run_lanes) for ring platoons."""
    params = np.ascontiguousarray([p[0] for p in platoons])
    nd = np.ascontiguousarray([p[1] for p in platoons])
    H0, v0 = np.ascontiguousarray([p[2] for p in platoons]), np.ascontiguousarray([p[3] for p in platoons])
    R, N = H0.shape
    a_lead = np.zeros(steps)
    results = []
    for path in ("scalar", "lanes"):
        out = [np.full(R, -7, dtype=np.int64), np.full(R, -7.0), np.full(R, -7, dtype=np.int64)] + \
            [np.full((R, N), -7.0) for _ in simulate.BATCH_FIELDS]
        args = (params, nd, H0, v0, np.zeros((R, N)), np.zeros(R), a_lead, DT, False, True, 0.0, False, True, stop)
        if path == "scalar":
            kernel._run_batch(*args, *out)
        else:
            order, lo, hi = kernel.lane_chunks(params, nd)
            kernel._run_lanes(order, lo, hi, *args, *out)
        results.append(out)
    return results


@pytest.mark.parametrize("mixed", [False, True])
@pytest.mark.parametrize("stop", [False, True])
def test_the_lanes_give_the_scalar_loops_numbers_on_rings_of_every_law(mixed, stop):
    """Random rings of every law (cacc with feed-forward delays of 0-3 steps, lags, delays and feedback on half of
    them), uniform and mixed, through both time loops: every output the same bits (status, event, min H, peak |a|,
    final v and H)."""
    rng = np.random.default_rng(7 + mixed + 2 * stop)
    platoons = ring_platoons(rng, 48, mixed=mixed)
    scalar, lanes = both_loops(platoons, 2000, stop)
    compared = [0, 1, 2, 3, 5, 8, 9]  # status, event time and vehicle, and SWEEP_FIELDS (the lanes keep only these)
    for j in compared:
        assert np.array_equal(scalar[j], lanes[j], equal_nan=True), j
    assert len({int(p[0][0, kernel.PARAM_LAW]) for p in platoons}) == 4


def naive_ring(models, H, v, steps, length, D=5.0):
    """tests/naive.py's plain loop on a ring: positions from the headways, vehicle 1 at x = 0."""
    x = -np.concatenate([[0.0], np.cumsum(H[1:] + D)])
    laws = []
    for m in models:
        if m.law == "davis":
            law = None
        elif m.law == "cacc":
            law = naive.cacc(m.alpha, m.k, m.h, m.v_max, m.kappa)
        elif m.law == "idm":
            law = naive.idm(a=m.a_idm, b=m.b_idm, v0=m.v0, T=m.T, s0=m.s0, delta=m.delta)
        else:
            law = naive.ovm(a=m.a_ov, V1=m.V1, V2=m.V2, C1=m.C1, C2=m.C2)
        laws.append(law or (lambda Hh, vv, vf, af, m=m: m.alpha * (naive.clip(Hh / m.h, 0.0, m.v_max) - vv)
                            + m.k * (vf - vv)))
    out_H, out_v, _ = naive.simulate(
        [m.alpha for m in models], [m.k for m in models], [m.h for m in models], [m.a_max for m in models], 32.0,
        [m.tau for m in models], [round(m.td / DT) for m in models], [m.xi for m in models], list(x), list(v),
        [0.0] * len(models), 0.0, 0.0, [0.0] * steps, DT, D=D, b_max=[m.b_max for m in models], law=laws,
        ff_steps=[round(m.theta / DT) if m.law == "cacc" else 0 for m in models], ring_length=length)
    return np.array(out_H), np.array(out_v)


@pytest.mark.parametrize("seed", range(6))
def test_the_kernels_ring_agrees_with_the_plain_loop(seed):
    """A random ring (a mixed one for odd seeds) through the kernel's trajectory and through tests/naive.py's loop,
    which holds positions rather than headways: the same headways and speeds at every step, to round-off."""
    rng = np.random.default_rng(100 + seed)
    rows, nd, H, v, models = ring_platoons(rng, 1, n=6, mixed=bool(seed % 2))[0]
    spacing_total = float(H.sum() + 6 * 5.0)
    p = simulate.Platoon(rows[0], int(nd[0]), H, v, np.zeros(6), 0.0, rows, nd, spacing_total)
    tr = simulate.run_trajectory(p, np.zeros(1500), config.Numerics(dt=DT), every=1, D=5.0)
    nH, nv = naive_ring(models, H, v, 1500, spacing_total)
    assert np.allclose(tr["H"], nH, rtol=0, atol=1e-8) and np.allclose(tr["v"], nv, rtol=0, atol=1e-8)


def test_the_uniform_flow_fills_the_ring():
    """A uniform ring: every headway exactly L/N - D, at the speed the law holds there (davis: H/h; idm: its
    equilibrium), to the last bit of the bisection; a mixed ring: one speed, each vehicle at its own law's
    equilibrium headway, filling the ring."""
    davis = dataclasses.replace(config.Model(), h=1.5)
    H, v = road.ring_flow([davis] * 20, 420.0, 5.0)
    assert np.all(H == 16.0) and np.all(np.abs(v - 16.0 / 1.5) <= 2 * np.spacing(16.0 / 1.5))
    idm = dataclasses.replace(config.Model(), law="idm")
    H, v = road.ring_flow([idm] * 22, 230.0, 5.0)
    from accplat.laws import idm as idm_law
    assert np.all(H == 230.0 / 22 - 5.0) and abs(float(idm_law.equilibrium_headway(idm, v[0])) - H[0]) < 1e-9
    models = [davis] + [idm] * 21
    H, v = road.ring_flow(models, 230.0, 5.0)
    assert abs(H.sum() + 22 * 5.0 - 230.0) < 1e-9 and np.ptp(v) == 0
    assert abs(H[0] - 1.5 * v[0]) < 1e-9 and abs(float(idm_law.equilibrium_headway(idm, v[0])) - H[1]) < 1e-9
    fast = dataclasses.replace(davis, v_max=10.0)  # a ring too long for v_max: every vehicle free at v_max
    H, v = road.ring_flow([fast] * 10, 1000.0, 5.0)
    assert np.all(v == road.top_speed(fast)) and abs(v[0] - 10.0) < 1e-12 and np.all(H == 95.0)


def test_the_wave_speed_period_and_stops_of_a_made_up_wave():
    """A jam of known speed c = -5 m/s travelling round a 300 m ring through 15 vehicles at 8 m/s mean speed: the
    readings recover c, the period L / (v_mean - c) and the stops."""
    L, n, c, vbar = 300.0, 15, -5.0, 8.0
    t = np.arange(0.0, 400.0, 0.2)
    x0 = -np.arange(n) * L / n
    # each vehicle slows to 0.5 m/s where it meets the jam: v = vbar - 7.5 cos(2 pi (x - c t) / L)
    x = np.empty((t.size, n))
    v = np.empty((t.size, n))
    x[0] = x0
    for i in range(t.size):
        v[i] = vbar - 7.5 * np.cos(2 * np.pi * (x[i] - c * t[i]) / L)
        if i + 1 < t.size:
            x[i + 1] = x[i] + v[i] * 0.2
    xw = np.mod(x, L)
    measured = road.wave_speed(t, xw, v, L)
    assert abs(measured - c) < 0.05 * abs(c)
    mean = v[:, 0].mean()
    assert abs(road.period(t, v[:, 0]) - L / (mean - c)) < 0.05 * L / (mean - c)
    assert road.stops(v, 1.0) == pytest.approx(n * t[-1] * (mean - c) / L, abs=n)
    assert np.isnan(road.wave_speed(t, xw, np.full_like(v, 8.0), L))


@pytest.mark.parametrize("raw, message", [
    (dict(road=dict(kind="ring", length=100.0)), "road.length = 100.0 is too short"),
    (dict(perturbation=dict(vehicle=1, dx=-17.0)), "perturbation.dx = -17.0 is out of range"),
    (dict(perturbation=dict(vehicle=3, dv=-20.0)), "perturbation.dv = -20.0 is out of range"),
    (dict(leader=dict(profile="steady")), "leader: a ring has no scripted leader"),
    (dict(kind="collision_boundary"), "runs on the open road only; the kinds for road.kind = 'ring' are"),
    (dict(kind="ring_map", sweep=dict(x="alpha"), perturbation=dict(vehicle=1, dx=0.0)),
     "a ring map needs a disturbance"),
])
def test_a_ring_that_cannot_be_is_refused_in_one_line(raw, message):
    """Too short for its vehicles, a perturbation putting two vehicles on top of each other or a speed below 0, a
    scripted leader, the semi-implicit order, a kind of the open road, a map with nothing to disturb."""
    base = dict(kind="single", road=dict(kind="ring", length=420.0), model=dict(vehicles=20),
                perturbation=dict(vehicle=1, dx=-5.0))
    base.update(raw)
    with pytest.raises(config.ConfigError) as err:
        config.resolve(base, "bad-ring")
    assert message in str(err.value) and "\n" not in str(err.value)


@pytest.mark.parametrize("kind", ["ring", "ring_map"])
def test_a_ring_kind_is_refused_on_the_open_road(kind):
    """A ring kind without [road] kind = "ring" is refused in one line rather than run behind a leader."""
    with pytest.raises(config.ConfigError) as err:
        config.resolve(dict(kind=kind, perturbation=dict(dx=-1.0)), "open-ring")
    assert "kind " + repr(kind) + " runs on the ring road only" in str(err.value) and "\n" not in str(err.value)


def test_a_mixed_ring_too_long_for_its_slowest_vehicle_is_refused():
    with pytest.raises(config.ConfigError, match="too long: a mixed ring has no uniform flow"):
        ring_exp(dict(v_max=10.0), length=2000.0, vehicles=[dict(index=2, law="idm")])


def test_simulate_on_a_ring_reports_the_rings_readings():
    """`accplat simulate --ring`: exit 0, the ring's fields in --json (the spread, the jam, its wave speed); with
    a leader's option: exit 2 and one line."""
    runner = CliRunner()
    res = runner.invoke(app, ["simulate", "--ring", "230", "--vehicles", "22", "--law", "idm", "--set",
                              "model.a_max=3", "--set", "model.b_max=9", "--dx", "-0.5", "--duration", "900", "--json"])
    assert res.exit_code == 0, res.output
    out = json.loads(res.output)
    assert out["road"] == "ring" and out["ring_length"] == 230.0 and not out["collided"]
    assert out["jam"] and -20.0 < out["wave_speed_kmh"] < -5.0 and out["headway_spread_end"] > 1.0
    res = runner.invoke(app, ["simulate", "--ring", "230", "--v0", "10"])
    assert res.exit_code == 2 and "a ring has no leader" in res.output and len(res.output.strip().splitlines()) == 1


def test_the_open_roads_stored_config_has_no_road_and_a_rings_has_no_leader():
    """What does not change a number is not in the hashed config: the open road's length, a ring's leader."""
    ring = ring_exp()
    assert "leader" not in ring.to_dict() and ring.to_dict()["road"] == dict(kind="ring", length=420.0)
    assert config.from_dict(ring.to_dict()).road == ring.road
    open_road = config.resolve(dict(kind="single"), "open")
    assert "road" not in open_road.to_dict() and config.from_dict(open_road.to_dict()).road.kind == "open"


def test_the_api_runs_a_ring():
    """accplat.api.simulate(ring=L): the ring's tidy table (vehicles 1..N, positions round the ring, no leader's
    rows), and a leader's argument refused in one line."""
    from accplat import api

    tr = api.simulate(vehicles=20, ring=420.0, perturb_dx=-5.0, duration=30.0, alpha=2.0, k=1.0)
    t = tr.table
    assert sorted(t["vehicle"].unique()) == list(range(1, 21))
    assert ((t["position"] >= 0) & (t["position"] < 420.0)).all() and t["headway"].notna().all()
    assert tr.config["road"] == dict(kind="ring", length=420.0) and not tr.collided
    summary = tr.summary()
    assert summary["road"] == "ring" and summary["ring_length"] == 420.0 and "wave_speed_kmh" in summary
    assert summary["headway_spread_end"] == float(tr.per_vehicle["final_headway"].max()
                                                  - tr.per_vehicle["final_headway"].min())
    for leader in (dict(v0=10.0), dict(leader__v0=3.0)):  # an argument, or its section__key, is refused
        with pytest.raises(config.ConfigError, match="a ring has no leader"):
            api.simulate(ring=420.0, **leader)
