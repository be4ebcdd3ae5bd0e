"""accplat.random: Philox4x32-10 against Random123's known-answer vectors and against a naive big-integer
transcription of the algorithm, the pure-Python forms giving the compiled (lanes) forms' bits, the counter layout,
the uniform and normal deviates' exact construction and their statistics (each checked against its stated
sampling error), and the lanes loops compiling to packed arithmetic with no libm call."""

import importlib.util
import math
import re
import struct
import subprocess
import sys
from fractions import Fraction
from pathlib import Path

import numpy as np
import pytest
from numba import njit

from accplat import elementary as E
from accplat import random as R
from test_elementary import LIBM, PACKED, _has_avx

INLINE = dict(inline="always", nogil=True, error_model="numpy")  # the kernel's decorator for inlined code
R.compile_functions(njit(**INLINE))


def _pure_copy(name, path, package_attrs=None):
    """A second copy of a module file, never compiled (the compiled module's py_func would call intrinsics)."""
    spec = importlib.util.spec_from_file_location(name, path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    for attr, value in (package_attrs or {}).items():
        setattr(mod, attr, value)
    return mod


PE = _pure_copy("accplat._elementary_pure", Path(E.__file__))
# The pure copy of random reaches elementary through its global `elementary`: point it at the pure copy.
P = _pure_copy("accplat._random_pure", Path(R.__file__), {"elementary": PE})

U = np.uint64
MASK = 0xFFFFFFFF


def _bits(x: float) -> int:
    return struct.unpack("<q", struct.pack("<d", x))[0]


# --- references ---

# Random123, tests/kat_vectors (github.com/DEShawResearch/random123, commit 9545ff64): name, rounds, counter
# (4 words), key (2 words), expected output (4 words). The counters: all 0, all 0xffffffff, and the first hex
# digits of pi (the file's "digits_of_pi" counter, "more_digits_of_pi" key). The 7-round lines check the naive
# reference's round count and key schedule.
KAT = """
philox4x32 7 00000000 00000000 00000000 00000000 00000000 00000000   5f6fb709 0d893f64 4f121f81 4f730a48
philox4x32 7 ffffffff ffffffff ffffffff ffffffff ffffffff ffffffff   5207ddc2 45165e59 4d8ee751 8c52f662
philox4x32 7 243f6a88 85a308d3 13198a2e 03707344 a4093822 299f31d0   4dfccaba 190a87f0 c47362ba b6b5242a
philox4x32 10 00000000 00000000 00000000 00000000 00000000 00000000   6627e8d5 e169c58d bc57ac4c 9b00dbd8
philox4x32 10 ffffffff ffffffff ffffffff ffffffff ffffffff ffffffff   408f276d 41c83b0e a20bc7c6 6d5451fd
philox4x32 10 243f6a88 85a308d3 13198a2e 03707344 a4093822 299f31d0   d16cfe09 94fdcceb 5001e420 24126ea1
"""
VECTORS = [(int(f[1]), tuple(int(w, 16) for w in f[2:6]), tuple(int(w, 16) for w in f[6:8]),
            tuple(int(w, 16) for w in f[8:12])) for f in (line.split() for line in KAT.strip().splitlines())]


def naive_philox(ctr, key, rounds=10):
    """Philox4x32 in Python's big integers, transcribed from Salmon et al. (SC 2011), section 3.3, and Random123's
    philox.h: round r uses the key plus r times the Weyl constants (mod 2^32), the closed form of the bumps; each
    round multiplies words 0 and 2, splits the products by division, and permutes."""
    m0, m1 = 0xD2511F53, 0xCD9E8D57
    w0, w1 = 0x9E3779B9, 0xBB67AE85
    x0, x1, x2, x3 = ctr
    for r in range(rounds):
        r0, r1 = (key[0] + r * w0) % 2**32, (key[1] + r * w1) % 2**32
        hi0, lo0 = divmod(m0 * x0, 2**32)
        hi1, lo1 = divmod(m1 * x2, 2**32)
        x0, x1, x2, x3 = hi1 ^ x1 ^ r0, lo1, hi0 ^ x3 ^ r1, lo0
    return x0, x1, x2, x3


def naive_u01(a, b):
    """The uniform of two words as an exact fraction: (2j + 1) / 2^53, j = (a >> 6) 2^26 + (b >> 6)."""
    return Fraction(2 * ((a >> 6) * 2**26 + (b >> 6)) + 1, 2**53)


def _random_words(n, seed):
    """n random counters and keys of 32-bit words (np.uint64 arrays), with the extreme words mixed in."""
    rng = np.random.default_rng(seed)
    w = rng.integers(0, 2**32, size=(6, n), dtype=np.uint64)
    w[:, :3] = np.array([0, MASK, 1], np.uint64)  # columns: all 0, all 0xffffffff, all 1
    return w


# --- the compiled lanes loops (one compile each, reused by several tests) ---

@njit(error_model="numpy")
def _philox_lanes(c0, c1, c2, c3, k0, k1, o0, o1, o2, o3):
    for i in range(o0.shape[0]):
        o0[i], o1[i], o2[i], o3[i] = R.philox4x32(c0[i], c1[i], c2[i], c3[i], k0[i], k1[i])


@njit(error_model="numpy")
def _uniform_lanes(c0, c1, c2, c3, k0, k1, o0, o1):
    for i in range(o0.shape[0]):
        o0[i], o1[i] = R.uniform_pair(c0[i], c1[i], c2[i], c3[i], k0[i], k1[i])


@njit(error_model="numpy")
def _normal_lanes(c0, c1, c2, c3, k0, k1, o0, o1):
    for i in range(o0.shape[0]):
        o0[i], o1[i] = R.normal_pair(c0[i], c1[i], c2[i], c3[i], k0[i], k1[i])


def philox_many(w):
    out = [np.empty(w.shape[1], np.uint64) for _ in range(4)]
    _philox_lanes(*w, *out)
    return out


def uniforms(w):
    out = [np.empty(w.shape[1]) for _ in range(2)]
    _uniform_lanes(*w, *out)
    return out


def normals(w):
    out = [np.empty(w.shape[1]) for _ in range(2)]
    _normal_lanes(*w, *out)
    return out


def counters(steps, pairs, member=7, stream=R.STREAM_ACCELERATION, seed=12345):
    """Counter words (6, n) for every (step, pair) of the ranges (step fastest), one member, stream and seed."""
    k, p = np.meshgrid(np.asarray(steps, np.uint64), np.asarray(pairs, np.uint64), indexing="xy")
    n = k.size
    k0, k1 = R.key(seed)
    return np.stack([k.ravel(), p.ravel(), np.full(n, member, np.uint64), np.full(n, stream, np.uint64),
                     np.full(n, k0, np.uint64), np.full(n, k1, np.uint64)])


# --- Philox4x32-10 ---

def test_naive_reference_reproduces_the_known_answers():
    for rounds, ctr, key, want in VECTORS:
        assert naive_philox(ctr, key, rounds) == want, (rounds, ctr, key)


@pytest.mark.parametrize("module", ["pure", "compiled"])
def test_known_answer_vectors(module):
    f = (P if module == "pure" else R).philox4x32
    for rounds, ctr, key, want in VECTORS:
        if rounds == 10:
            got = f(*(U(w) for w in ctr), *(U(w) for w in key))
            assert tuple(int(x) for x in got) == want, (ctr, key, [hex(int(x)) for x in got])


def test_against_the_naive_reference():
    """1000 random counters and keys (the extremes included), pure Python and the compiled lanes loop."""
    w = _random_words(1000, 1)
    lanes = philox_many(w)
    for i in range(w.shape[1]):
        ctr, key = tuple(int(x) for x in w[:4, i]), tuple(int(x) for x in w[4:, i])
        want = naive_philox(ctr, key)
        assert tuple(int(x) for x in P.philox4x32(*w[:, i])) == want, (ctr, key)
        assert tuple(int(o[i]) for o in lanes) == want, (ctr, key)


def test_only_the_low_32_bits_count():
    w = _random_words(200, 2)
    high = w | (np.random.default_rng(3).integers(1, 2**31, size=w.shape, dtype=np.uint64) << U(32))
    assert all((a == b).all() for a, b in zip(philox_many(w), philox_many(high)))
    for i in range(20):
        assert P.philox4x32(*w[:, i]) == P.philox4x32(*high[:, i])


def test_outputs_are_32_bit_words_of_np_uint64():
    w = _random_words(2000, 4)
    for o in philox_many(w):
        assert o.max() <= MASK
    out = P.philox4x32(*w[:, 5])
    assert all(type(x) is np.uint64 and x <= MASK for x in out)


def test_key_splits_the_seed():
    assert tuple(int(k) for k in R.key(0)) == (0, 0)
    assert tuple(int(k) for k in R.key(2**40 + 5)) == (5, 256)
    assert tuple(int(k) for k in R.key(2**63 - 1)) == (MASK, 2**31 - 1)
    assert tuple(int(k) for k in P.key(2**40 + 5)) == (5, 256)
    assert all(type(k) is np.uint64 for k in P.key(3))


# --- pure Python == compiled, bit for bit ---

def test_pure_python_gives_the_compiled_bits():
    """3000 inputs: the pure-Python forms against the compiled lanes loops (philox4x32, uniform_pair,
    normal_pair), and the compiled scalar calls on the first 200: lanes = scalar = pure Python."""
    w = _random_words(3000, 5)
    ph, un, no = philox_many(w), uniforms(w), normals(w)
    for i in range(w.shape[1]):
        args = w[:, i]
        assert tuple(int(x) for x in P.philox4x32(*args)) == tuple(int(o[i]) for o in ph), args
        assert [_bits(x) for x in P.uniform_pair(*args)] == [_bits(o[i]) for o in un], args
        assert [_bits(x) for x in P.normal_pair(*args)] == [_bits(o[i]) for o in no], args
        if i < 200:
            assert [_bits(x) for x in R.normal_pair(*args)] == [_bits(o[i]) for o in no], args
            assert [_bits(x) for x in R.uniform_pair(*args)] == [_bits(o[i]) for o in un], args


def test_compile_functions_is_idempotent():
    before = {name: getattr(R, name) for name in R.PUBLIC + R._HELPERS}
    R.compile_functions(njit(**INLINE))
    assert all(getattr(R, name) is f for name, f in before.items())
    assert all(hasattr(getattr(R, name), "py_func") for name in R.PUBLIC + R._HELPERS)
    assert not any(hasattr(getattr(P, name), "py_func") for name in P.PUBLIC + P._HELPERS)


def test_import_does_not_import_numba():
    code = "import sys, accplat.random; assert 'numba' not in sys.modules"
    subprocess.run([sys.executable, "-c", code], check=True, cwd=Path(R.__file__).parents[1])


# --- the counter layout ---

def test_stream_constants():
    assert (R.STREAM_ACCELERATION, R.STREAM_HEADWAY, R.STREAM_SPEED_DIFFERENCE, R.STREAM_LOSS,
            R.STREAM_INITIAL) == (0, 1, 2, 3, 4)


@pytest.mark.parametrize("module", ["pure", "compiled"])
def test_deviate_and_uniform_follow_the_layout(module):
    """Vehicle n at step k of member m in stream s: output n % 2 of the block (k, n // 2, m, s)."""
    M = P if module == "pure" else R
    k0, k1 = R.key(2**33 + 77)
    for step, vehicle, member, stream in [(0, 0, 0, 0), (0, 1, 0, 0), (5, 2, 3, 1), (5, 3, 3, 1), (10**6, 99, 40, 3),
                                          (123, 1000, 2**31, 2)]:
        c = (U(step), U(vehicle // 2), U(member), U(stream), k0, k1)
        z, u = P.normal_pair(*c), P.uniform_pair(*c)
        assert _bits(M.deviate(k0, k1, step, vehicle, member, stream)) == _bits(z[vehicle % 2])
        assert _bits(M.uniform(k0, k1, step, vehicle, member, stream)) == _bits(u[vehicle % 2])
    # the initial draw: both outputs of (0, n, m, STREAM_INITIAL) go to vehicle n
    for vehicle, member in [(0, 0), (1, 0), (7, 3)]:
        want = P.normal_pair(U(0), U(vehicle), U(member), U(R.STREAM_INITIAL), k0, k1)
        assert [_bits(z) for z in M.initial_pair(k0, k1, vehicle, member)] == [_bits(z) for z in want]


def test_neighbouring_vehicles_share_a_block_and_no_more():
    k0, k1 = R.key(9)
    z = [P.deviate(k0, k1, 4, n, 2, 0) for n in range(6)]
    assert len(set(z)) == 6
    pair = P.normal_pair(U(4), U(1), U(2), U(0), k0, k1)
    assert (z[2], z[3]) == pair


# --- the uniform deviates ---

def test_uniform_is_the_exact_open_grid():
    """u = (2j + 1) 2^-53 exactly, on 2000 random word pairs and the extremes: 2^-53 and 1 - 2^-53."""
    w = _random_words(2000, 6)
    un = uniforms(w)
    ph = philox_many(w)
    for i in range(w.shape[1]):
        x = [int(o[i]) for o in ph]
        assert Fraction(un[0][i]) == naive_u01(x[0], x[1])
        assert Fraction(un[1][i]) == naive_u01(x[2], x[3])
    for M in (P, R):
        assert M._u01(U(0), U(0)) == 2.0**-53
        assert M._u01(U(MASK), U(MASK)) == 1.0 - 2.0**-53
        assert M._u01(U(0), U(63)) == 2.0**-53  # the low 6 bits of each word are not used
        assert M._u01(U(0), U(64)) == 3 * 2.0**-53


def _kolmogorov_q(lam):
    """Kolmogorov's limit distribution of sqrt(n) D: Q(lam) = P(sqrt(n) D > lam) = 2 sum (-1)^(j-1)
    exp(-2 j^2 lam^2) (1 below lam = 0.2, where the series converges slowly and Q differs from 1 by < 1e-10)."""
    if lam < 0.2:
        return 1.0
    j = np.arange(1, 101)
    return float(np.clip(2.0 * np.sum((-1.0) ** (j - 1) * np.exp(-2.0 * j**2 * lam**2)), 0.0, 1.0))


def _ks_p(sample, cdf):
    """Kolmogorov-Smirnov against a continuous cdf: D = sup |F_n - F| and its p-value Q(lam), with Stephens'
    small-sample correction lam = (sqrt(n) + 0.12 + 0.11/sqrt(n)) D (Numerical Recipes, 14.3)."""
    x = np.sort(sample)
    n = x.size
    f = cdf(x)
    i = np.arange(1, n + 1)
    d = max((i / n - f).max(), (f - (i - 1) / n).max())
    return d, _kolmogorov_q((math.sqrt(n) + 0.12 + 0.11 / math.sqrt(n)) * d)


@njit(error_model="numpy")
def _normal_cdf(x):
    out = np.empty_like(x)
    for i in range(x.shape[0]):
        out[i] = 0.5 * math.erfc(-x[i] / math.sqrt(2.0))
    return out


def test_ks_p_value_function():
    """The control: Kolmogorov's limit gives p = 0.05 at lam = 1.3581 and 0.01 at 1.6276 (the classical critical
    values), D of a small sample by hand, and the test rejects normals shifted by 0.01 sd at n = 10^6."""
    assert _kolmogorov_q(1.3581) == pytest.approx(0.05, abs=2e-4)
    assert _kolmogorov_q(1.6276) == pytest.approx(0.01, abs=2e-4)
    # ecdf steps 1/3, 2/3, 1 at 0.1, 0.2, 0.9 against the uniform: the largest gap is 2/3 - 0.2
    assert _ks_p(np.array([0.9, 0.1, 0.2]), lambda v: v)[0] == pytest.approx(2 / 3 - 0.2)
    z, _ = normals(counters(range(1000), range(1000)))
    assert _ks_p(z + 0.01, _normal_cdf)[1] < 1e-6


def _scipy_ks(sample, dist):
    """scipy.stats.kstest's p-value where scipy is installed (it is not a dependency of the project)."""
    try:
        from scipy import stats
    except ImportError:
        return None
    return stats.kstest(sample, dist).pvalue


def test_uniform_statistics():
    """10^6 uniforms: strictly inside (0, 1), mean 1/2 and variance 1/12 within 4 standard errors, KS p > 1e-3."""
    u0, u1 = uniforms(counters(range(1000), range(500)))
    u = np.concatenate([u0, u1])
    n = u.size
    assert u.min() > 0.0 and u.max() < 1.0
    assert abs(u.mean() - 0.5) < 4 * math.sqrt(1 / 12 / n)
    # Var(U) = 1/12; the sample variance's standard error is sqrt((mu4 - sigma^4)/n), mu4 = 1/80
    assert abs(u.var() - 1 / 12) < 4 * math.sqrt((1 / 80 - 1 / 144) / n)
    d, p = _ks_p(u[:200_000], lambda v: v)
    assert p > 1e-3, (d, p)
    p_scipy = _scipy_ks(u[:200_000], "uniform")
    assert p_scipy is None or p_scipy > 1e-3


def test_normal_statistics():
    """10^6 normals from 5 10^5 blocks (1000 steps x 500 vehicle pairs): mean 0 (standard error 1/sqrt(n)),
    variance 1 (standard error sqrt(2/n)), kurtosis 3 (standard error sqrt(24/n)), each within 4 standard
    errors; KS against the normal on 2 10^5 of them, p > 1e-3; the tail below sqrt(106 ln 2)."""
    z0, z1 = normals(counters(range(1000), range(500)))
    z = np.concatenate([z0, z1])
    n = z.size
    assert np.isfinite(z).all()
    assert abs(z.mean()) < 4 / math.sqrt(n)
    var = z.var()
    assert abs(var - 1.0) < 4 * math.sqrt(2 / n)
    kurt = np.mean((z - z.mean()) ** 4) / var**2
    assert abs(kurt - 3.0) < 4 * math.sqrt(24 / n)
    for half in (z0, z1):  # each output on its own: the cos and the sin halves
        assert abs(half.mean()) < 4 / math.sqrt(half.size)
        assert abs(half.var() - 1.0) < 4 * math.sqrt(2 / half.size)
    d, p = _ks_p(z[::5], _normal_cdf)
    assert p > 1e-3, (d, p)
    p_scipy = _scipy_ks(z[::5], "norm")
    assert p_scipy is None or p_scipy > 1e-3
    assert np.abs(z).max() <= math.sqrt(106 * math.log(2))


def test_box_muller_against_math():
    """normal_pair against Box-Muller with libm's log, cos and sin of the same uniforms (elementary: 1 ulp)."""
    w = _random_words(2000, 7)
    (z0, z1), (u0, u1) = normals(w), uniforms(w)
    r = np.sqrt(-2.0 * np.log(u0))
    np.testing.assert_allclose(z0, r * np.cos(2 * np.pi * u1), rtol=1e-13, atol=1e-14)
    np.testing.assert_allclose(z1, r * np.sin(2 * np.pi * u1), rtol=1e-13, atol=1e-14)


def test_tail_limit():
    """The smallest uniform, 2^-53, gives the largest radius sqrt(-2 ln 2^-53) = sqrt(106 ln 2) ~ 8.57."""
    for M in (P, R):
        z0, z1 = M._box_muller(2.0**-53, 0.0)
        assert z0 == pytest.approx(math.sqrt(106 * math.log(2)), rel=1e-15) and z1 == 0.0
        z0, z1 = M._box_muller(1.0 - 2.0**-53, 0.25)
        assert abs(z0) < 1e-8 and 0.0 < z1 < 2e-8


def _corr(a, b):
    return float(np.corrcoef(a, b)[0, 1])


def test_correlations_within_sampling_error():
    """Correlation coefficients, |r| < 4/sqrt(n) (the standard error of r between independent samples is
    1/sqrt(n)): the two outputs of a block; neighbouring steps, vehicle pairs, members, streams and seeds."""
    steps, pairs = range(1000), range(250)
    base = counters(steps, pairs)
    z0, z1 = normals(base)
    n = z0.size
    bound = 4 / math.sqrt(n)
    assert abs(_corr(z0, z1)) < bound
    assert abs(_corr(z0**2, z1**2)) < bound  # Box-Muller's pair is independent, not merely uncorrelated
    others = {
        "next step": counters(range(1, 1001), pairs),
        "next pair": counters(steps, range(1, 251)),
        "next member": counters(steps, pairs, member=8),
        "next stream": counters(steps, pairs, stream=R.STREAM_HEADWAY),
        "next seed": counters(steps, pairs, seed=12346),
    }
    for what, w in others.items():
        y0, y1 = normals(w)
        assert abs(_corr(z0, y0)) < bound, what
        assert abs(_corr(z1, y1)) < bound, what
        assert abs(_corr(z0, y1)) < bound, what


# --- vectorisation ---

PACKED_INT = r"\bvpmul(?:udq|lq)\s+[^\n]*%[yz]mm"


@pytest.mark.skipif(not _has_avx(), reason="no AVX2 or AVX-512 on this CPU: nothing packed to look for")
def test_lanes_loops_compile_to_packed_arithmetic_without_libm():
    """The lanes loop of normal_pair holds packed double arithmetic (log, sincos, Box-Muller) and packed 32 x 32
    multiplies, philox4x32's packed multiplies (scalar code has none of either), and neither calls libm."""
    normals(_random_words(64, 8))
    philox_many(_random_words(64, 8))
    asm = "".join(_normal_lanes.inspect_asm().values())
    assert not re.findall(LIBM, asm)
    assert len(re.findall(PACKED, asm)) >= 20
    assert len(re.findall(PACKED_INT, asm)) >= 10
    asm = "".join(_philox_lanes.inspect_asm().values())
    assert not re.findall(LIBM, asm)
    assert len(re.findall(PACKED_INT, asm)) >= 10
