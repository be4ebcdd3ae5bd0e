"""Linear analysis: the follower transfer function G(s), internal and string stability, k_min, and the
closed forms of Sec. 4 (Eqs. 4.15, 4.17, 4.24). NumPy only; every function broadcasts over its arguments.

Linearised about uniform flow, below the clips, a law's command changes by
dA = f_H dH + f_v dv_n + f_f dv_{n-1} + f_a da_{n-1}(t - theta) (its `linearise`, accplat.laws), and through the
shared actuator (tau, t_d, xi) vehicle n answers its predecessor's speed through

    G(s) = e^{-s t_d} (f_a e^{-s theta} s^2 + f_f s + f_H) / D(s),
    D(s) = tau s^3 + s^2 + e^{-s t_d} (xi s^2 - f_v s + f_H).

For Davis's law (f_H = alpha/h, f_v = -(alpha + k), f_f = k, f_a = 0) this is (docs/model.md)

    G(s) = e^{-s t_d} (k s + alpha/h) / D(s),
    D(s) = tau s^3 + s^2 + e^{-s t_d} (xi s^2 + (alpha + k) s + alpha/h),

and `analyse(alpha, k, h, ...)` is `analyse_linear` at those coefficients, in the same floating-point operations.
Below, c_H = f_H, c_v = -f_v, c_f = f_f and c_a = f_a.

String stable: D has no root with Re s >= 0 (internal stability of the single-follower loop) and
|G(i omega)| <= 1 for every omega > 0.
"""

from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor

import numpy as np

# Dominance margin for the tail of the argument principle: beyond omega_end, |Q| < this * |P|, so
# arg(1 + Q/P) stays within (-pi/6, pi/6) and D winds no further than P does.
_TAIL = 0.5
# A gain within this of 1 counts as <= 1: G(0) = 1 exactly, and round-off near omega -> 0 is ~1e-15.
GAIN_TOL = 1e-9
# "Unacceptable acceleration oscillations" (ref. [22], which we do not have): a resonant peak of |G(i omega)|
# at omega > 0 at least this high (docs/model.md). Without a threshold the class is ill-posed with a
# delay: |D(i omega)| then wiggles at every frequency, so |G| is never monotone.
RESONANCE_THRESHOLD = 0.9
# Beyond omega_end, |numerator| <= this * |P|, so |G| <= _NUM_TAIL / (1 - _TAIL) = 0.4 < RESONANCE_THRESHOLD:
# no peak that counts can hide past the grid.
_NUM_TAIL = 0.2
FEEDFORWARD_OMEGA_END = 200.0  # rad/s: how far the grid follows a law with feed-forward and no lag (_omega_end)


def transfer(omega, alpha, k, h, tau=0.0, td=0.0, xi=0.0):
    """G(i omega) of Davis's law."""
    s = 1j * np.asarray(omega, dtype=float)
    e = np.exp(-s * td)
    return e * (k * s + alpha / h) / (tau * s**3 + s**2 + e * (xi * s**2 + (alpha + k) * s + alpha / h))


def transfer_linear(omega, c_H, c_v, c_f, c_a=0.0, theta=0.0, tau=0.0, td=0.0, xi=0.0):
    """G(i omega) of any law, from its linearisation (module docstring)."""
    s = 1j * np.asarray(omega, dtype=float)
    e = np.exp(-s * td)
    num = c_f * s + c_H + c_a * np.exp(-s * theta) * s**2
    return e * num / (tau * s**3 + s**2 + e * (xi * s**2 + c_v * s + c_H))


def _numerator(s, c_H, c_f, c_a, theta):
    """G's numerator without e^{-s t_d}: Davis's c_f s + c_H exactly where c_a = 0 (the same bits), plus the
    feed-forward term c_a e^{-s theta} s^2 where the law has one."""
    num = c_f * s + c_H
    if np.any(c_a != 0):
        num = np.where(c_a != 0, num + c_a * np.exp(-s * theta) * s**2, num)
    return num


def linear_coefficients(model, v) -> tuple:
    """(c_H, c_v, c_f, c_a, theta) of a model's law at the equilibrium of speed v; `model` may hold arrays."""
    from .laws import LAWS, feedforward_delay

    f_H, f_v, f_f, f_a = LAWS[model.law].linearise(model, v)
    theta = np.asarray(feedforward_delay(model), dtype=float)
    return f_H, -np.asarray(f_v), f_f, f_a, theta + np.zeros_like(np.asarray(f_H, dtype=float))


def analyse_model(model, values: dict, v) -> dict:
    """The linear analysis of `model` with some parameters given as arrays (`values`, by name) at the equilibrium
    of speed v: Davis's (`analyse`, its closed-form low-frequency condition) for davis, the law's linearisation
    (`analyse_linear`) for any other law."""
    import dataclasses
    from types import SimpleNamespace

    def get(name):
        """A parameter: the given array, else the model's value."""
        return values.get(name, getattr(model, name))

    if model.law == "davis":
        return analyse(get("alpha"), get("k"), get("h"), get("tau"), get("td"), get("xi"))
    ns = SimpleNamespace(**{f.name: get(f.name) for f in dataclasses.fields(model)})
    return analyse_linear(*linear_coefficients(ns, v), tau=get("tau"), td=get("td"), xi=get("xi"))


def string_line(model, column: str, columns, row: str, rows, v) -> np.ndarray:
    """Per value of `column`: the smallest value on the grid `rows` (ascending) from which every larger grid
    value of `row` is string stable (`analyse_model`), NaN where the top of the grid is not: the string-stability
    line of a map, for laws without a closed form (cacc with a communication delay)."""
    columns, rows = np.asarray(columns, dtype=float), np.asarray(rows, dtype=float)
    C, R = np.meshgrid(columns, rows, indexing="ij")
    stable = analyse_model(model, {column: C, row: R}, v)["string_stable"]
    from_here_up = np.flip(np.logical_and.accumulate(np.flip(stable, axis=1), axis=1), axis=1)
    return np.where(from_here_up.any(axis=1), rows[np.argmax(from_here_up, axis=1)], np.nan)


def low_frequency_stable_linear(c_H, c_v, c_f, c_a=0.0, xi=0.0):
    """|G(i omega)| <= 1 as omega -> 0, from the omega^2 term of |D|^2 - |num|^2:
    c_v^2 - c_f^2 - 2 c_H (1 + xi - c_a) >= 0, for any tau, t_d, theta. For a law a = f(H, v, v_front) (c_a = 0,
    xi = 0) this is f_v^2 / 2 - f_dv f_v - f_H >= 0 with f_dv = f_f (dv = v_front - v, and f_v then taken at fixed
    dv), the criterion of R. E. Wilson and J. A. Ward, "Car-following models: fifty years of linear stability
    analysis - a mathematical perspective", Transp. Planning Technol. 34, 3 (2011); at Davis's coefficients it
    is alpha (alpha + 2k - 2 (1 + xi)/h) >= 0."""
    c_H, c_v, c_f, c_a, xi = (np.asarray(x, dtype=float) for x in (c_H, c_v, c_f, c_a, xi))
    return c_v**2 - c_f**2 - 2 * c_H * (1 + xi - c_a) >= -1e-12 * np.maximum(c_v**2, 1.0)


def low_frequency_stable(alpha, k, h, xi=0.0):
    """|G(i omega)| <= 1 as omega -> 0 iff alpha + 2k >= 2(1 + xi)/h, for any tau, t_d (the omega^2 term of
    |D|^2 - |num|^2). At xi = 0 this is Liang and Peng's alpha + 2k > 2/h."""
    return np.asarray(alpha) + 2 * np.asarray(k) >= 2 * (1 + np.asarray(xi)) / np.asarray(h) - 1e-12


def tau_max(alpha, k, h, xi=0.0):
    """Largest tau with string stability at t_d = 0 (from |D|^2 - |num|^2 >= 0, a cubic in omega^2):
    tau_max = (1 + xi)^2 / (2 [alpha + k - sqrt(alpha (alpha + 2k - 2(1 + xi)/h))]).
    NaN where the low-frequency condition already fails."""
    alpha, k, h, xi = np.broadcast_arrays(*(np.asarray(x, dtype=float) for x in (alpha, k, h, xi)))
    c0 = alpha * (alpha + 2 * k - 2 * (1 + xi) / h)
    with np.errstate(invalid="ignore"):
        out = (1 + xi) ** 2 / (2 * (alpha + k - np.sqrt(c0)))
    return np.where(c0 >= 0, out, np.nan)


def k_min(alpha, h=1.0):
    """Sec. 4: the smallest k that is string stable (alpha + 2k > 2/h) and makes omega (Eq. 4.13) real:
    k_min = max(1/h - alpha/2, 2 sqrt(alpha/h) - alpha)."""
    alpha = np.asarray(alpha, dtype=float)
    return np.maximum(1 / h - alpha / 2, 2 * np.sqrt(alpha / h) - alpha)


def _omega_end(c_H, c_v, c_f, c_a, tau, td, xi):
    """A frequency beyond which D's undelayed part P dominates: |delayed part| <= _TAIL |P| for all larger
    omega, so D(i omega) winds no further than P does. Found on a geometric grid (monotone tail). The feed-forward
    part of the numerator, c_a omega^2, does not decay against P when tau = 0: its limit is added to the peak
    gain instead (`_feedforward_limit`), so only the rest of the numerator is asked to fall below P here."""
    w = np.geomspace(1.0, 1e7, 400)[None, :]
    cH, cv, cf, ta, x = (np.asarray(v, dtype=float).reshape(-1, 1) for v in (c_H, c_v, c_f, tau, xi))
    ca = np.asarray(c_a, dtype=float).reshape(-1, 1)
    # tau > 0: P = tau s^3 + s^2 and the delayed part holds xi s^2; tau = 0 (neutral): P = s^2 (1 + xi e^{-s t_d}),
    # |P| >= omega^2 (1 - |xi|), and the delayed part is c_v s + c_H.
    q = np.abs(np.where(ta > 0, -x * w**2, 0.0) + 1j * cv * w + cH)
    p = np.where(ta > 0, w**2 * np.sqrt(1 + (ta * w) ** 2), w**2 * np.abs(1 - np.abs(x)))
    num = np.abs(1j * cf * w + cH)
    if np.any(ca != 0):  # tau > 0: |c_a| omega^2 falls below P too
        num = np.where((ca != 0) & (ta > 0), num + np.abs(ca) * w**2, num)
    ok = (q <= _TAIL * p) & (num <= _NUM_TAIL * p)
    # the first index after which every point dominates
    last_bad = np.where(~ok, np.arange(w.shape[1]), -1).max(axis=1)
    idx = np.minimum(last_bad + 1, w.shape[1] - 1)
    end = w[0, idx]
    td = np.asarray(td, dtype=float).reshape(-1)
    ta = ta.reshape(-1)
    # Feed-forward without a lag: |G| tends to c_a / |1 + xi e^{-i omega t_d}|, approached with terms of relative
    # size c_f / omega that oscillate with e^{-i omega theta}; with c_a near 1 they decide |G| <= 1 at frequencies of
    # order c_v^2 / c_f (a few rad/s for the gains of the paper's maps, 20 rad/s for k = 0.05), so the grid runs on
    # to FEEDFORWARD_OMEGA_END, and `_feedforward_limit` adds the limit itself.
    if np.any(ca != 0):
        end = np.where((ca.reshape(-1) != 0) & (ta == 0), np.maximum(end, FEEDFORWARD_OMEGA_END), end)
    # Neutral case (tau = 0, t_d > 0): end where e^{-i omega t_d} = 1, so P = -omega^2 (1 + xi) is real.
    neutral = (ta == 0) & (td > 0)
    period = np.where(td > 0, 2 * np.pi / np.where(td > 0, td, 1.0), 1.0)
    return np.where(neutral, np.ceil(end / period) * period, end)


def _grid(w_end: np.ndarray, n_lin: int, n_geo: int = 600) -> np.ndarray:
    """Per-row frequency grid: geometric from 1e-4 rad/s (where |G| -> 1) plus uniform up to omega_end."""
    geo = np.geomspace(1e-4, 10.0, n_geo)
    lin = np.linspace(0.0, 1.0, n_lin)[1:]
    w = np.concatenate([np.broadcast_to(geo, (w_end.size, geo.size)), w_end[:, None] * lin[None, :]], axis=1)
    w = np.sort(w, axis=1)
    return np.where(w <= w_end[:, None], w, w_end[:, None])  # the grid ends exactly at omega_end


def analyse(alpha, k, h, tau=0.0, td=0.0, xi=0.0, chunk_elems: int = 1_000_000, density: float = 1.0) -> dict:
    """`analyse_linear` for Davis's law, with the low-frequency condition in its closed form alpha + 2k >=
    2(1 + xi)/h (`low_frequency_stable`)."""
    shape = np.broadcast(*(np.asarray(v) for v in (alpha, k, h, tau, td, xi))).shape
    a, kk, hh, ta, d, x = [np.broadcast_to(np.asarray(v, dtype=float), shape).reshape(-1)
                           for v in (alpha, k, h, tau, td, xi)]
    zero = np.zeros(a.size)
    res = _analyse(a / hh, a + kk, kk, zero, zero, ta, d, x, low_frequency_stable(a, kk, hh, x), chunk_elems, density)
    return {name: v.reshape(shape) for name, v in res.items()}


def analyse_linear(c_H, c_v, c_f, c_a=0.0, theta=0.0, tau=0.0, td=0.0, xi=0.0, chunk_elems: int = 1_000_000,
                   density: float = 1.0) -> dict:
    """Internal stability, peak gain and string stability of any law from its linearisation (module docstring;
    `linear_coefficients`) for every parameter set (broadcast, flattened and restored). Returns arrays:
    internally_stable, unstable_roots, peak_gain, peak_omega, low_frequency_stable, string_stable, resonant,
    resonant_peak, oscillatory.

    Internal stability by the argument principle on the imaginary axis: with n = 3 (tau > 0) or 2
    (tau = 0) the number of roots of D in Re s > 0 is n/2 - Delta arg D(i omega)|_{0}^{inf} / pi. The
    winding is followed on a grid fine enough to resolve e^{-i omega t_d} (>= 16 points per turn) up to
    omega_end, and the rest of the way analytically (P = tau s^3 + s^2 dominates there). `density` scales
    the number of grid points (tests check that refining the grid changes no verdict). D(0) = c_H must be > 0.
    """
    shape = np.broadcast(*(np.asarray(v) for v in (c_H, c_v, c_f, c_a, theta, tau, td, xi))).shape
    args = [np.broadcast_to(np.asarray(v, dtype=float), shape).reshape(-1)
            for v in (c_H, c_v, c_f, c_a, theta, tau, td, xi)]
    lowf = low_frequency_stable_linear(args[0], args[1], args[2], args[3], args[7])
    res = _analyse(*args, lowf, chunk_elems, density)
    return {name: v.reshape(shape) for name, v in res.items()}


def _feedforward_limit(c_a, tau, xi):
    """sup of |G(i omega)| as omega -> infinity: c_a / (1 - |xi|) where tau = 0 (P = s^2 (1 + xi e^{-s t_d})
    then grows like the feed-forward term), 0 otherwise."""
    with np.errstate(divide="ignore"):
        return np.where((tau == 0) & (c_a != 0), np.abs(c_a) / np.abs(1 - np.abs(xi)), 0.0)


def _threads() -> int:
    """Threads for the analysis: NUMBA_NUM_THREADS where it is set (the kernel's setting), else the CPUs this
    process may run on."""
    try:
        return max(1, int(os.environ["NUMBA_NUM_THREADS"]))
    except (KeyError, ValueError):
        return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)


def _analyse(cH, cv, cf, ca, th, ta, d, x, lowf, chunk_elems, density) -> dict:
    """The argument principle and peak gain over chunks of cells (flat arrays), and the verdicts."""
    w_end = _omega_end(cH, cv, cf, ca, ta, d, x)
    # Grid points a cell needs: >= 16 per turn of e^{-i omega t_d}, >= 20 per rad/s, >= 1500 in all; and with a
    # feed-forward delay, >= 16 per turn of e^{-i omega theta}.
    need = (density * np.maximum(1500, np.maximum(w_end * (d + th) * 16 / (2 * np.pi), w_end * 20))).astype(
        np.int64) + 1
    n_geo = int(600 * density)
    need = np.minimum(need, 2_000_000)
    out = {name: np.empty(cH.size) for name in ("unstable_roots", "peak_gain", "peak_omega", "resonant_peak")}
    args = (cH, cv, cf, ca, th, ta, d, x)
    order = np.argsort(need)  # chunks of similar size, so no cell pays for the largest grid
    chunks = []
    lo = 0
    while lo < cH.size:
        # sorted by need: grow the chunk while its largest grid still fits in chunk_elems
        hi = lo + 1
        while hi < cH.size and (hi + 1 - lo) * (need[order[hi]] + n_geo) <= chunk_elems:
            hi += 1
        chunks.append(order[lo:hi])
        lo = hi

    def one(idx):
        """One chunk's cells, into their entries of `out` (the chunks' cells are disjoint)."""
        sub = {name: np.empty(idx.size) for name in out}
        _analyse_chunk(_grid(w_end[idx], int(need[idx].max()), n_geo), *(v[idx] for v in args), sub, slice(None))
        for name in out:
            out[name][idx] = sub[name]

    # NumPy releases the GIL inside its array operations, so chunks in threads use every core; each chunk's
    # numbers are computed alone, as in one thread, so they do not depend on the number of threads.
    threads = min(len(chunks), _threads())
    if threads <= 1:
        for idx in chunks:
            one(idx)
    else:
        with ThreadPoolExecutor(threads, thread_name_prefix="accplat-stability") as pool:
            for _ in pool.map(one, chunks):  # in order, so that the first failure is raised
                pass
    if np.any(ca != 0):
        out["peak_gain"] = np.maximum(out["peak_gain"], _feedforward_limit(ca, ta, x))
    neutral_bad = (ta == 0) & (d > 0) & (np.abs(x) >= 1)  # essential spectrum at Re s = ln|xi|/t_d >= 0
    roots = np.where(neutral_bad, np.maximum(out["unstable_roots"], 1), out["unstable_roots"])
    internal = roots == 0
    string = internal & lowf & (out["peak_gain"] <= 1 + GAIN_TOL)
    resonant = out["resonant_peak"] >= RESONANCE_THRESHOLD
    # `oscillatory`: our definition of the paper's "string stable but with unacceptable acceleration
    # oscillations" (ref. [22], which we do not have): string stable, and |G(i omega)| has a resonant peak at
    # some omega > 0 (it rises somewhere, then peaks) of height >= RESONANCE_THRESHOLD. `resonant_peak` is the
    # largest |G| after the first rise (0 where |G| is monotone on the grid).
    return dict(internally_stable=internal, unstable_roots=roots, peak_gain=out["peak_gain"],
                peak_omega=out["peak_omega"], low_frequency_stable=lowf, string_stable=string,
                resonant=resonant, resonant_peak=out["resonant_peak"], oscillatory=string & resonant)


def _analyse_chunk(w, cH, cv, cf, ca, th, ta, d, x, out, sl):
    """Argument principle and peak gain for one chunk of parameter sets, written into `out`."""
    w_end = w[:, -1]
    s = 1j * w
    e = np.exp(-s * d[:, None])
    lag = (ta > 0)[:, None]
    # D = P + Q: P the part that dominates at high frequency, Q the rest (see _omega_end).
    P = ta[:, None] * s**3 + s**2 + np.where(lag, 0.0, x[:, None] * s**2 * e)
    Q = e * (np.where(lag, x[:, None] * s**2, 0.0) + cv[:, None] * s + cH[:, None])
    D = P + Q
    gain = np.abs(e * _numerator(s, cH[:, None], cf[:, None], ca[:, None], th[:, None]) / D)
    # Argument principle: unwrapped phase of D from omega = 0 (D(0) = c_H > 0, arg 0) to omega_end.
    phase = np.unwrap(np.concatenate([np.zeros((w.shape[0], 1)), np.angle(D)], axis=1), axis=1)[:, -1]
    ratio_end = 1 + (Q / P)[:, -1]
    # arg P(i omega) = pi + atan(tau omega) continuously; at infinity pi + pi/2 (tau > 0) or pi (tau = 0).
    argP_end = np.pi + np.arctan(ta * w_end)
    argP_inf = np.where(ta > 0, 1.5 * np.pi, np.pi)
    unwrapped_P_end = phase - np.angle(ratio_end)
    total = unwrapped_P_end + (argP_inf - argP_end)
    n = np.where(ta > 0, 3, 2)
    out["unstable_roots"][sl] = np.maximum(0, np.rint(n / 2 - total / np.pi))
    j = np.argmax(gain, axis=1)
    out["peak_gain"][sl], out["peak_omega"][sl] = _refine_peak(w, gain, j, cH, cv, cf, ca, th, ta, d, x)
    # Resonance: |G| rises somewhere along omega (beyond round-off); its height is the largest |G| after
    # the first rise.
    rises = np.diff(gain, axis=1) > 1e-9 * gain[:, :-1]
    first = np.where(rises.any(axis=1), np.argmax(rises, axis=1), gain.shape[1])
    after = np.arange(gain.shape[1] - 1)[None, :] >= first[:, None]
    out["resonant_peak"][sl] = np.where(after, gain[:, 1:], 0.0).max(axis=1)


def _refine_peak(w, gain, j, cH, cv, cf, ca, th, ta, d, x, iterations: int = 40):
    """Golden-section search for the maximum of |G| between the grid neighbours of the grid maximum."""
    rows = np.arange(w.shape[0])
    lo = w[rows, np.maximum(j - 1, 0)]
    hi = w[rows, np.minimum(j + 1, w.shape[1] - 1)]
    g = (np.sqrt(5) - 1) / 2
    f = lambda om: np.abs(_transfer(om, cH, cv, cf, ca, th, ta, d, x))  # noqa: E731
    c, dd = hi - g * (hi - lo), lo + g * (hi - lo)
    fc, fd = f(c), f(dd)
    for _ in range(iterations):
        left = fc > fd
        hi = np.where(left, dd, hi)
        lo = np.where(left, lo, c)
        c, dd = hi - g * (hi - lo), lo + g * (hi - lo)
        fc, fd = f(c), f(dd)
    best_w = np.where(fc > fd, c, dd)
    best = np.maximum(np.maximum(fc, fd), gain[rows, j])
    return best, np.where(np.maximum(fc, fd) >= gain[rows, j], best_w, w[rows, j])


def _transfer(omega, c_H, c_v, c_f, c_a, theta, tau, td, xi):
    """G(i omega) as the chunks compute it: `transfer` at Davis's coefficients where c_a = 0."""
    s = 1j * np.asarray(omega, dtype=float)
    e = np.exp(-s * td)
    return e * _numerator(s, c_H, c_f, c_a, theta) / (tau * s**3 + s**2 + e * (xi * s**2 + c_v * s + c_H))


def _sinhc(omega, t):
    """sinh(omega t) / omega, with its omega -> 0 limit t (omega may be imaginary: then sin/|omega|)."""
    omega = np.asarray(omega, dtype=complex)
    small = np.abs(omega) < 1e-9
    safe = np.where(small, 1.0, omega)
    return np.where(small, t, np.sinh(safe * t) / safe)


def brake_closed_form(alpha, k, h=1.0, a_max=1.0, v0=32.0, b_max=None) -> dict:
    """Vehicle 1 behind a leader braking at a_max from v0 (Sec. 4), valid while vehicle 1's linear deceleration
    stays within its braking limit b_max (None: a_max, the paper's symmetric limit).

    With a braking limit apart from a_max, a_max here is the leader's rate (Eq. 4.1; the leader's profile does not
    change with b_max) and the linear solution, Eqs. 4.3-4.17, holds until vehicle 1's deceleration reaches b_max
    instead of a_max: `peak_deceleration` is the largest -x''(t) of Eq. 4.11 on [0, t0] (on a grid of 2001
    times), `within_braking_limit` whether it stays <= b_max. Eq. 4.24 has no limit in it (a_max cancels).

    Returns t0 = v0/a_max; H(t0) from Eq. 4.15; v(t0) twice: `v_t0_eq417` is Eq. 4.17 as printed, `v_t0` is
    the derivative of Eq. 4.4 worked out again,
        v(t0) = h a_max [1 - e^{-gamma t0} (cosh(omega t0) + (gamma h - 1)/(omega h) sinh(omega t0))],
    which agrees with the kernel where Eq. 4.17's transient coefficient does not (they differ only by terms
    of order e^{-(gamma - omega) t0}); and the no-collision bound of Eq. 4.24, alpha H(t0) / (h gamma), with
    gamma = (alpha + k)/2 (Eq. 4.16) and omega from Eq. 4.13 (the omega -> 0 limit taken where it vanishes;
    an imaginary omega turns cosh, sinh into cos, sin).
    """
    alpha, k = np.broadcast_arrays(np.asarray(alpha, dtype=float), np.asarray(k, dtype=float))
    t0 = v0 / a_max
    gamma = (alpha + k) / 2
    disc = (alpha + k) ** 2 - 4 * alpha / h
    omega = 0.5 * np.sqrt(disc + 0j)
    decay = np.exp(-gamma * t0)
    cosh = np.cosh(omega * t0)
    sinhc = _sinhc(omega, t0)
    H = (h * v0 - h * a_max * t0 + a_max * h / alpha * (h * (alpha + k) - 1) * (1 - decay * cosh)
         + h * a_max * (3 * alpha + k - h * (alpha + k) ** 2) / (2 * alpha) * decay * sinhc)  # Eq. 4.15
    v_printed = h * a_max * (1 - decay * (cosh + ((2 * omega**2 + alpha / h) * (2 * gamma * h - 1) - alpha * gamma)
                                          / alpha * sinhc))  # Eq. 4.17 as printed
    v = h * a_max * (1 - decay * (cosh + (gamma * h - 1) / h * sinhc))
    H = np.real(H)
    # Eq. 4.11: x'' = -a_max [1 - e^{-gamma t} (cosh(omega t) + (alpha - k) / (2 omega) sinh(omega t))]. (Eq. 4.12
    # as printed has (alpha - k) / omega there, twice Eq. 4.11's; the kernel follows Eq. 4.11, tests/test_mixed.py.)
    t = np.linspace(0.0, t0, 2001).reshape((-1,) + (1,) * alpha.ndim)
    decel = a_max * np.real(1 - np.exp(-gamma * t) * (np.cosh(omega * t) + (alpha - k) / 2 * _sinhc(omega, t)))
    peak = decel.max(axis=0)
    limit = a_max if b_max is None else b_max
    return dict(t0=np.full(alpha.shape, t0), H_t0=H, v_t0=np.real(v), v_t0_eq417=np.real(v_printed),
                v_bound=alpha * H / (h * gamma), omega_real=disc >= -1e-12 * (alpha + k) ** 2,
                peak_deceleration=peak, within_braking_limit=peak <= limit * (1 + 1e-12))


def platoon_analysis(alpha, k, h, tau=0.0, td=0.0, xi=0.0, n_omega: int = 20000) -> dict:
    """Linear analysis of a mixed platoon: parameters per follower (arrays of length N, vehicle 1 first; a number
    is the same for every vehicle).

    Below the clips the platoon is a cascade: vehicle n answers vehicle n - 1 through its own G_n, so the leader's
    speed reaches vehicle n through the product G_1 ... G_n. The cascade is internally stable iff every vehicle's
    loop is (its D_n has no root in Re s >= 0), and a disturbance of the leader's speed at frequency omega reaches
    the last vehicle amplified by |prod_n G_n(i omega)|. Returns per vehicle: internally_stable, string_stable,
    peak_gain (sup |G_n|, from `analyse`) and gain_to (sup over omega of |G_1 ... G_n|, on a geometric grid of
    `n_omega` points from 1e-4 rad/s to the largest omega_end of the vehicles, where every |G_n| has fallen
    below 0.4); and for the platoon: internally_stable_all, gain_to_last and omega_to_last (where it peaks).
    """
    arrays = np.broadcast_arrays(*(np.atleast_1d(np.asarray(v, dtype=float)) for v in (alpha, k, h, tau, td, xi)))
    a, kk, hh, ta, d, x = (np.ascontiguousarray(v) for v in arrays)
    each = analyse(a, kk, hh, ta, d, x)
    zero = np.zeros(a.size)
    w_end = float(_omega_end(a / hh, a + kk, kk, zero, ta, d, x).max())
    w = np.geomspace(1e-4, w_end, n_omega)
    # |prod G| accumulated vehicle by vehicle: one row of the grid at a time keeps memory at O(n_omega)
    product = np.ones(w.size)
    gain_to = np.empty(a.size)
    for n in range(a.size):
        product = product * np.abs(transfer(w, a[n], kk[n], hh[n], ta[n], d[n], x[n]))
        gain_to[n] = product.max()
    j = int(np.argmax(product))
    return dict(internally_stable=each["internally_stable"], string_stable=each["string_stable"],
                peak_gain=each["peak_gain"], gain_to=gain_to,
                internally_stable_all=bool(each["internally_stable"].all()),
                gain_to_last=float(product[j]), omega_to_last=float(w[j]))


def cascade_peak_gain(alpha, k, h, tau, td, xi, counts, n_omega: int = 4000) -> tuple[np.ndarray, np.ndarray]:
    """sup over omega of |prod_n G_n(i omega)| for many mixed platoons at once, each made of T vehicle types:
    parameters shaped (T, C) (type, platoon), `counts` (T,) the vehicles of each type. The product does not
    depend on the order of the vehicles, so a platoon of two types is two transfer functions and two powers.
    Returns the peak gain and its frequency per platoon (C,), on the geometric grid of `platoon_analysis`."""
    arrays = np.broadcast_arrays(*(np.asarray(v, dtype=float) for v in (alpha, k, h, tau, td, xi)))
    T, C = arrays[0].shape
    a, kk, hh, ta, d, x = (v.reshape(-1) for v in arrays)
    w_end = float(_omega_end(a / hh, a + kk, kk, np.zeros(a.size), ta, d, x).max())
    w = np.geomspace(1e-4, w_end, n_omega)
    log_gain = np.zeros((C, w.size))
    for t in range(T):  # one type at a time: memory O(C n_omega)
        g = np.abs(transfer(w[None, :], *(v[t][:, None] for v in arrays)))
        log_gain += counts[t] * np.log(g)
    j = np.argmax(log_gain, axis=1)
    return np.exp(log_gain[np.arange(C), j]), w[j]


# --- The ring: linear stability of its uniform flow (docs/ring-analysis.md) -----------------------------------------
#
# On a ring vehicle 1 follows vehicle N, so the chain closes on itself and a perturbation cannot leave: the uniform
# flow is stable iff every eigenvalue of the ring's linearisation, but the one that the conservation of the total
# headway pins at 0 (at 1 for the Euler map), decays. Vehicles are 0-based below (vehicle 1 of the paper is 0).

# A growth rate above -RING_TOL [1/s] counts as marginal, and `ring_stable` calls it not stable.
RING_TOL = 1e-9


def _ring_coefficients(models, v) -> list[tuple]:
    """Per vehicle: (f_H, f_v, f_vf, f_a, theta, tau, td, xi) as floats, from its law's `linearise` at speed v."""
    from .laws import LAWS, feedforward_delay

    out = []
    for m in models:
        f_H, f_v, f_vf, f_a = (float(x) for x in LAWS[m.law].linearise(m, v))
        out.append((f_H, f_v, f_vf, f_a, float(feedforward_delay(m)), float(m.tau), float(m.td), float(m.xi)))
    return out


def _headway_complement(n_states: int, n_veh: int) -> np.ndarray:
    """An orthonormal basis (n_states, n_states - 1) of the states with sum_n dH_n = 0 (H the first n_veh rows):
    the subspace that conservation of the total headway leaves invariant, without the conserved direction."""
    ell = np.zeros((n_states, 1))
    ell[:n_veh, 0] = 1.0
    q, _ = np.linalg.qr(ell, mode="complete")
    return q[:, 1:]


def _check_algebraic_loop(coef, where: str) -> None:
    """ValueError where every vehicle's acceleration is algebraic (tau = 0) and the feed-forward loop around the
    ring, prod_n f_a,n / (1 + xi_n), has modulus >= 1: a = (A) / (1 + xi) then has no solution, or only one of a
    neutral system whose continuous-time limit is ill-posed."""
    if all(c[5] == 0.0 for c in coef):
        loop = float(np.prod([c[3] / (1.0 + c[7]) for c in coef]))
        if abs(loop) >= 1.0:
            raise ValueError(f"{where}: the feed-forward loop around the ring has gain prod f_a/(1 + xi) = {loop:.6g}, "
                             "|gain| >= 1 with no lag (tau = 0): the continuous-time ring is ill-posed; give a dt")


def ring_matrix(models, v) -> np.ndarray:
    """The continuous-time Jacobian of the ring at its uniform flow of speed v (t_d = theta = 0 everywhere):
    states H_0..H_{N-1}, v_0..v_{N-1}, then a_n of each vehicle with tau_n > 0 in vehicle order. With tau_n = 0
    vehicle n's acceleration is algebraic, (1 + xi_n) a_n = f_H dH_n + f_v dv_n + f_vf dv_{n-1} + f_a a_{n-1}, a
    cyclic linear system around the ring, solved here; with tau_n > 0,
    tau_n da_n/dt = f_H dH_n + f_v dv_n + f_vf dv_{n-1} + f_a a_{n-1} - (1 + xi_n) a_n."""
    coef = _ring_coefficients(models, v)
    bad = [n + 1 for n, c in enumerate(coef) if c[4] != 0.0 or c[6] != 0.0]
    if bad:
        raise ValueError(f"ring_growth: vehicle {bad[0]} has a delay (t_d or theta > 0); the continuous-time ring "
                         "needs t_d = theta = 0 everywhere: give a dt for the Euler map")
    _check_algebraic_loop(coef, "ring_growth")
    n_veh = len(coef)
    lagged = [n for n, c in enumerate(coef) if c[5] > 0.0]
    a_index = {n: 2 * n_veh + j for j, n in enumerate(lagged)}
    dim = 2 * n_veh + len(lagged)
    K = np.zeros((n_veh, n_veh))  # K a = R x: every vehicle's acceleration from the states
    R = np.zeros((n_veh, dim))
    base = np.zeros((n_veh, dim))  # f_H dH_n + f_v dv_n + f_vf dv_{n-1}
    for n, (f_H, f_v, f_vf, f_a, _, tau, _, xi) in enumerate(coef):
        pred = (n - 1) % n_veh
        base[n, n] += f_H
        base[n, n_veh + n] += f_v
        base[n, n_veh + pred] += f_vf
        if tau > 0.0:
            K[n, n] = 1.0
            R[n, a_index[n]] = 1.0
        else:
            K[n, n] += 1.0 + xi
            K[n, pred] -= f_a
            R[n] = base[n]
    acc = np.linalg.solve(K, R)
    J = np.zeros((dim, dim))
    for n, (f_H, f_v, f_vf, f_a, _, tau, _, xi) in enumerate(coef):
        pred = (n - 1) % n_veh
        J[n, n_veh + pred] += 1.0
        J[n, n_veh + n] -= 1.0
        J[n_veh + n] = acc[n]
        if tau > 0.0:
            row = base[n] + f_a * acc[pred]
            row[a_index[n]] -= 1.0 + xi
            J[a_index[n]] = row / tau
    return J


def _ring_index(n_veh, coef, nd, ff):
    """The state layout of the Euler map: H, v, the lag states, each delay line (vehicle n's commands of the nd_n
    previous steps) and each acceleration history (vehicle m's applied accelerations of the previous steps, as
    many as its follower reads). Returns (dim, a_index, cmd_index, act_index), the last two per vehicle a list of
    state rows, entry k - 1 holding the value of k steps ago."""
    pos = 2 * n_veh
    a_index = {}
    for n, c in enumerate(coef):
        if c[5] > 0.0:
            a_index[n], pos = pos, pos + 1
    cmd_index = []
    for n in range(n_veh):
        cmd_index.append(list(range(pos, pos + nd[n])))
        pos += nd[n]
    act_index = []
    for m in range(n_veh):
        follower = (m + 1) % n_veh
        depth = 0
        if coef[follower][3] != 0.0:
            depth = ff[follower] if ff[follower] >= 1 else (1 if follower == 0 else 0)
        act_index.append(list(range(pos, pos + depth)))
        pos += depth
    return pos, a_index, cmd_index, act_index


def ring_euler_map(models, v, dt: float) -> np.ndarray:
    """The exact linear map of one step of the kernel's explicit Euler (accplat.kernel._run_one, on_ring, clips
    inactive) about the ring's uniform flow of speed v, as a matrix on the state layout of `_ring_index`.

    Per step, from the state at t, front to back: vehicle n's command A_n = f_H H_n + f_v v_n + f_vf v_{n-1}
    + f_a a_front, where a_front is what vehicle n - 1 applied during the step that began ff_n = round(theta/dt)
    steps ago (ff_n >= 1), during this step (ff_n = 0, n >= 1) or, for vehicle 0 at ff_0 = 0, during the previous
    step; then the actuator: tau = t_d = 0: a = A / (1 + xi); tau = 0 < t_d: a is the command a_d of nd = round(t_d/dt)
    steps ago and a_d = A - xi a is pushed; tau > 0: a is the state, a_d = A - xi a is pushed and
    a <- a + (a_d(t - nd dt) - a) dt / tau. Then H_n += (v_{n-1} - v_n) dt and v_n += a_n dt."""
    coef = _ring_coefficients(models, v)
    n_veh = len(coef)
    nd = [int(round(c[6] / dt)) for c in coef]
    ff = [int(round(c[4] / dt)) for c in coef]
    dim, a_index, cmd_index, act_index = _ring_index(n_veh, coef, nd, ff)
    eye = np.eye(dim)
    H, vel = eye[:n_veh], eye[n_veh:2 * n_veh]
    M = np.zeros((dim, dim))
    acting = [None] * n_veh
    for n, (f_H, f_v, f_vf, f_a, _, tau, _, xi) in enumerate(coef):
        pred = (n - 1) % n_veh
        A = f_H * H[n] + f_v * vel[n] + f_vf * vel[pred]
        if f_a != 0.0:
            if ff[n] >= 1:
                a_front = eye[act_index[pred][ff[n] - 1]]
            elif n == 0:  # vehicle N-1's command of this step comes after vehicle 0's
                a_front = eye[act_index[pred][0]]
            else:
                a_front = acting[pred]
            A = A + f_a * a_front
        if tau == 0.0 and nd[n] == 0:
            a_n = A / (1.0 + xi)
        else:
            a_n = eye[a_index[n]] if tau > 0.0 else eye[cmd_index[n][-1]]
            command = A - xi * a_n
            if tau > 0.0:
                delayed = command if nd[n] == 0 else eye[cmd_index[n][-1]]
                M[a_index[n]] = a_n + (delayed - a_n) * (dt / tau)
            rows = cmd_index[n]
            if rows:
                M[rows[0]] = command
                for k in range(1, len(rows)):
                    M[rows[k]] = eye[rows[k - 1]]
        acting[n] = a_n
    for n in range(n_veh):
        pred = (n - 1) % n_veh
        M[n] = H[n] + (vel[pred] - vel[n]) * dt
        M[n_veh + n] = vel[n] + acting[n] * dt
        rows = act_index[n]
        if rows:
            M[rows[0]] = acting[n]
            for k in range(1, len(rows)):
                M[rows[k]] = eye[rows[k - 1]]
    return M


def ring_eigenvalues(models, v, dt: float | None = None) -> np.ndarray:
    """The eigenvalues of the ring's linearisation at its uniform flow of speed v without the one that conservation
    of the total headway fixes (0 in continuous time, 1 for the Euler map): those of the matrix restricted to the
    invariant subspace sum_n dH_n = 0 (`ring_matrix`, dt None; `ring_euler_map`, dt given)."""
    M = ring_matrix(models, v) if dt is None else ring_euler_map(models, v, dt)
    Q = _headway_complement(M.shape[0], len(models))
    return np.linalg.eigvals(Q.T @ M @ Q)


def ring_growth(models, v, dt: float | None = None) -> float:
    """The largest growth rate [1/s] of a perturbation of the ring's uniform flow at common speed v: `models` holds
    each vehicle's Model, vehicle 1 first (laws may differ), each at its own equilibrium headway for v; the mode
    of the conserved total headway is left out (docs/ring-analysis.md).

    dt None: continuous time, max Re(lambda) of `ring_matrix`; every vehicle needs t_d = 0 and theta = 0
    (ValueError, one line, otherwise); lag tau, feedback xi and cacc's kappa (the predecessor's acceleration at
    the same time) are allowed. dt given: the kernel's explicit Euler step (`ring_euler_map`), max ln|mu| / dt over
    its eigenvalues mu, which is what a tiny perturbation does in the kernel's time domain."""
    lam = ring_eigenvalues(models, v, dt)
    if dt is None:
        return float(lam.real.max())
    mod = float(np.abs(lam).max())
    return float(np.log(mod) / dt) if mod > 0.0 else -np.inf


def ring_stable(models, v, dt: float | None = None) -> bool:
    """Whether the ring's uniform flow at speed v is linearly stable: `ring_growth` < -RING_TOL. A growth within
    RING_TOL of 0 (or above) is marginal or unstable, and counts as not stable."""
    return ring_growth(models, v, dt) < -RING_TOL


def ring_mode_growth(model, v, N: int, per_mode: bool = False):
    """`ring_growth` of a uniform ring of N vehicles of `model` (continuous time, t_d = theta = 0), mode by mode.

    A perturbation w^n X of vehicle n with w^N = 1 has its predecessor's w^{-1} times it; with q = e^{-2 pi i j/N},
    mode j = 0..N-1 obeys the small system (H, v[, a])
        dH/dt = (q - 1) v,  dv/dt = a,
        tau = 0:  a = (f_H H + (f_v + f_vf q) v) / (1 + xi - f_a q),
        tau > 0:  tau da/dt = f_H H + (f_v + f_vf q) v + (f_a q - 1 - xi) a.
    Modes j = 1..N-1 are the travelling waves; j = 0 is every vehicle alike, whose H (the conserved total headway)
    is left out: what remains of it is the common speed relaxing at fixed headways, always decaying for these laws.
    Returns the largest Re(lambda) over the modes, or with per_mode the array of each mode's largest (N,)."""
    (f_H, f_v, f_vf, f_a, theta, tau, td, xi), = _ring_coefficients([model], v)
    if theta != 0.0 or td != 0.0:
        raise ValueError("ring_mode_growth: continuous time needs t_d = theta = 0; use ring_growth with a dt")
    _check_algebraic_loop([(f_H, f_v, f_vf, f_a, theta, tau, td, xi)] * N, "ring_mode_growth")
    q = np.exp(-2j * np.pi * np.arange(N) / N)
    q[0] = 1.0
    if tau > 0.0:
        B = np.zeros((N, 3, 3), dtype=complex)
        B[:, 0, 1] = q - 1
        B[:, 1, 2] = 1.0
        B[:, 2, 0] = f_H / tau
        B[:, 2, 1] = (f_v + f_vf * q) / tau
        B[:, 2, 2] = (f_a * q - 1 - xi) / tau
    else:
        den = 1 + xi - f_a * q
        B = np.zeros((N, 2, 2), dtype=complex)
        B[:, 0, 1] = q - 1
        B[:, 1, 0] = f_H / den
        B[:, 1, 1] = (f_v + f_vf * q) / den
    growth = np.empty(N)
    growth[1:] = np.linalg.eigvals(B[1:]).real.max(axis=1)
    growth[0] = np.linalg.eigvals(B[0, 1:, 1:]).real.max()  # j = 0 without its (conserved) H
    return growth if per_mode else float(growth.max())


def bando_critical_sensitivity(model, v, N: int) -> float:
    """Bando et al. (Phys. Rev. E 51, 1035 (1995)): the OVM's uniform flow of N vehicles (continuous time, no
    actuator) is linearly unstable iff V'(H_e) > a_ov / (1 + cos(2 pi / N)), i.e. iff a_ov is below
    a_c = V'(H_e) (1 + cos(2 pi / N)), returned here (V' from the law's linearisation at speed v)."""
    from .laws import LAWS

    if model.law != "ovm":
        raise ValueError(f"bando_critical_sensitivity: law {model.law!r}; Bando's criterion is the ovm's")
    f_H = float(LAWS["ovm"].linearise(model, v)[0])
    return f_H / float(model.a_ov) * (1.0 + np.cos(2 * np.pi / N))


def bando_unstable(model, v, N: int) -> bool:
    """Bando's criterion: V'(H_e) > a_ov / (1 + cos(2 pi / N)) (`bando_critical_sensitivity`)."""
    return float(model.a_ov) < bando_critical_sensitivity(model, v, N)
