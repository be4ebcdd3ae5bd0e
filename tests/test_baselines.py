"""The hand-written NumPy and pure-Python platoons (accplat.baselines) against the kernel; the benchmark's output."""

import json

import numpy as np
import pytest

from accplat import baselines, bench, config, laws, simulate
from accplat.config import Perturbation

MODELS = {
    "simple": dict(model="simple", alpha=2.0, k=1.0),
    "simple-weak": dict(model="simple", alpha=0.8, k=0.4),  # string unstable: collides, speed floor in play
    "general": dict(model="general", alpha=2.0, k=1.0, tau=0.3, td=0.3, xi=0.75),
    "general-delay-only": dict(model="general", alpha=2.0, k=1.0, tau=0.0, td=0.2, xi=0.5),
    "general-lag-only": dict(model="general", alpha=2.0, k=1.0, tau=0.5, td=0.0, xi=0.25),
    "general-xi-only": dict(model="general", alpha=3.0, k=0.2, xi=0.5),
}
LEADERS = [dict(profile="square-wave", v0=16.0), dict(profile="brake-to-stop", v0=12.0)]


def experiment(model, leader, order="explicit", duration=8.0, vehicles=5):
    raw = dict(kind="single", model=dict(MODELS[model], vehicles=vehicles), leader=leader,
               numerics=dict(duration=duration, update_order=order), perturbation=dict(dx=1.0, dv=0.5))
    return config.resolve(raw, "t")


def kernel_trajectory(exp):
    _, a_lead = simulate.leader(exp)
    p = simulate.platoon(exp)
    return p, a_lead, simulate.run_trajectory(p, a_lead, exp.numerics)


def close(got, want):
    np.testing.assert_allclose(np.asarray(got, dtype=float), want, rtol=1e-9, atol=1e-9)


@pytest.mark.parametrize("leader", LEADERS, ids=lambda d: d["profile"])
@pytest.mark.parametrize("model", MODELS)
@pytest.mark.parametrize("order", ["explicit", "semi_implicit"])
def test_trajectories_match_kernel(model, leader, order):
    exp = experiment(model, leader, order)
    p, a_lead, tr = kernel_trajectory(exp)
    semi = order == "semi_implicit"
    args = (p.params, p.delay_steps, p.H0, p.v0, p.a0, p.v_lead0)
    nb = baselines.numpy_platoons(*(np.asarray(x)[None] for x in args), a_lead, exp.numerics.dt, record=True,
                                  semi_implicit=semi)
    py = baselines.python_platoon(*args, a_lead, exp.numerics.dt, record=True, semi_implicit=semi)
    for key in ("H", "v", "a"):
        close(nb[f"{key}_t"][:, 0], tr[key])
        close(py[f"{key}_t"], tr[key])
    close(nb["v_lead_t"][:, 0], tr["v_lead"])
    close(py["v_lead_t"], tr["v_lead"])
    # Final states: the recorded last row's H and v (the kinematics of the last step are the same).
    close(nb["H"][0], tr["H"][-1])
    close(py["v"], tr["v"][-1])


@pytest.mark.parametrize("leader", LEADERS, ids=lambda d: d["profile"])
def test_numpy_batch_matches_run_batch_mixed_models(leader):
    """One batch mixing every model branch (and so different delay lengths): final H, v as run_batch's."""
    exps = [experiment(m, leader) for m in MODELS]
    _, a_lead = simulate.leader(exps[0])
    plats = [simulate.platoon(e, perturbation=Perturbation(dx=dx)) for e in exps for dx in (0.0, 0.7)]
    ref = simulate.run_batch(plats, a_lead, exps[0].numerics)
    nb = baselines.numpy_platoons(*bench.stack(plats), a_lead, exps[0].numerics.dt)
    close(nb["H"], ref["final_headway"])
    close(nb["v"], ref["final_speed"])


@pytest.mark.parametrize("model", ["simple", "general"])
def test_python_final_state_matches_run_batch(model):
    exp = experiment(model, LEADERS[0], vehicles=10)
    _, a_lead = simulate.leader(exp)
    p = simulate.platoon(exp)
    ref = simulate.run_batch([p], a_lead, exp.numerics)
    py = baselines.python_platoon(p.params, p.delay_steps, p.H0, p.v0, p.a0, p.v_lead0, a_lead, exp.numerics.dt)
    close(py["H"], ref["final_headway"][0])
    close(py["v"], ref["final_speed"][0])


def test_check_baselines_passes_and_detects_a_mismatch(monkeypatch):
    assert bench.check_baselines(steps=300, n_batch=2) < 1e-9
    real = baselines.python_platoon

    def off_by_a_bit(*args, **kwargs):
        out = real(*args, **kwargs)
        out["v_t"][-1][0] += 1e-6
        return out

    monkeypatch.setattr(baselines, "python_platoon", off_by_a_bit)
    with pytest.raises(RuntimeError, match="baseline mismatch"):
        bench.check_baselines(steps=300, n_batch=2)


@pytest.mark.slow
def test_run_bench_quick_writes_json(tmp_path):
    small = dict(batch=32, batch_steps=300, numpy_one_steps=300, numpy_batch_steps=100, python_steps=100,
                 sumo_steps=100, check_steps=200, check_batch=2, min_time=0.0, single_steps=300, lanes_min_time=0.05)
    result = bench.run_bench(quick=True, repeats=1, results_dir=tmp_path, sizes=small)
    on_disk = json.loads((tmp_path / "bench.json").read_text())
    assert on_disk == result
    assert set(result) == {"kernel", "laws", "noise", "single_run", "baselines", "ratios", "jit", "reproduce",
                           "machine", "notes"}
    assert set(result["noise"]) == set(bench.NOISE_CASES)  # each noise case's rate, spread and cost, against davis
    for row in result["noise"].values():
        assert row["rate"] > 0 and row["cost"] == pytest.approx(result["kernel"]["simple"]["batch_one_core"] /
                                                                row["rate"])
    assert set(result["single_run"]) == set(bench.SINGLE_RUN_LAWS) == set(laws.NAMES) - set(
        n for n in laws.NAMES if hasattr(laws.LAWS[n], "STATE"))
    for row in result["single_run"].values():  # the path and the plain loop, each timed, and their ratio
        assert row["path"] > 0 and row["plain"] > 0 and row["ratio"] == pytest.approx(row["path"] / row["plain"])
    assert {"load_average_at_start", "load_average_at_end", "other_processes_cpus"} <= set(result["machine"])
    assert set(result["laws"]) == set(laws.NAMES) and all(v > 0 for v in result["laws"].values())
    for model in ("simple", "general"):
        assert set(result["kernel"][model]) == {"one_platoon", "batch_one_core", "batch_one_core_spread",
                                                "batch_all_cores", "batch_all_cores_spread", "scalar_batch_one_core",
                                                "scalar_batch_all_cores"}
        assert all(v > 0 for k, v in result["kernel"][model].items() if not k.endswith("_spread"))
        assert result["kernel"][model]["batch_one_core_spread"] >= 0
        assert result["kernel"][model]["batch_all_cores_spread"] >= 0
    assert set(result["baselines"]) == {"numpy_one_platoon", "numpy_batch", "python_one_platoon", "sumo_one_platoon"}
    assert all(result["baselines"][key] > 0 for key in ("numpy_one_platoon", "numpy_batch", "python_one_platoon"))
    assert {"kernel_vs_numpy_one_platoon", "kernel_batch_vs_numpy_batch", "kernel_vs_python_one_platoon"} \
        <= set(result["ratios"])
    assert set(result["jit"]) == {"cold_compile_s", "help_s", "list_s", "laws_s", "simulate_warm_s"}
    assert all(result["jit"][k] > 0 for k in ("help_s", "list_s", "laws_s", "simulate_warm_s"))
    assert result["reproduce"] == {"warm_s": None, "cold_s": None, "noop_s": None, "status_s": None,
                                   "peak_rss_mb": None}
    assert {"cpu_count", "platform", "python", "numpy", "numba", "cpu_model"} <= set(result["machine"])
    assert isinstance(result["notes"], list) and all(isinstance(n, str) for n in result["notes"])
    if result["baselines"]["sumo_one_platoon"] is None:
        assert any("libsumo" in n for n in result["notes"])
    table = bench.format_table(result)
    assert "targets" in table and "kernel vs numpy, one platoon" in table
    assert not list(tmp_path.glob(".bench.json.*"))  # no temp file left behind


def test_a_missed_target_with_a_wide_spread_is_noisy_not_missed():
    """The per-core verdict: met at or above the target; [MISSED] below it only when the repeats agree (spread
    within NOISY_SPREAD); [noisy] below it when they do not."""
    def result(rate, spread):
        row = dict(batch_one_core=rate, batch_one_core_spread=spread)
        return dict(kernel=dict(simple=row, general=row), jit=dict(help_s=0.5),
                    ratios={k: 1.0 for k in ("parallel_speedup_simple", "parallel_speedup_general",
                                             "kernel_vs_numpy_one_platoon", "kernel_batch_vs_numpy_batch",
                                             "kernel_batch_all_cores_vs_numpy_batch")})

    def simple(res):
        return bench.targets(res)[0][2]

    assert simple(result(6e8, 0.5)) is True
    assert simple(result(4e8, 0.05)) is False
    assert simple(result(4e8, 0.30)) == "noisy"
    assert "spread 30%" in bench.targets(result(4e8, 0.30))[0][1]


def test_the_speed_up_verdict_is_noisy_when_its_repeats_disagree_and_the_single_run_is_no_target():
    """A missed two-core speed-up is [MISSED] only when both timings behind it agree within NOISY_SPREAD, otherwise
    [noisy]; the single-run ratio is reported in the table but is no longer a target."""
    def result(speedup, spreads, ratio, single_spread):
        row = dict(batch_one_core=6e8, batch_one_core_spread=spreads[0], batch_all_cores_spread=spreads[1])
        return dict(kernel=dict(simple=row, general=row), jit=dict(help_s=0.5),
                    single_run=dict(davis=dict(ratio=ratio, path_spread=single_spread, plain_spread=0.01)),
                    ratios={"parallel_speedup_simple": speedup, "parallel_speedup_general": speedup,
                            "kernel_vs_numpy_one_platoon": 1.0, "kernel_batch_vs_numpy_batch": 1.0,
                            "kernel_batch_all_cores_vs_numpy_batch": 1.0})

    def verdict(res, what):
        return next(met for name, _, met in bench.targets(res) if name.startswith(what))

    assert verdict(result(1.9, (0.5, 0.5), 1.0, 0.5), "batch speed-up") is True
    assert verdict(result(1.5, (0.05, 0.05), 1.0, 0.0), "batch speed-up") is False
    assert verdict(result(1.5, (0.05, 0.20), 1.0, 0.0), "batch speed-up") == "noisy"
    assert not [name for name, _, _ in bench.targets(result(1.9, (0.0, 0.0), 0.5, 0.05)) if "single run" in name]


def test_the_laws_and_start_up_targets():
    """idm and ovm are held to 0.6x davis's lanes rate; the start-up, status and no-op reproduce to their seconds;
    a value not measured (quick mode) reads n/a."""
    row = dict(batch_one_core=6e8, batch_one_core_spread=0.0, batch_all_cores_spread=0.0)
    res = dict(kernel=dict(simple=row, general=row), laws=dict(davis=3e8, cacc=1e8, idm=2e8, ovm=1.5e8),
               jit=dict(help_s=0.3, list_s=0.6, laws_s=0.4, simulate_warm_s=0.8),
               reproduce=dict(status_s=None, noop_s=4.0),
               ratios={k: 1.0 for k in ("parallel_speedup_simple", "parallel_speedup_general",
                                        "kernel_vs_numpy_one_platoon", "kernel_batch_vs_numpy_batch",
                                        "kernel_batch_all_cores_vs_numpy_batch")})
    verdicts = {name.split(" >=")[0].split(" <=")[0]: met for name, _, met in bench.targets(res)}
    assert verdicts["idm"] is True and verdicts["ovm"] is False and "cacc" not in verdicts
    assert verdicts["accplat --help"] is True and verdicts["accplat list"] is False
    assert verdicts["accplat laws"] is True and verdicts["accplat simulate --json, warm"] is True
    assert verdicts["accplat status, everything current"] is None
    assert verdicts["accplat reproduce, everything current"] is True


@pytest.mark.parametrize("law", sorted(bench.SINGLE_RUN_LAWS))
def test_the_plain_reference_gives_the_single_run_paths_numbers(law):
    """The single-run benchmark's plain loop does the path's work: every recorded H, v, a and position of a
    uniform platoon with the simple actuator, the leader's speed and position and the summaries are the
    kernel's, bit for bit (so the comparison is of like with like)."""
    from accplat import config, laws

    exp = bench.experiment(law, 2000, **bench.SINGLE_RUN_OVERRIDES.get(law, {}))
    p, num = simulate.platoon(exp), exp.numerics
    _, a_lead = bench.square_wave(2000)
    want = simulate.run_trajectory(p, a_lead, num, D=5.0)
    m = config.with_b_max(exp.model)
    rows = a_lead.size + 1
    out = [np.empty((rows, bench.VEHICLES)) for _ in range(4)] + [np.empty(rows), np.empty(rows)]
    stats = np.empty((5, bench.VEHICLES))
    bench._plain_reference(laws.kernel_command(m))(np.array(laws.coefficient_row(m)), m.a_max, m.b_max, 5.0,
                                                   p.H0.copy(), p.v0.copy(), p.v_lead0, a_lead, num.dt, *out, stats)
    for got, key in zip(out, ("H", "v", "a", "x", "v_lead", "x_lead")):
        assert np.array_equal(got, want[key]), key
    for got, key in zip(stats, ("min_headway", "min_headway_time", "peak_abs_a", "min_speed", "max_speed")):
        assert np.array_equal(got, want[key]), key
    assert np.ptp(want["a"]) > 0.1  # the leader's square wave reaches the platoon
