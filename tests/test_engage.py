"""A controller that engages at a time ([[vehicles]] engage_at), the semi-implicit order on a ring, and the readings
a wave-dampening study takes (accplat.road): each against tests/naive.py or a made-up trajectory with a known
answer, and the two time loops against each other bit for bit."""

import dataclasses

import numpy as np
import pytest

import naive
from accplat import config, kernel, road, simulate
from accplat.config import ConfigError

DT = 0.01


def ring(vehicles, n=8, length=None, duration=40.0, order="explicit", noise=None, **model):
    """A ring of n IDM drivers (ext07b's limits) with [[vehicles]] `vehicles`."""
    raw = dict(kind="single", road=dict(kind="ring", length=length or n * 11.0),
               model=dict(law="idm", a_max=3.0, b_max=9.0, vehicles=n, D=5.0, **model),
               numerics=dict(dt=DT, duration=duration, update_order=order),
               perturbation=dict(vehicle=1, dx=-0.5), vehicles=vehicles)
    if noise:
        raw["noise"] = noise
    return config.resolve(raw, "engage-test")


FS = dict(law="follower_stopper", U=3.0, t_v=0.3)
PI = dict(law="pi_saturation", W_U=10.0, dx_s0=4.0, t_v=0.3)


def naive_laws(exp):
    """tests/naive.py's law of each follower and the one it drives with before it engages."""
    def law_of(m):
        if m.law == "idm":
            return naive.idm(a=m.a_idm, b=m.b_idm, v0=m.v0, T=m.T, s0=m.s0, delta=m.delta)
        if m.law == "follower_stopper":
            return naive.follower_stopper(m.U, m.dx1_0, m.dx2_0, m.dx3_0, m.d1, m.d2, m.d3, m.t_v)
        if m.law == "pi_saturation":  # one object per vehicle: it holds that vehicle's state
            return naive.PISaturation(DT, m.g_l, m.g_u, m.v_catch, m.gamma_pi, m.dx_s0, m.W_U, m.t_s, m.t_v)
        return lambda H, v, vf, af, m=m: m.alpha * (naive.clip(H / m.h, 0.0, m.v_max) - v) + m.k * (vf - v)
    own = [law_of(m) for m in config.vehicle_models(exp.model, exp.vehicles)]
    start = [law_of(m) for m in config.vehicle_models(exp.model, exp.vehicles, at_start=True)]
    return own, start


def naive_ring_run(exp):
    """The experiment's ring through tests/naive.py's plain loop (positions as the state)."""
    p = simulate.platoon(exp)
    models = config.vehicle_models(exp.model, exp.vehicles)
    own, start = naive_laws(exp)
    x0 = -np.concatenate([[0.0], np.cumsum(p.H0[1:] + exp.model.D)])
    steps = round(exp.numerics.duration / DT)
    H, v, _ = naive.simulate(
        0.0, 0.0, 1.0, [config.with_b_max(m).a_max for m in models], 32.0, 0.0, 0, 0.0, list(x0), list(p.v0),
        [0.0] * len(models), 0.0, 0.0, [0.0] * steps, DT, D=exp.model.D,
        b_max=[config.with_b_max(m).b_max for m in models], law=own, law_before=start,
        engage=config.engage_list(exp), ring_length=exp.road.length,
        semi_implicit=exp.numerics.update_order == "semi_implicit")
    return np.array(H), np.array(v)


@pytest.mark.parametrize("order", ["explicit", "semi_implicit"])
@pytest.mark.parametrize("controller", [FS, PI], ids=["follower_stopper", "pi_saturation"])
def test_a_vehicle_that_engages_agrees_with_the_naive_ring(order, controller):
    """Vehicle 1 drives as an IDM driver for 10 s, then as a FollowerStopper or a PI controller with saturation (its
    state starting then); vehicle 5 is a davis vehicle from the start: the kernel's trajectory is tests/naive.py's
    (which switches its law function at the engage step), and the switch changes the run (an IDM vehicle 1
    throughout differs after 10 s, not before)."""
    vehicles = [dict(index=1, engage_at=10.0, **controller), dict(index=5, law="davis", h=1.2, alpha=1.0, k=0.5)]
    exp = ring(vehicles, order=order)
    p = simulate.platoon(exp)
    tr = simulate.run_trajectory(p, np.zeros(round(exp.numerics.duration / DT)), exp.numerics, every=1, D=5.0)
    nH, nv = naive_ring_run(exp)
    assert np.allclose(tr["H"], nH, rtol=0, atol=1e-8) and np.allclose(tr["v"], nv, rtol=0, atol=1e-8)
    human = ring([dict(index=5, law="davis", h=1.2, alpha=1.0, k=0.5)], order=order)
    th = simulate.run_trajectory(simulate.platoon(human), np.zeros(4000), human.numerics, every=1, D=5.0)
    switch = 1000  # the row at t = 10 s
    assert np.array_equal(th["v"][:switch + 1], tr["v"][:switch + 1])
    assert np.abs(th["v"][switch + 2:] - tr["v"][switch + 2:]).max() > 1e-3


def test_the_semi_implicit_ring_moves_every_headway_with_the_new_speeds():
    """One step by hand: in SUMO's order H_1 advances with vehicle N's new speed and vehicle 1's new speed."""
    exp = ring([dict(index=3, law="davis", h=1.0, alpha=1.0, k=0.5)], order="semi_implicit")
    p = simulate.platoon(exp)
    tr = simulate.run_trajectory(p, np.zeros(1), exp.numerics, every=1, D=5.0)
    v1 = tr["v"][1]
    expected = p.H0 + (np.roll(v1, 1) - v1) * DT
    assert np.allclose(tr["H"][1], expected, rtol=0, atol=1e-12)
    explicit = p.H0 + (np.roll(p.v0, 1) - p.v0) * DT
    assert np.abs(tr["H"][1] - explicit).max() > 1e-6  # the perturbation moves the speeds in the first step
    assert abs(tr["H"][-1].sum() + 8 * 5.0 - exp.road.length) < 1e-9


def batch_and_trajectories(platoons, exp):
    """run_batch (the lanes where the runs fill a chunk) and each run's trajectory (the scalar loop)."""
    steps = round(exp.numerics.duration / DT)
    batch = simulate.run_batch(platoons, np.zeros(steps), exp.numerics)
    trs = [simulate.run_trajectory(p, np.zeros(steps), exp.numerics) for p in platoons]
    return batch, trs


@pytest.mark.parametrize("noisy", [False, True])
@pytest.mark.parametrize("controller, swept, values", [(FS, "U", (1.0, 6.0)), (PI, "dx_s0", (1.0, 6.0))],
                         ids=["follower_stopper", "pi_saturation"])
def test_the_lanes_switch_law_at_the_engage_step_as_the_scalar_loop_does(noisy, controller, swept, values):
    """A chunk of rings whose vehicle 1 engages a controller at 5 s (one of its parameters swept, so the lanes
    differ; the PI controller's state starts then), with and without the drivers' noise: run_batch through the
    lanes gives every run's trajectory's numbers bit for bit."""
    exp = ring([dict(index=1, engage_at=5.0, **controller)], duration=30.0,
               noise=dict(seed=3, sigma_a=0.2, sigma_headway=0.1, tau_c=1.0) if noisy else None)
    plats = [simulate.platoon(dataclasses.replace(exp, vehicles=(dataclasses.replace(
        exp.vehicles[0], values=tuple((k, u if k == swept else v) for k, v in exp.vehicles[0].values)),)))
        for u in np.linspace(*values, kernel.LANES)]
    order, lo, hi = kernel.lane_chunks(*(lambda r: (np.array([x[0] for x in r]), np.array([x[1] for x in r])))(
        [p.rows() for p in plats]))
    assert len(lo) == 1 and hi[0] - lo[0] == kernel.LANES  # one chunk: the lanes run it
    batch, trs = batch_and_trajectories(plats, exp)
    for r in (0, 13, kernel.LANES - 1):
        for key in ("status", *simulate.SWEEP_FIELDS):
            assert np.array_equal(batch[key][r], trs[r][key], equal_nan=True), (r, key)
    assert np.ptp(batch["final_speed"][:, 0]) > 0.01  # the swept parameter moved vehicle 1


def test_a_semi_implicit_ring_batch_is_its_trajectories():
    """The lanes cannot advance vehicle N before vehicle 1: run_batch sends such rings to the scalar loop, and its
    numbers are the trajectories'."""
    exp = ring([dict(index=1, engage_at=5.0, **FS)], duration=20.0, order="semi_implicit")
    plats = [simulate.platoon(exp)] * kernel.LANES
    batch, trs = batch_and_trajectories(plats[:2] * (kernel.LANES // 2), exp)
    for key in simulate.SWEEP_FIELDS:
        assert np.array_equal(batch[key][0], trs[0][key]), key


@pytest.mark.parametrize("vehicles, message", [
    ([dict(index=1, engage_at=-1.0, **FS)], r"^vehicles\[0\].engage_at = -1.0 is out of range: allowed 0 to "
                                            r"numerics.duration = 40.0"),
    ([dict(index=1, engage_at=41.0, **FS)], r"^vehicles\[0\].engage_at = 41.0 is out of range"),
    ([dict(index=1, engage_at=1.005, **FS)], r"^vehicles\[0\].engage_at = 1.005: must be a multiple of numerics.dt"),
    ([dict(index=1, engage_at="soon", **FS)], r"^vehicles\[0\].engage_at = 'soon': must be a number"),
    ([dict(index=1, engage_at=5.0, law="follower_stopper", dx1_0=6.0)],
     r"^vehicles\[0\]: model.dx2_0 = 5.25 is out of range: the curves need dx1_0 < dx2_0 < dx3_0"),
])
def test_a_bad_engage_is_refused_in_one_line(vehicles, message):
    with pytest.raises(ConfigError, match=message):
        ring(vehicles)


def test_engage_at_is_a_vehicles_key_only():
    with pytest.raises(ConfigError, match=r"^model.engage_at"):
        config.resolve(dict(kind="single", model=dict(engage_at=3.0)), "t")


def test_an_engaging_vehicle_must_read_its_predecessor_with_one_delay():
    """cacc humans (theta = 0.3 s) and a vehicle that engages davis (no feed-forward): refused."""
    with pytest.raises(ConfigError, match=r"^vehicles\[0\].engage_at: the platoon's law 'cacc' and the vehicle's "
                                          r"'davis' read the predecessor's acceleration with different delays"):
        config.resolve(dict(kind="single", model=dict(law="cacc", theta=0.3),
                            vehicles=[dict(index=2, law="davis", engage_at=10.0)]), "t")


def test_the_ring_starts_in_the_uniform_flow_of_the_laws_driven_at_t0():
    """A FollowerStopper that engages later starts as an IDM driver: the ring's uniform flow is the all-IDM one."""
    engaged_later = simulate.platoon(ring([dict(index=1, engage_at=10.0, **FS)]))
    humans = simulate.platoon(ring([]))
    assert np.array_equal(engaged_later.H0, humans.H0) and np.array_equal(engaged_later.v0, humans.v0)


def test_the_stored_config_keeps_engage_at_and_round_trips():
    exp = ring([dict(index=1, engage_at=10.0, **FS)])
    stored = exp.to_dict()
    assert stored["vehicles"][0]["engage_at"] == 10.0
    assert config.from_dict(stored) == exp


# --- the readings, on made-up trajectories ------------------------------------------------------------------


def test_the_speed_standard_deviation_of_a_known_signal():
    """v = 5 + 2 sin(omega t) over whole periods: standard deviation 2 / sqrt(2), the mean 5."""
    t = np.linspace(0.0, 100.0, 100_001)
    v = np.stack([5.0 + 2.0 * np.sin(2 * np.pi * t / 10.0), np.full(t.size, 3.0)], axis=1)
    std = road.speed_std(v[:-1])
    assert abs(std[0] - 2 / np.sqrt(2)) < 1e-9 and std[1] == 0.0


def test_braking_events_are_counted_once_each():
    """Vehicle 1 brakes three times (from the first row on, for three rows, and in the last row), vehicle 2 never
    (it touches -0.5 but does not go below); from the third row on, vehicle 1's first event is not seen."""
    a = np.array([[-1.0, 0.0], [-0.7, -0.5], [0.2, -0.5], [-0.6, 0.1], [-2.0, 0.0], [-0.9, 0.0], [0.0, 0.0],
                  [-0.51, 0.0]])
    assert road.braking_events(a).tolist() == [3, 0]
    assert road.braking_events(a[1:]).tolist() == [3, 0] and road.braking_events(a[2:]).tolist() == [2, 0]


def test_throughput_counts_the_vehicles_past_a_point():
    """Two vehicles at 10 m/s on a 100 m ring for 100 s: each passes any point 10 times, 20 in all, 720 per hour;
    at 5 m/s for one of them, 15 in all."""
    t = np.arange(0.0, 100.0 + 1e-9, 0.5)
    x = np.mod(np.stack([10.0 * t + 0.25, 10.0 * t + 50.25], axis=1), 100.0)
    assert road.throughput(t, x, 100.0) == pytest.approx(20 / 100.0 * 3600.0)
    x[:, 1] = np.mod(5.0 * t + 50.25, 100.0)
    assert road.throughput(t, x, 100.0, point=30.0) == pytest.approx(15 / 100.0 * 3600.0)


def test_the_positive_work_of_a_known_cycle():
    """One vehicle accelerating at 1 m/s^2 from 0 to 10 m/s (10 s), then cruising 10 s, then braking to 0: the
    positive work is v^2/2 = 50 J/kg over 200 m, 250 J/(kg km); braking adds nothing."""
    dt = 1e-4
    t = np.arange(0.0, 30.0 + dt / 2, dt)
    a = np.where(t < 10.0, 1.0, np.where(t < 20.0, 0.0, -1.0))
    v = np.concatenate([[0.0], np.cumsum(a[:-1] * dt)])
    w = road.positive_work_per_km(t, v[:, None], a[:, None])
    assert w == pytest.approx(250.0, rel=1e-3)
    assert np.isnan(road.positive_work_per_km(t, np.zeros((t.size, 1)), np.zeros((t.size, 1))))


def test_the_dampening_readings_of_a_uniform_flow():
    """A uniform flow: no spread, no braking, throughput density x speed."""
    t = np.arange(0.0, 200.0 + 1e-9, 0.5)
    n, L, u = 10, 200.0, 8.0
    x = np.mod(u * t[:, None] + np.arange(n)[None, :] * L / n + 0.1, L)
    r = road.dampening(t, x, np.full((t.size, n), u), np.zeros((t.size, n)), L)
    assert r["speed_std"] == 0.0 and r["braking_events_per_vehicle_hour"] == 0.0 and r["mean_speed"] == u
    assert r["throughput_veh_h"] == pytest.approx(n / L * u * 3600.0, rel=0.01)
    assert r["positive_work_j_kg_km"] == 0.0
    assert set(r) == set(road.DAMPENING_READINGS)


# --- av_count (ext15): its template and counts ---------------------------------------------------------------


def av_count(vehicles, **sweep):
    raw = dict(kind="av_count", road=dict(kind="ring", length=88.0),
               model=dict(law="idm", a_max=3.0, b_max=9.0, vehicles=8, D=5.0),
               numerics=dict(dt=DT, duration=40.0), perturbation=dict(vehicle=1, dx=-0.5), vehicles=vehicles,
               sweep=dict(window=10.0, **sweep))
    return config.resolve(raw, "av-count-test")


@pytest.mark.parametrize("vehicles, sweep, message", [
    ([dict(index=1, **FS)], {}, r"^vehicles: an av_count experiment has exactly one \[\[vehicles\]\] table, index = 1 "
                                r"with engage_at > 0"),
    ([dict(index=2, engage_at=20.0, **FS)], {}, r"^vehicles: an av_count experiment"),
    ([dict(index=1, engage_at=20.0, **FS)], dict(counts=[0, 9]), r"^sweep.counts = 9.0: allowed whole numbers from 0 "
                                                                   r"\(none\) to model.vehicles = 8"),
    ([dict(index=1, engage_at=20.0, **FS)], dict(counts=[1, 1]), r"^sweep.counts = \[1.0, 1.0\]: values must differ"),
    ([dict(index=1, engage_at=5.0, **FS)], {}, r"^sweep.window = 10.0 is out of range: allowed <= "
                                               r"vehicles\[0\].engage_at = 5.0 s"),
])
def test_a_bad_av_count_is_refused_in_one_line(vehicles, sweep, message):
    with pytest.raises(ConfigError, match=message):
        av_count(vehicles, **sweep)


def test_av_count_spreads_the_controlled_vehicles_evenly():
    from accplat.kinds import av_count as kind

    assert kind.positions(22, 1) == [1] and kind.positions(22, 2) == [1, 12] and kind.positions(22, 4) == [1, 6, 12, 17]
    exp = av_count([dict(index=1, engage_at=20.0, **FS)])
    placed = kind.placed(exp, 4)
    assert [o.first for o in placed] == [1, 3, 5, 7] and all(o.values == exp.vehicles[0].values for o in placed)
    assert kind.placed(exp, 0) == ()


def test_a_ring_whose_window_does_not_fit_before_t_on_is_refused():
    with pytest.raises(ConfigError, match=r"^sweep.window = 20.0 is out of range: allowed <= the first engage_at = "
                                          r"10.0 s"):
        config.resolve(dict(kind="ring", road=dict(kind="ring", length=88.0),
                            model=dict(law="idm", a_max=3.0, b_max=9.0, vehicles=8, D=5.0),
                            numerics=dict(dt=DT, duration=40.0), perturbation=dict(vehicle=1, dx=-0.5),
                            vehicles=[dict(index=1, engage_at=10.0, **FS)], sweep=dict(every=10, window=20.0)),
                       "t")
