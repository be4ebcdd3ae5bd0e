"""accplat.transfer (`accplat transfer`): the empirical speed transfer of measured leader/follower pairs.

First on synthetic pairs with a known G: a band-limited leader speed drives a linear_acc follower in tests/naive.py
(explicit Euler at DT, sampled every STEPS steps), whose exact transfer from the sampled leader speed to the sampled
follower speed is the law's G(s) at s = (e^{i w DT} - 1) / DT (derived below), and white measurement noise of a known
level is added to the follower's record, so the true coherence is known too. Then on the OpenACC records.
"""

import hashlib
import json
import math

import naive
import numpy as np
import pandas as pd
import pytest
from realdata import real
from scipy import signal, stats
from typer.testing import CliRunner

from accplat import transfer as tf
from accplat import traces as tr
from accplat.cli import app
from accplat.config import ConfigError

FS = 10.0  # the records' sampling rate [Hz], OpenACC's
DT = 0.05  # naive's step [s]
STEPS = 2  # steps per sample
WARM = 2000  # steps simulated before the record starts (the initial state forgotten)
V0 = 15.0  # the leader's mean speed [m/s]
CUTOFF = 0.6  # the leader's excitation: white noise through an 8th-order Butterworth low-pass at this [Hz]
SIGMA_W = 3.0  # the white noise's standard deviation per step (the leader's speed then has an std of about 1 m/s)
ETA, D = 2.0, 5.0
AMPLIFYING = dict(k1=1.0, k2=0.6, h=0.3)  # k1 h^2 + 2 k2 h = 0.45 < 2: string unstable, peak |G| 1.38 at 0.13 Hz
ATTENUATING = dict(k1=0.1, k2=0.6, h=3.0)  # 0.9 + 3.6 > 2: string stable, |G(0.025 Hz)| = 0.86
NOISE = 0.8  # the follower's measurement noise [m/s]: true coherence 0.96 at the amplifying peak, below 0.5 at 0.5 Hz
RECORD = 1300  # samples: 130 s, as dynamic_part12


def butter():
    return signal.butter(8, CUTOFF, fs=1 / DT, output="sos")


def leader_per_step(n_steps, rng):
    """The leader's speed at every naive step: V0 plus band-limited noise."""
    return V0 + signal.sosfilt(butter(), SIGMA_W * rng.standard_normal(n_steps))


def leader_psd(f):
    """The exact one-sided PSD [(m/s)^2/Hz] of the leader's speed: white noise of variance SIGMA_W^2 at 1/DT through
    the filter; sampling at FS changes nothing below FS/2 (the filter leaves nothing to fold back)."""
    _, h = signal.sosfreqz(butter(), worN=np.asarray(f, dtype=float), fs=1 / DT)
    return 2 * SIGMA_W ** 2 * DT * np.abs(h) ** 2


def exact_gain(f, k1, k2, h):
    """|G| of linear_acc under naive's explicit Euler, from the sampled leader speed to the sampled follower speed.
    With v_{n+1} = v_n + DT A_n, A_n = k1 (H_n - eta - h v_n) + k2 (vl_n - v_n), H_{n+1} = H_n + DT (vl_n - v_n),
    the z-transform gives (z - 1)^2 V + DT (k1 h + k2)(z - 1) V + DT^2 k1 V = DT k2 (z - 1) VL + DT^2 k1 VL: the
    continuous G(s) = (k2 s + k1) / (s^2 + (k1 h + k2) s + k1) at s = (z - 1) / DT, z = e^{i 2 pi f DT}."""
    s = (np.exp(2j * np.pi * np.asarray(f) * DT) - 1) / DT
    return np.abs((k2 * s + k1) / (s ** 2 + (k1 * h + k2) * s + k1))


def continuous_gain(f, k1, k2, h):
    """|G(i 2 pi f)| of linear_acc, written out (Milanes and Shladover's law, no lag or delay)."""
    s = 2j * np.pi * np.asarray(f)
    return np.abs((k2 * s + k1) / (s ** 2 + (k1 * h + k2) * s + k1))


def simulate_pair(samples, seed, law=None, noise=NOISE):
    """(leader, follower) speeds sampled at FS: the follower a linear_acc vehicle in naive.simulate behind the
    band-limited leader, its record plus white noise of std `noise`."""
    law = AMPLIFYING if law is None else law
    rng = np.random.default_rng(seed)
    n = WARM + samples * STEPS
    vl = leader_per_step(n + 1, rng)
    a_lead = list(np.diff(vl) / DT)
    H0 = ETA + law["h"] * vl[0]
    _, v, _ = naive.simulate(0.0, 0.0, 1.0, 100.0, 100.0, 0.0, 0, 0.0, [-D - H0], [vl[0]], [0.0], 0.0, vl[0],
                             a_lead, DT, law=naive.linear_acc(law["k1"], law["k2"], ETA, law["h"]), b_max=100.0,
                             D=D)
    v = np.array([row[0] for row in v])
    lead = vl[WARM::STEPS][:samples]
    follow = v[WARM::STEPS][:samples] + noise * rng.standard_normal(samples)
    return lead, follow


def true_coherence(f, law, noise=NOISE):
    """gamma^2 = |G|^2 S_ll / (|G|^2 S_ll + N), N = 2 noise^2 / FS the follower's white noise."""
    signal_power = exact_gain(f, **law) ** 2 * leader_psd(f)
    return signal_power / (signal_power + 2 * noise ** 2 / FS)


def z_scores(est, law, min_coherence=0.85):
    """(G_hat - G) / gain_error at the kept frequencies whose true coherence is at least `min_coherence` (well above
    the threshold, so that which of them are kept does not depend on their own estimate: the error formula is
    tested, not the selection)."""
    f = np.array(est["kept_hz"])
    ok = true_coherence(f, law) >= min_coherence
    return ((np.array(est["gain"]) - exact_gain(f, **law)) / np.array(est["gain_error"]))[ok]


def small_sample_tail(c, n_d):
    """P(|z| > c) for z = (G_hat - G) / gain_error with eq. 9.90's error at n_d segments: z is sqrt(n_d/(n_d - 1))
    times Student's t with 2 (n_d - 1) degrees of freedom (Goodman 1965: the residual spectrum estimated from n_d
    segments has n_d - 1 complex degrees of freedom)."""
    return 2 * stats.t.sf(c * math.sqrt((n_d - 1) / n_d), 2 * (n_d - 1))


# ---------------------------------------------------------------------------------------------- the kernels


def test_the_discrete_gain_is_the_laws_gain_as_dt_shrinks():
    """The test's exact |G| (naive's Euler) tends to the law's continuous |G| (and accplat.stability's)."""
    from accplat import stability

    f = np.linspace(0.01, 0.5, 50)
    law = AMPLIFYING
    assert np.max(np.abs(exact_gain(f, **law) / continuous_gain(f, **law) - 1)) < 0.1
    k1, k2, h = law["k1"], law["k2"], law["h"]
    np.testing.assert_allclose(np.abs(stability.transfer_linear(2 * np.pi * f, k1, k1 * h + k2, k2)),
                               continuous_gain(f, **law), rtol=1e-12)


def test_effective_segments_hann_half_overlap():
    """Welch's variance formula for Hann segments at 50 % overlap: neighbours correlate by rho = 1/6, others not, so
    n_d = K / (1 + 2 (1 - 1/K) / 36)."""
    for K in (1, 2, 5, 36):
        assert tf.effective_segments(K, 400) == pytest.approx(K / (1 + 2 * (1 - 1 / K) / 36), rel=1e-9)
    assert tf.segment_count(1300, 400) == 5
    assert tf.segment_count(399, 400) == 0


def test_coherence_threshold_keeps_independent_signals_at_the_stated_rate():
    """Two independent white series of 130 s: the share of frequencies whose coherence reaches the threshold is at
    most FALSE_KEEP (Carter et al.'s law, with Welch's effective segments, is slightly conservative for overlapped
    segments) and not far below it (the threshold is not needlessly strict)."""
    rng = np.random.default_rng(11)
    nperseg = tf.nperseg_of(tf.SEGMENT, FS)
    n_d = tf.effective_segments(tf.segment_count(RECORD, nperseg), nperseg)
    threshold = tf.coherence_threshold(n_d)
    assert threshold > tf.COHERENCE_MIN  # at 130 s the false-keep level decides, not the fixed 0.5
    hits = total = 0
    for _ in range(150):
        s = tf.spectra(rng.standard_normal(RECORD), rng.standard_normal(RECORD), FS, nperseg)
        inner = (s["f"] > 0) & (s["f"] < FS / 2)
        hits += int(np.sum(s["coherence"][inner] >= threshold))
        total += int(inner.sum())
    rate = hits / total
    # neighbouring frequencies of Hann segments are correlated: count half as many independent ones
    sd = math.sqrt(tf.FALSE_KEEP * (1 - tf.FALSE_KEEP) / (total / 2))
    assert tf.FALSE_KEEP / 2 < rate <= tf.FALSE_KEEP + 3 * sd


def test_keep_needs_the_leader_above_its_floor():
    """With perfect coherence, a frequency is kept only where S_ll >= LEADER_FLOOR x the median of S_ll over the
    upper half of the band, and only in (0, F_MAX]."""
    f = np.arange(0, 5.0001, 0.025)
    S = np.where(f < 0.2, 1.0, 1e-3)
    S[f >= 2.5] = 1e-3
    S[(f > 0.3) & (f < 0.35)] = 9.9e-3  # just under 10 x the floor
    S[(f > 0.4) & (f < 0.45)] = 1.0e-2  # at 10 x the floor
    kept = tf.keep(f, S, np.ones_like(f), FS, 20.0)
    expect = (f > 0) & (f < 0.2) | (f > 0.4) & (f < 0.45)
    np.testing.assert_array_equal(kept, expect)
    S[(f > 0.45) & (f < 2.5)] = 1.0  # excited up to 2.5 Hz: still nothing above F_MAX
    kept = tf.keep(f, S, np.ones_like(f), FS, 20.0)
    assert f[kept].max() == pytest.approx(tf.F_MAX)


def test_verdict_three_valued():
    assert tf.verdict([1.5, 0.9], [0.1, 0.1]) is True  # 1.5 - 3 x 0.1 > 1
    assert tf.verdict([1.2, 0.5], [0.1, 0.1]) == "undetermined"
    assert tf.verdict([0.6, 0.5], [0.1, 0.1]) is False  # 0.6 + 0.3 < 1
    assert tf.verdict([0.6, 0.75], [0.1, 0.1]) == "undetermined"
    assert tf.verdict([], []) == "undetermined"


# ---------------------------------------------------------------------------------------------- known G


def test_amplifying_follower_matches_the_exact_gain():
    """A 1200 s record of the amplifying law: every kept frequency within 3 sigma of the exact |G|, the band from the
    lowest frequency up, and amplifies true; the largest kept gain near the exact peak."""
    lead, follow = simulate_pair(12000, seed=1)
    est = tf.estimate(lead, follow, FS, tf.nperseg_of(tf.SEGMENT, FS))
    assert est["segments"] == 59
    z = z_scores(est, AMPLIFYING, min_coherence=0.0)  # every kept frequency
    assert z.size == len(est["kept_hz"]) >= 8
    assert np.all(np.abs(z) <= 3)
    assert est["band_hz"][0] == pytest.approx(1 / tf.SEGMENT)
    assert est["amplifies"] is True
    f = np.array(est["kept_hz"])
    i = int(np.argmax(est["gain"]))
    assert abs(est["gain_max"] - exact_gain(f[i], **AMPLIFYING)) <= 3 * est["gain_error"][i]
    assert exact_gain(f, **AMPLIFYING).max() > 1.3
    # every frequency whose true coherence is well above the threshold (0.85 is 13 of its estimate's standard
    # deviations above 0.5 at 56 effective segments) is kept
    grid = np.arange(1, int(tf.F_MAX * tf.SEGMENT) + 1) / tf.SEGMENT
    assert set(np.round(grid[true_coherence(grid, AMPLIFYING) >= 0.85], 6)) <= set(np.round(f, 6))


def test_attenuating_follower_says_false():
    lead, follow = simulate_pair(12000, seed=2, law=ATTENUATING, noise=0.3)
    est = tf.estimate(lead, follow, FS, tf.nperseg_of(tf.SEGMENT, FS))
    f = np.array(est["kept_hz"])
    assert f.size >= 8 and f[0] == pytest.approx(1 / tf.SEGMENT)
    z = (np.array(est["gain"]) - exact_gain(f, **ATTENUATING)) / np.array(est["gain_error"])
    assert np.all(np.abs(z) <= 3)
    assert est["amplifies"] is False
    assert est["gain_max"] < 1


@pytest.mark.slow
def test_gain_error_is_the_sampling_error_on_short_records():
    """60 records of 130 s (5 segments each, as dynamic_part12): the share of standardised errors beyond 2 and 3
    gain_errors is what the small-sample law predicts (eq. 9.90 is first order: at n_d = 4.8 its 2 sigma covers
    about 89 %, not 95 %), within the binomial sampling error of the count."""
    pieces = 60
    lead, follow = simulate_pair(RECORD * pieces, seed=3)
    nperseg = tf.nperseg_of(tf.SEGMENT, FS)
    z = []
    for p in range(pieces):
        sl = slice(p * RECORD, (p + 1) * RECORD)
        est = tf.estimate(lead[sl], follow[sl], FS, nperseg)
        z.append(z_scores(est, AMPLIFYING))
    z = np.concatenate(z)
    n_d = tf.effective_segments(5, nperseg)
    assert z.size > 300
    for c in (2.0, 3.0):
        p = small_sample_tail(c, n_d)
        share = float(np.mean(np.abs(z) > c))
        sd = math.sqrt(p * (1 - p) / (z.size / 2))  # neighbouring frequencies correlate: half as many independent
        assert abs(share - p) <= 3 * sd, (c, share, p)
    assert abs(float(np.mean(z))) < 3 / math.sqrt(z.size / 2)  # no bias beyond the sampling error


def test_independent_follower_keeps_nothing():
    """A follower whose speed is noise independent of the leader (with the same spectrum, so that only the coherence
    can reject it): nothing kept, undetermined."""
    rng = np.random.default_rng(4)
    n = 12000
    lead = leader_per_step(n * STEPS, rng)[::STEPS]
    follow = leader_per_step(n * STEPS, rng)[::STEPS]
    est = tf.estimate(lead, follow, FS, tf.nperseg_of(tf.SEGMENT, FS))
    assert est["kept_hz"] == [] and est["band_hz"] is None and est["gain_max"] is None
    assert est["amplifies"] == "undetermined"
    # the leader is excited well above its floor over the whole band: the coherence alone rejected it
    spec = est["spectrum"]
    band = np.array(spec["hz"]) <= tf.F_MAX
    assert np.all(np.array(spec["leader_psd"])[band] >= tf.LEADER_FLOOR * est["leader_floor"])


def test_amplitude_and_peak_ratios():
    rng = np.random.default_rng(5)
    lead = 8 + rng.standard_normal(500)
    follow = 9 + 2.5 * (lead - 8) + 0.0
    est = tf.estimate(lead, follow, FS, 100)
    assert est["amplitude_ratio"] == pytest.approx(2.5)
    assert est["peak_ratio"] == pytest.approx(2.5)
    follow = 9 + 0.5 * (lead - 8)
    assert tf.estimate(lead, follow, FS, 100)["amplitude_ratio"] == pytest.approx(0.5)


# ---------------------------------------------------------------------------------------------- the command


runner = CliRunner()


def invoke(*args):
    return runner.invoke(app, [str(a) for a in args])


def write_pair(path, lead, follow, gap=None):
    """A tidy CSV: vehicle 1 the leader, vehicle 2 following it (recorded gap), at FS."""
    t = np.arange(lead.size) / FS
    gap = np.full(lead.size, 20.0) if gap is None else gap
    rows = ["time,vehicle,speed,gap"]
    rows += [f"{ti:.1f},1,{a:.6f}," for ti, a in zip(t, lead)]
    rows += [f"{ti:.1f},2,{b:.6f},{g:.4f}" for ti, b, g in zip(t, follow, gap)]
    path.write_text("\n".join(rows) + "\n")
    return path


@pytest.fixture(scope="module")
def pair_file(tmp_path_factory):
    lead, follow = simulate_pair(3000, seed=6)
    return write_pair(tmp_path_factory.mktemp("transfer") / "pair.csv", lead, follow)


def test_cli_json(pair_file, tmp_path):
    r = invoke("--results-dir", tmp_path, "transfer", pair_file, "--json")
    assert r.exit_code == 0, r.output
    out = json.loads(r.output)
    assert out["format"] == "tidy" and out["fs_hz"] == pytest.approx(FS) and out["nperseg"] == 400
    assert set(out["thresholds"]) >= {"coherence_min", "false_keep", "leader_floor", "f_max_hz", "z"}
    (row,) = out["pairs"]
    assert (row["leader"], row["follower"]) == (1, 2)
    assert row["resolution_hz"] == pytest.approx(0.025) and row["segments"] == (3000 - 400) // 200 + 1
    for key in ("band_hz", "kept_hz", "gain", "gain_error", "gain_max", "amplitude_ratio", "peak_ratio",
                "coherence", "amplifies"):
        assert key in row
    assert len(row["gain"]) == len(row["kept_hz"]) == len(row["gain_error"]) == len(row["coherence"]) > 0
    figure = tmp_path / "figures" / "transfer-pair.png"
    assert out["figure"] == str(figure) and figure.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert [p.name for p in figure.parent.iterdir()] == ["transfer-pair.png"]  # no temp file left


def test_cli_table_and_figure_path(pair_file, tmp_path):
    fig = tmp_path / "here.png"
    r = invoke("transfer", pair_file, "--figure", fig, "--segment", "20")
    assert r.exit_code == 0, r.output
    assert "vehicle 2 " in r.output and "behind 1" in r.output and "f Hz" in r.output
    assert "resolution 0.05 Hz" in r.output and f"figure -> {fig}" in r.output
    assert fig.exists()


def test_cli_errors(pair_file, tmp_path):
    for bad in ("5", "601", "nan"):
        r = invoke("--results-dir", tmp_path, "transfer", pair_file, "--segment", bad)
        assert r.exit_code == 2
        assert r.output.strip().splitlines() == [f"error: --segment = {float(bad):g}: allowed 10 to 600 s"]
    r = invoke("--results-dir", tmp_path, "transfer", pair_file, "--segment", "200")  # the 300 s holds 2 of them
    assert r.exit_code == 2 and len(r.output.strip().splitlines()) == 1
    assert "--segment = 200" in r.output and "allowed 10 to 120 s for this trace" in r.output
    alone = tmp_path / "alone.csv"  # two vehicles, neither behind the other (the `ahead` column empty)
    alone.write_text("time,vehicle,speed,position,ahead\n" + "".join(
        f"{t / 10:.1f},{n},10.0,{t + 100 * n:.1f},\n" for n in (1, 2) for t in range(500)))
    r = invoke("--results-dir", tmp_path, "transfer", alone)
    assert r.exit_code == 2 and len(r.output.strip().splitlines()) == 1
    assert "no leader/follower pair" in r.output
    r = invoke("--results-dir", tmp_path, "transfer", pair_file, "--figure", tmp_path / "x.svg")
    assert r.exit_code == 2 and "--figure" in r.output and ".png" in r.output


def fit_doc(path, law, sha, mean_speed=15.0):
    return dict(trace=str(path), trace_sha256=sha, format="tidy", laws=["linear_acc"], ranked_by="rmse_gap",
                cars=[dict(number=2, label="2", leader=1, law="linear_acc", mean_speed=mean_speed, peak_gain=None,
                           model=dict(law="linear_acc", eta=ETA, D=D, vehicles=3, **law))],
                left_out=[])


def test_cli_fit_adds_the_fitted_gain(pair_file, tmp_path):
    sha = hashlib.sha256(pair_file.read_bytes()).hexdigest()
    fit = tmp_path / "fit.json"
    fit.write_text(json.dumps(fit_doc(pair_file, AMPLIFYING, sha)))
    r = invoke("--results-dir", tmp_path, "transfer", pair_file, "--fit", fit, "--json")
    assert r.exit_code == 0, r.output
    (row,) = json.loads(r.output)["pairs"]
    np.testing.assert_allclose(row["model_gain"], continuous_gain(np.array(row["kept_hz"]), **AMPLIFYING),
                               rtol=1e-12)
    assert row["model"]["law"] == "linear_acc" and row["model"]["mean_speed"] == 15.0
    fit.write_text(json.dumps(fit_doc(pair_file, AMPLIFYING, "0" * 64)))
    r = invoke("--results-dir", tmp_path, "transfer", pair_file, "--fit", fit)
    assert r.exit_code == 2 and "fitted to another trace" in r.output and len(r.output.strip().splitlines()) == 1
    r = invoke("--results-dir", tmp_path, "transfer", pair_file, "--fit", tmp_path / "none.json")
    assert r.exit_code == 2 and "--fit" in r.output and "not found" in r.output


def test_a_pair_too_short_is_said_so_beside_one_that_is_not(tmp_path):
    """A pair whose longest stretch cannot hold MIN_SEGMENTS segments is reported with why, the others analysed."""
    lead, follow = simulate_pair(3000, seed=7)
    path = write_pair(tmp_path / "three.csv", lead, follow)
    t = np.arange(lead.size) / FS
    holes = np.zeros(lead.size, bool)
    holes[[200]] = holes[1000:1100] = holes[1500:1600] = True  # vehicle 3's longest run: samples 1600-2999
    with path.open("a") as fh:
        fh.write("".join(f"{ti:.1f},3,{b:.6f},20\n" for ti, b, hole in zip(t, follow, holes) if not hole))
    trace = tr.read(path)
    r = tf.analyse(trace, 60.0)  # 4 segments of 60 s need 150 s
    rows = {row["follower"]: row for row in r["pairs"]}
    assert rows[2]["segments"] == (3000 - 600) // 300 + 1 and rows[3]["segments"] is None
    assert "fewer than 4 segments of 60 s" in rows[3]["why"] and rows[3]["amplifies"] == "undetermined"
    assert rows[3]["samples"] == 1400
    with pytest.raises(ConfigError, match="allowed 10 to"):
        tf.analyse(trace, 150.0)


# ---------------------------------------------------------------------------------------------- real data


def openacc_speeds(path):
    """The Speed columns of an OpenACC file, read here without accplat (five metadata lines, then the header)."""
    return pd.read_csv(path, skiprows=5).filter(regex=r"^Speed\d+$")


def test_part12(tmp_path):
    path = real("openacc_zalazone", "short_setting__dynamic_part12.csv")
    r = tf.analyse(tr.read(path))
    speeds = openacc_speeds(path)
    assert len(speeds) == 1299 and not speeds.isna().any().any()
    assert r["fs_hz"] == 10.0 and r["nperseg"] == 400
    assert [(p["leader"], p["follower"]) for p in r["pairs"]] == [(k, k + 1) for k in range(1, 11)]
    for p in r["pairs"]:
        # 1299 samples: (1299 - 400) // 200 + 1 = 5 segments of 40 s, 0.025 Hz apart
        assert p["segments"] == 5 and p["samples"] == 1299 and p["resolution_hz"] == pytest.approx(0.025)
        v_l, v_f = speeds[f"Speed{p['leader']}"], speeds[f"Speed{p['follower']}"]
        assert p["amplitude_ratio"] == pytest.approx(v_f.std(ddof=0) / v_l.std(ddof=0), rel=1e-9)
    # the ratios chain: car 11's speed spread over car 1's, from the file itself
    chained = math.prod(p["amplitude_ratio"] for p in r["pairs"])
    assert chained == pytest.approx(speeds["Speed11"].std(ddof=0) / speeds["Speed1"].std(ddof=0), rel=1e-9)
    assert chained > 20  # the README: the leader holds 8.1-8.2 m/s while car 11 swings over 4.8-15.6 m/s
    # the target car's speed is nearly constant: car 2 does not follow its few cm/s of wobble coherently
    first = r["pairs"][0]
    assert first["band_hz"] is None and first["amplifies"] == "undetermined"
    band = np.array(first["spectrum"]["hz"]) <= tf.F_MAX
    assert np.array(first["spectrum"]["coherence"])[band].max() < first["coherence_threshold"]


def test_part10():
    path = real("openacc_zalazone", "short_setting__dynamic_part10.csv")
    r = tf.analyse(tr.read(path))
    n = len(openacc_speeds(path))
    for p in r["pairs"]:
        assert p["samples"] == n and p["segments"] == (n - 400) // 200 + 1
        assert p["effective_segments"] == pytest.approx(tf.effective_segments(p["segments"], 400))
        # more segments, a lower coherence threshold than part12's 0.70
        assert p["coherence_threshold"] < 0.7
        assert p["band_hz"] is not None


def test_off_grid_samples_are_refused(tmp_path):
    """Sample times that wander off the uniform grid (by 10 % of a step, more than GRID_JITTER) are not
    resampled: the pair says why, and with no other pair the command refuses in one line."""
    lead, follow = simulate_pair(1500, seed=8)
    jitter = np.random.default_rng(8).uniform(-0.01, 0.01, lead.size)
    t = np.arange(lead.size) / FS + jitter
    rows = ["time,vehicle,speed,gap"] + [f"{ti:.4f},1,{a:.6f}," for ti, a in zip(t, lead)]
    rows += [f"{ti:.4f},2,{b:.6f},20" for ti, b in zip(t, follow)]
    path = tmp_path / "jitter.csv"
    path.write_text("\n".join(rows) + "\n")
    with pytest.raises(ConfigError, match="not on a uniform grid"):
        tf.analyse(tr.read(path))
    r = invoke("--results-dir", tmp_path, "transfer", path)
    assert r.exit_code == 2 and len(r.output.strip().splitlines()) == 1 and "uniform grid" in r.output


def test_noise_in_the_leaders_speed_biases_h1_low():
    """White noise of PSD N on the leader's record (the follower responds to the true speed): H1 estimates
    |G| S / (S + N), not |G| (docs/transfer.md): below the true |G| by more than 3 gain_errors at every frequency up
    to 0.3 Hz (where the leader's spectrum S is flat), and |G_hat| / |G| averaged over them is S / (S + N) within 3
    standard errors of that mean (from the frequencies' own scatter: a frequency's ratio varies with the realised
    leader spectrum, which gain_error, conditional on the leader, does not cover). The leader floor sees it:
    S_ll < 10 N everywhere, so nothing is kept and the verdict is undetermined, where H1 alone would understate the
    amplification by a third."""
    lead, follow = simulate_pair(12000, seed=9, noise=0.2)
    sigma = 1.5
    noisy = lead + sigma * np.random.default_rng(10).standard_normal(lead.size)
    nperseg = tf.nperseg_of(tf.SEGMENT, FS)
    s = tf.spectra(noisy, follow, FS, nperseg)
    n_d = tf.effective_segments(tf.segment_count(noisy.size, nperseg), nperseg)
    f = s["f"][(s["f"] > 0) & (s["f"] <= 0.3)]
    at = np.isin(s["f"], f)
    g = np.abs(s["H1"][at])
    err = tf.gain_error(g, s["coherence"][at], n_d)
    S, N = leader_psd(f), 2 * sigma ** 2 / FS
    assert np.ptp(S) / S.mean() < 0.01  # flat: one S / (S + N) for all of them
    ratio = g / exact_gain(f, **AMPLIFYING)
    expect = S.mean() / (S.mean() + N)
    assert abs(ratio.mean() - expect) <= 3 * ratio.std(ddof=1) / math.sqrt(ratio.size)
    assert np.all(exact_gain(f, **AMPLIFYING) - g > 3 * err)
    est = tf.estimate(noisy, follow, FS, nperseg)
    assert est["kept_hz"] == [] and est["amplifies"] == "undetermined"
