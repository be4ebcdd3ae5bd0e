"""Benchmark of a fit to a measured ACC car: OpenACC part10's Tesla (vehicle 3) on its longest gap-free stretch
(0.1-757.8 s, 7578 samples, 75770 steps of dt = 0.01 s), linear_acc with k1, k2, eta and h, the model's defaults.

    .venv/bin/python -m accplat.bench_real_fit [--repeats 3] [--json PATH]

Three cases, each an `accplat.calibrate.TraceFit` built once from the resolved config (the trace read, the limits
raised) and timed as `fit` runs it: `report`, the search, the bootstrap and the verdict without the profiles of the
parameters at a bound; `profiles`, the same with them (the default report: here h ends at its lower bound 0.1 s);
`td grid`, td profiled over 0, 0.1, ..., 1 s (one search per delay and the whole report at the best). Each case's
first call (numba's compile or cache load) is timed apart and excluded; then `repeats` interleaved rounds, the
median and min..max, and the load average before and after each round (a shared machine's timings swing 2x).
Needs the openacc_zalazone dataset in the data directory.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import tempfile
import time


def _cases(path: str):
    """The three cases: (name, a function running one fit and returning its kernel runs)."""
    from . import api, config
    from .kinds import calibration

    span = "0.1:757.8"
    raw = api.calibration_config(path, "linear_acc", "k1,k2,eta,h", follower=3, options=dict(span=span))
    exp = config.resolve(config.apply_overrides(raw, []), "bench", base_dir=None)

    def report(with_profiles: bool):
        def run():
            fit = calibration.trace_fit(exp)
            if not with_profiles:
                fit.profile = lambda i, x, bounds: []
            got = fit.fit(calibration.search_settings(exp.sweep), exp.sweep.bootstrap, exp.sweep.segment)
            return got["evaluations"]
        return run

    raw_td = api.calibration_config(path, "linear_acc", "k1,k2,eta,h,td", follower=3,
                                    options=dict(span=span, model="general"))
    exp_td = config.resolve(config.apply_overrides(raw_td, []), "bench-td", base_dir=None)

    def td_grid():
        _, got = calibration.td_profile(exp_td)
        return got["evaluations"]

    return [("report", report(False)), ("profiles", report(True)), ("td grid", td_grid)]


def main(argv=None) -> None:
    from . import data

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--json", default="")
    args = ap.parse_args(argv)
    path = str(data.resolve("openacc_zalazone/short_setting__dynamic_part10.csv"))
    os.environ.setdefault("ACCPLAT_RESULTS", tempfile.mkdtemp())
    cases = _cases(path)
    first, times, runs, loads = {}, {n: [] for n, _ in cases}, {}, []
    for name, run in cases:
        t = time.perf_counter()
        runs[name] = run()
        first[name] = time.perf_counter() - t
    for _ in range(args.repeats):
        before = os.getloadavg()[0]
        for name, run in cases:
            t = time.perf_counter()
            run()
            times[name].append(time.perf_counter() - t)
        loads.append((before, os.getloadavg()[0]))
    out = dict(machine=f"{os.cpu_count()} cores", repeats=args.repeats, loads=loads, cases={
        n: dict(median_s=statistics.median(ts), min_s=min(ts), max_s=max(ts), first_s=first[n], kernel_runs=runs[n])
        for n, ts in times.items()})
    for n, c in out["cases"].items():
        print(f"{n:<9} {c['median_s']:6.2f} s  [{c['min_s']:.2f}..{c['max_s']:.2f}]  first {c['first_s']:.1f} s  "
              f"{c['kernel_runs']} kernel runs")
    print("load average before/after each round: " + ", ".join(f"{a:.2f}/{b:.2f}" for a, b in loads))
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(out, fh, indent=2)


if __name__ == "__main__":
    main()
