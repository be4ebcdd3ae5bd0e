"""accplat.elementary against Python's math (glibc): the error in ulp on 10^7 points per function over its
documented domain (bounds: elementary.MAX_ULP; docs/elementary.md), the special values, the pure-Python forms
giving the compiled forms' bits, and each function compiling to packed double arithmetic with no libm call."""

import importlib.util
import math
import re
import struct
from fractions import Fraction
from pathlib import Path

import numpy as np
import pytest
from numba import njit

from accplat import elementary as E

INLINE = dict(inline="always", nogil=True, error_model="numpy")  # the kernel's decorator for inlined code
E.compile_functions(njit(**INLINE))

# A second copy of the module, never compiled: the pure-Python forms (the compiled module's py_func would
# call the intrinsics, which only run inside numba).
_spec = importlib.util.spec_from_file_location("accplat_elementary_pure", Path(E.__file__))
P = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(P)

INF, NAN = math.inf, math.nan
TINY = 5e-324  # the smallest subnormal
DBL_MAX = 1.7976931348623157e308
BOUND = E.SIN_COS_BOUND
N = 10_000_000  # points per function


def _bits(x: float) -> int:
    return struct.unpack("<q", struct.pack("<d", x))[0]


def _ulp_py(a: float, b: float) -> float:
    """Distance of two doubles in ulp, by their bits (0 for two nans, inf for one)."""
    if a != a or b != b:
        return 0.0 if (a != a and b != b) else INF
    ka, kb = (i if i >= 0 else -(i & 0x7FFFFFFFFFFFFFFF) for i in (_bits(a), _bits(b)))
    return float(abs(ka - kb))


@njit(error_model="numpy")
def _ulp(a, b):
    """_ulp_py in numba: the bits ordered as integers (negative doubles mirrored, so -0 = +0)."""
    if a != a or b != b:
        return 0.0 if (a != a and b != b) else np.inf
    ia = E._as_int(a)
    ib = E._as_int(b)
    ka = ia if ia >= 0 else -(ia & 0x7FFFFFFFFFFFFFFF)
    kb = ib if ib >= 0 else -(ib & 0x7FFFFFFFFFFFFFFF)
    if (ka >= 0) != (kb >= 0):  # opposite signs: far apart (the integer difference could overflow)
        return abs(float(ka)) + abs(float(kb))
    return float(abs(ka - kb))


@njit(error_model="numpy")
def _point(u, v, lo, hi, log_spread, signed):
    """A point of a sweep from uniform deviates u, v: uniform on [lo, hi], or exp(uniform on [lo, hi]) (lo, hi
    then logarithms), negated where `signed` and v < 1/2."""
    x = lo + (hi - lo) * u
    if log_spread:
        x = math.exp(x)
    if signed and v < 0.5:
        x = -x
    return x


def _sweeper(ours, ref):
    """A compiled sweep: (max ulp, its argument) of ours against ref on n points."""
    @njit(error_model="numpy")
    def sweep(lo, hi, n, log_spread, signed, seed):
        np.random.seed(seed)
        worst, at = 0.0, np.nan
        for _ in range(n):
            x = _point(np.random.random(), np.random.random(), lo, hi, log_spread, signed)
            d = _ulp(ours(x), ref(x))
            if d > worst:
                worst, at = d, x
        return worst, at
    return sweep


# (lo, hi, share of N, log_spread, signed) per sweep; the shares of a function add up to 1.
SWEEPS = {
    "exp": (E.exp, njit(lambda x: math.exp(x)), [
        (-745.2, 709.8, 0.4, False, False),   # the whole range: subnormal results, overflow at both ends
        (-1.0, 1.0, 0.3, False, False),
        (math.log(1e-300), math.log(745.2), 0.3, True, True)]),
    "log": (E.log, njit(lambda x: math.log(x)), [
        (math.log(TINY), math.log(DBL_MAX), 0.5, True, False),  # subnormals to DBL_MAX
        (0.5, 2.0, 0.3, False, False),                          # around 1, where log is small
        (0.0, 1e300, 0.2, False, False)]),
    "tanh": (E.tanh, njit(lambda x: math.tanh(x)), [
        (-20.0, 20.0, 0.4, False, False),
        (-1.0, 1.0, 0.3, False, False),                          # the polynomial and the switch at 0.55
        (math.log(1e-310), math.log(40.0), 0.3, True, True)]),
    "sin": (E.sin, njit(lambda x: math.sin(x)), [
        (-2 * math.pi, 2 * math.pi, 0.4, False, False),         # Box-Muller's arguments
        (-BOUND, BOUND, 0.3, False, False),
        (math.log(1e-300), math.log(BOUND), 0.3, True, True)]),
    "cos": (E.cos, njit(lambda x: math.cos(x)), [
        (-2 * math.pi, 2 * math.pi, 0.4, False, False),
        (-BOUND, BOUND, 0.3, False, False),
        (math.log(1e-300), math.log(BOUND), 0.3, True, True)]),
}


@pytest.mark.parametrize("name", list(SWEEPS))
def test_max_ulp_against_math(name):
    ours, ref, sweeps = SWEEPS[name]
    assert sum(s[2] for s in sweeps) == pytest.approx(1.0)
    sweep = _sweeper(ours, ref)
    for i, (lo, hi, share, log_spread, signed) in enumerate(sweeps):
        worst, at = sweep(lo, hi, int(share * N), log_spread, signed, 1000 + i)
        assert worst <= E.MAX_ULP[name], (name, lo, hi, worst, at)


@njit(error_model="numpy")
def _pow_sweep(alo, ahi, zlo, zhi, divide, n, seed):
    """pow(x, y) against math.pow: x = e^a, a uniform on [alo, ahi]; z uniform on [zlo, zhi], y = z / a where
    `divide` (so that z, the log of the result, spreads over its range), else y = z."""
    np.random.seed(seed)
    worst, wx, wy = 0.0, np.nan, np.nan
    for _ in range(n):
        a = alo + (ahi - alo) * np.random.random()
        z = zlo + (zhi - zlo) * np.random.random()
        x = math.exp(a)
        y = z / a if divide else z
        d = _ulp(E.pow(x, y), math.pow(x, y))
        if d > worst:
            worst, wx, wy = d, x, y
    return worst, wx, wy


def test_pow_max_ulp_against_math():
    for i, (alo, ahi, zlo, zhi, divide, share) in enumerate([
            (-709.0, 709.0, -745.0, 709.7, True, 0.4),  # x from 1e-308 to 1e308, results subnormal to DBL_MAX
            (-0.7, 0.7, -20.0, 20.0, False, 0.2),       # x in [0.5, 2], |y| <= 20
            (-1e-3, 1e-3, -745.0, 709.7, True, 0.2),    # x near 1, |y| >= 7e5: y log x needs all its bits
            (-744.0, 709.7, -5.0, 5.0, True, 0.2)]):    # x from subnormal to 1e308, results near 1
        worst, x, y = _pow_sweep(alo, ahi, zlo, zhi, divide, int(share * N), 2000 + i)
        assert worst <= E.MAX_ULP["pow"], (alo, ahi, zlo, zhi, worst, x, y)


@njit(error_model="numpy")
def _powi_sweep(n_exp, lo, hi, n, seed):
    """powi(x, n_exp) against math.pow on n points x = e^a, a uniform on [lo, hi]; and the largest distance from
    the product written out (x^2)^2-style, which powi must equal bit for bit (it is that product)."""
    np.random.seed(seed)
    worst, at, off = 0.0, np.nan, 0.0
    for _ in range(n):
        x = math.exp(lo + (hi - lo) * np.random.random())
        got = E.powi(x, float(n_exp))
        d = _ulp(got, math.pow(x, float(n_exp)))
        if d > worst:
            worst, at = d, x
        x2 = x * x
        product = (1.0, x, x2, x2 * x, x2 * x2)[n_exp]
        off = max(off, _ulp(got, product))
    return worst, at, off


def test_powi_max_ulp_against_math_and_it_is_the_product():
    """Every n of its domain, 2*10^6 points each (10^7 in all), over x whose n-th power stays normal: within
    MAX_ULP["powi"] of math.pow, and bit for bit the product written out."""
    assert E.POWI_MAX == 4
    for n_exp in range(E.POWI_MAX + 1):
        lo, hi = -700.0 / max(n_exp, 1), 700.0 / max(n_exp, 1)
        worst, at, off = _powi_sweep(n_exp, lo, hi, N // 5, 3000 + n_exp)
        assert worst <= E.MAX_ULP["powi"], (n_exp, worst, at)
        assert off == 0.0, (n_exp, off)


def test_powi_special_values():
    for x in (0.0, 1.0, INF, 0.5, 2.0, 3.0):
        for n_exp in range(E.POWI_MAX + 1):
            assert _same(E.powi(x, float(n_exp)), math.pow(x, n_exp)), (x, n_exp)
    assert E.powi(NAN, 4.0) != E.powi(NAN, 4.0) and E.powi(NAN, 0.0) == 1.0
    assert E.powi(1e-90, 4.0) == 0.0 and E.powi(1e-90, 2.0) == 1e-90 * 1e-90  # x^4 underflows; the square does not
    assert E.powi(-2.0, 3.0) == -8.0 and E.powi(-2.0, 4.0) == 16.0


@njit(error_model="numpy")
def _sincos_matches(n, seed):
    """Whether sincos(x) is (sin x, cos x), bit for bit, on n points of [-BOUND, BOUND] (log-spread)."""
    np.random.seed(seed)
    for _ in range(n):
        x = _point(np.random.random(), np.random.random(), math.log(1e-300), math.log(BOUND), True, True)
        s, c = E.sincos(x)
        if E._as_int(s) != E._as_int(E.sin(x)) or E._as_int(c) != E._as_int(E.cos(x)):
            return False
    return True


def test_sincos_is_sin_and_cos():
    assert _sincos_matches(100_000, 3)


# --- special values and edges: (argument(s), expected) with expected exact (0 ulp) or within MAX_ULP ---

def _same(a, b):
    return _bits(a) == _bits(b) or (a != a and b != b)


EXP_SPECIAL = [(0.0, 1.0), (-0.0, 1.0), (INF, INF), (-INF, 0.0), (NAN, NAN), (TINY, 1.0), (-TINY, 1.0),
               (709.78, None), (709.782712893384, None), (709.7827128933841, INF), (710.0, INF), (1e300, INF),
               (-708.4, None), (-740.0, None), (-745.1332191019411, None), (-745.1332191019412, None),
               (-745.14, 0.0), (-746.0, 0.0), (-1e300, 0.0)]
LOG_SPECIAL = [(0.0, -INF), (-0.0, -INF), (INF, INF), (-INF, NAN), (NAN, NAN), (-1.0, NAN), (-TINY, NAN),
               (1.0, 0.0), (TINY, None), (2.2250738585072014e-308, None), (2.225073858507201e-308, None),
               (DBL_MAX, None), (2.0, None), (0.5, None), (1.0000000000000002, None), (0.9999999999999999, None)]
TANH_SPECIAL = [(0.0, 0.0), (-0.0, -0.0), (INF, 1.0), (-INF, -1.0), (NAN, NAN), (TINY, TINY), (-TINY, -TINY),
                (1e-310, 1e-310), (1e-9, None), (0.55, None), (0.5499999999999999, None), (-0.55, None),
                (20.0, 1.0), (-20.0, -1.0), (19.0, None), (19.1, 1.0), (22.0, 1.0), (400.0, 1.0), (1e300, 1.0),
                (-1e300, -1.0)]
SIN_SPECIAL = [(0.0, 0.0), (-0.0, -0.0), (INF, NAN), (-INF, NAN), (NAN, NAN), (TINY, TINY), (-TINY, -TINY),
               (1e-310, 1e-310), (BOUND, None), (-BOUND, None), (math.pi, None), (math.pi / 2, None),
               (math.pi / 4, None), (0.7853981633974484, None), (1e-8, None), (BOUND * 1.0000000000000002, NAN),
               (1e300, NAN), (6381956970095103.0 * 2.0 ** -30, None)]
COS_SPECIAL = [(0.0, 1.0), (-0.0, 1.0), (INF, NAN), (-INF, NAN), (NAN, NAN), (TINY, 1.0), (BOUND, None),
               (-BOUND, None), (math.pi, None), (math.pi / 2, None), (math.pi / 4, None), (1e300, NAN),
               (BOUND * 1.0000000000000002, NAN)]


# The doubles nearest to k pi/2: there sin or cos is as small as x's rounding (down to 1e-10 of x near 2^24),
# and only an exact reduction (every part of pi/2) keeps its relative error; pi to 64 digits.
_PI = Fraction("3.141592653589793238462643383279502884197169399375105820974944592")
_KS = sorted(set(range(1, 200)) | {int(k) for k in np.geomspace(200, BOUND / 1.5708, 400)})
NEAR_MULTIPLES = [float(k * _PI / 2) for k in _KS]
SIN_SPECIAL += [(x, None) for x in NEAR_MULTIPLES]
COS_SPECIAL += [(x, None) for x in NEAR_MULTIPLES]


@pytest.mark.parametrize("name, cases", [("exp", EXP_SPECIAL), ("log", LOG_SPECIAL), ("tanh", TANH_SPECIAL),
                                         ("sin", SIN_SPECIAL), ("cos", COS_SPECIAL)])
@pytest.mark.parametrize("module", ["compiled", "pure"])
def test_special_values(name, cases, module):
    f = getattr(E if module == "compiled" else P, name)
    for x, expected in cases:
        got = f(x)
        if expected is None:  # a finite edge: within the bound of math's value
            assert _ulp_py(got, getattr(math, name)(x)) <= E.MAX_ULP[name], (name, x, got)
        else:
            assert _same(got, expected), (name, x, got, expected)


POW_SPECIAL = [
    ((2.0, 0.0), 1.0), ((NAN, 0.0), 1.0), ((NAN, -0.0), 1.0), ((1.0, NAN), 1.0), ((1.0, INF), 1.0),
    ((-1.0, INF), 1.0), ((-1.0, -INF), 1.0),
    ((0.0, 1.0), 0.0), ((0.0, 2.5), 0.0), ((0.0, -1.0), INF), ((0.0, -2.5), INF), ((-0.0, 2.0), 0.0),
    ((-0.0, 3.0), -0.0), ((-0.0, -3.0), -INF), ((-0.0, -2.0), INF), ((0.0, NAN), NAN),
    ((INF, 1.0), INF), ((INF, -1.0), 0.0), ((-INF, 3.0), -INF), ((-INF, 2.0), INF), ((-INF, -3.0), -0.0),
    ((-INF, -2.0), 0.0), ((INF, NAN), NAN), ((NAN, 1.0), NAN), ((2.0, NAN), NAN),
    ((2.0, INF), INF), ((2.0, -INF), 0.0), ((0.5, INF), 0.0), ((0.5, -INF), INF),
    ((-2.0, 3.0), -8.0), ((-2.0, 2.0), 4.0), ((-2.0, -1.0), -0.5), ((-2.0, 0.5), NAN), ((-2.0, 1e300), INF),
    ((-0.5, 1e300), 0.0), ((-2.0, 9007199254740993.0), INF), ((-1.0, 9007199254740991.0), -1.0),
    ((2.0, 1024.0), INF), ((2.0, 1023.0), 2.0 ** 1023), ((2.0, -1074.0), TINY), ((2.0, -1075.0), 0.0),
    ((2.0, -1022.0), 2.2250738585072014e-308), ((10.0, 308.0), None), ((10.0, -323.0), None),
    ((DBL_MAX, 1.0), DBL_MAX), ((DBL_MAX, 0.5), None), ((TINY, 1.0), TINY), ((TINY, -1.0), INF),
    ((TINY, 0.5), None), ((TINY, -0.5), None), ((1.0000000000000002, 1e16), None),
    ((0.9999999999999999, -1e16), None), ((3.0, 1e305), INF), ((3.0, -1e305), 0.0), ((1.5, 1e-310), 1.0),
    ((2.0, 0.5), None), ((7.0, 2.0), 49.0), ((0.1, 3.0), None)]


@pytest.mark.parametrize("module", ["compiled", "pure"])
def test_pow_special_values(module):
    f = (E if module == "compiled" else P).pow
    for (x, y), expected in POW_SPECIAL:
        got = f(x, y)
        if expected is None:
            assert _ulp_py(got, math.pow(x, y)) <= E.MAX_ULP["pow"], (x, y, got)
        else:
            assert _same(got, expected), (x, y, got, expected)


def test_sincos_special_values():
    for x in (0.0, -0.0, INF, NAN, TINY, BOUND, 1e300, 1.0, -3.0):
        s, c = E.sincos(x)
        assert _same(s, E.sin(x)) and _same(c, E.cos(x)), x


# --- pure Python = compiled, bit for bit ---

def test_pure_python_gives_the_compiled_bits():
    rng = np.random.default_rng(5)
    n = 10_000
    pts = {
        "exp": np.concatenate([rng.uniform(-750, 712, n // 2), rng.uniform(-1, 1, n // 2)]),
        "log": np.concatenate([np.exp(rng.uniform(-744, 709.7, n // 2)), rng.uniform(0.5, 2, n // 2)]),
        "tanh": np.concatenate([rng.uniform(-25, 25, n // 2), rng.uniform(-1, 1, n // 2)]),
        "sin": np.concatenate([rng.uniform(-7, 7, n // 2), rng.uniform(-BOUND, BOUND, n // 2)]),
    }
    pts["cos"] = pts["sincos"] = pts["sin"]
    for name, xs in pts.items():
        fp, fc = getattr(P, name), getattr(E, name)
        for x in xs.tolist():
            a, b = fp(x), fc(x)
            assert (a == b and _bits(a) == _bits(b)) if name != "sincos" else \
                all(_bits(u) == _bits(v) for u, v in zip(a, b)), (name, x, a, b)
    xs = np.exp(rng.uniform(-700, 700, n))
    ys = rng.uniform(-745, 709, n) / np.log(xs)
    for x, y in zip(xs.tolist(), ys.tolist()):
        assert _bits(P.pow(x, y)) == _bits(E.pow(x, y)), (x, y)
    for x in rng.uniform(-3, 3, n).tolist():
        for n_exp in (0.0, 1.0, 2.0, 3.0, 4.0):
            assert _bits(P.powi(x, n_exp)) == _bits(E.powi(x, n_exp)), (x, n_exp)


def test_compile_functions_is_idempotent():
    before = {name: getattr(E, name) for name in E.PUBLIC + ("_as_int", "_as_float")}
    E.compile_functions(njit(**INLINE))
    assert all(getattr(E, name) is f for name, f in before.items())
    assert all(hasattr(getattr(E, name), "py_func") for name in E.PUBLIC)
    assert not any(hasattr(getattr(P, name), "py_func") for name in P.PUBLIC)


# --- vectorisation ---

def _has_avx() -> bool:
    try:
        flags = Path("/proc/cpuinfo").read_text()
    except OSError:
        return False
    return " avx2 " in flags or " avx512f " in flags


PACKED = r"\bv(?:mul|add|sub|div|max|min|and|or|xor|blendv|cmp\w*)pd\s+[^\n]*%[yz]mm"
LIBM = r"(?:\$|call\w*\s+)(?:exp|expm1|log|log1p|pow|tanh|sin|cos|sincos|floor|round|trunc)\b"


def _loop_asm(name):
    f = getattr(E, name)
    if name in ("pow", "powi"):
        @njit(error_model="numpy")
        def loop(x, y, out):
            for i in range(x.shape[0]):
                out[i] = f(x[i], y[i])
        x = np.linspace(0.1, 3.0, 64)
        loop(x, x, np.empty_like(x))
    elif name == "sincos":
        @njit(error_model="numpy")
        def loop(x, out, out2):
            for i in range(x.shape[0]):
                out[i], out2[i] = f(x[i])
        x = np.linspace(0.1, 3.0, 64)
        loop(x, np.empty_like(x), np.empty_like(x))
    else:
        @njit(error_model="numpy")
        def loop(x, out):
            for i in range(x.shape[0]):
                out[i] = f(x[i])
        x = np.linspace(0.1, 3.0, 64)
        loop(x, np.empty_like(x))
    return "".join(loop.inspect_asm().values())


@pytest.mark.skipif(not _has_avx(), reason="no AVX2 or AVX-512 on this CPU: nothing packed to look for")
def test_the_check_sees_libm_calls():
    """The control: a loop over math.tanh and math.sin calls libm, and the pattern below finds it."""
    @njit(error_model="numpy")
    def loop(x, out):
        for i in range(x.shape[0]):
            out[i] = math.tanh(x[i]) + math.sin(x[i])
    x = np.linspace(0.1, 3.0, 64)
    loop(x, np.empty_like(x))
    assert re.search(LIBM, "".join(loop.inspect_asm().values()))


@pytest.mark.skipif(not _has_avx(), reason="no AVX2 or AVX-512 on this CPU: nothing packed to look for")
@pytest.mark.parametrize("name", E.PUBLIC)
def test_loop_compiles_to_packed_doubles_without_libm(name):
    asm = _loop_asm(name)
    calls = re.findall(LIBM, asm)
    assert not calls, (name, calls)
    # scalar code of these functions has no packed instruction at all; vectorised, each holds dozens
    assert len(re.findall(PACKED, asm)) >= 20, name
