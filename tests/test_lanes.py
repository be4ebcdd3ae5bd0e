"""The lanes batch kernel against the scalar one, bit for bit, on random batches (and against the naive platoon)."""

import numpy as np
import pytest

import naive
from accplat import kernel, laws, simulate
from accplat.config import Numerics

# davis's coefficients in the kernel's parameter matrix (accplat.laws.davis.coefficients): alpha, k, 1/h, v_max
ALPHA, K, INV_H, V_MAX = (kernel.PARAM_C0 + j for j in range(4))

N_VEH = 6
FIELDS = ("status", "event_time", "event_vehicle", *simulate.BATCH_FIELDS)  # the kernels' output arguments
COMPARED = ("status", "event_time", "event_vehicle", *simulate.SWEEP_FIELDS)  # what the lanes path computes


def random_batch(rng, R, general=True, huge_gain_share=0.0, bad_start_share=0.0, law_names=("davis",)):
    """R random runs: params (R, N_PARAMS), delay steps (R,) in 0..4, perturbed equilibrium starts; some runs with a
    huge gain, no acceleration limit and a huge speed (they diverge, whether speeds are floored or not), some
    starting with a headway <= 0. Each run's law is drawn from `law_names` with random coefficients (cacc with a
    feed-forward delay of 0 to 3 steps); davis runs draw exactly what they drew before other laws existed."""
    params = np.zeros((R, kernel.N_PARAMS))
    params[:, kernel.PARAM_LAW] = laws.LAW_ID["davis"]
    params[:, ALPHA] = rng.uniform(0.2, 4.0, R)
    params[:, K] = rng.uniform(0.0, 2.0, R)
    h = rng.uniform(0.5, 2.0, R)
    params[:, INV_H] = 1.0 / h
    params[:, kernel.PARAM_A_MAX] = rng.choice([0.5, 1.0, 3.0, np.inf], R)
    params[:, V_MAX] = rng.uniform(15.0, 40.0, R)
    if general:
        params[:, kernel.PARAM_TAU] = rng.choice([0.0, 0.05, 0.3], R)
        params[:, kernel.PARAM_XI] = rng.choice([0.0, 0.5, 0.75], R)
        nd = rng.integers(0, 5, R)
    else:
        params[:, kernel.PARAM_TAU] = params[:, kernel.PARAM_XI] = 0.0
        nd = np.zeros(R, dtype=np.int64)
    huge = rng.random(R) < huge_gain_share
    params[huge, ALPHA] = 500.0
    params[huge, kernel.PARAM_A_MAX] = np.inf
    params[:, kernel.PARAM_B_MAX] = params[:, kernel.PARAM_A_MAX]  # the symmetric limit of the paper
    v0 = rng.uniform(5.0, 25.0, (R, 1)) + rng.normal(0.0, 1.0, (R, N_VEH))
    H0 = h[:, None] * np.minimum(v0, params[:, V_MAX, None]) + rng.normal(0.0, 2.0, (R, N_VEH))
    if law_names != ("davis",):
        for r, name in enumerate(rng.choice(law_names, R)):
            params[r] = random_law_row(rng, name, params[r], huge[r])
    H0[rng.random(R) < bad_start_share, rng.integers(0, N_VEH)] = -0.5
    v0[huge, rng.integers(0, N_VEH)] = 1e306  # the huge gain then overflows to inf within a few steps
    a0 = rng.normal(0.0, 0.3, (R, N_VEH))
    v_lead0 = v0[:, 0] + rng.normal(0.0, 1.0, R)
    return params, nd.astype(np.int64), H0, v0, a0, v_lead0


def random_law_row(rng, name, row, huge=False):
    """`row` (a davis row) turned into one of law `name` with random parameters around its defaults."""
    from types import SimpleNamespace

    row = row.copy()
    values = {p.name: p.default for p in laws.LAWS[name].PARAMS}
    values.update(alpha=row[ALPHA], k=row[K], h=1.0 / row[INV_H], v_max=row[V_MAX])
    if name == "cacc":
        values.update(kappa=rng.choice([0.0, 0.5, 1.0]), theta=0.0)
        row[kernel.PARAM_FF_STEPS] = rng.integers(0, 4)
    elif name == "idm":
        values.update(a_idm=rng.uniform(0.5, 2.0), T=rng.uniform(0.8, 2.0), s0=rng.uniform(1.0, 3.0))
        # both of its commands, a product for an integer delta and pow otherwise; picked from a drawn value, so
        # that the random stream (and so every other run of the batch) is as it was before idm had two
        values.update(delta=(1.0, 2.0, 3.0, 4.0, 3.5, 4.25)[int(values["a_idm"] * 1e6) % 6])
    elif name == "ovm":
        values.update(a_ov=rng.uniform(0.5, 3.0))
    elif name == "follower_stopper":
        values.update(U=rng.uniform(5.0, 30.0), t_v=rng.uniform(0.05, 1.0))
    elif name == "pi_saturation":  # a window the 20 s runs fill, so that the running sum drops its oldest speeds
        values.update(W_U=rng.uniform(1.0, 10.0), dx_s0=rng.uniform(2.0, 6.0), t_v=rng.uniform(0.05, 1.0))
    model = SimpleNamespace(law=name, **values)
    row[kernel.PARAM_LAW] = laws.kernel_id(model)
    row[kernel.PARAM_C0:kernel.PARAM_C0 + laws.N_COEF] = laws.coefficient_row(model)
    row[kernel.PARAM_MEAN_STEPS] = round(laws.mean_window(model) / 0.01)
    if huge:
        row[kernel.PARAM_C0] = 500.0
    return row


def random_leader(rng, steps, dt=0.01):
    """Piecewise-constant accelerations in [-3, 1] m/s^2: hard braking (to a stop, where the floor matters)."""
    a = np.empty(steps)
    i = 0
    while i < steps:
        n = int(rng.integers(50, 800))
        a[i:i + n] = rng.choice([-3.0, -1.0, 0.0, 1.0])
        i += n
    return a


def per_vehicle(params, nd, H0, v0, a0, v_lead0):
    """The kernel's per-vehicle layout of a batch: params (R, N_PARAMS) -> (R, N_VEH, N_PARAMS), delay steps
    (R,) -> (R, N_VEH); a batch already per vehicle is left as it is."""
    if params.ndim == 2:
        params = np.repeat(params[:, None, :], N_VEH, axis=1)
        nd = np.repeat(np.asarray(nd)[:, None], N_VEH, axis=1)
    return np.ascontiguousarray(params), np.ascontiguousarray(nd, dtype=np.int64), H0, v0, a0, v_lead0


def run(kind, batch, a_lead, dt=0.01, semi=False, floor=True, threshold=0.0, hist=False, stop=False, lanes=None,
        ring=False):
    """All outputs of the scalar kernel (`_run_batch`) or the lanes kernel (`_run_lanes`, every chunk however
    few runs it has) on one batch."""
    params, nd, H0, v0, a0, v_lead0 = per_vehicle(*batch)
    R = H0.shape[0]
    out = [np.full(R, -7, dtype=np.int64), np.full(R, -7.0), np.full(R, -7, dtype=np.int64)] + \
        [np.full((R, N_VEH), -7.0) for _ in simulate.BATCH_FIELDS]
    args = (params, nd, H0, v0, a0, v_lead0, a_lead, dt, semi, floor, threshold, hist, ring, stop)
    if kind == "scalar":
        kernel._run_batch(*args, *out)
    else:
        order, lo, hi = kernel.lane_chunks(params, nd, lanes or kernel.LANES)
        kernel._run_lanes(order, lo, hi, *args, *out)
    return dict(zip(FIELDS, out))


def assert_same(got, want):
    for name in COMPARED:
        assert np.array_equal(got[name], want[name], equal_nan=True), name


OPTIONS = [dict(), dict(semi=True), dict(floor=False), dict(hist=True), dict(threshold=-1e-3),
           dict(threshold=0.5, stop=True), dict(stop=True), dict(semi=True, hist=True, stop=True, floor=False)]


@pytest.mark.parametrize("case", range(len(OPTIONS)),
                         ids=[",".join(f"{k}={v}" for k, v in o.items()) or "defaults" for o in OPTIONS])
@pytest.mark.parametrize("general", [False, True], ids=["simple", "general"])
def test_lanes_match_scalar_bit_for_bit(general, case):
    """Random mixed batches (delays 0-4 steps, lags incl. 0, huge gains that diverge, starts in collision,
    hard braking that makes runs collide at different times): every output is the scalar kernel's, bit for
    bit; R = 75 is not a multiple of LANES, so the last chunk of a group is padded."""
    options = OPTIONS[case]
    rng = np.random.default_rng(10 * case + general)
    batch = random_batch(rng, 75, general=general, huge_gain_share=0.15, bad_start_share=0.05)
    a_lead = random_leader(rng, 2500)
    want = run("scalar", batch, a_lead, **options)
    got = run("lanes", batch, a_lead, **options)
    assert_same(got, want)
    # the batch exercises what it claims to
    assert (want["status"] == kernel.STATUS_DIVERGED).any()
    assert (want["status"] == kernel.STATUS_COLLIDED).any()
    if options.get("floor", True):  # without the floor, vehicles reverse into each other: every run collides
        assert (want["status"] == kernel.STATUS_OK).any()
    if general:
        assert len(np.unique(batch[1])) > 1 and set(kernel.run_mode(batch[0][:, kernel.PARAM_TAU], batch[1])) == {
            kernel.MODE_INSTANT, kernel.MODE_DELAY, kernel.MODE_LAG, kernel.MODE_LAG_NO_DELAY}


@pytest.mark.parametrize("case", [0, 3, 5, 7], ids=lambda c: ",".join(f"{k}={v}" for k, v in OPTIONS[c].items())
                         or "defaults")
def test_lanes_match_scalar_bit_for_bit_for_every_law(case):
    """Random batches of every law (cacc with feed-forward delays of 0-3 steps), general actuator: the lanes path
    gives the scalar kernel's every output, bit for bit."""
    options = OPTIONS[case]
    rng = np.random.default_rng(1000 + case)
    batch = random_batch(rng, 160, general=True, huge_gain_share=0.1, bad_start_share=0.05, law_names=laws.NAMES)
    a_lead = random_leader(rng, 2000)
    want = run("scalar", batch, a_lead, **options)
    assert_same(run("lanes", batch, a_lead, **options), want)
    assert set(batch[0][:, kernel.PARAM_LAW].astype(int)) == set(laws.KERNEL_ID.values())  # every command
    assert (batch[0][:, kernel.PARAM_FF_STEPS] > 0).any()
    assert (want["status"] == kernel.STATUS_COLLIDED).any()
    if options.get("floor", True):  # without the floor, vehicles reverse into each other: every run may collide
        assert (want["status"] == kernel.STATUS_OK).any()


def with_noise(rng, params, share=0.7, dt=0.01):
    """A copy of a batch's params with the noise columns (accplat.simulate.noise_columns) drawn for a `share` of the
    runs: seed, member, acceleration noise, sensing errors (white and correlated), and for the runs of a law with
    feed-forward a lossy link (beacon of 1-3 steps, hold or degrade, independent or bursty losses)."""
    params = params.copy()
    R = params.shape[0]
    on = rng.random(R) < share
    params[:, kernel.PARAM_SEED] = rng.integers(0, 2**40, R)
    params[:, kernel.PARAM_MEMBER] = rng.integers(0, 1000, R)
    params[on, kernel.PARAM_Q_A] = rng.choice([0.0, 0.1, 0.5], on.sum()) * np.sqrt(dt)
    rho = np.where(rng.random(R) < 0.5, 0.0, np.exp(-dt / 0.5))
    sigma_h, sigma_dv = rng.choice([0.0, 0.3], R) * on, rng.choice([0.0, 0.2], R) * on
    params[:, kernel.PARAM_RHO] = rho
    params[:, kernel.PARAM_SIGMA_H], params[:, kernel.PARAM_Q_H] = sigma_h, sigma_h * np.sqrt(1 - rho**2)
    params[:, kernel.PARAM_SIGMA_DV], params[:, kernel.PARAM_Q_DV] = sigma_dv, sigma_dv * np.sqrt(1 - rho**2)
    link = on & (params[:, kernel.PARAM_LAW] == laws.KERNEL_ID[("cacc", "command")])
    loss, burst = rng.choice([0.0, 0.3, 0.8, 1.0], R), rng.choice([1.0, 4.0], R)
    params[link, kernel.PARAM_BEACON] = rng.integers(1, 4, link.sum())
    params[link, kernel.PARAM_DEGRADE] = rng.integers(0, 2, link.sum())
    params[:, kernel.PARAM_LOSS] = loss
    params[:, kernel.PARAM_LOSS_BB], params[:, kernel.PARAM_LOSS_GB] = 1 - (1 - loss) / burst, loss / burst
    return params


@pytest.mark.parametrize("case", [0, 1, 3, 5], ids=lambda c: ",".join(f"{k}={v}" for k, v in OPTIONS[c].items())
                         or "defaults")
def test_lanes_match_scalar_bit_for_bit_with_noise(case):
    """Random batches of every law with acceleration noise, sensing errors and lossy links on most runs (each
    from its own seed and member): the lanes path draws the scalar loop's random numbers and gives its every
    output, bit for bit."""
    options = OPTIONS[case]
    rng = np.random.default_rng(2000 + case)
    params, *rest = random_batch(rng, 160, general=True, huge_gain_share=0.05, bad_start_share=0.02,
                                 law_names=laws.NAMES)
    batch = (with_noise(rng, params), *rest)
    a_lead = random_leader(rng, 2000)
    want = run("scalar", batch, a_lead, **options)
    assert_same(run("lanes", batch, a_lead, **options), want)
    quiet = run("scalar", (params, *rest), a_lead, **options)  # the noise changes the numbers where it is on
    assert not np.array_equal(quiet["min_headway"], want["min_headway"], equal_nan=True)
    assert (batch[0][:, kernel.PARAM_BEACON] > 0).any() and (batch[0][:, kernel.PARAM_Q_A] > 0).any()


def test_stop_at_collision_freezes_only_the_collided_lanes():
    """With stop_at_collision, runs that collide early stop (their summaries final at the collision) while
    their neighbours in the same chunk run on to the end; the outputs are the scalar kernel's."""
    rng = np.random.default_rng(7)
    batch = random_batch(rng, kernel.LANES, general=False)
    a_lead = random_leader(rng, 3000)
    want = run("scalar", batch, a_lead, stop=True, threshold=2.0)
    got = run("lanes", batch, a_lead, stop=True, threshold=2.0)
    assert_same(got, want)
    collided = want["status"] == kernel.STATUS_COLLIDED
    assert 0 < collided.sum() < kernel.LANES
    free = run("scalar", batch, a_lead, stop=False, threshold=2.0)
    # a stopped run's final state is its state at the collision, not at the end
    assert not np.array_equal(free["final_speed"][collided], want["final_speed"][collided])


@pytest.mark.parametrize("R", [1, 2, 31, 33, 64, 65])
@pytest.mark.parametrize("lanes", [kernel.LANES, 5])
def test_batch_sizes_and_chunk_sizes(R, lanes):
    """Batches of 1 and around multiples of the chunk, and chunks of fewer runs than LANES."""
    rng = np.random.default_rng(R * 100 + lanes)
    batch = random_batch(rng, R, general=True, huge_gain_share=0.05)
    a_lead = random_leader(rng, 1500)
    assert_same(run("lanes", batch, a_lead, lanes=lanes, stop=True), run("scalar", batch, a_lead, stop=True))


def test_lane_chunks_group_by_delay_branch_law_and_feedforward():
    tau = np.array([0.0, 0.3, 0.0, 0.3, 0.0, 0.0, 0.3, 0.0, 0.0])
    nd = np.array([0, 0, 2, 2, 0, 2, 0, 0, 0])
    law = np.array([1, 1, 1, 1, 1, 1, 1, 2, 0])
    ff = np.array([0, 0, 0, 0, 0, 0, 0, 0, 3])
    params = np.zeros((9, kernel.N_PARAMS))
    params[:, kernel.PARAM_TAU], params[:, kernel.PARAM_LAW], params[:, kernel.PARAM_FF_STEPS] = tau, law, ff
    order, lo, hi = kernel.lane_chunks(params, nd, lanes=2)
    chunks = [order[a:b].tolist() for a, b in zip(lo, hi)]
    assert sorted(sum(chunks, [])) == list(range(9))
    for c in chunks:
        assert len({(nd[r], kernel.run_mode(tau[r], nd[r]).item(), law[r], ff[r]) for r in c}) == 1
        assert 1 <= len(c) <= 2
    assert [0, 4] in chunks and [1, 6] in chunks and [2, 5] in chunks and [3] in chunks
    assert [7] in chunks and [8] in chunks


def test_run_batch_takes_the_lanes_path_and_gives_the_scalar_numbers(monkeypatch):
    """simulate.run_batch sends full chunks through the lanes kernel (its numbers are the scalar kernel's)."""
    rng = np.random.default_rng(3)
    params, nd, H0, v0, a0, v_lead0 = random_batch(rng, 80, general=True)
    plats = [simulate.Platoon(params[r], int(nd[r]), H0[r], v0[r], a0[r], float(v_lead0[r])) for r in range(80)]
    a_lead = random_leader(rng, 1000)
    num = Numerics()
    calls = []
    real = kernel._run_lanes
    monkeypatch.setattr(kernel, "_run_lanes", lambda *a: calls.append(len(a[1])) or real(*a))
    res = simulate.run_batch(plats, a_lead, num, stop_at_collision=True)
    assert sum(calls) > 0
    want = run("scalar", (params, nd, H0, v0, a0, v_lead0), a_lead, dt=num.dt, threshold=num.collision_threshold,
               stop=True)
    for name in ("status", *simulate.SWEEP_FIELDS):
        assert np.array_equal(res[name], want[name], equal_nan=True), name
    assert not set(simulate.BATCH_FIELDS) - set(simulate.SWEEP_FIELDS) & set(res)  # not computed, not returned
    collided = want["status"] == kernel.STATUS_COLLIDED
    assert np.array_equal(res["collision_time"][collided], want["event_time"][collided])
    assert np.isnan(res["collision_time"][~collided]).all()


def test_lanes_final_state_matches_the_naive_platoon():
    """The lanes kernel against the slow position-based reference of tests/naive.py: final headways and speeds
    of a chunk of general-model runs (lags and delays of several lengths)."""
    rng = np.random.default_rng(11)
    R, dt, D = 12, 0.01, 5.0
    params, nd, H0, v0, a0, v_lead0 = random_batch(rng, R, general=True)
    params[:, kernel.PARAM_A_MAX] = params[:, kernel.PARAM_B_MAX] = 1.0
    H0 = np.abs(H0) + 5.0  # no collisions: the naive platoon knows nothing of them
    a0[:] = 0.0
    a_lead = random_leader(rng, 1500) / 3.0
    got = run("lanes", (params, nd, H0, v0, a0, v_lead0), a_lead, dt=dt, threshold=-np.inf)
    for r in range(R):
        p = params[r]
        x0 = -np.cumsum(H0[r] + D)
        H, v, _ = naive.simulate(p[ALPHA], p[K], 1.0 / p[INV_H], p[kernel.PARAM_A_MAX],
                                 p[V_MAX], p[kernel.PARAM_TAU], int(nd[r]), p[kernel.PARAM_XI],
                                 list(x0), list(v0[r]), list(a0[r]), 0.0, v_lead0[r], list(a_lead), dt, D=D)
        np.testing.assert_allclose(got["final_headway"][r], H[-1], atol=1e-8)
        np.testing.assert_allclose(got["final_speed"][r], v[-1], atol=1e-9)
        np.testing.assert_allclose(got["min_headway"][r], np.min(H, axis=0), atol=1e-8)


def test_trajectory_reports_what_the_batch_reports():
    """run_trajectory's status, collision and per-vehicle summaries are run_batch's for the same run."""
    rng = np.random.default_rng(5)
    params, nd, H0, v0, a0, v_lead0 = random_batch(rng, 6, general=True)
    a_lead = random_leader(rng, 2000) / 3.0
    num = Numerics(collision_threshold=0.0)
    plats = [simulate.Platoon(params[r], int(nd[r]), H0[r], v0[r], a0[r], float(v_lead0[r])) for r in range(6)]
    batch = simulate.run_batch(plats, a_lead, num)
    assert batch["collided"].any() and not batch["collided"].all()
    for r, p in enumerate(plats):
        tr = simulate.run_trajectory(p, a_lead, num, every=7)
        for key in ("status", "collided", "diverged", "collision_time", "collision_vehicle", *simulate.SWEEP_FIELDS):
            assert np.array_equal(tr[key], batch[key][r], equal_nan=True), key


@pytest.mark.parametrize("kind", ["scalar", "lanes"])
def test_one_thread_and_two_give_the_same_bits(kind):
    """Runs and chunks are spread over threads (kernel._in_threads): one thread and two give every output bit for
    bit, diverged lanes (handed back to the scalar loop) included."""
    import numba

    rng = np.random.default_rng(21)
    batch = random_batch(rng, 150, general=True, huge_gain_share=0.15, bad_start_share=0.05)
    a_lead = random_leader(rng, 1500)
    previous = numba.get_num_threads()
    try:
        numba.set_num_threads(1)
        one = run(kind, batch, a_lead, stop=True)
        numba.set_num_threads(min(2, numba.config.NUMBA_NUM_THREADS))
        two = run(kind, batch, a_lead, stop=True)
    finally:
        numba.set_num_threads(previous)
    assert_same(two, one)
    assert (one["status"] == kernel.STATUS_DIVERGED).any()
    assert not (one["status"] == kernel.STATUS_RERUN).any()


def test_threads_run_side_by_side_and_pass_on_a_failure(monkeypatch):
    """_in_threads runs its work on numba.get_num_threads() threads at once: the first two items meet at a
    barrier, which only two threads running together can pass (it is broken, and the test fails, otherwise);
    an exception in one item reaches the caller."""
    import threading

    monkeypatch.setattr(kernel.numba, "get_num_threads", lambda: 2)
    barrier = threading.Barrier(2, timeout=60)
    seen = set()

    def work(j):
        if j < 2:
            barrier.wait()
        seen.add(j)

    kernel._in_threads(work, 6)
    assert seen == set(range(6))

    def failing(j):
        if j == 3:
            raise ValueError("item 3")

    with pytest.raises(ValueError, match="item 3"):
        kernel._in_threads(failing, 6)
