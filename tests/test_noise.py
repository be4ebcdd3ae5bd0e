"""The noise and the lossy link beyond their statistics (tests/test_noise_theory.py): what must be bit for bit,
what must differ, the ensembles' numbers, and bad input."""

import dataclasses
import json
import subprocess
import sys

import numba
import numpy as np
import pytest

from accplat import config, ensemble, simulate
from accplat.kinds import KINDS

CACC = dict(kind="single", model=dict(law="cacc", vehicles=6, kappa=1.0, theta=0.1),
            leader=dict(profile="square-wave", v0=16.0), numerics=dict(duration=60.0))


def batch(raw, members=8, **sections):
    """Final speeds and headways, collisions, of `members` members of the config with `sections` merged in."""
    exp = config.resolve({**raw, **sections}, "noise")
    _, a_lead = simulate.leader(exp)
    out = simulate.run_batch([simulate.platoon(exp, member=m) for m in range(members)], a_lead, exp.numerics)
    traj = simulate.run_trajectory(simulate.platoon(exp), a_lead, exp.numerics, every=7)  # member 0's series
    out.update({k: traj[k] for k in ("H", "v", "a")})
    return out


def same(a, b):
    keys = ("final_speed", "final_headway", "min_headway", "peak_abs_a", "H", "v", "a")
    return all(np.array_equal(a[k], b[k], equal_nan=True) for k in keys)


def test_a_link_that_loses_nothing_is_cacc_bit_for_bit():
    """loss 1e-300 switches the link model on (every message drawn for), yet no uniform in (0, 1) is below it."""
    plain = batch(CACC)
    assert same(batch(CACC, comm=dict(loss=1e-300)), plain)
    assert same(batch(CACC, comm=dict(loss=1e-300, on_loss="degrade", burst=3.0)), plain)


def test_a_dead_link_that_degrades_is_kappa_0_bit_for_bit():
    dead = batch(CACC, comm=dict(loss=1.0, on_loss="degrade"))
    acc = batch({**CACC, "model": {**CACC["model"], "kappa": 0.0}})
    assert same(dead, acc)
    assert not same(dead, batch(CACC))


def test_losses_hold_and_degrade_and_the_beacon_change_the_numbers():
    plain = batch(CACC)
    hold, degrade = batch(CACC, comm=dict(loss=0.5)), batch(CACC, comm=dict(loss=0.5, on_loss="degrade"))
    slow = batch(CACC, comm=dict(beacon=0.5))
    assert not same(hold, plain) and not same(degrade, plain) and not same(hold, degrade) and not same(slow, plain)


def test_no_noise_is_the_deterministic_run_whatever_the_seed():
    raw = dict(kind="single", model=dict(vehicles=5), numerics=dict(duration=60.0))
    assert same(batch(raw), batch(raw, noise=dict(seed=123)))
    assert np.ptp(batch(raw)["final_speed"], axis=0).max() == 0.0  # every member the same


def test_members_and_seeds_differ_and_repeat():
    raw = dict(kind="single", model=dict(vehicles=5), numerics=dict(duration=60.0), noise=dict(seed=1, sigma_a=0.2))
    a, b = batch(raw), batch(raw)
    assert same(a, b)
    assert np.unique(a["final_speed"][:, 0]).size == 8  # 8 members, 8 different noises
    other = batch({**raw, "noise": dict(seed=2, sigma_a=0.2)})
    assert not np.array_equal(other["final_speed"], a["final_speed"])


def test_one_noisy_vehicle_among_clean_ones():
    """[[vehicles]] noise: only vehicle 3 is noisy; the vehicles ahead of it run as without noise, bit for bit."""
    raw = dict(kind="single", model=dict(vehicles=5), numerics=dict(duration=60.0),
               leader=dict(profile="square-wave", v0=16.0))
    noisy = batch({**raw, "vehicles": [dict(index=3, sigma_a=0.3, sigma_headway=0.5, tau_c=1.0)]})
    clean = batch(raw)
    assert np.array_equal(noisy["v"][:, :2], clean["v"][:, :2])
    assert not np.array_equal(noisy["v"][:, 2], clean["v"][:, 2])


def test_the_same_numbers_on_one_and_two_threads():
    raw = dict(kind="collision_map", model=dict(vehicles=4), numerics=dict(duration=40.0),
               noise=dict(seed=3, sigma_a=0.3, sigma_headway=0.3, tau_c=0.3),
               sweep=dict(x_num=5, y_num=4, members=20))
    exp = config.resolve(raw, "threads")
    before = numba.get_num_threads()
    try:
        numba.set_num_threads(1)
        one, _ = KINDS["collision_map"].run(exp)
        numba.set_num_threads(min(2, numba.config.NUMBA_NUM_THREADS))
        two, _ = KINDS["collision_map"].run(exp)
    finally:
        numba.set_num_threads(before)
    assert one.equals(two)
    p = one["collision_probability"]
    assert ((one["collision_probability_low"] <= p) & (p <= one["collision_probability_high"])).all()


def _wilson_by_root(k, n, z=ensemble.Z_95):
    """The score interval as the roots of (k - n p)^2 = z^2 n p (1 - p) on either side of a point inside it (where
    the left side is the smaller), by bisection: an independent computation of ensemble.wilson's closed form. At
    k = 0 (k = n) the lower (upper) end is 0 (1)."""
    f = lambda p: (k - n * p) ** 2 - z * z * n * p * (1 - p)  # noqa: E731
    inside = k / n if 0 < k < n else (1e-9 if k == 0 else 1 - 1e-9)

    def towards(end):
        a, b = inside, end
        for _ in range(200):
            m = (a + b) / 2
            a, b = (m, b) if f(m) < 0 else (a, m)
        return (a + b) / 2
    return (0.0 if k == 0 else towards(0.0)), (1.0 if k == n else towards(1.0))


@pytest.mark.parametrize("k,n", [(0, 10), (0, 12), (12, 12), (1, 10), (5, 10), (10, 10), (3, 200), (81, 263)])
def test_wilson_interval(k, n):
    low, high = ensemble.wilson(k, n)
    ref_low, ref_high = _wilson_by_root(k, n)
    assert low == pytest.approx(ref_low, abs=1e-12) and high == pytest.approx(ref_high, abs=1e-12)
    assert (low == 0.0) == (k == 0) and (high == 1.0) == (k == n)  # exactly the ends, and only there
    if (k, n) == (0, 10):  # the textbook value: 0 of 10 gives [0, 0.2775]
        assert round(float(high), 4) == 0.2775


def test_wilson_interval_covers_at_its_level():
    """Over 4000 binomial samples of n = 40 at p = 0.3 the 95 % interval covers p in 95 % of them, within the
    coverage's own sampling error (Wilson's actual coverage at n = 40 is near, not exactly, 95 %: 4 SE + 1.5 %)."""
    rng = np.random.default_rng(11)
    k = rng.binomial(40, 0.3, 4000)
    low, high = ensemble.wilson(k, np.full(k.shape, 40))
    cover = ((low <= 0.3) & (0.3 <= high)).mean()
    assert abs(cover - 0.95) < 4 * np.sqrt(0.95 * 0.05 / 4000) + 0.015


def test_quantile_columns_drop_members_without_a_value():
    values = np.array([[1.0, 2.0, 3.0, np.nan], [np.nan] * 4])
    q = ensemble.quantile_columns("b", values)
    assert q["b_q50"][0] == 2.0 and np.isnan(q["b_q50"][1]) and q["b_q05"][0] == pytest.approx(1.1)


BAD = [
    ({"noise": {"sigma_a": -0.1}}, "noise.sigma_a = -0.1 is out of range"),
    ({"noise": {"tau_c": -1.0}}, "noise.tau_c = -1.0 is out of range"),
    ({"noise": {"sigma_headway": -0.3}}, "noise.sigma_headway = -0.3 is out of range"),
    ({"noise": {"seed": -1}}, "noise.seed = -1 is out of range"),
    ({"comm": {"loss": 1.5}}, "comm.loss = 1.5 is out of range"),
    ({"comm": {"burst": 0.5}}, "comm.burst = 0.5 is out of range"),
    ({"comm": {"beacon": 0.015}}, "comm.beacon = 0.015: must be a multiple of numerics.dt"),
    ({"vehicles": [{"index": 2, "sigma_a": -1.0}]}, "vehicles[0].sigma_a = -1.0 is out of range"),
]


@pytest.mark.parametrize("change,message", BAD, ids=[m.split(" ")[0] for _, m in BAD])
def test_bad_noise_is_one_line_naming_the_field(change, message):
    raw = {**CACC, **{k: {**CACC.get(k, {}), **v} if isinstance(v, dict) else v for k, v in change.items()}}
    with pytest.raises(config.ConfigError) as e:
        config.resolve(raw, "bad")
    assert str(e.value).startswith(message) and "\n" not in str(e.value), str(e.value)


def test_a_link_for_a_law_without_feed_forward_is_refused():
    raw = dict(kind="single", model=dict(law="idm", vehicles=3), comm=dict(loss=0.2))
    with pytest.raises(config.ConfigError, match=r"^comm: law 'idm' reads no message from its predecessor; \[comm\] "
                                                 r"applies to the laws with feed-forward \(cacc\)"):
        config.resolve(raw, "bad")


def test_members_need_noise_and_a_sane_count():
    raw = dict(kind="collision_map", model=dict(vehicles=4), sweep=dict(x_num=3, y_num=3, members=5))
    with pytest.raises(config.ConfigError, match=r"^sweep.members = 5: the experiment has no noise"):
        config.resolve(raw, "m")
    with pytest.raises(config.ConfigError, match=r"^sweep.members = 0 is out of range"):
        config.resolve({**raw, "sweep": dict(members=0)}, "m")


def cli(*args):
    return subprocess.run([sys.executable, "-c", "from accplat.cli import main; main()", *args], capture_output=True,
                          text=True, timeout=300)


def test_cli_bad_input_exits_2_with_one_line(tmp_path):
    r = cli("--results-dir", str(tmp_path), "run", "ext10", "--set", "noise.sigma_a=-1")
    assert r.returncode == 2 and r.stderr.strip().count("\n") == 0 and "noise.sigma_a = -1.0 is out of range" in \
        r.stderr, r.stderr
    r = cli("--results-dir", str(tmp_path), "run", "ext10", "--set", "sweep.members=1000000")
    assert r.returncode == 2 and "sweep.members = 1000000 is out of range" in r.stderr, r.stderr
    r = cli("--results-dir", str(tmp_path), "run", "ext10", "--set", "sweep.members=5000")  # above the work limit
    assert r.returncode == 2 and "exceeds the limit" in r.stderr and r.stderr.strip().count("\n") == 0, r.stderr
    r = cli("simulate", "--members", "4", "--json")  # no noise: every member the same run
    assert r.returncode == 2 and "members = 4: the experiment has no noise" in r.stderr, r.stderr
    assert not list(tmp_path.rglob("*.parquet"))


def test_cli_simulate_members_and_oscillations():
    r = cli("simulate", "--vehicles", "4", "--duration", "60", "--members", "16", "--json",
            "--set", "noise.sigma_headway=2.0", "--set", "noise.tau_c=1.0", "--alpha", "2.5", "--k", "0.2")
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert out["members"] == 16
    assert out["collision_probability_low"] <= out["collision_probability"] <= out["collision_probability_high"]
    assert len(out["speed_std_per_vehicle"]) == 4 and len(out["headway_std_per_vehicle"]) == 4
    assert min(out["speed_std_per_vehicle"]) > 0  # the square-wave leader and the noise keep everyone moving


def test_members_of_one_config_share_the_cells_noise():
    """Common random numbers: the same member in two cells of a sweep sees the same noise, so a tiny change of a
    parameter changes its numbers a little, where another member's differ by the noise's own size."""
    raw = dict(kind="single", model=dict(vehicles=4), leader=dict(profile="steady"), numerics=dict(duration=100.0),
               noise=dict(seed=9, sigma_a=0.3))
    exp = config.resolve(raw, "crn")
    _, a_lead = simulate.leader(exp)
    near = dataclasses.replace(exp.model, alpha=exp.model.alpha * (1 + 1e-9))
    ps = [simulate.platoon(exp, member=0), simulate.platoon(exp, near, member=0), simulate.platoon(exp, member=1)]
    v = simulate.run_batch(ps, a_lead, exp.numerics)["final_speed"] - 16.0
    assert np.abs(v[0] - v[1]).max() < 1e-6 * np.abs(v[0]).max() < np.abs(v[0] - v[2]).max()


def test_api_simulate_members_table_and_the_clis_numbers():
    import accplat

    args = ("--vehicles", "4", "--duration", "60", "--members", "12", "--json", "--set", "noise.sigma_headway=2.0",
            "--set", "noise.tau_c=1.0", "--alpha", "2.5", "--k", "0.2")
    t = accplat.api.simulate(vehicles=4, duration=60, members=12, noise__sigma_headway=2.0, noise__tau_c=1.0,
                             alpha=2.5, k=0.2)
    assert list(t.members["member"]) == list(range(12))
    s = t.summary()
    assert s["collision_probability"] == (t.members["collided"] | t.members["diverged"]).mean()
    out = json.loads(cli("simulate", *args).stdout)
    for key in ("members", "collision_probability", "collision_probability_low", "collision_probability_high",
                "speed_std_per_vehicle", "headway_std_per_vehicle"):
        assert s[key] == out[key], key
    with pytest.raises(config.ConfigError, match="members = 0: allowed an integer >= 1"):
        accplat.api.simulate(members=0)


def test_an_ensembles_recording_shows_members_and_the_speed_band(tmp_path):
    from accplat import experiments, recording

    raw = dict(kind="oscillation_growth", model=dict(law="idm", vehicles=4, a_max=3.0, b_max=9.0),
               leader=dict(profile="steady", v0=13.9), numerics=dict(duration=60.0), noise=dict(sigma_a=0.3),
               sweep=dict(members=30))
    exp = config.resolve(raw, "band")
    res = experiments.run(exp, tmp_path)
    props = recording.read_properties(res.recording)
    assert [r["label"] for r in props["runs"]] == ["idm", "idm (member 1)", "idm (member 2)"]
    _, low = recording.read_series(res.recording, "runs/idm/velocity_q05")
    _, high = recording.read_series(res.recording, "runs/idm/velocity_q95")
    _, v = recording.read_series(res.recording, "runs/idm/velocity")
    _, v1 = recording.read_series(res.recording, "runs/idm_member_1/velocity")
    assert (low <= high).all() and (low < high)[1:].all()  # members start together, then spread
    assert not np.array_equal(v, v1)
    inside = ((low <= v) & (v <= high))[1:].mean()
    assert 0.75 < inside < 1.0  # member 0 is one of the 30: inside its 5-95 % band most, not all, of the time


@pytest.mark.parametrize("kind,sweep", [
    ("collision_map", dict(x_num=3, y_num=3)),
    ("ring_map", dict(x_num=3, y_num=2)),
    ("collision_boundary", dict(column_num=3, scan_step=0.25, resolution=0.1)),
])
def test_an_ensemble_keeps_the_noiseless_answer_beside_its_members(kind, sweep):
    """With members the kind's own columns are the noiseless experiment's, bit for bit, and the members' columns
    are added: probabilities inside their Wilson intervals, quantiles in order."""
    raw = dict(kind=kind, model=dict(vehicles=5), numerics=dict(duration=60.0), sweep=sweep)
    if kind == "ring_map":
        raw.update(road=dict(kind="ring", length=105.0), perturbation=dict(dx=-0.5))
    clean, _ = KINDS[kind].run(config.resolve(raw, "clean"))
    noisy = {**raw, "noise": dict(seed=4, sigma_a=0.3, sigma_headway=0.5, tau_c=0.5),
             "sweep": {**sweep, "members": 12}}
    ens, info = KINDS[kind].run(config.resolve(noisy, "ens"))
    for name in clean:
        assert ens[name].equals(clean[name]), name
    if kind == "collision_boundary":
        q = ens[["boundary_q05", "boundary_q50", "boundary_q95"]].dropna()
        assert (q.diff(axis=1).iloc[:, 1:] >= 0).all().all()
    else:
        p = ens["collision_probability"]
        assert ((ens["collision_probability_low"] <= p) & (p <= ens["collision_probability_high"])).all()
        assert (ens["min_headway_q05"] <= ens["min_headway_q95"]).all()
    assert info["kernel_runs"] == KINDS[kind].planned_runs(config.resolve(noisy, "ens")) or kind == "collision_boundary"


def _shipped_raw(name, **sections):
    """A shipped experiment's TOML data with sections updated (each a dict merged into the file's)."""
    import tomllib
    from pathlib import Path

    raw = tomllib.loads((Path(__file__).resolve().parents[1] / "experiments" / f"{name}.toml").read_text())
    for key, value in sections.items():
        raw[key] = {**raw.get(key, {}), **value}
    return raw


@pytest.mark.parametrize("name,sweep,quantile", [
    ("fig06", dict(x_num=3, y_num=4), "min_headway_q50"),
    ("fig11", dict(rays=4, scan_points=4, resolution=0.05, variant_tau=[0.0], variant_td=[0.0], variant_xi=[0.0]),
     "r_safe_q50"),
])
def test_stability_map_and_perturbation_region_ensembles(name, sweep, quantile):
    raw = _shipped_raw(name, numerics=dict(duration=60.0), sweep=sweep)
    kind = raw["kind"]
    clean, _ = KINDS[kind].run(config.resolve(raw, "clean"))
    noisy = _shipped_raw(name, numerics=dict(duration=60.0), sweep={**sweep, "members": 6},
                         noise=dict(seed=2, sigma_a=0.2, sigma_headway=0.3, tau_c=0.5))
    ens, info = KINDS[kind].run(config.resolve(noisy, "ens"))
    for column in clean:
        assert ens[column].equals(clean[column]), column
    assert ens[quantile].notna().any() and (ens["members"] == 6).all() and info["members"] == 6
    if kind == "stability_map":
        p = ens["collision_probability"]
        assert ((ens["collision_probability_low"] <= p) & (p <= ens["collision_probability_high"])).all()
        with pytest.raises(config.ConfigError, match="allowed with method = 'grid' only"):
            config.resolve({**noisy, "sweep": {**noisy["sweep"], "method": "adaptive"}}, "adaptive")


@pytest.mark.parametrize("loss,burst", [(0.3, 1.0), (0.3, 4.0), (0.6, 2.0)])
def test_the_links_losses_have_the_chains_rate_and_burst_length(loss, burst):
    """Each lost message read back from the follower's applied acceleration (degrade: it hears 0, so its command
    is Davis's alone; received: Davis's plus kappa times the leader's +-1 m/s^2): the share lost is the stationary
    loss p, and the mean burst is burst / (1 - p) messages (Gilbert-Elliott with P(loss | loss) = 1 - (1 - p)/burst,
    P(loss | received) = p/burst), each within 4 standard errors (the chain's lag-one correlation 1 - 1/burst
    inflates the share's variance by (2 - 1/burst) / (1/burst); bursts are geometric)."""
    from accplat.laws import davis

    raw = dict(kind="single", model=dict(law="cacc", vehicles=1, kappa=1.0, theta=0.0),
               vehicles=[dict(index=1, a_max=20.0, b_max=20.0)], leader=dict(profile="square-wave", v0=16.0),
               numerics=dict(duration=40.0), comm=dict(loss=loss, burst=burst, on_loss="degrade"),
               noise=dict(seed=11))
    exp = config.resolve(raw, "link")
    _, a_lead = simulate.leader(exp)
    m = exp.model
    lost = []
    for member in range(40):
        tr = simulate.run_trajectory(simulate.platoon(exp, member=member), a_lead, exp.numerics, every=1)
        H, v, a, v_lead = tr["H"][:-1, 0], tr["v"][:-1, 0], tr["a"][:-1, 0], tr["v_lead"][:-1]
        own = np.array([davis.command(m.alpha, m.k, 1 / m.h, m.v_max, 0, 0, 0, 0, *x, 0.0) for x in zip(H, v, v_lead)])
        heard = a - own  # kappa = 1
        assert np.all((np.abs(heard) < 1e-9) | (np.abs(np.abs(heard) - 1.0) < 1e-9))
        lost.append(np.abs(heard) < 0.5)
    lost = np.array(lost)
    n = lost.size
    share_se = np.sqrt(loss * (1 - loss) / n * (2 - 1 / burst) / (1 / burst))
    assert abs(lost.mean() - loss) < 4 * share_se, (lost.mean(), loss, share_se)
    bursts = []
    for row in lost:  # lengths of the runs of losses, ignoring those cut by the end of a run
        edges = np.flatnonzero(np.diff(np.r_[0, row.astype(int), 0]))
        starts, ends = edges[::2], edges[1::2]
        keep = ends < row.size
        bursts += list((ends - starts)[keep])
    bursts = np.array(bursts)
    p_bb = 1 - (1 - loss) / burst
    mean, se = 1 / (1 - p_bb), np.sqrt(p_bb) / (1 - p_bb) / np.sqrt(bursts.size)
    assert abs(bursts.mean() - mean) < 4 * se, (bursts.mean(), mean, se)
