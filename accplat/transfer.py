"""Model-free string stability from data: each recorded leader/follower pair's empirical speed transfer |G(f)|.

For the follower k behind the vehicle ahead of it (the leader l), over the longest stretch where both speeds are
recorded on a uniform grid, Welch's averaged spectra (Hann segments of `segment` seconds, 50 % overlap, each
segment's mean removed) give the H1 estimate

    G_hat(f) = S_lf(f) / S_ll(f)        (leader = input, follower = output),

its coherence gamma^2 = |S_lf|^2 / (S_ll S_ff), and the random error of |G_hat| (Bendat and Piersol, Random Data,
4th ed., eq. 9.90)

    eps = sqrt(1 - gamma^2) / (|gamma| sqrt(2 n_d)),        gain_error = eps |G_hat|,

with n_d the effective number of independent segments (`effective_segments`: overlapping segments are correlated).
A frequency is kept only where the data can say something about it (`keep`): 0 < f <= F_MAX, the coherence at or
above `coherence_threshold(n_d)`, and the leader's speed spectrum at least LEADER_FLOOR times its floor.
`verdict` turns the kept gains into amplifies = True / False / "undetermined". docs/transfer.md has the method,
why each threshold is what it is, and what it can and cannot say.

Kernels (`spectra`, `effective_segments`, `coherence_threshold`, `gain_error`, `keep`, `verdict`,
`amplitude_ratio`, `peak_ratio`, `estimate`) are pure functions of arrays; `analyse` runs them over a Trace's
pairs, `model_gains` adds a fitted law's |G(i 2 pi f)| (accplat.stability) from a calibration's fit file.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from .config import ConfigError

# The Welch segment [s]. 40 s gives a resolution of 0.025 Hz, fine enough to resolve the low-frequency peak of an
# ACC's |G| (linear_acc at Milanes and Shladover's gains peaks at 0.07 Hz with a half-power width of about 0.05 Hz),
# and a 130 s record at 10 Hz (OpenACC's dynamic_part12) still holds 5 segments at 50 % overlap (MIN_SEGMENTS).
# Longer segments resolve more finely and average fewer.
SEGMENT = 40.0
# The allowed --segment [s]: from 10 s (0.1 Hz: still five frequencies up to F_MAX) to 600 s; and a trace's
# stretch must hold MIN_SEGMENTS of it.
SEGMENT_RANGE = (10.0, 600.0)
# Segments overlap by half: for the Hann window this recovers most of the averaging that the window's taper loses
# (Welch 1967; Harris 1978: 50 % is the usual choice for Hann, with 1/6 correlation between neighbours).
OVERLAP = 0.5
WINDOW = "hann"
# Each segment's mean is removed, not its least-squares line: the line fitted to the follower's segment is not the
# response to the line fitted to the leader's (the response lags), so removing both biases the lowest frequency,
# where |G| is near 1 and the verdict is decided: by about 5 % at 0.025 Hz with 40 s segments in simulations of
# linear_acc followers, against under 0.5 % with the mean. The Hann window's taper already keeps a segment's drift
# from leaking far.
DETREND = "constant"
# Fewer segments than this and the estimate is not worth stating: with one segment the coherence is 1 everywhere,
# with n_d segments an independent follower's coherence exceeds c with probability (1 - c)^(n_d - 1).
MIN_SEGMENTS = 4
# A frequency is kept only where the coherence is at least this. At gamma^2 = 0.5 the gain's random error
# sqrt((1 - gamma^2) / (2 n_d gamma^2)) is already 1 / sqrt(2 n_d) (32 % at n_d = 5): below it the estimate is
# noise (Bendat and Piersol, eqs. 9.52 and 9.90).
COHERENCE_MIN = 0.5
# ... and where an independent follower's speed would reach the coherence there with at most this probability (at
# that frequency): the threshold 1 - FALSE_KEEP^(1 / (n_d - 1)) (Carter, Knapp and Nuttall 1973: the estimate of
# two independent Gaussian signals' coherence from n_d segments has P(gamma_hat^2 >= c) = (1 - c)^(n_d - 1)). At
# n_d = 4.8 (a 130 s record) it is 0.70: the fixed 0.5 would keep an unrelated frequency one time in five. From
# n_d = 7.6 up the fixed 0.5 is the higher.
FALSE_KEEP = 0.01
# ... and where the leader's speed spectrum is at least this many times its floor. If the floor is the leader's
# measurement noise N (white), S_ll >= 10 N bounds the bias of H1, |H1| = |G| / (1 + N / S), to at most 10 % low.
LEADER_FLOOR = 10.0
# The floor: the median of S_ll over the frequencies above this share of the Nyquist frequency, far above any
# vehicle's speed response (a car's acceleration bandwidth is below 1 Hz), so what is left there is noise.
FLOOR_FROM = 0.5
# The highest frequency kept [Hz]: ACC amplification is reported below it (Li et al.), and in
# these records the leader's excitation above it is negligible.
F_MAX = 0.5
# The verdict's multiple of gain_error: a gain significantly above 1 at some kept frequency amplifies. eq. 9.90 is a
# first-order error; at n_d = 5 the standardised error follows sqrt(n_d/(n_d - 1)) t with 2 (n_d - 1) degrees of
# freedom (Goodman 1965), heavier-tailed than a Gaussian: 3 keeps a false "amplifies" at one frequency near 1.5 %
# there (0.13 % for a long record), where 2 would be 6 %.
Z = 3.0
# Sample times may deviate from the uniform grid by at most this share of the step: at the Nyquist frequency that
# is a phase error of pi/1000.
GRID_JITTER = 1e-3
# The figure draws the estimate up to this frequency [Hz], the kept band shaded within it.
FIGURE_F_MAX = 1.0


# ---------------------------------------------------------------------------------------------- kernels


def nperseg_of(segment: float, fs: float) -> int:
    """Samples per Welch segment."""
    return int(round(segment * fs))


def segment_count(samples: int, nperseg: int) -> int:
    """How many Welch segments (OVERLAP) a record of `samples` holds (scipy's count)."""
    step = nperseg - int(nperseg * OVERLAP)
    return 0 if samples < nperseg else (samples - nperseg) // step + 1


def effective_segments(segments: int, nperseg: int) -> float:
    """The number of independent segments that average as well as `segments` overlapping ones (Welch 1967, eq. for
    the variance of the averaged periodogram): K / (1 + 2 sum_j (1 - j/K) rho(j)^2), rho(j) the window's
    correlation with itself shifted by j steps."""
    from scipy import signal

    w = signal.get_window(WINDOW, nperseg)
    step = nperseg - int(nperseg * OVERLAP)
    power = float(np.sum(w * w))
    total = 1.0
    for j in range(1, segments):
        shift = j * step
        if shift >= nperseg:
            break
        rho = float(np.sum(w[:nperseg - shift] * w[shift:])) / power
        total += 2.0 * (1.0 - j / segments) * rho ** 2
    return segments / total


def coherence_threshold(n_d: float) -> float:
    """The coherence a frequency needs to be kept: COHERENCE_MIN, or where higher the coherence an independent
    follower reaches with probability FALSE_KEEP from n_d segments."""
    return max(COHERENCE_MIN, 1.0 - FALSE_KEEP ** (1.0 / max(n_d - 1.0, 1e-12)))


def spectra(leader: np.ndarray, follower: np.ndarray, fs: float, nperseg: int) -> dict:
    """Welch's spectra of one pair (WINDOW, OVERLAP, DETREND per segment): frequencies f [Hz], S_ll, S_ff [(m/s)^2/Hz],
    S_lf, the coherence, and H1 = S_lf / S_ll."""
    from scipy import signal

    kw = dict(fs=fs, window=WINDOW, nperseg=nperseg, noverlap=int(nperseg * OVERLAP), detrend=DETREND)
    f, S_ll = signal.welch(leader, **kw)
    _, S_ff = signal.welch(follower, **kw)
    _, S_lf = signal.csd(leader, follower, **kw)
    _, coh = signal.coherence(leader, follower, **kw)
    with np.errstate(divide="ignore", invalid="ignore"):
        H1 = S_lf / S_ll
    return dict(f=f, S_ll=S_ll, S_ff=S_ff, S_lf=S_lf, coherence=coh, H1=H1)


def gain_error(gain: np.ndarray, coh: np.ndarray, n_d: float) -> np.ndarray:
    """The 1-sigma random error of |G_hat| (Bendat and Piersol, eq. 9.90):
    |G| sqrt(1 - gamma^2) / (|gamma| sqrt(2 n_d))."""
    coh = np.asarray(coh, dtype=float)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.asarray(gain) * np.sqrt(np.clip(1.0 - coh, 0.0, None) / (2.0 * n_d * coh))


def leader_floor(f: np.ndarray, S_ll: np.ndarray, fs: float) -> float:
    """The leader's spectral floor: the median of S_ll above FLOOR_FROM times the Nyquist frequency."""
    return float(np.median(S_ll[f >= FLOOR_FROM * fs / 2]))


def keep(f: np.ndarray, S_ll: np.ndarray, coh: np.ndarray, fs: float, n_d: float) -> np.ndarray:
    """The frequencies the data say something about (module docstring): 0 < f <= F_MAX, coherence at least
    coherence_threshold(n_d), S_ll at least LEADER_FLOOR times its floor."""
    band = (f > 0) & (f <= F_MAX + 1e-12)
    coherent = coh >= coherence_threshold(n_d)
    excited = S_ll >= LEADER_FLOOR * leader_floor(f, S_ll, fs)
    return band & coherent & excited


def verdict(gain: np.ndarray, err: np.ndarray, z: float = Z):
    """True where some kept gain is significantly above 1 (gain - z err > 1), False where every kept gain is
    significantly below 1 (gain + z err < 1), else (or with nothing kept) "undetermined"."""
    gain, err = np.asarray(gain, dtype=float), np.asarray(err, dtype=float)
    if gain.size == 0:
        return "undetermined"
    if np.any(gain - z * err > 1.0):
        return True
    if np.all(gain + z * err < 1.0):
        return False
    return "undetermined"


def amplitude_ratio(leader: np.ndarray, follower: np.ndarray) -> float:
    """||v_f - mean v_f||_2 / ||v_l - mean v_l||_2: the ratio of the speeds' standard deviations about their means
    (no trend removed: a trend the follower copies is part of what it passes on)."""
    return float(np.std(follower) / np.std(leader))


def peak_ratio(leader: np.ndarray, follower: np.ndarray) -> float:
    """max |v_f - mean v_f| / max |v_l - mean v_l|."""
    return float(np.max(np.abs(follower - np.mean(follower))) / np.max(np.abs(leader - np.mean(leader))))


def estimate(leader: np.ndarray, follower: np.ndarray, fs: float, nperseg: int) -> dict:
    """One pair's estimate from its two speed series (same uniform grid, no gaps): the kept frequencies, |G_hat|,
    its error, the coherence, the verdict, the amplitude and peak ratios, and the spectrum up to FIGURE_F_MAX."""
    leader, follower = np.asarray(leader, dtype=float), np.asarray(follower, dtype=float)
    K = segment_count(leader.size, nperseg)
    n_d = effective_segments(K, nperseg)
    s = spectra(leader, follower, fs, nperseg)
    f, coh = s["f"], s["coherence"]
    gain = np.abs(s["H1"])
    err = gain_error(gain, coh, n_d)
    kept = keep(f, s["S_ll"], coh, fs, n_d)
    shown = (f > 0) & (f <= FIGURE_F_MAX + 1e-12)
    k = np.flatnonzero(kept)
    return dict(
        segments=K, effective_segments=n_d, nperseg=nperseg, resolution_hz=fs / nperseg,
        coherence_threshold=coherence_threshold(n_d), leader_floor=leader_floor(f, s["S_ll"], fs),
        band_hz=[float(f[k[0]]), float(f[k[-1]])] if k.size else None,
        kept_hz=f[k].tolist(), gain=gain[k].tolist(), gain_error=err[k].tolist(), coherence=coh[k].tolist(),
        gain_max=float(gain[k].max()) if k.size else None,
        amplifies=verdict(gain[k], err[k]),
        amplitude_ratio=amplitude_ratio(leader, follower), peak_ratio=peak_ratio(leader, follower),
        spectrum=dict(hz=f[shown].tolist(), gain=gain[shown].tolist(), gain_error=err[shown].tolist(),
                      coherence=coh[shown].tolist(), leader_psd=s["S_ll"][shown].tolist(),
                      kept=kept[shown].tolist()))


# ---------------------------------------------------------------------------------------------- a trace's pairs


def pairs(trace) -> list[tuple[int, int]]:
    """(leader column, follower column) for every vehicle whose vehicle ahead is recorded."""
    out = []
    for i in range(len(trace.vehicles)):
        j = trace.ahead_index(i)
        if j is not None:
            out.append((j, i))
    return out


def longest_stretch(trace, lead: int, col: int) -> tuple[int, int] | None:
    """The first and last sample of the longest run where both speeds are recorded, consecutive on the sample grid
    (accplat.traces.stretches, with no gap condition: the speed transfer needs no gap); None if there is none."""
    from . import traces

    assert trace.ahead_index(col) == lead
    found = traces.stretches(trace, [col], np.ones(trace.speed.shape), min_seconds=0.0)
    if not found:
        return None
    best = max(found, key=lambda st: st.last - st.first)
    return best.first, best.last


def _uniform(t: np.ndarray, dt: float) -> bool:
    """The sample times lie on a uniform grid of step dt (within GRID_JITTER of a step)."""
    return bool(np.all(np.abs(np.diff(t) - dt) <= GRID_JITTER * dt))


def check_segment(segment: float) -> None:
    """--segment within SEGMENT_RANGE, else a one-line ConfigError naming the range."""
    lo, hi = SEGMENT_RANGE
    if not (math.isfinite(segment) and lo <= segment <= hi):
        raise ConfigError(f"--segment = {segment:g}: allowed {lo:g} to {hi:g} s")


def analyse(trace, segment: float = SEGMENT) -> dict:
    """Every pair of `trace` (module docstring): the report's top level and its `pairs`. A pair whose stretch holds
    fewer than MIN_SEGMENTS segments, or whose samples are off a uniform grid, says so in `why`; a trace with no pair,
    or with no pair long enough for `segment`, is a ConfigError."""
    check_segment(segment)
    found = pairs(trace)
    if not found:
        raise ConfigError(f"trace {trace.path}: no leader/follower pair: no vehicle's vehicle ahead is recorded "
                          f"(vehicles {', '.join(map(str, trace.numbers))})")
    fs = 1.0 / float(f"{trace.dt:.9g}")  # steps that differ in their last bits are one (traces.SAME_TIME)
    nperseg = nperseg_of(segment, fs)
    rows, longest = [], 0.0  # longest: the longest stretch [s] of a pair too short for `segment`
    for lead, col in found:
        row = dict(leader=trace.vehicles[lead].number, follower=trace.vehicles[col].number,
                   leader_label=trace.vehicles[lead].label, follower_label=trace.vehicles[col].label)
        span = longest_stretch(trace, lead, col)
        if span is None:
            rows.append(dict(row, **_empty("no sample where both speeds are recorded")))
            continue
        a, b = span
        t = trace.time[a:b + 1]
        seconds = float(t[-1] - t[0]) + 1.0 / fs
        row.update(stretch=[float(t[0]), float(t[-1])], samples=int(b - a + 1))
        if not _uniform(t, 1.0 / fs):
            steps = np.diff(t)
            rows.append(dict(row, **_empty(f"the samples {t[0]:g} to {t[-1]:g} s are not on a uniform grid of "
                                           f"{1 / fs:.4g} s (steps {steps.min():.4g} to {steps.max():.4g} s)")))
            continue
        if segment_count(b - a + 1, nperseg) < MIN_SEGMENTS:
            rows.append(dict(row, **_empty(f"its stretch of {seconds:.4g} s holds fewer than {MIN_SEGMENTS} "
                                           f"segments of {segment:g} s")))
            longest = max(longest, seconds)
            continue
        est = estimate(trace.speed[a:b + 1, lead], trace.speed[a:b + 1, col], fs, nperseg)
        why = None
        if est["band_hz"] is None:
            why = "no frequency kept: the coherence or the leader's excitation is too low everywhere up to " \
                  f"{F_MAX:g} Hz"
        rows.append(dict(row, **est, why=why))
    if all(r.get("segments") is None for r in rows):
        most = longest * 2.0 / (MIN_SEGMENTS + 1)  # MIN_SEGMENTS half-overlapping segments span (K + 1)/2 of one
        reasons = "; ".join(sorted({r["why"] for r in rows}))
        if longest and most >= SEGMENT_RANGE[0]:
            raise ConfigError(f"--segment = {segment:g}: no pair of {trace.path} holds {MIN_SEGMENTS} segments of it "
                              f"(the longest stretch is {longest:.4g} s); allowed {SEGMENT_RANGE[0]:g} to "
                              f"{min(most, SEGMENT_RANGE[1]):.4g} s for this trace")
        raise ConfigError(f"trace {trace.path}: no pair can be analysed: {reasons}")
    return dict(trace=trace.path, format=trace.format, fs_hz=fs, segment_s=segment, nperseg=nperseg,
                thresholds=thresholds(), pairs=rows)


def _empty(why: str) -> dict:
    """A pair with nothing estimated, and why."""
    return dict(segments=None, band_hz=None, kept_hz=[], gain=[], gain_error=[], coherence=[], gain_max=None,
                amplitude_ratio=None, peak_ratio=None, amplifies="undetermined", why=why)


def thresholds() -> dict:
    """The settings and thresholds a report was made with (the module's constants)."""
    return dict(estimator="H1 = S_lf / S_ll", window=WINDOW, overlap=OVERLAP, detrend=DETREND,
                min_segments=MIN_SEGMENTS, coherence_min=COHERENCE_MIN, false_keep=FALSE_KEEP,
                leader_floor=LEADER_FLOOR, floor_from_nyquist=FLOOR_FROM, f_max_hz=F_MAX, z=Z)


# ---------------------------------------------------------------------------------------------- a fitted law


def model_gain(model, v: float, f) -> np.ndarray:
    """|G(i 2 pi f)| of a config.Model's law at the equilibrium of speed v, from its linearisation
    (accplat.stability)."""
    from . import stability

    coef = stability.linear_coefficients(model, v)
    return np.abs(stability.transfer_linear(2 * np.pi * np.asarray(f, dtype=float), *coef, tau=model.tau,
                                            td=model.td, xi=model.xi))


def read_fit(path: Path | str) -> dict:
    """A calibration's fit file (`accplat calibrate --json`), or a one-line ConfigError."""
    path = Path(path)
    try:
        doc = json.loads(path.read_text())
    except FileNotFoundError:
        raise ConfigError(f"--fit {path}: file not found") from None
    except json.JSONDecodeError as e:
        raise ConfigError(f"--fit {path}: not JSON ({e.msg} at line {e.lineno})") from None
    if not isinstance(doc, dict) or not isinstance(doc.get("cars"), list):
        raise ConfigError(f"--fit {path}: not a fit file: no list of 'cars'")
    return doc


def model_gains(report: dict, doc: dict, trace, fit_path: str = "") -> None:
    """Add to each pair of `report` the fitted law of its follower (the fit file's car with that number and leader):
    `model` (law, speed, peak gain) and `model_gain`, |G| at the kept frequencies, and the spectrum's. A fit file
    made from another trace (its trace_sha256) is refused."""
    from . import config

    sha = doc.get("trace_sha256")
    if sha and sha != trace.sha256:
        raise ConfigError(f"--fit {fit_path}: fitted to another trace (sha256 {sha[:12]}..., this trace's "
                          f"{trace.sha256[:12]}...)")
    cars = {(c.get("number"), c.get("leader")): c for c in doc["cars"] if isinstance(c, dict)}
    for row in report["pairs"]:
        car = cars.get((row["follower"], row["leader"]))
        row["model"], row["model_gain"] = None, None
        if car is None or not isinstance(car.get("model"), dict):
            continue
        raw = {k: v for k, v in car["model"].items() if k != "vehicles"}
        m = config.build_section(config.Model, "model", raw)
        v = car.get("mean_speed")
        if v is None:
            raise ConfigError(f"--fit {fit_path}: car {row['follower']} has no mean_speed")
        grid = np.linspace(0.0, FIGURE_F_MAX, 201)[1:]
        g = model_gain(m, float(v), grid)
        if not np.all(np.isfinite(g)):
            row["model"] = dict(law=m.law, mean_speed=float(v), peak_gain=None, why="no linearisation")
            continue
        row["model"] = dict(law=m.law, mean_speed=float(v), peak_gain=car.get("peak_gain"),
                            curve=dict(hz=grid.tolist(), gain=g.tolist()))
        row["model_gain"] = model_gain(m, float(v), row["kept_hz"]).tolist()
