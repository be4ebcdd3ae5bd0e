"""The ring road's behaviour that tests/mutants/mutants.toml's ring mutants showed untested: vehicle 1's recorded
position, the delay line's initial history on a ring, a mixed ring's flow to the last bit, the perturbation of
vehicle N (the ring closes) and its refusal at H = 0, the number of jams read off a wave, a ring map's classes,
and the ext07a / ext08 / ext09 verdicts on doctored tables."""

import dataclasses
import math

import numpy as np
import pytest

from accplat import claims, config, kernel, road, simulate
from accplat.kinds import ring as ring_kind
from accplat.kinds import ring_map

L, N, D = 420.0, 20, 5.0  # Fig. 2's equilibrium on a ring: H_e = L / N - D = 16 m


def ring_exp(model=None, kind="single", sweep=None, **sections):
    raw = dict(kind=kind, road=dict(kind="ring", length=L),
               model=dict(law="davis", vehicles=N, a_max=1.0, D=D, **(model or {})),
               numerics=dict(dt=0.01, duration=60.0), perturbation=dict(vehicle=1, dx=-5.0))
    raw.update(sections)
    if sweep:
        raw["sweep"] = sweep
    return config.resolve(raw, "ring-mutants")


# --- the kernel -------------------------------------------------------------------------------------------------


def test_vehicle_1s_recorded_position_advances_with_its_own_speed():
    """Explicit Euler: x_1(t + dt) = x_1(t) + v_1(t) dt, from x_1 = 0 at t = 0; vehicle 1 (set 5 m back, so
    accelerating) and vehicle N (its predecessor, still at 16 m/s) move differently, so the position tells whose
    speed it integrates. Round the ring: the positions, unwrapped, grow by the integral of v_1."""
    exp = ring_exp(dict(alpha=2.0, k=1.0, h=1.0))
    p = simulate.platoon(exp)
    _, a_lead = simulate.leader(exp)
    tr = simulate.run_trajectory(p, a_lead[:3000], exp.numerics, every=1, D=D)
    dt = exp.numerics.dt
    v1, x1 = tr["v"][:, 0], np.unwrap(tr["x"][:, 0], period=L)
    assert tr["x"][0, 0] == 0.0
    assert np.abs(tr["v"][:, 0] - tr["v"][:, -1]).max() > 0.1  # vehicles 1 and N do move differently
    np.testing.assert_allclose(np.diff(x1), v1[:-1] * dt, rtol=0, atol=1e-9)
    assert x1[-1] == pytest.approx(dt * v1[:-1].sum(), abs=1e-6) and x1[-1] > L  # once round the ring and more
    np.testing.assert_allclose(tr["x_lead"], x1, rtol=0, atol=1e-9)


def _delayed(dx):
    """A ring of delayed, lagged Davis vehicles whose delay lines start from the initial command."""
    return ring_exp(dict(alpha=2.0, k=1.0, h=1.0, model="general", tau=0.1, td=0.1),
                    numerics=dict(dt=0.01, duration=60.0, delay_history="initial"),
                    perturbation=dict(vehicle=1, dx=dx))


def test_an_unperturbed_ring_with_the_initial_history_stays_in_its_uniform_flow():
    """delay_history = initial fills each delay line with the command of the initial state. In the uniform flow
    (H = 16 m, v = 16 m/s, h = 1) every vehicle, vehicle 1 behind vehicle N included, commands
    alpha (H/h - v) + k (v_N - v) = 0: nothing moves, in both time loops (the trajectory and a full batch of lanes)."""
    exp = _delayed(0.0)
    p = simulate.platoon(exp)
    assert np.all(p.H0 == 16.0) and np.all(p.v0 == 16.0)
    _, a_lead = simulate.leader(exp)
    tr = simulate.run_trajectory(p, a_lead, exp.numerics, every=100, D=D)
    assert np.abs(tr["H"] - 16.0).max() < 1e-9 and np.abs(tr["v"] - 16.0).max() < 1e-9
    batch = simulate.run_batch([p] * kernel.LANES, a_lead, exp.numerics)
    assert np.abs(batch["final_headway"] - 16.0).max() < 1e-9 and np.abs(batch["final_speed"] - 16.0).max() < 1e-9
    assert np.abs(batch["min_headway"] - 16.0).max() < 1e-9


def test_a_perturbed_ring_with_the_initial_history_is_the_same_in_both_time_loops():
    """Vehicle 1 set 3 m back with delay_history = initial: the lanes give the scalar loop's numbers bit for bit."""
    exp = _delayed(-3.0)
    p = simulate.platoon(exp)
    _, a_lead = simulate.leader(exp)
    tr = simulate.run_trajectory(p, a_lead, exp.numerics, every=1000, D=D)
    batch = simulate.run_batch([p] * kernel.LANES, a_lead, exp.numerics)
    assert np.array_equal(batch["final_headway"][0], tr["final_headway"])
    assert np.array_equal(batch["min_headway"][0], tr["min_headway"])


# --- accplat.road ------------------------------------------------------------------------------------------------


def test_a_mixed_ring_whose_vehicles_share_the_equilibrium_flows_as_the_uniform_one():
    """Davis vehicles differing only in alpha and k all keep H = h v, so the mixed ring's flow is the uniform one:
    sum_n h v = L - N D gives v = 16 m/s exactly (h = 1), a representable number the bisection to the last bit must
    find, and every headway 16 m."""
    base = dataclasses.replace(config.Model(), h=1.0)
    models = [dataclasses.replace(base, alpha=0.5 + 0.1 * n, k=0.05 * n) for n in range(N)]
    H, v = road.ring_flow(models, L, D)
    Hu, vu = road.ring_flow([base] * N, L, D)
    assert np.all(vu == 16.0) and np.all(Hu == 16.0)
    assert np.all(v == 16.0) and np.all(H == 16.0)
    models = [base] * 10 + [dataclasses.replace(base, alpha=2.0)] * 10
    assert np.all(road.ring_flow(models, L, D)[1] == 16.0)


@pytest.mark.parametrize("dx", [-3.0, 2.5])
def test_moving_vehicle_n_changes_vehicle_1s_headway(dx):
    """Vehicle N moved dx forward: its own headway shrinks by dx and its follower's, vehicle 1's (the ring
    closes), grows by dx; the headways still fill the ring, and no other headway moves."""
    H, v = road.ring_flow([config.Model()] * N, L, D)
    H2, v2 = road.perturb_ring(H, v, N, dx, 0.0)
    assert H2[-1] == H[-1] - dx and H2[0] == H[0] + dx
    assert np.array_equal(H2[1:-1], H[1:-1]) and np.array_equal(v2, v)
    assert H2.sum() + N * D == pytest.approx(L, abs=1e-9)
    exp = ring_exp(perturbation=dict(vehicle=N, dx=dx))  # the same through config
    p = simulate.platoon(exp)
    assert p.H0[-1] == 16.0 - dx and p.H0[0] == 16.0 + dx and p.H0.sum() + N * D == pytest.approx(L)


@pytest.mark.parametrize("vehicle", [1, 7, N])
@pytest.mark.parametrize("dx", [16.0, -16.0])
def test_a_perturbation_leaving_two_vehicles_bumper_to_bumper_is_refused(vehicle, dx):
    """H = 0 is a collision (the kernel's H <= threshold, 0): moving a vehicle by exactly its headway onto the one
    ahead (dx = H_e) or by its follower's back onto that one (dx = -H_e) is refused in one line; just short of it
    is allowed."""
    with pytest.raises(config.ConfigError) as err:
        ring_exp(perturbation=dict(vehicle=vehicle, dx=dx))
    assert "perturbation.dx" in str(err.value) and "\n" not in str(err.value)
    H, v = road.ring_flow([config.Model()] * N, L, D)
    with pytest.raises(config.ConfigError):
        road.perturb_ring(H, v, vehicle, dx, 0.0)
    H2, _ = road.perturb_ring(H, v, vehicle, 0.999 * dx, 0.0)
    assert H2.min() > 0.0


# --- accplat.kinds.ring: readings ----------------------------------------------------------------------------------


@pytest.mark.parametrize("k", [1, 2])
def test_the_readings_count_the_jams_of_a_made_up_wave(k):
    """k jams of speed c = -5 m/s on a 300 m ring through 15 vehicles (mean speed about 8 m/s): a vehicle meets one
    jam every L / (k (v_mean - c)) seconds, so the readings give k jams, the wave's speed and a backward wave."""
    length, n, c, vbar, dt = 300.0, 15, -5.0, 8.0, 0.2
    exp = config.resolve(dict(kind="ring", road=dict(kind="ring", length=length),
                              model=dict(law="davis", vehicles=n, D=D), numerics=dict(dt=dt, duration=400.0),
                              perturbation=dict(vehicle=1, dx=-1.0),
                              sweep=dict(every=1, window=300.0, jam_speed_spread=1.0, stop_speed=1.0)), "jams")
    t = np.arange(0.0, 400.0, dt)
    x = np.empty((t.size, n))
    v = np.empty((t.size, n))
    x[0] = -np.arange(n) * length / n
    for i in range(t.size):
        v[i] = vbar - 7.5 * np.cos(2 * np.pi * k * (x[i] - c * t[i]) / length)
        if i + 1 < t.size:
            x[i + 1] = x[i] + v[i] * dt
    H = (np.roll(x, 1, axis=1) - x) % length - D  # vehicle 1 behind vehicle N
    out = ring_kind.readings(exp, dict(t=t, x=np.mod(x, length), v=v, H=H, collided=False))
    assert out["jam"] and out["wave_speed_kmh"] == pytest.approx(c * 3.6, rel=0.05)
    assert out["jams"] == pytest.approx(k, rel=0.05)
    assert out["period_s"] == pytest.approx(length / (k * (v[t >= t[-1] - 300.0, 0].mean() - c)), rel=0.05)


# --- accplat.kinds.ring_map: the classes --------------------------------------------------------------------------


@pytest.fixture(scope="module")
def small_map():
    """A ring map of 10 Davis vehicles (h = 1, a_max = 10: no clip acts on the 0.5 m disturbance) over alpha at
    k = 0.5, 120 s: from slowly growing (alpha + 2k < 2/h) to quickly decaying cells."""
    exp = config.resolve(dict(kind="ring_map", road=dict(kind="ring", length=210.0),
                              model=dict(law="davis", vehicles=10, h=1.0, k=0.5, a_max=10.0, D=D),
                              numerics=dict(dt=0.01, duration=120.0), perturbation=dict(vehicle=1, dx=-0.5),
                              sweep=dict(x="alpha", x_start=0.2, x_stop=3.0, x_num=15)), "small-map")
    table, _ = ring_map.run(exp)
    return exp, table


def test_a_ring_map_cell_decays_when_its_disturbance_falls_to_a_tenth_of_the_initial_one(small_map):
    """The classes (accplat.kinds.ring_map): `decays` where the final disturbance is at most decay_fraction of the
    initial one, else `stop_and_go` (nothing collides here). Among the cells are ones that have fallen below a tenth
    of their start, but not below a tenth of their half-time value: they decay (the fast modes of the start are gone
    by half time, so the half-time disturbance is much smaller than the initial one)."""
    exp, t = small_map
    frac = exp.sweep.decay_fraction
    assert not t["collided"].any()
    assert np.allclose(t["disturbance_initial"], 0.5)
    decays = t["disturbance_end"] <= frac * t["disturbance_initial"]
    assert ((t["outcome"] == "decays") == decays).all()
    assert decays.any() and (~decays).any()
    assert (decays & (t["disturbance_end"] > frac * t["disturbance_half"])).any()


def test_a_ring_maps_measured_growth_is_the_linear_one_where_no_clip_acts(small_map):
    """A 0.5 m disturbance with no clip acting is linear: its measured decay rate over the second half is the
    uniform flow's linear growth rate (continuous time) within 10 %, wherever the rate is at least 0.01 1/s."""
    _, t = small_map
    far = t["linear_growth"] < -0.01
    assert far.sum() >= 5
    np.testing.assert_allclose(t["measured_growth"][far], t["linear_growth"][far], rtol=0.1)


# --- accplat.claims: ext07a, ext08, ext09 on doctored tables --------------------------------------------------------


def verdict(name, table, meta):
    v = claims.verdict(name, config.from_dict(meta["config"]), table, meta)
    return v["holds"], v["evidence"]


def test_ext07_ovm_a_linearly_stable_flow_that_collides_fails(stored):
    """ext07a claims an unstable uniform flow whose wave ends in a collision: a collision from a stable flow (growth
    rate of the opposite sign) is not that finding."""
    t, meta = stored("ext07_ovm")
    assert verdict("ext07_ovm", t, meta)[0] is True
    assert verdict("ext07_ovm", t, {**meta, "linear_growth": -abs(meta["linear_growth"])})[0] is False


def test_ext08_the_wave_dying_out_in_only_80_percent_of_the_stable_cells_fails(stored):
    """ext08 claims the wave dies out in at least 90 % of the linearly stable cells: with a fifth of them turned
    into stop-and-go cycles, it fails."""
    t, meta = stored("ext08")
    assert verdict("ext08", t, meta)[0] is True
    stable = t.index[(t["linear_growth"] < 0) & (t["outcome"] == "decays")]
    assert len(stable) >= 10
    t.loc[stable[: math.ceil(0.2 * len(stable))], "outcome"] = "stop_and_go"
    assert verdict("ext08", t, meta)[0] is False


def test_ext09_a_stable_cell_holding_a_stop_and_go_cycle_fails(stored):
    """ext09 claims every linearly stable cell recovers: one stable cell left in a stop-and-go cycle (no
    collision) is a counterexample."""
    t, meta = stored("ext09")
    assert verdict("ext09", t, meta)[0] is True
    t.loc[t.index[t["linear_growth"] < 0][0], "outcome"] = "stop_and_go"
    assert verdict("ext09", t, meta)[0] is False
