"""Benchmark of a calibration: accplat's fit (`accplat.api.calibrate`: differential evolution with one lanes batch
per generation, then an L-BFGS-B polish) against the same fit written around a one-run simulator (SciPy's
differential evolution, not vectorized, then L-BFGS-B, each evaluation one `accplat.api.simulate` call).

    .venv/bin/python -m accplat.bench_calibrate [--repeats 5] [--json PATH]

The trace: one leader and one follower over 600 s at dt = 0.01 s, sampled every 0.1 s (6001 samples), made by
`api.simulate` with davis alpha = 0.8, k = 0.6, h = 1.3, a_max = 2 behind a piecewise-linear leader speed (knots
every 10 s, a random walk clipped to 2..28 m/s, so |slope| <= 1.2 m/s^2, seed LEADER_SEED), with Gaussian
measurement noise on every recorded position (SIGMA_POSITION) and speed (SIGMA_SPEED), seed NOISE_SEED.

The comparison minimises the same function as accplat: the mean square of the simulated minus the recorded gap
at the trace's samples (PENALTY^2 for a run that diverges), over the same bounds, with differential evolution's
same settings (popsize 15, tol 0.01, the same atol, seed 0, Latin hypercube start, deferred updating, no polish of
its own), then L-BFGS-B (SciPy's own forward differences, at most 50 iterations) on the objective divided by its
value at the search's best point, as accplat's polish does. Each run starts the follower from the recorded gap and
speed at t = 0 as accplat's fit does: `api.simulate` starts it at the equilibrium (H = h v0, v = v0, v0 the
recorded leader's speed), so the perturbation moves it forward by h v0 - H_recorded (accplat.simulate.perturb: its
headway shrinks by dx) and adds v_recorded - v0. accplat's fit is timed as a user calls it: `api.calibrate` with
its defaults, so its wall time includes the bootstrap (200 replicates over one Jacobian batch), the fitted series'
run and storing the table and its recording; the report's own `seconds` (the fit alone) is beside it.

For scale, `kernel_floor` times the one-run kernel path alone (the scalar loop `api.simulate` calls, everything
around it built once): a one-at-a-time fit's cost per run at the very least; its "implied" fit time is that cost
times the one-at-a-time fit's runs, an extrapolation, not a timed fit.

Method (a shared machine whose timings swing): the first call of each case (numba's compile or cache load) is timed
apart and excluded; then `repeats` rounds, each timing accplat's fit on 1 numba thread, on 2 threads, the
one-at-a-time fit and FLOOR_RUNS one-run kernel calls, in that order; medians and min..max over the rounds, the
load average before and after each round. Every accplat fit's parameters, RMSE, runs and generations are compared
bit for bit across thread counts and rounds.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from . import api
from .calibrate import ABS_TOL, PENALTY

TRUE = dict(alpha=0.8, k=0.6, h=1.3)
A_MAX = 2.0
DURATION = 600.0
DT = 0.01
EVERY = 10  # a sample every 10 steps: 0.1 s
KNOT_SPACING = 10.0  # [s]
SPEED_RANGE = (2.0, 28.0)  # [m/s]
MAX_SLOPE = 1.2  # [m/s^2]
LEADER_SEED = 7
NOISE_SEED = 11
SIGMA_POSITION = 0.05  # [m]
SIGMA_SPEED = 0.02  # [m/s]
FIT = ("alpha", "k", "h")
BOUNDS = dict(alpha=(0.05, 5.0), k=(0.0, 5.0), h=(0.3, 3.0))  # the parameters' declared fit ranges
POPSIZE, TOL, SEED, POLISH = 15, 0.01, 0, 50
THREADS = (1, 2)
FLOOR_RUNS = 100  # one-run kernel calls timed per round (`kernel_floor`)


# ---------------------------------------------------------------------------------------------- the trace


def make_trace(folder: Path) -> dict:
    """Write the synthetic trace (module docstring) to folder/trace.csv and its recorded leader speed to
    folder/leader_recorded.csv (time, speed); return the paths and the recorded arrays the objective compares."""
    import pandas as pd

    rng = np.random.default_rng(LEADER_SEED)
    knots = np.arange(0.0, DURATION + KNOT_SPACING / 2, KNOT_SPACING)
    step = MAX_SLOPE * KNOT_SPACING
    speed = [15.0]
    for _ in knots[1:]:
        speed.append(float(np.clip(speed[-1] + rng.uniform(-step, step), *SPEED_RANGE)))
    knots_csv = folder / "leader_knots.csv"
    pd.DataFrame({"time": knots, "speed": speed}).to_csv(knots_csv, index=False)
    truth = api.simulate(law="davis", vehicles=1, duration=DURATION, leader="csv", trace=str(knots_csv), a_max=A_MAX,
                         every=EVERY, dt=DT, **TRUE)
    if truth.collided or truth.diverged:
        raise RuntimeError(f"the synthetic trace's run did not finish cleanly: {truth!r}")
    table = truth.table[["time", "vehicle", "position", "speed"]].copy()
    noise = np.random.default_rng(NOISE_SEED)
    table["position"] += noise.normal(0.0, SIGMA_POSITION, len(table))
    table["speed"] = np.maximum(table["speed"] + noise.normal(0.0, SIGMA_SPEED, len(table)), 0.0)
    trace_csv = folder / "trace.csv"
    table.to_csv(trace_csv, index=False)  # shortest round-trip text: accplat's fit reads back these very numbers
    lead, follow = (table[table["vehicle"] == n].reset_index(drop=True) for n in (0, 1))
    leader_csv = folder / "leader_recorded.csv"
    lead[["time", "speed"]].to_csv(leader_csv, index=False)
    D = float(truth.config["model"]["D"])
    return dict(trace_csv=trace_csv, leader_csv=leader_csv, time=lead["time"].to_numpy(),
                speed_lead=lead["speed"].to_numpy(), gap=(lead["position"] - follow["position"] - D).to_numpy(),
                v_lead0=float(lead["speed"][0]), v_follow0=float(follow["speed"][0]), knots=len(knots), D=D)


# ---------------------------------------------------------------------------------------------- the two fits


def accplat_fit(trace: dict, results_dir: Path, threads: int) -> dict:
    """accplat's fit on `threads` numba threads: its wall seconds and its report."""
    import numba

    previous = numba.get_num_threads()
    numba.set_num_threads(threads)
    try:
        start = time.perf_counter()
        fit = api.calibrate(trace["trace_csv"], law="davis", fit=",".join(FIT), follower=1, a_max=A_MAX,
                            results_dir=results_dir, force=True, popsize=POPSIZE, tol=TOL, seed=SEED, polish=POLISH)
        wall = time.perf_counter() - start
    finally:
        numba.set_num_threads(previous)
    if fit.report["bounds"] != {n: list(BOUNDS[n]) for n in FIT}:
        raise RuntimeError(f"accplat's bounds {fit.report['bounds']} are not the comparison's {BOUNDS}")
    return dict(wall=wall, report=fit.report)


class OneAtATime:
    """The fit's objective through `api.simulate`, one run a call, counting the calls."""

    def __init__(self, trace: dict):
        """The recorded gaps and start of `trace` (make_trace)."""
        self.trace = trace
        self.runs = 0

    def __call__(self, x) -> float:
        """The mean square of the simulated minus the recorded gap at the samples for x = (alpha, k, h)."""
        tr = self.trace
        p = dict(zip(FIT, map(float, x)))
        self.runs += 1
        run = api.simulate(law="davis", vehicles=1, duration=DURATION, leader="csv", trace=str(tr["leader_csv"]),
                           a_max=A_MAX, every=EVERY, dt=DT, perturb_dx=p["h"] * tr["v_lead0"] - tr["gap"][0],
                           perturb_dv=tr["v_follow0"] - tr["v_lead0"], after_collision=True, **p)
        gap = run.table["headway"].to_numpy()[1::2]  # vehicle 1's rows
        if run.diverged or gap.size != tr["gap"].size:
            return PENALTY ** 2
        r = gap - tr["gap"]
        return float(np.mean(r * r))


def one_at_a_time_fit(trace: dict) -> dict:
    """The comparison's fit (module docstring): its wall seconds, runs, generations and result."""
    from scipy.optimize import differential_evolution, minimize

    f = OneAtATime(trace)
    bounds = [BOUNDS[n] for n in FIT]
    atol = (ABS_TOL * math.sqrt(float(np.mean(trace["gap"] ** 2)))) ** 2  # accplat's, from the gaps' RMS
    start = time.perf_counter()
    de = differential_evolution(f, bounds, popsize=POPSIZE, tol=TOL, atol=atol, seed=SEED, polish=False,
                                updating="deferred", init="latinhypercube")
    de_runs = f.runs
    x, value = np.asarray(de.x, dtype=float), float(de.fun)
    res = minimize(lambda z: f(z) / value, x, method="L-BFGS-B", bounds=bounds, options=dict(maxiter=POLISH))
    if float(res.fun) <= 1.0:
        x, value = np.asarray(res.x, dtype=float), float(res.fun) * value
    wall = time.perf_counter() - start
    return dict(wall=wall, runs=f.runs, de_runs=de_runs, generations=int(de.nit), polish_iterations=int(res.nit),
                parameters=dict(zip(FIT, map(float, x))), rmse_gap=math.sqrt(value))


def kernel_floor(trace: dict, runs: int) -> float:
    """Wall seconds per run of the one-run kernel path alone (accplat.simulate.run_trajectory, the scalar loop that
    `api.simulate` calls, with the leader, the parameters and the start built once): what any one-at-a-time fit pays
    per run at least, without `api.simulate`'s config, trace reading and table."""
    from . import simulate as sim
    from .config import Model, Numerics, build_section, check_timing

    num = build_section(Numerics, "numerics", dict(dt=DT, duration=DURATION))
    model = build_section(Model, "model", dict(law="davis", vehicles=1, a_max=A_MAX, **TRUE))
    steps = int(round(DURATION / DT))
    speed = np.interp(np.arange(steps + 1) * DT, trace["time"], trace["speed_lead"])
    a_lead = np.diff(speed) / DT
    p = sim.Platoon(sim.param_row(model, num), check_timing(model.tau, model.td, DT, "round"),
                    np.array([trace["gap"][0]]), np.array([trace["v_follow0"]]), np.zeros(1), float(speed[0]))
    sim.run_trajectory(p, a_lead, num, every=EVERY)  # compiled or loaded from the cache: not timed
    start = time.perf_counter()
    for _ in range(runs):
        sim.run_trajectory(p, a_lead, num, every=EVERY)
    return (time.perf_counter() - start) / runs


# ---------------------------------------------------------------------------------------------- the benchmark


def spread(values: list[float]) -> dict:
    """Median, min and max of a measurement's repeats."""
    return dict(median=statistics.median(values), min=min(values), max=max(values), values=values)


def identity(report: dict) -> tuple:
    """What must be the same bits on any thread count: the parameters (as hex), the RMSE and the runs."""
    return (tuple(float(report["parameters"][n]).hex() for n in FIT), float(report["rmse_gap"]).hex(),
            report["evaluations"], report["generations"])


def run_bench(repeats: int = 5) -> dict:
    """Make the trace, warm up, time `repeats` interleaved rounds (module docstring); the summary as a dict."""
    import numba
    import scipy

    load_start = os.getloadavg()
    with tempfile.TemporaryDirectory(prefix="accplat-bench-calibrate-") as tmp:
        folder = Path(tmp)
        trace = make_trace(folder)
        results = folder / "results"
        warm = dict(accplat=accplat_fit(trace, results, THREADS[-1])["wall"])
        start = time.perf_counter()
        OneAtATime(trace)([TRUE[n] for n in FIT])
        warm["simulate_one_run"] = time.perf_counter() - start
        fits: dict[int, list[dict]] = {n: [] for n in THREADS}
        baseline, floor, rounds = [], [], []
        for _ in range(repeats):
            before = os.getloadavg()
            for n in THREADS:
                fits[n].append(accplat_fit(trace, results, n))
            baseline.append(one_at_a_time_fit(trace))
            floor.append(kernel_floor(trace, FLOOR_RUNS))
            rounds.append(dict(loadavg_before=before, loadavg_after=os.getloadavg()))
        best = fits[THREADS[0]][0]["report"]
        check = OneAtATime(trace)([best["parameters"][n] for n in FIT])

    ids = {n: [identity(f["report"]) for f in fits[n]] for n in THREADS}
    b0 = baseline[0]
    base_walls = [b["wall"] for b in baseline]
    floor_fit = statistics.median(floor) * b0["runs"]  # the one-at-a-time fit's runs at the kernel floor
    every_id = [i for n in THREADS for i in ids[n]]
    accplat = {}
    for n in THREADS:
        walls = [f["wall"] for f in fits[n]]
        seconds = [f["report"]["seconds"] for f in fits[n]]
        runs = best["evaluations"]
        accplat[n] = dict(wall_s=spread(walls), fit_seconds_s=spread(seconds), kernel_runs=runs,
                          per_run_ms=1e3 * statistics.median(walls) / runs,
                          speedup=statistics.median(base_walls) / statistics.median(walls),
                          speedup_over_kernel_floor=floor_fit / statistics.median(walls))
    return dict(
        command="python -m accplat.bench_calibrate" + (f" --repeats {repeats}" if repeats != 5 else ""),
        machine=dict(cpus=os.cpu_count(), numba_default_threads=numba.get_num_threads(),
                     numba_num_threads=int(numba.config.NUMBA_NUM_THREADS), threads_timed=list(THREADS),
                     python=platform.python_version(), numba=numba.__version__, scipy=scipy.__version__,
                     platform=platform.platform()),
        loadavg=dict(start=load_start, end=os.getloadavg(), rounds=rounds),
        trace=dict(duration_s=DURATION, dt_s=DT, sample_s=EVERY * DT, samples=int(trace["time"].size),
                   true=TRUE, a_max=A_MAX, leader_knots=trace["knots"], leader_seed=LEADER_SEED,
                   noise=dict(sigma_position_m=SIGMA_POSITION, sigma_speed_ms=SIGMA_SPEED, seed=NOISE_SEED)),
        fit=dict(parameters=list(FIT), bounds=BOUNDS, popsize=POPSIZE, tol=TOL, seed=SEED, polish_maxiter=POLISH),
        warmup_s=warm,
        accplat=dict(threads={str(n): v for n, v in accplat.items()}, parameters=best["parameters"],
                     rmse_gap=best["rmse_gap"], generations=best["generations"],
                     polish_iterations=best["polish_iterations"], kernel_runs=best["evaluations"],
                     bit_identical_1_vs_2_threads=ids[THREADS[0]][0] == ids[THREADS[1]][0],
                     bit_identical_all=len(set(every_id)) == 1),
        one_at_a_time=dict(wall_s=spread(base_walls), kernel_runs=b0["runs"], de_runs=b0["de_runs"],
                           polish_runs=b0["runs"] - b0["de_runs"], generations=b0["generations"],
                           polish_iterations=b0["polish_iterations"], parameters=b0["parameters"],
                           rmse_gap=b0["rmse_gap"], per_run_ms=1e3 * statistics.median(base_walls) / b0["runs"],
                           same_result_every_round=len({(tuple(b["parameters"].values()), b["runs"])
                                                        for b in baseline}) == 1),
        kernel_floor=dict(per_run_ms=spread([1e3 * f for f in floor]), runs_per_round=FLOOR_RUNS,
                          implied_one_at_a_time_fit_s=floor_fit),
        objective_check=dict(accplat_objective_value=best["objective_value"],
                             one_at_a_time_at_accplat_parameters=math.sqrt(check)),
    )


def table(s: dict) -> str:
    """The summary as a short table."""
    def ms(w):
        """median [min..max] seconds"""
        return f"{w['median']:7.2f} s [{w['min']:.2f}..{w['max']:.2f}]"

    a, b, fl = s["accplat"], s["one_at_a_time"], s["kernel_floor"]
    rows = [f"davis fit of {','.join(s['fit']['parameters'])} to a {s['trace']['duration_s']:g} s trace at dt = "
            f"{s['trace']['dt_s']} s ({s['trace']['samples']} samples); {len(b['wall_s']['values'])} rounds; "
            f"load average {s['loadavg']['start'][0]:.2f} -> {s['loadavg']['end'][0]:.2f}",
            f"{'case':<28} {'wall: median [min..max]':<28} {'runs':>6} {'ms/run':>8} {'speed-up':>9} "
            f"{'vs floor':>9}"]
    for n, t in a["threads"].items():
        rows.append(f"{'accplat, ' + n + ' thread(s)':<28} {ms(t['wall_s']):<28} {t['kernel_runs']:>6} "
                    f"{t['per_run_ms']:>8.3f} {t['speedup']:>8.1f}x {t['speedup_over_kernel_floor']:>8.1f}x")
    rows.append(f"{'api.simulate one at a time':<28} {ms(b['wall_s']):<28} {b['kernel_runs']:>6} "
                f"{b['per_run_ms']:>8.3f} {1.0:>8.1f}x")
    rows.append(f"{'one-run kernel floor':<28} {fl['implied_one_at_a_time_fit_s']:7.2f} s (implied) {'':<9} "
                f"{b['kernel_runs']:>6} {fl['per_run_ms']['median']:>8.3f} "
                f"[{fl['per_run_ms']['min']:.3f}..{fl['per_run_ms']['max']:.3f}] ms/run")
    fmt = lambda p: ", ".join(f"{k}={v:.6g}" for k, v in p.items())  # noqa: E731
    rows += [f"accplat:       {fmt(a['parameters'])}; rmse_gap {a['rmse_gap']:.5g} m; {a['generations']} "
             f"generations; bit-identical on 1 and 2 threads: {a['bit_identical_1_vs_2_threads']} (every fit: "
             f"{a['bit_identical_all']})",
             f"one at a time: {fmt(b['parameters'])}; rmse_gap {b['rmse_gap']:.5g} m; {b['generations']} "
             f"generations ({b['de_runs']} search + {b['polish_runs']} polish runs)",
             f"objective at accplat's parameters: accplat {s['objective_check']['accplat_objective_value']:.17g}, "
             f"api.simulate {s['objective_check']['one_at_a_time_at_accplat_parameters']:.17g}"]
    return "\n".join(rows)


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark; print the JSON summary and the table (and write the JSON where --json says)."""
    parser = argparse.ArgumentParser(prog="python -m accplat.bench_calibrate", description=__doc__.split("\n")[0])
    parser.add_argument("--repeats", type=int, default=5, help="interleaved rounds timed (default 5)")
    parser.add_argument("--json", type=Path, default=None, help="also write the JSON summary here")
    args = parser.parse_args(argv)
    if args.repeats < 1:
        parser.error("--repeats must be >= 1")
    summary = run_bench(args.repeats)
    text = json.dumps(summary, indent=2)
    if args.json is not None:
        args.json.write_text(text + "\n", encoding="utf-8")
    print(text)
    print(table(summary))
    return 0


if __name__ == "__main__":
    sys.exit(main())
