"""Benchmarks: the numba kernel against hand-written NumPy and pure-Python platoons (and, optionally, SUMO).

`run_bench()` measures, in this one process and one measurement after another (never two at once):

* kernel throughput in vehicle-steps per second (followers x update steps / wall seconds, the first call,
  which compiles or loads the numba cache, excluded and reported in the notes), for the simple model and the
  general model (tau = t_d = 0.3 s, xi = 0.75), alpha = 2, k = 1, h = 1, 10 followers, 300 s at dt = 0.01 s
  behind the square-wave leader of Fig. 1: one platoon on one core, a batch of 1000 platoons on one core,
  the same batch on all cores. Timed through the public `accplat.simulate.run_batch` (the lanes kernel for
  the batch, the scalar one for one platoon), so the (small) cost of its argument packing is included; the
  batch also through the scalar kernel (`kernel._run_batch`, one platoon per thread at a time) for comparison;
* the same batch on a ring road (`ring_batch`: the 10 vehicles at the open road's equilibrium on a ring of 210 m,
  vehicle 1 following vehicle 10, no leader) and for each control law, through the lanes on one core: every
  one-core lanes case (both models, open road and ring, and the laws) is timed in one interleaved set
  (`_lanes_one_core`), and the ratio ring / open road;
* the baselines of `accplat.baselines` (simple model): NumPy for one platoon and for the batch, the pure-Python
  loop for one platoon, on fewer steps where that would take long (scaled to vehicle-steps per second; the
  notes say how many steps), and SUMO's ACC car-following model where `libsumo` is importable (a speed
  reference only: a different control law);
* the single-run path (`simulate.run_trajectory`) per law against a plain numba loop for one platoon
  (`_plain_reference`), interleaved;
* numba's cold compile time, the start-up of `accplat --help`, `list` and `laws`, a warm `accplat simulate`, and
  (unless quick) a full `accplat reproduce` cold, warm and once more with nothing to redo, with its peak memory,
  and `accplat status` on the result, each in a subprocess.

Before anything is timed, every implementation is checked against the kernel on a shorter run of both
models (`check_baselines`): a mismatch beyond round-off raises, and nothing is timed.

Medians of `repeats` repeats throughout (at least 3 for the interleaved cases); spreads (max - min) / median beside
the per-core, two-core and single-run figures, and a target missed with a spread above NOISY_SPREAD reads
"[noisy]", not "[MISSED]". The result is written to <results_dir>/bench.json atomically.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from . import baselines, config, kernel, laws, leaders, simulate, store
from .config import Perturbation

DT = 0.01
VEHICLES = 10
V0, A_MAX, PERIOD = 16.0, 1.0, 20.0
FULL_STEPS = 30000  # 300 s at 0.01 s
MODELS = {
    "simple": dict(model="simple", alpha=2.0, k=1.0, h=1.0),
    "general": dict(model="general", alpha=2.0, k=1.0, h=1.0, tau=0.3, td=0.3, xi=0.75),
}
# One row per control law (accplat.laws), simple actuator, through the lanes on one core; each law at a speed
# inside its range (ovm's equilibrium exists only below V1 + V2 = 14.7 m/s). davis is the "simple" row's model.
LAW_MODELS = {
    "davis": dict(MODELS["simple"], law="davis"),
    "cacc": dict(MODELS["simple"], law="cacc", kappa=0.5, theta=0.1),
    "idm": dict(model="simple", law="idm", b_max=9.0),
    "ovm": dict(model="simple", law="ovm", a_ov=2.0),
    "linear_acc": dict(model="simple", law="linear_acc", k1=0.6, k2=0.8, eta=2.0, h=1.0),
    "follower_stopper": dict(model="simple", law="follower_stopper", U=20.0),
    "pi_saturation": dict(model="simple", law="pi_saturation"),
}
LAW_V0 = {"ovm": 10.0}
# The laws the single-run rows time against `_plain_reference`, a loop with no room for a law's own state: those
# without one.
SINGLE_RUN_LAWS = tuple(law for law in LAW_MODELS if not hasattr(laws.LAWS[law], "STATE"))
# The single-run rows take LAW_MODELS with these changes: the plain loop they are timed against has no delay line
# for cacc's feed-forward (theta = 0: the predecessor's acceleration of the same step).
SINGLE_RUN_OVERRIDES = {"cacc": dict(theta=0.0)}
# The ring row: the same 10 vehicles on a ring (vehicle 1 follows vehicle 10, no leader) at the open road's
# equilibrium, H = h v = 16 m at v = 16 m/s with D = 5 m, so the circumference is 10 (16 + 5) = 210 m; each
# platoon of its batch has vehicle 1 moved back by dx in RING_DX (the ring is not trivially steady), and the
# parameters of MODELS are stable on it (no run collides or diverges).
RING_D = 5.0
RING_LENGTH = VEHICLES * (MODELS["simple"]["h"] * V0 + RING_D)
RING_DX = (-1.0, -0.5)

# How much each measurement simulates. Kernel rows always use the full 300 s for one platoon; the batch and the
# baselines use fewer steps where noted (throughput does not depend on the run length once it is past the
# per-call overhead). `min_time`: short calls are repeated inside one timing until it lasts this long;
# `lanes_min_time` the same for the batch through the lanes on one core (open road and ring), the per-core targets.
SIZES = {
    "full": dict(batch=1000, batch_steps=FULL_STEPS, single_steps=FULL_STEPS, numpy_one_steps=FULL_STEPS,
                 numpy_batch_steps=3000, python_steps=3000, sumo_steps=FULL_STEPS, check_steps=2000, check_batch=8,
                 min_time=0.2, lanes_min_time=0.5),
    "quick": dict(batch=1000, batch_steps=3000, single_steps=FULL_STEPS, numpy_one_steps=2000, numpy_batch_steps=300,
                  python_steps=500, sumo_steps=3000, check_steps=1000, check_batch=4, min_time=0.05,
                  lanes_min_time=0.5),
}
SUBPROCESS_TIMEOUT_S = 3600.0
SUMO_LABEL = "speed reference only: a different control law"

TARGETS = dict(simple_per_core=5e8, general_per_core=3e8, parallel_2_cores=1.8, law_vs_davis=0.6,
               numpy_one_platoon=100.0, numpy_batch=5.0, help_s=0.5, list_s=0.5, laws_s=0.5, simulate_s=0.8,
               status_s=1.0, noop_reproduce_s=5.0, noise_vs_noiseless=1.5)
# The noise cases of the lanes set (docs/model.md): davis, simple actuator, every run its own member. The target
# is held by "acceleration" (sigma_a alone); the others are reported.
NOISE_CASES = {"acceleration": dict(sigma_a=0.05), "sensing": dict(sigma_headway=0.3, tau_c=0.5),
               "all": dict(sigma_a=0.05, sigma_headway=0.3, sigma_dv=0.1, tau_c=0.5)}
# Laws held to TARGETS["law_vs_davis"] (the human-driver laws, whose tanh and pow are accplat.elementary's).
LAWS_HELD_TO_DAVIS = ("idm", "ovm")
# Reported, no longer targets: the single-run path against the plain loop (its milliseconds hide behind the start-up
# of `accplat simulate`, which has a target of its own).

# Imports the kernel and runs a tiny batch through the lanes, two platoons through the scalar loop and one
# trajectory: both compiled loops, what every first sweep pays.
_JIT_PROBE = (
    "from accplat import config, kernel, simulate\n"
    "exp = config.resolve({'kind': 'single', 'numerics': {'duration': 1.0}}, 'bench')\n"
    "p = simulate.platoon(exp)\n"
    "_, a_lead = simulate.leader(exp)\n"
    "simulate.run_batch([p] * kernel.LANES, a_lead, exp.numerics)\n"
    "simulate.run_batch([p, p], a_lead, exp.numerics)\n"
    "simulate.run_trajectory(p, a_lead, exp.numerics)\n"
)


# ----------------------------------------------------------------------------------------------------------
# Inputs


def experiment(model: str, steps: int = FULL_STEPS, **overrides) -> config.Experiment:
    """The benchmark experiment: 10 vehicles behind the square-wave leader, `steps` steps of 0.01 s (`model`: a key
    of MODELS, or of LAW_MODELS; `overrides`: model parameters set on top)."""
    raw = dict(kind="single", model=dict(MODELS.get(model) or LAW_MODELS[model], vehicles=VEHICLES, **overrides),
               leader=dict(profile="square-wave", v0=LAW_V0.get(model, V0), period=PERIOD),
               numerics=dict(dt=DT, duration=steps * DT))
    return config.resolve(raw, "bench")


def ring_experiment(model: str, steps: int = FULL_STEPS) -> config.Experiment:
    """The ring benchmark: the 10 vehicles of `experiment(model)` on a ring of RING_LENGTH (no leader), `steps` steps
    of 0.01 s (`model`: a key of MODELS)."""
    raw = dict(kind="single", road=dict(kind="ring", length=RING_LENGTH),
               model=dict(MODELS[model], vehicles=VEHICLES, D=RING_D),
               numerics=dict(dt=DT, duration=steps * DT), perturbation=dict(vehicle=1, dx=RING_DX[0]))
    return config.resolve(raw, "bench-ring")


def ring_batch(model: str, count: int, steps: int) -> tuple[list[simulate.Platoon], np.ndarray, config.Numerics]:
    """The ring case of `model`: `count` ring platoons (vehicle 1's offset dx spread over RING_DX), the ring's
    (all-zero) leader array of `steps` steps, and its numerics: what run_batch takes."""
    exp = ring_experiment(model, steps)
    _, a_ring = simulate.leader(exp)
    return batch_platoons(exp, count, RING_DX), a_ring, exp.numerics


def _lanes_one_core(sizes: dict, repeats: int) -> dict:
    """Every batch through the lanes on one core, interleaved round by round in one `_timed_each` (each round
    times every case once, after a warm-up of each, so a slow spell of the machine hits all of them): the simple
    and the general model on the open road and on the ring (`ring_batch`), and each control law of LAW_MODELS
    (davis's is the simple model's case, the same experiment). Returns {case: (vehicle-steps/s, spread)}, the
    cases named "simple", "general", "ring simple", "ring general" and by law."""
    _, a_full = square_wave(FULL_STEPS)
    a_batch = a_full[: sizes["batch_steps"]]
    cases = {}
    for model in MODELS:  # ring cases between the open road's, so that no two ring timings run back to back
        exp = experiment(model)
        cases[model] = (batch_platoons(exp, sizes["batch"]), a_batch, exp.numerics)
        cases[f"ring {model}"] = ring_batch(model, sizes["batch"], sizes["batch_steps"])
    for law in LAW_MODELS:
        exp = experiment(law)
        if exp != experiment("simple"):
            cases[law] = (batch_platoons(exp, sizes["batch"]), a_batch, exp.numerics)
    for name, noise in NOISE_CASES.items():
        exp = dataclasses.replace(experiment("simple"), noise=config.Noise(seed=1, **noise))
        cases[f"noise {name}"] = ([simulate.platoon(exp, perturbation=Perturbation(dx=float(x)), member=m)
                                   for m, x in enumerate(np.linspace(0.0, 1.0, sizes["batch"]))], a_batch,
                                  exp.numerics)
    fns = {key: (lambda plats=plats, a=a, num=num: simulate.run_batch(plats, a, num))
           for key, (plats, a, num) in cases.items()}
    with _threads(1):
        timed = _timed_each(fns, max(3, repeats), min_time=sizes["lanes_min_time"], warmup=True)
    return {key: (len(plats) * VEHICLES * a.size / timed[key][0], timed[key][1])
            for key, (plats, a, _) in cases.items()}


def _plain_reference(command):
    """A plain scalar loop for one uniform platoon of a law with the simple actuator, independent of
    accplat.kernel, that records what the single-run path records: explicit Euler, the clip to [-b_max, a_max],
    the speed floor, every step's H, v, a and position x of each follower (Eq. 4.14, vehicle length D) and the
    leader's speed and position, the summaries min H and its time, peak |a|, min v, max v, the first collision
    noted. The law's own `command` (accplat.laws, compiled) is called, so the comparison with the kernel's
    single-run path measures what is around the law: the path's generality (any actuator, mixed platoons, the
    ring, the options), not a difference of work. numba-compiled on first use, for that law."""
    from numba import njit

    @njit(nogil=True, error_model="numpy")
    def run(c, a_max, b_max, D, H, v, v_lead, a_lead, dt, out_H, out_v, out_a, out_x, out_v_lead, out_x_lead, stats):
        n, steps = H.shape[0], a_lead.shape[0]
        acc = np.zeros(n)
        for i in range(n):
            stats[0, i], stats[1, i], stats[2, i], stats[3, i], stats[4, i] = H[i], 0.0, 0.0, v[i], v[i]
        collided = -1
        x_lead = 0.0
        for step in range(steps + 1):
            v_front, a_front = v_lead, (a_lead[step] if step < steps else 0.0)
            behind = 0.0  # the sum of (H + D) from the leader back
            for i in range(n):
                a = min(max(command(c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7], H[i], v[i], v_front, a_front),
                            -b_max), a_max)
                behind += H[i] + D
                out_H[step, i], out_v[step, i], out_a[step, i], out_x[step, i] = H[i], v[i], a, x_lead - behind
                acc[i] = a
                v_front, a_front = v[i], a
            out_v_lead[step], out_x_lead[step] = v_lead, x_lead
            if step == steps:
                break
            v_front = v_lead
            x_lead += v_lead * dt
            v_lead = max(v_lead + a_lead[step] * dt, 0.0)
            t = (step + 1) * dt
            for i in range(n):
                v_new = max(v[i] + acc[i] * dt, 0.0)
                H[i] += (v_front - v[i]) * dt
                v_front = v[i]
                v[i] = v_new
                if H[i] < stats[0, i]:
                    stats[0, i], stats[1, i] = H[i], t
                stats[2, i] = max(stats[2, i], abs(acc[i]))
                stats[3, i] = min(stats[3, i], v_new)
                stats[4, i] = max(stats[4, i], v_new)
                if H[i] <= 0.0 and collided < 0:
                    collided = i
        return collided

    return run


def _single_run(sizes: dict, repeats: int, notes: list) -> dict:
    """Per law without a state (SINGLE_RUN_LAWS; simple actuator, 10 vehicles, 300 s; SINGLE_RUN_OVERRIDES): the
    single-run path (`simulate.run_trajectory`, every step recorded: what `accplat simulate` and every recording
    run) against `_plain_reference` (compiled first; its allocation of the recorded arrays included; it records what
    the path records), in vehicle-steps/s on one core, interleaved round by round, each timing at least
    sizes["lanes_min_time"] (0.5 s); and their ratio."""

    _, a_full = square_wave(sizes.get("single_steps", FULL_STEPS))
    out = {}
    for law in SINGLE_RUN_LAWS:
        exp = experiment(law, a_full.size, **SINGLE_RUN_OVERRIDES.get(law, {}))
        num, p = exp.numerics, simulate.platoon(exp)
        m = config.with_b_max(exp.model)
        c = np.array(laws.coefficient_row(m))
        plain = _plain_reference(laws.kernel_command(m))
        rows = a_full.size + 1
        plain(c, float(m.a_max), float(m.b_max), 0.0, p.H0.copy(), p.v0.copy(), float(p.v_lead0), a_full[:1],
              float(num.dt), *(np.empty((2, VEHICLES)) for _ in range(4)), np.empty(2), np.empty(2),
              np.empty((5, VEHICLES)))  # compile it

        def reference(plain=plain, c=c, m=m, p=p):
            # what run_trajectory allocates: H, v, a, x, the leader's v and x, the summaries
            out = [np.empty((rows, VEHICLES)) for _ in range(4)] + [np.empty(rows), np.empty(rows)]
            plain(c, float(m.a_max), float(m.b_max), 0.0, p.H0.copy(), p.v0.copy(), float(p.v_lead0), a_full,
                  float(num.dt), *out, np.empty((5, VEHICLES)))

        timed = _timed_each(dict(path=lambda p=p, num=num: simulate.run_trajectory(p, a_full, num), plain=reference),
                            max(3, repeats), min_time=sizes["lanes_min_time"])
        work = VEHICLES * a_full.size
        out[law] = dict(path=work / timed["path"][0], plain=work / timed["plain"][0],
                        path_spread=timed["path"][1], plain_spread=timed["plain"][1],
                        ratio=timed["plain"][0] / timed["path"][0])
    notes.append("single run: simulate.run_trajectory (every step recorded, positions computed) against a plain "
                 "numba loop for one uniform platoon (bench._plain_reference: the law's own command, clip, speed "
                 "floor, H/v/a/x and the leader's v/x recorded, five summaries: the path's numbers bit for bit), "
                 "one core, interleaved; ratio = plain seconds / path seconds (>= 1: the path is at least as fast)")
    return out


def square_wave(steps: int = FULL_STEPS) -> tuple[float, np.ndarray]:
    """The square-wave leader's initial speed and per-step accelerations."""
    return leaders.square_wave(V0, A_MAX, PERIOD, DT, steps)


def batch_platoons(exp: config.Experiment, count: int, dx: tuple[float, float] = (0.0, 1.0)) -> list[simulate.Platoon]:
    """`count` platoons differing only in vehicle 1's initial offset dx, spread evenly over [dx[0], dx[1]] m."""
    return [simulate.platoon(exp, perturbation=Perturbation(dx=float(x))) for x in np.linspace(*dx, count)]


def stack(platoons: list[simulate.Platoon]) -> tuple:
    """The kernel's argument arrays for `baselines.numpy_platoons`: params, delay_steps, H0, v0, a0, v_lead0."""
    return (np.array([p.params for p in platoons]), np.array([p.delay_steps for p in platoons], dtype=np.int64),
            np.array([p.H0 for p in platoons]), np.array([p.v0 for p in platoons]),
            np.array([p.a0 for p in platoons]), np.array([p.v_lead0 for p in platoons]))


# ----------------------------------------------------------------------------------------------------------
# Equality before timing


def check_baselines(steps: int = 1000, n_batch: int = 4, rtol: float = 1e-9, atol: float = 1e-9) -> float:
    """Both baselines against the kernel for both models; raise RuntimeError on a mismatch.

    Per model: the full trajectory (H, v, a and the leader's speed at every step) of one perturbed platoon
    from `baselines.numpy_platoons` and `baselines.python_platoon` against `simulate.run_trajectory`, and the
    final headways and speeds of `n_batch` platoons from `numpy_platoons` against `simulate.run_batch`.
    Returns the largest absolute difference seen.
    """
    v_lead0, a_lead = square_wave(steps)
    worst = 0.0

    def compare(what: str, got, want) -> None:
        """Fail loudly where a baseline and the kernel disagree beyond the tolerances."""
        nonlocal worst
        got, want = np.asarray(got, dtype=np.float64), np.asarray(want, dtype=np.float64)
        if got.shape != want.shape or not np.allclose(got, want, rtol=rtol, atol=atol):
            diff = np.abs(got - want).max() if got.shape == want.shape else float("nan")
            raise RuntimeError(f"baseline mismatch: {what} differs from the kernel (max |diff| = {diff:.3g}, "
                               f"shapes {got.shape} vs {want.shape}); benchmark numbers would be meaningless")
        worst = max(worst, float(np.abs(got - want).max()) if got.size else 0.0)

    for model in MODELS:
        exp = experiment(model, steps)
        p = simulate.platoon(exp, perturbation=Perturbation(dx=1.0, dv=0.5))
        tr = simulate.run_trajectory(p, a_lead, exp.numerics)
        args = (p.params, p.delay_steps, p.H0, p.v0, p.a0, p.v_lead0)
        nb = baselines.numpy_platoons(*(np.asarray(x)[None] for x in args), a_lead, DT, record=True)
        py = baselines.python_platoon(*args, a_lead, DT, record=True)
        for key in ("H", "v", "a"):
            compare(f"{model} numpy_platoons {key}(t)", nb[f"{key}_t"][:, 0], tr[key])
            compare(f"{model} python_platoon {key}(t)", py[f"{key}_t"], tr[key])
        compare(f"{model} numpy_platoons v_lead(t)", nb["v_lead_t"][:, 0], tr["v_lead"])
        compare(f"{model} python_platoon v_lead(t)", py["v_lead_t"], tr["v_lead"])
        plats = batch_platoons(exp, n_batch)
        ref = simulate.run_batch(plats, a_lead, exp.numerics)
        nb = baselines.numpy_platoons(*stack(plats), a_lead, DT)
        compare(f"{model} numpy_platoons batch final H", nb["H"], ref["final_headway"])
        compare(f"{model} numpy_platoons batch final v", nb["v"], ref["final_speed"])
    return worst


# ----------------------------------------------------------------------------------------------------------
# Timing helpers


# A measurement whose repeats spread by more than this (max - min over the median) is too noisy to call a target
# missed: the table says [noisy] instead of [MISSED].
NOISY_SPREAD = 0.10


def _timed_each(fns: dict, repeats: int, min_time: float = 0.0, warmup: bool = False) -> dict:
    """Per key of `fns`: (median wall seconds of one call of its fn over `repeats` timings, their spread
    (max - min) / median). The fns are interleaved: each of the `repeats` rounds times every fn once, in order, so
    a slow spell of the machine hits all of them. Short calls are looped within a timing until it lasts
    `min_time`, after one untimed warm-up call of each fn (made before the first round; `warmup`: that call
    without the looping)."""
    inner = dict.fromkeys(fns, 1)
    if warmup or min_time > 0.0:
        for key, fn in fns.items():
            t0 = time.perf_counter()
            fn()
            first = time.perf_counter() - t0
            if min_time > 0.0:
                inner[key] = max(1, math.ceil(min_time / max(first, 1e-9)))
    times = {key: [] for key in fns}
    for _ in range(max(1, repeats)):
        for key, fn in fns.items():
            t0 = time.perf_counter()
            for _ in range(inner[key]):
                fn()
            times[key].append((time.perf_counter() - t0) / inner[key])
    out = {}
    for key, t in times.items():
        median = statistics.median(t)
        out[key] = (median, (max(t) - min(t)) / median)
    return out


def _timed(fn, repeats: int, min_time: float = 0.0, warmup: bool = False) -> tuple[float, float]:
    """(median wall seconds of one call of fn over `repeats` timings, their spread (max - min) / median); short
    calls are looped within a timing until it lasts `min_time`, after one untimed warm-up call (`_timed_each`)."""
    return _timed_each({None: fn}, repeats, min_time, warmup)[None]


def _median_seconds(fn, repeats: int, min_time: float = 0.0, warmup: bool = False) -> float:
    """Median wall seconds of one call of fn over `repeats` timings (`_timed`)."""
    return _timed(fn, repeats, min_time, warmup)[0]


@contextmanager
def _threads(n: int):
    """Run the block with numba on `n` threads, then restore the count."""
    import numba

    previous = numba.get_num_threads()
    numba.set_num_threads(n)
    try:
        yield
    finally:
        numba.set_num_threads(previous)


def _cpu_busy_s() -> float | None:
    """Busy CPU-seconds of the whole machine since boot (Linux /proc/stat), or None."""
    try:
        fields = [int(x) for x in Path("/proc/stat").read_text().split("\n", 1)[0].split()[1:]]
    except (OSError, ValueError):
        return None
    idle = fields[3] + (fields[4] if len(fields) > 4 else 0)  # idle + iowait
    return (sum(fields[:8]) - idle) / os.sysconf("SC_CLK_TCK")  # user .. steal; guest is inside user


@contextmanager
def _cpu_probe():
    """On exit, the dict holds the average CPUs this process used (ours) and the rest of the machine (others)."""
    result = dict(ours=0.0, others=None)
    wall0, cpu0, busy0 = time.perf_counter(), time.process_time(), _cpu_busy_s()
    try:
        yield result
    finally:
        wall = max(time.perf_counter() - wall0, 1e-9)
        ours = time.process_time() - cpu0
        result["ours"] = ours / wall
        busy1 = _cpu_busy_s()
        if busy0 is not None and busy1 is not None:
            result["others"] = max(0.0, (busy1 - busy0 - ours) / wall)


def _ratio(a, b):
    """a / b, or None where either is missing."""
    return None if a is None or b is None or b == 0 else a / b


def _console_script() -> list[str]:
    """The command that runs the installed `accplat` CLI in a child process."""
    script = Path(sys.executable).parent / "accplat"
    if script.is_file():
        return [str(script)]
    return [sys.executable, "-c", "import sys; from accplat.cli import app; sys.argv[0] = 'accplat'; app()"]


def _run_child(args: list[str], env: dict | None = None, timeout: float = SUBPROCESS_TIMEOUT_S) -> dict:
    """Run a child to completion: wall seconds, exit code, its own peak RSS (os.wait4) and the tail of stderr."""
    with tempfile.TemporaryFile() as err:
        start = time.perf_counter()
        proc = subprocess.Popen(args, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=err, env=env)
        killer = threading.Timer(timeout, proc.kill)
        killer.start()
        try:
            _, status, usage = os.wait4(proc.pid, 0)
        finally:
            killer.cancel()
        wall = time.perf_counter() - start
        proc.returncode = os.waitstatus_to_exitcode(status)
        err.seek(0)
        tail = err.read().decode(errors="replace").strip().splitlines()[-3:]
    # ru_maxrss is in kilobytes on Linux, bytes on macOS.
    rss_mb = usage.ru_maxrss / (1024 * 1024 if sys.platform == "darwin" else 1024)
    return dict(wall_s=wall, rc=proc.returncode, peak_rss_mb=rss_mb, stderr=" | ".join(tail))


def _env(**extra) -> dict:
    """The environment for a child process, with `extra` set."""
    env = dict(os.environ)
    env.update(extra)
    return env


# ----------------------------------------------------------------------------------------------------------
# The measurements


def _scalar_batch(platoons: list[simulate.Platoon], a_lead: np.ndarray, num: config.Numerics) -> None:
    """The batch through the scalar kernel (`kernel._run_batch`, one platoon per thread at a time), packed as run_batch
    packs it: the reference the lanes path is measured against."""
    R, N = len(platoons), platoons[0].H0.size
    rows = [p.rows() for p in platoons]  # the kernel takes one parameter row and delay per vehicle
    stacked = (np.array([r[0] for r in rows]), np.array([r[1] for r in rows], dtype=np.int64), *stack(platoons)[2:])
    semi, floor, hist = simulate._options(num)
    outputs = (np.empty(R, dtype=np.int64), np.empty(R), np.empty(R, dtype=np.int64),
               *(np.empty((R, N)) for _ in simulate.BATCH_FIELDS))
    kernel._run_batch(*(np.ascontiguousarray(x) for x in stacked), np.ascontiguousarray(a_lead), float(num.dt), semi,
                      floor, float(num.collision_threshold), hist, False, False, *outputs)


def _kernel(model: str, sizes: dict, repeats: int, notes: list) -> dict:
    """Kernel throughput: one platoon, and the batch through the scalar path on 1 core, and through the lanes and
    the scalar path on all cores (the lanes on one core: `_lanes_one_core`)."""
    import numba

    exp = experiment(model)
    _, a_full = square_wave(FULL_STEPS)
    num = exp.numerics
    one = [simulate.platoon(exp)]
    batch = batch_platoons(exp, sizes["batch"])
    a_batch = a_full[: sizes["batch_steps"]]
    all_threads = int(numba.config.NUMBA_NUM_THREADS)
    out = {}
    with _threads(1):
        secs = _median_seconds(lambda: simulate.run_batch(one, a_full, num), repeats, sizes["min_time"])
        out["one_platoon"] = VEHICLES * FULL_STEPS / secs
        secs = _median_seconds(lambda: _scalar_batch(batch, a_batch, num), repeats, warmup=True)
        out["scalar_batch_one_core"] = len(batch) * VEHICLES * a_batch.size / secs
    with _threads(all_threads), _cpu_probe() as load:
        secs, out["batch_all_cores_spread"] = _timed(lambda: simulate.run_batch(batch, a_batch, num), max(repeats, 3),
                                                     min_time=sizes["lanes_min_time"], warmup=True)
        out["batch_all_cores"] = len(batch) * VEHICLES * a_batch.size / secs
        secs = _median_seconds(lambda: _scalar_batch(batch, a_batch, num), repeats, warmup=True)
        out["scalar_batch_all_cores"] = len(batch) * VEHICLES * a_batch.size / secs
    if load["ours"] < 0.9 * all_threads:
        others = "" if load["others"] is None else f", other processes {load['others']:.2f} CPUs"
        notes.append(f"kernel {model}, batch on {all_threads} threads: this process got only {load['ours']:.2f} "
                     f"CPUs on average{others}; its all-cores number and the speed-up are understated "
                     "(rerun on an idle machine)")
    return out


def _baselines(sizes: dict, repeats: int, notes: list) -> dict:
    """Throughput of the NumPy and pure-Python baselines (checked against the kernel first)."""
    exp = experiment("simple")
    _, a_full = square_wave(FULL_STEPS)
    p = simulate.platoon(exp)
    one_args = tuple(np.asarray(x)[None] for x in (p.params, p.delay_steps, p.H0, p.v0, p.a0, p.v_lead0))
    batch_args = stack(batch_platoons(exp, sizes["batch"]))
    out = {}

    steps = sizes["numpy_one_steps"]
    a = a_full[:steps]
    secs = _median_seconds(lambda: baselines.numpy_platoons(*one_args, a, DT), repeats)
    out["numpy_one_platoon"] = VEHICLES * steps / secs

    steps_b = sizes["numpy_batch_steps"]
    a = a_full[:steps_b]
    secs = _median_seconds(lambda: baselines.numpy_platoons(*batch_args, a, DT), repeats)
    out["numpy_batch"] = sizes["batch"] * VEHICLES * steps_b / secs

    steps_p = sizes["python_steps"]
    a = list(a_full[:steps_p])
    secs = _median_seconds(lambda: baselines.python_platoon(p.params, p.delay_steps, p.H0, p.v0, p.a0, p.v_lead0,
                                                            a, DT), repeats)
    out["python_one_platoon"] = VEHICLES * steps_p / secs
    notes.append(f"baselines (simple model, 10 followers): numpy one platoon timed on {steps} steps, numpy batch "
                 f"of {sizes['batch']} on {steps_b} steps, pure Python on {steps_p} steps of the same leader; "
                 f"throughput scaled to vehicle-steps/s")

    sumo, note = sumo_one_platoon(sizes["sumo_steps"], repeats)
    out["sumo_one_platoon"] = sumo
    notes.append(note)
    return out


def _sumo_files(folder: Path, v_lead0: float, road_m: float = 20000.0) -> tuple[Path, Path]:
    """A straight one-lane road and a leader + 10 ACC followers at the kernel's equilibrium spacing."""
    net = folder / "road.net.xml"
    net.write_text(f"""<?xml version="1.0" encoding="UTF-8"?>
<net version="1.9" junctionCornerDetail="5" limitTurnSpeed="5.50">
    <location netOffset="0.00,0.00" convBoundary="0.00,0.00,{road_m:.2f},0.00"
              origBoundary="0.00,0.00,{road_m:.2f},0.00" projParameter="!"/>
    <edge id="road" from="start" to="end" priority="-1">
        <lane id="road_0" index="0" speed="40.00" length="{road_m:.2f}" shape="0.00,-1.60 {road_m:.2f},-1.60"/>
    </edge>
    <junction id="start" type="dead_end" x="0.00" y="0.00" incLanes="" intLanes="" shape="0.00,0.00 0.00,-3.20"/>
    <junction id="end" type="dead_end" x="{road_m:.2f}" y="0.00" incLanes="road_0" intLanes=""
              shape="{road_m:.2f},-3.20 {road_m:.2f},0.00"/>
</net>
""")
    length, gap = 5.0, 1.0 * v_lead0  # D = 5 m; equilibrium headway h v = 16 m
    front = VEHICLES * (length + gap) + 10.0
    vehicles = [f'    <vehicle id="leader" type="leader" route="r" depart="0" departLane="0" '
                f'departPos="{front:.2f}" departSpeed="{v_lead0:.2f}" insertionChecks="none"/>']
    for n in range(1, VEHICLES + 1):
        vehicles.append(f'    <vehicle id="f{n}" type="acc" route="r" depart="0" departLane="0" '
                        f'departPos="{front - n * (length + gap):.2f}" departSpeed="{v_lead0:.2f}" '
                        f'insertionChecks="none"/>')
    routes = folder / "platoon.rou.xml"
    routes.write_text(f"""<?xml version="1.0" encoding="UTF-8"?>
<routes>
    <vType id="leader" accel="5" decel="5" emergencyDecel="9" sigma="0" length="{length}" minGap="0" maxSpeed="40"
           speedDev="0"/>
    <vType id="acc" carFollowModel="ACC" accel="{A_MAX}" decel="{A_MAX}" emergencyDecel="9" sigma="0" tau="1.0"
           length="{length}" minGap="0" maxSpeed="32" speedDev="0"/>
    <route id="r" edges="road"/>
{chr(10).join(vehicles)}
</routes>
""")
    return net, routes


def sumo_one_platoon(steps: int, repeats: int) -> tuple[float | None, str]:
    """Vehicle-steps/s of SUMO's ACC model for 10 followers behind the square-wave leader at 0.01 s, or None."""
    try:
        import libsumo
    except ImportError:
        return None, "SUMO row skipped: libsumo not installed (optional extra `bench`: eclipse-sumo, libsumo)"
    v_lead0, a_lead = square_wave(steps)
    # The leader's speed after each step, as the kernel integrates it (speed floor at 0).
    v_target = np.maximum(v_lead0 + np.cumsum(a_lead) * DT, 0.0).tolist()
    times = []
    try:
        with tempfile.TemporaryDirectory(prefix="accplat-sumo-") as tmp:
            net, routes = _sumo_files(Path(tmp), v_lead0)
            cmd = ["sumo", "-n", str(net), "-r", str(routes), "--step-length", f"{DT}", "--begin", "0",
                   "--no-step-log", "true", "--no-warnings", "true", "--collision.action", "none",
                   "--time-to-teleport", "-1", "--seed", "1"]
            for _ in range(max(1, repeats)):
                libsumo.start(cmd)
                try:
                    libsumo.simulationStep()  # inserts the platoon at t = 0
                    count = libsumo.vehicle.getIDCount()
                    if count != VEHICLES + 1:
                        raise RuntimeError(f"{count} of {VEHICLES + 1} vehicles inserted")
                    libsumo.vehicle.setSpeedMode("leader", 0)  # follow setSpeed exactly, no safety checks
                    set_speed, step = libsumo.vehicle.setSpeed, libsumo.simulationStep
                    t0 = time.perf_counter()
                    for s in range(steps):
                        set_speed("leader", v_target[s])
                        step()
                    times.append(time.perf_counter() - t0)
                finally:
                    libsumo.close()
    except Exception as e:  # noqa: BLE001 - an optional speed reference must not sink the benchmark
        return None, f"SUMO row skipped: libsumo failed ({type(e).__name__}: {e})"
    version = getattr(libsumo, "__version__", None) or "?"
    return (VEHICLES * steps / statistics.median(times),
            f"SUMO (libsumo {version}, ACC car-following model, 10 followers, step 0.01 s, {steps} steps): "
            f"{SUMO_LABEL}")


def _jit(repeats: int, notes: list) -> dict:
    """numba cold compile time (empty cache, child process) and the start-up of `accplat --help` and a warm run."""
    out = {}
    with tempfile.TemporaryDirectory(prefix="accplat-numba-") as cache:
        probe = [sys.executable, "-c", _JIT_PROBE]
        cold = _run_child(probe, _env(NUMBA_CACHE_DIR=cache))
        warm = [_run_child(probe, _env(NUMBA_CACHE_DIR=cache)) for _ in range(max(1, repeats))]
    bad = [r for r in [cold, *warm] if r["rc"] != 0]
    if bad:
        raise RuntimeError(f"the compile probe failed (exit {bad[0]['rc']}): {bad[0]['stderr']}")
    warm_s = statistics.median(r["wall_s"] for r in warm)
    out["cold_compile_s"] = cold["wall_s"] - warm_s
    notes.append("cold_compile_s: a fresh interpreter importing accplat.simulate and running a tiny batch through "
                 f"the lanes, two platoons through the scalar loop and one trajectory took {cold['wall_s']:.2f} s "
                 f"with an empty NUMBA_CACHE_DIR and {warm_s:.2f} s with that cache filled; the difference is "
                 "reported")

    script = _console_script()
    for key, args in (("help_s", ["--help"]), ("list_s", ["list"]), ("laws_s", ["laws"])):
        runs = [_run_child([*script, *args]) for _ in range(max(1, repeats))]
        if any(r["rc"] != 0 for r in runs):
            raise RuntimeError(f"accplat {' '.join(args)} failed: {runs[0]['stderr']}")
        out[key] = statistics.median(r["wall_s"] for r in runs)

    sim = [*script, "simulate", "--vehicles", str(VEHICLES), "--duration", "300", "--json"]
    first = _run_child(sim)  # fills the default numba cache if it is empty
    if first["rc"] != 0:
        raise RuntimeError(f"accplat simulate failed: {first['stderr']}")
    out["simulate_warm_s"] = statistics.median(_run_child(sim)["wall_s"] for _ in range(max(1, repeats)))
    return out


def _reproduce(notes: list) -> dict:
    """`accplat reproduce` into empty results folders: cold (empty numba cache), then warm (that cache, filled)."""
    script = _console_script()
    with tempfile.TemporaryDirectory(prefix="accplat-bench-") as tmp:
        tmp = Path(tmp)
        cache = tmp / "numba-cache"
        cache.mkdir()
        env = _env(NUMBA_CACHE_DIR=str(cache))
        runs = {}
        for name in ("cold", "warm"):
            results = tmp / f"results-{name}"
            results.mkdir()
            runs[name] = _run_child([*script, "--results-dir", str(results), "reproduce"], env)
        warm = [*script, "--results-dir", str(tmp / "results-warm")]
        if runs["warm"]["rc"] == 0:  # into the warm folder again: every table, figure and recording current
            runs["noop"] = _run_child([*warm, "reproduce"], env)
            status = [_run_child([*warm, "status"], env) for _ in range(3)]
    failed = {k: r for k, r in runs.items() if r["rc"] != 0}
    if failed:
        for name, r in failed.items():
            notes.append(f"reproduce ({name}) exited with code {r['rc']} after {r['wall_s']:.1f} s: {r['stderr']}")
        return dict(warm_s=None, cold_s=None, noop_s=None, status_s=None, peak_rss_mb=None)
    notes.append("reproduce: `accplat --results-dir <empty folder> reproduce`, cold = empty NUMBA_CACHE_DIR "
                 "(compile included), warm = the same cache filled, noop = once more into the warm folder (nothing "
                 "to redo); status_s: `accplat status` on that folder, median of 3; peak_rss_mb is the larger of "
                 f"cold and warm (cold {runs['cold']['peak_rss_mb']:.0f} MB, warm {runs['warm']['peak_rss_mb']:.0f} "
                 "MB)")
    return dict(warm_s=runs["warm"]["wall_s"], cold_s=runs["cold"]["wall_s"], noop_s=runs["noop"]["wall_s"],
                status_s=statistics.median(r["wall_s"] for r in status),  # exit 0: all current
                peak_rss_mb=max(runs[k]["peak_rss_mb"] for k in ("cold", "warm")))


def _machine(load_at_start: list | None = None) -> dict:
    """What the numbers were measured on: CPUs, load, versions."""
    import numba

    try:
        usable = len(os.sched_getaffinity(0))
    except AttributeError:
        usable = os.cpu_count()
    try:
        layer = numba.threading_layer()
    except ValueError:
        layer = None
    return dict(cpu_count=os.cpu_count(), usable_cpus=usable, cpu_model=store.cpu_model(), platform=platform.platform(),
                python=platform.python_version(), numpy=np.__version__, numba=numba.__version__,
                numba_threads=int(numba.config.NUMBA_NUM_THREADS), threading_layer=layer,
                load_average_at_start=load_at_start)


def _write_atomic(path: Path, payload: dict) -> None:
    """bench.json, written atomically."""
    text = json.dumps(payload, indent=2, sort_keys=False, allow_nan=False) + "\n"
    store.atomic_write_bytes(path, lambda tmp: tmp.write_text(text))


def _finite(x):
    """NaN / inf -> None, recursively, so the JSON is strict."""
    if isinstance(x, dict):
        return {k: _finite(v) for k, v in x.items()}
    if isinstance(x, list):
        return [_finite(v) for v in x]
    if isinstance(x, (float, np.floating)):
        return float(x) if math.isfinite(x) else None
    if isinstance(x, np.integer):
        return int(x)
    return x


def run_bench(quick: bool = False, repeats: int = 3, results_dir: Path | None = None, *,
              sizes: dict | None = None) -> dict:
    """Run every measurement (see the module docstring); write and return the result.

    quick: shorter batches and baselines, and no `accplat reproduce` (its fields are null).
    sizes: overrides of SIZES entries (batch, batch_steps, numpy_*_steps, python_steps, sumo_steps,
    check_steps, check_batch, min_time, lanes_min_time), e.g. a small batch for the test suite.
    """
    import numba

    started = time.perf_counter()
    load_at_start = list(os.getloadavg()) if hasattr(os, "getloadavg") else None
    size = dict(SIZES["quick" if quick else "full"], **(sizes or {}))
    notes: list[str] = [f"mode: {'quick' if quick else 'full'}; medians of {repeats} repeats; vehicle-steps = "
                        "followers x update steps; dt = 0.01 s, 10 followers, square-wave leader "
                        "(16 m/s, +-1 m/s^2, T_p = 20 s)"]

    # First calls: compile, or load numba's on-disk cache.
    _, a_full = square_wave(FULL_STEPS)
    exp = experiment("simple", 10)
    t0 = time.perf_counter()
    simulate.run_batch([simulate.platoon(exp)], a_full[:10], exp.numerics)
    t1 = time.perf_counter()
    simulate.run_trajectory(simulate.platoon(exp), a_full[:10], exp.numerics)
    t2 = time.perf_counter()
    notes.append(f"first call in this process (compile or numba cache load, excluded from throughput): "
                 f"run_batch {t1 - t0:.2f} s, run_trajectory {t2 - t1:.2f} s")

    worst = check_baselines(size["check_steps"], size["check_batch"])
    notes.append(f"equality check passed before timing: numpy and python baselines vs the kernel, simple and "
                 f"general models, {size['check_steps']} steps, max |diff| = {worst:.3g} (rtol 1e-9)")

    notes.append(f"kernel: one platoon = 300 s ({FULL_STEPS} steps); batch = {size['batch']} platoons "
                 f"(vehicle 1 offset dx in [0, 1] m) over {size['batch_steps']} steps; one core = "
                 f"numba.set_num_threads(1), all cores = {numba.config.NUMBA_NUM_THREADS} threads; timed through "
                 "simulate.run_batch (argument packing included); every lanes case on one core (simple, general, "
                 "their rings, the laws) in one set, round by round, after a warm-up of each, each timing at least "
                 f"{size['lanes_min_time']:g} s")
    notes.append(f"ring: the same batch size, vehicles and steps on a ring of {RING_LENGTH:g} m (no leader; vehicle "
                 f"1 follows vehicle {VEHICLES}; uniform flow at 16 m/s, H = 16 m, D = {RING_D:g} m; vehicle 1 moved "
                 f"back by dx in [{-RING_DX[1]:g}, {-RING_DX[0]:g}] m) through the lanes on one core, timed in the "
                 "one-core lanes set; ring_vs_open_* = ring / open road")
    with _cpu_probe() as load:
        # the per-core figures first, every case interleaved with every other
        lanes = _lanes_one_core(size, repeats)
        kernel_rows = {model: _kernel(model, size, repeats, notes) for model in MODELS}
        for model in MODELS:
            kernel_rows[model].update(batch_one_core=lanes[model][0], batch_one_core_spread=lanes[model][1])
        kernel_rows["ring"] = {model: dict(batch_one_core=lanes[f"ring {model}"][0],
                                           batch_one_core_spread=lanes[f"ring {model}"][1]) for model in MODELS}
        law_rows = {law: lanes.get(law, lanes["simple"])[0] for law in LAW_MODELS}
        noise_rows = {name: dict(rate=lanes[f"noise {name}"][0], spread=lanes[f"noise {name}"][1],
                                 cost=_ratio(lanes["simple"][0], lanes[f"noise {name}"][0])) for name in NOISE_CASES}
        with _threads(1):
            single = _single_run(size, repeats, notes)
        base = _baselines(size, repeats, notes)
    others_cpus = load["others"]
    if load["others"] is not None and load["others"] > 0.25:
        notes.append(f"other processes used {load['others']:.2f} CPUs on average while this process timed the "
                     "kernel and the baselines: the numbers may be low; rerun on an idle machine")
    jit = _jit(repeats, notes)
    if quick:
        rep = dict(warm_s=None, cold_s=None, noop_s=None, status_s=None, peak_rss_mb=None)
        notes.append("reproduce skipped in quick mode")
    else:
        rep = _reproduce(notes)

    ks = kernel_rows["simple"]
    ratios = dict(
        kernel_vs_numpy_one_platoon=_ratio(ks["one_platoon"], base["numpy_one_platoon"]),
        kernel_batch_vs_numpy_batch=_ratio(ks["batch_one_core"], base["numpy_batch"]),
        kernel_batch_all_cores_vs_numpy_batch=_ratio(ks["batch_all_cores"], base["numpy_batch"]),
        kernel_vs_python_one_platoon=_ratio(ks["one_platoon"], base["python_one_platoon"]),
        kernel_vs_sumo_one_platoon=_ratio(ks["one_platoon"], base["sumo_one_platoon"]),
        parallel_speedup_simple=_ratio(ks["batch_all_cores"], ks["batch_one_core"]),
        parallel_speedup_general=_ratio(kernel_rows["general"]["batch_all_cores"],
                                        kernel_rows["general"]["batch_one_core"]),
        general_vs_simple_one_platoon=_ratio(kernel_rows["general"]["one_platoon"], ks["one_platoon"]),
        **{f"ring_vs_open_{model}": _ratio(kernel_rows["ring"][model]["batch_one_core"],
                                           kernel_rows[model]["batch_one_core"]) for model in MODELS},
    )
    notes.append("ratios use the simple model; kernel_batch_vs_numpy_batch compares one core with NumPy's one "
                 "core, kernel_batch_all_cores_vs_numpy_batch uses every core for the kernel")
    notes.append(f"bench wall time {time.perf_counter() - started:.1f} s")
    notes.append("laws: the same batch through the lanes on one core for each law (cacc: kappa = 0.5, theta = 0.1 s; "
                 "idm: Treiber et al.'s parameters; ovm: a_ov = 2/s behind a leader at 10 m/s), in the one-core lanes "
                 "set (davis's is the simple model's case)")
    machine = _machine(load_at_start)
    machine.update(load_average_at_end=list(os.getloadavg()) if hasattr(os, "getloadavg") else None,
                   other_processes_cpus=others_cpus)
    result = _finite(dict(kernel=kernel_rows, laws=law_rows, noise=noise_rows, single_run=single, baselines=base,
                          ratios=ratios, jit=jit, reproduce=rep, machine=machine, notes=notes))
    _write_atomic(Path("results") / "bench.json" if results_dir is None else Path(results_dir) / "bench.json",
                  result)
    return result


# ----------------------------------------------------------------------------------------------------------
# The table


def _num(x, unit: str = "") -> str:
    """A number for the table, with its unit; "-" where it is missing."""
    if x is None:
        return "n/a"
    return f"{x:.3g}{unit}"


def _pct(x) -> str:
    """A fraction as a percentage for the table; "n/a" where it is missing."""
    return "n/a" if x is None else f"{x:.0%}"


def targets(result: dict) -> list[tuple[str, str, bool | str | None]]:
    """(what, measured, met) for each target; met is None where the measurement is missing, and "noisy" where a
    figure misses its target but the repeats behind it (a per-core rate; both rates of a two-core speed-up; both
    sides of a single-run ratio) spread by more than NOISY_SPREAD."""
    k, r, j = result["kernel"], result["ratios"], result["jit"]

    def check(value, target):
        """Whether a measured value meets its target (None where it was not measured)."""
        return None if value is None else value >= target

    rows = []
    for model, key in (("simple", "simple_per_core"), ("general", "general_per_core")):
        val, spread = k[model]["batch_one_core"], k[model].get("batch_one_core_spread")
        met = check(val, TARGETS[key])
        if met is False and (spread is None or spread > NOISY_SPREAD):
            met = "noisy"  # below the target, but the repeats disagree too much to say so
        rows.append((f"kernel {model} >= {TARGETS[key]:.0e} vehicle-steps/s per core (lanes, batch of 1000)",
                     _num(val) + ("" if spread is None else f" (spread {spread:.0%})"), met))
    for model in MODELS:
        s = r[f"parallel_speedup_{model}"]
        met = check(s, TARGETS["parallel_2_cores"])
        spreads = [k[model].get("batch_one_core_spread"), k[model].get("batch_all_cores_spread")]
        if met is False and any(x is None or x > NOISY_SPREAD for x in spreads):
            met = "noisy"
        rows.append((f"batch speed-up on 2 cores >= {TARGETS['parallel_2_cores']}x ({model})",
                     _num(s, "x"), met))
    for name, row in (result.get("noise") or {}).items():
        rows.append((f"noise ({name}) <= {TARGETS['noise_vs_noiseless']}x the noiseless lanes time (davis, simple"
                     ", 1 core)" if name == "acceleration" else f"noise ({name}): times the noiseless lanes time",
                     _num(row["cost"], "x"), None if row["cost"] is None or name != "acceleration" else
                     row["cost"] <= TARGETS["noise_vs_noiseless"]))
    laws_row = result.get("laws") or {}
    for law in LAWS_HELD_TO_DAVIS:
        ratio = _ratio(laws_row.get(law), laws_row.get("davis"))
        rows.append((f"{law} >= {TARGETS['law_vs_davis']}x davis's rate (lanes, 1 core, same process)",
                     _num(ratio, "x"), check(ratio, TARGETS["law_vs_davis"])))
    rows.append((f"kernel vs numpy, one platoon >= {TARGETS['numpy_one_platoon']:.0f}x",
                 _num(r["kernel_vs_numpy_one_platoon"], "x"),
                 check(r["kernel_vs_numpy_one_platoon"], TARGETS["numpy_one_platoon"])))
    rows.append((f"kernel vs numpy, batch of 1000 >= {TARGETS['numpy_batch']:.0f}x (1 core each; all cores)",
                 f"{_num(r['kernel_batch_vs_numpy_batch'], 'x')}; "
                 f"{_num(r['kernel_batch_all_cores_vs_numpy_batch'], 'x')}",
                 check(r["kernel_batch_vs_numpy_batch"], TARGETS["numpy_batch"])))
    rep = result.get("reproduce") or {}
    for what, key, value in (("accplat --help", "help_s", j.get("help_s")), ("accplat list", "list_s", j.get("list_s")),
                             ("accplat laws", "laws_s", j.get("laws_s")),
                             ("accplat simulate --json, warm", "simulate_s", j.get("simulate_warm_s")),
                             ("accplat status, everything current", "status_s", rep.get("status_s")),
                             ("accplat reproduce, everything current", "noop_reproduce_s", rep.get("noop_s"))):
        rows.append((f"{what} <= {TARGETS[key]:g} s", _num(value, " s"),
                     None if value is None else value <= TARGETS[key]))
    return rows


def format_table(result: dict) -> str:
    """The benchmark as a text table, with the ratios and the targets."""
    k, b, r, j, rep, m = (result[key] for key in ("kernel", "baselines", "ratios", "jit", "reproduce", "machine"))
    w = 44
    lines = [f"accplat benchmark: {m.get('cpu_model')}, {m.get('cpu_count')} CPUs, python {m.get('python')}, "
             f"numpy {m.get('numpy')}, numba {m.get('numba')}",
             "",
             "headline (simple model, kernel / baseline)",
             f"  {'kernel vs numpy, one platoon':{w}} {_num(r['kernel_vs_numpy_one_platoon'], 'x'):>12}",
             f"  {'kernel vs numpy, batch (1 core each)':{w}} {_num(r['kernel_batch_vs_numpy_batch'], 'x'):>12}",
             f"  {'kernel vs numpy, batch (kernel on all cores)':{w}} "
             f"{_num(r['kernel_batch_all_cores_vs_numpy_batch'], 'x'):>12}",
             f"  {'kernel vs pure Python, one platoon':{w}} {_num(r['kernel_vs_python_one_platoon'], 'x'):>12}",
             f"  {'kernel vs SUMO ACC, one platoon (*)':{w}} {_num(r['kernel_vs_sumo_one_platoon'], 'x'):>12}",
             "",
             f"throughput, vehicle-steps/s {'':{w - 28}} {'simple':>12} {'general':>12}"]
    for key, label in (("one_platoon", "kernel, one platoon, 1 core"),
                       ("batch_one_core", "kernel, batch (lanes), 1 core"),
                       ("batch_all_cores", f"kernel, batch (lanes), {m.get('numba_threads')} cores"),
                       ("scalar_batch_one_core", "kernel, batch (scalar), 1 core"),
                       ("scalar_batch_all_cores", f"kernel, batch (scalar), {m.get('numba_threads')} cores")):
        lines.append(f"  {label:{w}} {_num(k['simple'].get(key)):>12} {_num(k['general'].get(key)):>12}")
    lines.append(f"  {'parallel speed-up':{w}} {_num(r['parallel_speedup_simple'], 'x'):>12} "
                 f"{_num(r['parallel_speedup_general'], 'x'):>12}")
    ring = k.get("ring") or {}
    if ring:
        rates = [_num((ring.get(model) or {}).get("batch_one_core")) for model in MODELS]
        spreads = [f"{_pct((ring.get(model) or {}).get('batch_one_core_spread'))} / "
                   f"{_pct(k[model].get('batch_one_core_spread'))}" for model in MODELS]
        lines.append(f"  {'kernel, ring batch (lanes), 1 core':{w}} {rates[0]:>12} {rates[1]:>12}")
        lines.append(f"  {'spread of the repeats, ring / open road':{w}} {spreads[0]:>12} {spreads[1]:>12}")
        lines.append(f"  {'ring / open road, batch (lanes), 1 core':{w}} "
                     f"{_num(r.get('ring_vs_open_simple'), 'x'):>12} {_num(r.get('ring_vs_open_general'), 'x'):>12}")
    laws = result.get("laws") or {}
    if laws:
        lines += ["", f"control laws, batch (lanes), 1 core {'':{w - 36}} {'steps/s':>12} {'rate/davis':>12}"]
        for law, rate in laws.items():
            lines.append(f"  {law:{w}} {_num(rate):>12} {_num(_ratio(rate, laws.get('davis')), 'x'):>12}")
        lines.append("")
    single = result.get("single_run") or {}
    if single:
        lines += ["single run (run_trajectory), 1 core: reported, no longer a target",
                  f"  {'':{w}} {'path':>12} {'plain loop':>12} {'ratio':>8}"]
        for law, row in single.items():
            lines.append(f"  {law:{w}} {_num(row['path']):>12} {_num(row['plain']):>12} {_num(row['ratio'], 'x'):>8}")
        lines.append("")
    for key, label in (("numpy_one_platoon", "numpy, one platoon"), ("numpy_batch", "numpy, batch"),
                       ("python_one_platoon", "pure Python, one platoon"),
                       ("sumo_one_platoon", "SUMO ACC, one platoon (*)")):
        lines.append(f"  {label:{w}} {_num(b[key]):>12}")
    lines.append(f"  (*) {SUMO_LABEL}" + ("" if b["sumo_one_platoon"] is not None else "; libsumo not available"))
    m_load = [m.get("load_average_at_start"), m.get("load_average_at_end"), m.get("other_processes_cpus")]
    lines += ["",
              f"machine load: load average {m_load[0]} at the start, {m_load[1]} at the end; other processes "
              f"{_num(m_load[2])} CPUs on average while the kernel and baselines were timed",
              "",
              "start-up and end to end",
              f"  {'numba cold compile':{w}} {_num(j['cold_compile_s'], ' s'):>12}",
              f"  {'accplat --help':{w}} {_num(j['help_s'], ' s'):>12}",
              f"  {'accplat list':{w}} {_num(j.get('list_s'), ' s'):>12}",
              f"  {'accplat laws':{w}} {_num(j.get('laws_s'), ' s'):>12}",
              f"  {'accplat simulate (300 s, warm cache)':{w}} {_num(j['simulate_warm_s'], ' s'):>12}",
              f"  {'accplat status, everything current':{w}} {_num(rep.get('status_s'), ' s'):>12}",
              f"  {'accplat reproduce, everything current':{w}} {_num(rep.get('noop_s'), ' s'):>12}",
              f"  {'accplat reproduce, warm cache':{w}} {_num(rep['warm_s'], ' s'):>12}",
              f"  {'accplat reproduce, cold cache':{w}} {_num(rep['cold_s'], ' s'):>12}",
              f"  {'accplat reproduce, peak RSS':{w}} {_num(rep['peak_rss_mb'], ' MB'):>12}",
              "",
              "targets"]
    for what, measured, met in targets(result):
        mark = "n/a   " if met is None else "noisy " if met == "noisy" else ("met   " if met else "MISSED")
        lines.append(f"  [{mark}] {what}: {measured}")
    lines += ["", "notes"] + [f"  - {n}" for n in result["notes"]]
    return "\n".join(lines)
