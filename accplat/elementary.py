"""Elementary functions (exp, log, pow, powi, tanh, sin, cos, sincos) that LLVM can vectorise.

Why these exist: the lanes loop of accplat.kernel runs one run per SIMD lane, and LLVM packs it into AVX2/AVX-512
arithmetic only while the loop body is plain arithmetic. This llvmlite has no SVML (Intel's vector maths
library), so `math.exp`, `math.tanh`, `x ** y` ... are scalar calls into libm that keep the whole loop scalar.
The functions below are branch-free float64 arithmetic: a range reduction, a polynomial, and special values
(+-0, +-inf, nan, subnormals, overflow) chosen by selects (`a if c else b`, which LLVM turns into vector
blends). Bit casts between float64 and int64 are free in vector registers; no float <-> int conversion
instruction is used (AVX2 has none for 64-bit integers): integers are read from or written into the bits of
floats with the 1.5 * 2^52 "magic number" trick.

The same source serves three callers, bit for bit the same: plain Python (tests, pure-Python callers; the bit
casts go through `struct`), and, after `compile_functions(njit)`, the scalar and the lanes time loops of the
kernel, into which numba inlines them (`inline="always"`). Nothing here imports numba at module import. No fused
multiply-add is assumed (numba does not contract `a * b + c`); where pow needs more than double precision it
uses Dekker's exact product (Veltkamp splitting) and two-sums, which are plain arithmetic.

Methods (docs/elementary.md has the domains, the measured errors and the special values):
    exp    Cody-Waite reduction x = n ln2 + r, |r| <= ln2/2 (Cephes, S. L. Moshier; W. J. Cody and W. Waite,
           "Software Manual for the Elementary Functions"), Taylor polynomial of degree 13, 2^n from its bits in
           two factors (so that subnormal results and n = 1024 need no branch).
    log    x = m 2^e with m in [sqrt(1/2), sqrt(2)), log m = 2 atanh(s), s = (m - 1)/(m + 1), evaluated as
           f - f^2/2 + s (f^2/2 + R(s^2)) (the decomposition of fdlibm's e_log.c, Sun Microsystems), R its
           Taylor series (atanh) through s^20.
    pow    exp(y log x) with log x and y log x in double-double (the approach of SLEEF's pow, N. Shibata):
           the same reduction as log, atanh series with its first terms in double-double.
    powi   x^n for a small integer n by binary powering (Knuth): idm's (v/v0)^delta at the published delta = 4.
    tanh   |x| < 0.55: x + x^3 P(x^2)/Q(x^2), a near-minimax rational of degree (2, 3) fitted against a 60-digit
           reference; else 1 - 2 / (e^2|x| + 1) (Cephes tanh), e^2|x| = 2^n (E + zO)/(E - zO) from the [6/6] Pade
           approximant (integer coefficients), saturating at 1; one division serves both branches.
    sin, cos, sincos
           Cody-Waite reduction by pi/2 in four parts, the reduced argument kept as a double-double
           (SLEEF's approach), Taylor polynomials on [-pi/4, pi/4] (Cephes sin.c's octant scheme with quadrants),
           the quadrant choosing sign and sin/cos by selects.
"""

from __future__ import annotations

import struct

_INF = float("inf")
_NAN = float("nan")

# Upper bounds of the error against Python's `math` (glibc), in ulp, over each function's documented domain
# (docs/elementary.md); tests/test_elementary.py asserts them on 10^7 points per function.
MAX_ULP = {"exp": 1, "log": 1, "pow": 2, "powi": 2, "tanh": 2, "sin": 1, "cos": 1}

SIN_COS_BOUND = 16777216.0  # 2^24: the |x| up to which sin/cos reduce accurately; beyond, they return nan


# --- bit casts: pure Python here; compile_functions replaces them by numba intrinsics (a bitcast instruction) ---

def _as_int(x):
    """The bits of float64 `x` as a signed int64."""
    return struct.unpack("<q", struct.pack("<d", x))[0]


def _as_float(i):
    """The float64 whose bits are int64 `i` (two's complement: only the low 64 bits count)."""
    return struct.unpack("<d", struct.pack("<Q", i & 0xFFFFFFFFFFFFFFFF))[0]


# 1.5 * 2^52: adding it to |v| < 2^51 rounds v to the nearest integer n (ties to even), and the low bits of the
# sum are n in two's complement: bits(v + MAGIC) - bits(MAGIC) = n (no float -> int conversion instruction), and
# back, float(n) = from_bits(n + bits(MAGIC)) - MAGIC.
_MAGIC = 6755399441055744.0
_MAGIC_BITS = 0x4338000000000000

# ln 2 split for Cody-Waite: _LN2_HI has 42 significant bits, so n * _LN2_HI is exact for |n| < 2^11 (every
# exponent of a double); _LN2_LO = ln 2 - _LN2_HI rounded (derived from a 80-digit ln 2).
_LN2_HI = 0.6931471805598903  # 0x1.62e42fefa3800p-1
_LN2_LO = 5.497923018708371e-14  # 0x1.ef35793c76730p-45
_LOG2E = 1.4426950408889634  # 1 / ln 2

_DBL_MIN = 2.2250738585072014e-308  # smallest normal double, 2^-1022
_TWO54 = 18014398509481984.0  # 2^54: scales a subnormal into the normals
_SQRT_HALF_BITS = 0x3FE6A09E667F3BCD  # bits of sqrt(1/2)

# pi/2 in four parts (Cody-Waite): the first three have at most 28 significant bits, so n * part is exact for
# n < 2^25 (|x| < 2^24 gives n < 2^24); the fourth is the rest, rounded (from a 90-digit pi, Machin's formula).
_PIO2_1 = 1.570796325802803  # 0x1.921fb54000000p+0
_PIO2_2 = 9.920935808982456e-10  # 0x1.10b4612000000p-30
_PIO2_3 = -1.2177051748566079e-18  # -0x1.676733a000000p-60
_PIO2_4 = -2.940788670387328e-27  # -0x1.d1fc8f8cbb5bfp-89
_TWO_OVER_PI = 0.6366197723675814

_TWO_THIRDS_HI = 0.6666666666666666  # 2/3 = hi + lo, for pow's double-double series
_TWO_THIRDS_LO = 3.700743415417188e-17

_SPLIT = 134217729.0  # 2^27 + 1: Veltkamp's splitting constant for doubles


# --- double-double building blocks (T. J. Dekker, "A floating-point technique for extending the available
# precision"); exact as long as nothing overflows ---

def _two_prod(a, b):
    """(p, e) with p = fl(a b) and p + e = a b exactly (Dekker's product on Veltkamp's halves, no FMA)."""
    p = a * b
    c = _SPLIT * a
    ah = c - (c - a)
    al = a - ah
    c = _SPLIT * b
    bh = c - (c - b)
    bl = b - bh
    return p, ((ah * bh - p) + ah * bl + al * bh) + al * bl


# --- exp ---

def _exp_dd(x, xlo):
    """exp(x + xlo) for |xlo| <= ulp(x) (pow's double-double argument; exp passes xlo = 0), nan taken as 0
    (callers select nan themselves): clamped to [-750, 710], where the result is already 0 or inf."""
    xc = 710.0 if x > 710.0 else x
    xc = -750.0 if xc < -750.0 else xc
    xc = 0.0 if xc != xc else xc  # keeps the integers below in range for nan
    # n = nearest integer to x / ln 2 (magic-number rounding), r = x - n ln 2 in [-ln2/2, ln2/2] (Cody-Waite:
    # fn * _LN2_HI is exact and cancels against xc exactly; the rest is small).
    t = xc * _LOG2E + _MAGIC
    n = _as_int(t) - _MAGIC_BITS
    fn = t - _MAGIC
    r = (xc - fn * _LN2_HI) + (xlo - fn * _LN2_LO)
    # exp(r) = 1 + r + r^2 q(r), q the Taylor series 1/2! + r/3! + ... + r^11/13! (first term left out:
    # r^14/14! < 5e-18 on |r| <= ln2/2); the 1 is added last, so its rounding is the only large one. The
    # polynomials here are evaluated in Estrin's scheme (pairs, then the powers r^2 and r^4), a shorter chain of
    # dependent operations than Horner's, for the scalar loop's latency; the rounding is as good here, since the
    # terms decrease.
    r2 = r * r
    r4 = r2 * r2
    q = ((0.5 + r * 0.16666666666666666) + r2 * (0.041666666666666664 + r * 0.008333333333333333)) + r4 * (
        ((0.001388888888888889 + r * 0.0001984126984126984) + r2 * (2.48015873015873e-05 + r * 2.7557319223985893e-06))
        + r4 * ((2.755731922398589e-07 + r * 2.505210838544172e-08)
                + r2 * (2.08767569878681e-09 + r * 1.6059043836821613e-10)))
    er = 1.0 + (r + r2 * q)
    # 2^n as two factors 2^n1 2^n2 (n1 = floor(n/2)), each a normal double built from its exponent bits, so
    # that n from -1082 to 1024 needs no branch: er 2^n1 is exact, the second product rounds once (subnormal
    # results, overflow to inf).
    n1 = n >> 1
    n2 = n - n1
    return er * _as_float((n1 + 1023) << 52) * _as_float((n2 + 1023) << 52)


def exp(x):
    """e^x (float64). exp(x > 709.78...) = inf, exp(x < -745.13...) = 0, subnormal results in between,
    exp(-inf) = 0, exp(nan) = nan."""
    y = _exp_dd(x, 0.0)
    return x if x != x else y


# --- log ---

def _log_reduce(x):
    """(m, k) with x = m 2^k, m in [sqrt(1/2), sqrt(2)), k an integer as a float (log's and pow's reduction);
    subnormals are scaled into the normals first."""
    tiny = x < _DBL_MIN
    xs = x * _TWO54 if tiny else x
    ix = _as_int(xs)
    # k from the bits of x / sqrt(1/2), m by taking k from the exponent
    k = (ix - _SQRT_HALF_BITS) >> 52
    m = _as_float(ix - (k << 52))
    k = k - 54 if tiny else k
    return m, _as_float(k + _MAGIC_BITS) - _MAGIC


def log(x):
    """Natural logarithm (float64). log(+-0) = -inf, log(x < 0) = nan, log(inf) = inf, log(nan) = nan;
    subnormals are scaled into the normals first."""
    m, fk = _log_reduce(x)
    f = m - 1.0  # exact (Sterbenz)
    s = f / (2.0 + f)
    z = s * s
    # log(1 + f) = 2 atanh(s) = 2s + s R, R = 2 s^2/3 + 2 s^4/5 + ... + 2 s^20/21 (Taylor; |s| <= 0.1716, the
    # first term left out is below 7e-19 relative); 2s = f - f^2/2 + s f^2/2, so log(1 + f) = f - hfsq + s
    # (hfsq + R) with hfsq = f^2/2 (fdlibm's arrangement: the large terms f and k ln2_hi are added last).
    z2 = z * z
    z4 = z2 * z2
    R = z * (((0.6666666666666666 + z * 0.4) + z2 * (0.2857142857142857 + z * 0.2222222222222222)) + z4 * (
        ((0.18181818181818182 + z * 0.15384615384615385) + z2 * (0.13333333333333333 + z * 0.11764705882352941))
        + z4 * (0.10526315789473684 + z * 0.09523809523809523)))
    hfsq = 0.5 * f * f
    r = fk * _LN2_HI + (f - (hfsq - (s * (hfsq + R) + fk * _LN2_LO)))
    r = x if not (x < _INF) else r  # +inf, nan
    r = -_INF if x == 0.0 else r
    return _NAN if x < 0.0 else r


# --- pow ---

def _log_dd(x):
    """log x as a double-double (hi, lo), relative error about 2^-64, for finite x > 0 (normal or subnormal)."""
    m, fk = _log_reduce(x)
    f = m - 1.0  # exact (Sterbenz)
    # s = f / (m + 1) as sh + sl: m + 1 = dh + dl exactly (fast two-sum: 1 has the larger exponent), then one
    # Newton correction of the quotient with the exact product sh * dh.
    dh = 1.0 + m
    dl = m - (dh - 1.0)
    sh = f / dh
    ph, pl = _two_prod(sh, dh)
    sl = (((f - ph) - pl) - sh * dl) / dh
    # t = s^2, w = s^3 (double-double)
    th, tl = _two_prod(sh, sh)
    tl = tl + 2.0 * sh * sl
    wh, wl = _two_prod(sh, th)
    wl = wl + (sh * tl + sl * th)
    # log m = 2 atanh(s) = 2s + s^3 u, u = 2/3 + t (2/5 + t (2/7 + ... + t 2/25)) (Taylor; the first term left
    # out, 2 s^26/27, is below 2^-70 relative): the tail after 2/3 in double (it is below 2^-6 of u), 2/3 + tail
    # and the products in double-double.
    t2 = th * th
    t4 = t2 * t2
    tail = ((0.4 + th * 0.2857142857142857) + t2 * (0.2222222222222222 + th * 0.18181818181818182)) + t4 * (
        ((0.15384615384615385 + th * 0.13333333333333333) + t2 * (0.11764705882352941 + th * 0.10526315789473684))
        + t4 * ((0.09523809523809523 + th * 0.08695652173913043) + t2 * 0.08))
    v = th * tail
    uh = _TWO_THIRDS_HI + v
    ul = ((_TWO_THIRDS_HI - uh) + v) + _TWO_THIRDS_LO
    qh, ql = _two_prod(wh, uh)
    ql = ql + (wh * ul + wl * uh)
    ah = 2.0 * sh
    rh = ah + qh  # fast two-sum: |2s| > |q|
    rl = (((ah - rh) + qh) + 2.0 * sl) + ql
    # + k ln 2: k * _LN2_HI is exact; fast two-sum (|k ln2| >= ln2 > |log m|, or k = 0)
    bh = fk * _LN2_HI
    hi = bh + rh
    lo = ((bh - hi) + rh) + (rl + fk * _LN2_LO)
    h = hi + lo
    return h, lo - (h - hi)


def _is_int(a):
    """Whether float `a` >= 0 is an integer (inf counts as one; nan does not): below 2^52, adding and
    subtracting 2^52 rounds it to an integer."""
    return (a >= 4503599627370496.0) | (((a + 4503599627370496.0) - 4503599627370496.0) == a)


def pow(x, y):
    """x^y (float64) as C's pow: any finite or infinite x and y; x < 0 only for integer y (else nan).
    pow(x, 0) = pow(1, y) = 1 (y or x nan included); pow(+-0, y > 0) = +0, pow(+-0, y < 0) = +inf,
    pow(+-inf, y > 0) = inf, pow(+-inf, y < 0) = 0, with the sign of x where x < 0 (or -0) and y is an odd
    integer; overflow to inf and underflow (through subnormals) to 0 as exp."""
    ax = abs(x)
    xs = ax if (ax > 0.0) & (ax < _INF) else 1.0  # keeps _log_dd on finite positive numbers
    lh, ll = _log_dd(xs)
    zh, zl = _two_prod(y, lh)  # y log|x| = zh + zl; the split overflows for |y| > 1e300: dropped below
    zl = zl + y * ll
    zl = zl if abs(zh) < 1000.0 else 0.0  # |zh| >= 1000 (or inf): the result is 0 or inf anyway
    r = _exp_dd(zh, zl)
    r = _NAN if zh != zh else r  # y nan, or y = +-inf with |x| = 1 (inf * 0)
    r = 1.0 if (ax == 1.0) & (y == y) else r  # |x| = 1: 1, y = +-inf included (the sign follows for x = -1)
    r = x if x != x else r
    r = (0.0 if y > 0.0 else (_INF if y < 0.0 else r)) if ax == 0.0 else r
    r = (_INF if y > 0.0 else (0.0 if y < 0.0 else r)) if ax == _INF else r
    ay = abs(y)
    y_int = _is_int(ay)
    y_odd = y_int != _is_int(0.5 * ay)  # an integer whose half is not
    negative = _as_int(x) < 0  # the sign bit: -0 and -inf included
    r = ((-r if y_odd else r) if y_int else _NAN) if negative else r
    return 1.0 if (x == 1.0) | (y == 0.0) else r


POWI_MAX = 4  # the largest n of powi: MAX_ULP["powi"] holds up to it (measured), not beyond (n = 5: 3 ulp)


def powi(x, n):
    """x^n for an integer n, 0 <= n <= POWI_MAX, given as a float (idm's delta): binary powering (D. E. Knuth,
    The Art of Computer Programming, vol. 2, 4.6.3), so x^4 = (x^2)^2. The bits of n are taken by exact float
    arithmetic (n even iff n/2 is an integer), three of them, and the square is carried on only while bits
    remain, so that a small x is not squared down into subnormals it does not need (slow on x86). Each product
    rounds once: the relative error is at most about (n - 1) 2^-53, for results in the normal range; against
    `math.pow` 2 ulp at n = 4 were measured (docs/elementary.md)."""
    r = 1.0
    b = x
    for _ in range(3):  # POWI_MAX < 2^3; numba's loop of constant length, unrolled by LLVM
        odd = not _is_int(0.5 * n)
        r = r * b if odd else r
        n = 0.5 * (n - 1.0) if odd else 0.5 * n
        b = b * b if n > 0.0 else b
    return r


# --- tanh ---

# The small branch, |x| < _TANH_SWITCH: tanh x = x + x t P(t)/Q(t), t = x^2, P/Q of degree (2, 3), Q monic, a
# near-minimax rational for (tanh(x)/x - 1)/t on t in [0, 0.3025], fitted by linearised least squares (the
# iteration of Sanathanan and Koerner, with Lawson's reweighting towards the largest errors) against a 60-digit
# reference: with the coefficients rounded to double, its error is below 0.07 ulp of tanh. P(0)/Q(0) = -1/3.
_TANH_P0 = -1613.3498086661584
_TANH_P1 = -99.22292226436986
_TANH_P2 = -0.9643737480912304
_TANH_Q0 = 4840.049425998475
_TANH_Q1 = 2233.688537192479
_TANH_Q2 = 112.74148619815406
_TANH_SWITCH = 0.55  # tanh(0.55) > 1/2: from here on the large branch's 1 - y, y <= 1/2, cancels no bits
# 1.5 * 2^52 + 1023: v = a + _MAGIC_EXP, for 0 <= a < 1024, holds n + 1023 (n = round(a)) in its low bits, so
# that bits(v) << 52 is the bit pattern of 2^n itself (one shift; the high bits are shifted out).
_MAGIC_EXP = 6755399441056767.0
_TWO_LOG2E = 2.0 * _LOG2E  # exact (a power of 2 times a double), as the halves below
_LN2_HI_HALF = 0.5 * _LN2_HI
_LN2_LO_HALF = 0.5 * _LN2_LO
_SIGN_BIT = -0x8000000000000000  # the int64 with only the sign bit set


def tanh(x):
    """Hyperbolic tangent (float64): odd, tanh(+-0) = +-0, tanh(subnormal) = itself, saturating to +-1 (exactly,
    for |x| > 19.06), tanh(+-inf) = +-1, tanh(nan) = nan. Both branches are computed in every lane, a select
    picks one: each is a short rational, and one division serves both (divisions are cheap in the lanes loop,
    polynomial terms are not: docs/elementary.md)."""
    ax = abs(x)
    t = ax * ax
    p = _TANH_P0 + t * (_TANH_P1 + t * _TANH_P2)
    q = _TANH_Q0 + t * (_TANH_Q1 + t * (_TANH_Q2 + t))
    # |x| >= 0.55: tanh = 1 - y, y = 2 / (e^2|x| + 1) (Cephes tanh). 2|x| = n ln2 + 2z, |z| <= ln2/4 (Cody-Waite
    # as in exp, with the halves of ln 2: z = r/2 exactly), e^2|x| = 2^n e^2z, and e^2z = (E + zO) / (E - zO)
    # with E = 10395 + 4725 z^2 + 210 z^4 + z^6, O = 10395 + 1260 z^2 + 21 z^4: the diagonal [6/6] Pade
    # approximant of e^r (G. A. Baker and P. Graves-Morris, "Pade Approximants": numerator coefficients
    # (12-k)! 6! / (12! k! (6-k)!), the denominator the numerator at -r) at r = 2z, times 12!/(6! 2^6) = 10395,
    # which makes every coefficient an integer (so exact); zO/E is also the convergent of Lambert's continued
    # fraction for tanh z. Truncation error below 2e-19 relative. With D = E - zO,
    # y = 2D / ((2^n + 1) D + 2^(n+1) zO): 2D and 2^(n+1) zO are exact, and the roundings of D and zO reach y
    # damped (by at most 0.42: they are those of Cephes exp's c = 2zO/D in y = 2 / ((2^n + 1) + 2^n c)).
    # |x| is clamped to 22 (tanh rounds to 1 from 19.06 on; n <= 63 keeps 2^n a normal double), which also maps
    # inf to 1; nan takes the small branch (ax >= 0.55 is false) and stays nan.
    a = 22.0 if ax > 22.0 else ax
    v = a * _TWO_LOG2E + _MAGIC_EXP
    fn = v - _MAGIC_EXP  # n, exactly
    z = (a - fn * _LN2_HI_HALF) - fn * _LN2_LO_HALF
    z2 = z * z
    e = 10395.0 + z2 * (4725.0 + z2 * (210.0 + z2))
    zo = z * (10395.0 + z2 * (1260.0 + z2 * 21.0))
    d = e - zo
    s = _as_float(_as_int(v) << 52)  # 2^n
    big = ax >= _TANH_SWITCH
    # one division for both: p/q (small) or y (large)
    w = ((d + d) if big else p) / (((s + 1.0) * d + (s + s) * zo) if big else q)
    # |x| < 0.55: ax + ax t P/Q, whose correction is at most a tenth of ax (its roundings count a tenth); zero
    # and subnormal ax give t = 0 and ax itself.
    r = (1.0 - w) if big else ax + ax * t * w
    return _as_float(_as_int(r) | (_as_int(x) & _SIGN_BIT))  # the sign of x (-0 and -inf included)


# --- sin, cos ---

def _sincos(x):
    """(sin x, cos x) for |x| <= SIN_COS_BOUND; nan beyond and for inf/nan."""
    ok = abs(x) <= SIN_COS_BOUND
    xc = x if ok else 0.0  # keeps the integers in range; the result is replaced by nan below
    # n = nearest integer to x 2/pi (magic number), r = x - n pi/2 in [-pi/4, pi/4] as rh + rl: n * each part is
    # exact, xc - n P1 is exact (Sterbenz), the next two subtractions are two-sums (SLEEF-style double-double
    # reduction), the last part is small enough to subtract in double.
    t = xc * _TWO_OVER_PI + _MAGIC
    q = _as_int(t) - _MAGIC_BITS
    fn = t - _MAGIC
    a = xc - fn * _PIO2_1
    b = fn * _PIO2_2
    rh = a - b
    rl = (a - rh) - b if abs(a) >= abs(b) else a - (rh + b)  # two-sum of a and -b, larger first
    b = fn * _PIO2_3
    u = rh - b
    rl = rl + ((rh - u) - b if abs(rh) >= abs(b) else rh - (u + b))
    rl = rl - fn * _PIO2_4
    rh = u + rl
    rl = rl - (rh - u)
    z = rh * rh
    # sin r = r + r^3 S(r^2), S the Taylor series -1/3! + r^2/5! - ... + r^14/17!; sin(rh + rl) = sin rh + rl cos rh
    # (to first order; rl < ulp(rh)). First term left out: r^19/19! < 1e-19 relative on |r| <= pi/4.
    z2 = z * z
    z4 = z2 * z2
    sp = ((-0.16666666666666666 + z * 0.008333333333333333) + z2 * (-0.0001984126984126984 + z * 2.7557319223985893e-06)
          ) + z4 * ((-2.505210838544172e-08 + z * 1.6059043836821613e-10)
                    + z2 * (-7.647163731819816e-13 + z * 2.8114572543455206e-15))
    s = rh + (rh * z * sp + rl * (1.0 - 0.5 * z))
    # cos r = 1 - r^2/2 + r^4 C(r^2), C the Taylor series 1/4! - r^2/6! + ... + r^12/16! (first term left out:
    # r^18/18! < 3e-18 relative); cos(rh + rl) = cos rh - rl sin rh. 1 - r^2/2 as w plus its rounding error
    # (fdlibm's k_cos.c arrangement).
    cp = ((0.041666666666666664 + z * -0.001388888888888889) + z2 * (2.48015873015873e-05 + z * -2.755731922398589e-07)
          ) + z4 * ((2.08767569878681e-09 + z * -1.1470745597729725e-11) + z2 * 4.779477332387385e-14)
    hz = 0.5 * z
    w = 1.0 - hz
    c = w + (((1.0 - w) - hz) + (z2 * cp - rh * rl))
    # quadrant n mod 4: (sin, cos) of x = (s, c), (c, -s), (-s, -c), (-c, s)
    odd = (q & 1) == 1
    sn = c if odd else s
    cs = s if odd else c
    sn = -sn if (q & 2) == 2 else sn
    cs = -cs if ((q + 1) & 2) == 2 else cs
    sn = x if abs(x) < 1e-8 else sn  # sin x = x rounded there (keeps -0 and subnormals)
    sn = sn if ok else _NAN
    cs = cs if ok else _NAN
    return sn, cs


def sincos(x):
    """(sin x, cos x) of the same argument, one range reduction (e.g. for Box-Muller deviates). Domain
    |x| <= SIN_COS_BOUND (2^24); nan beyond, and for +-inf and nan (libm: nan for +-inf)."""
    return _sincos(x)


def sin(x):
    """Sine (float64), |x| <= SIN_COS_BOUND (2^24); nan beyond and for +-inf, nan. sin(+-0) = +-0."""
    return _sincos(x)[0]


def cos(x):
    """Cosine (float64), |x| <= SIN_COS_BOUND (2^24); nan beyond and for +-inf, nan."""
    return _sincos(x)[1]


# --- compiling ---

_PY_BIT_CASTS = (_as_int, _as_float)  # the pure-Python bit casts, to tell whether they are replaced yet
PUBLIC = ("exp", "log", "pow", "powi", "tanh", "sin", "cos", "sincos")
_HELPERS = ("_two_prod", "_exp_dd", "_log_reduce", "_log_dd", "_is_int", "_sincos")


def _intrinsics():
    """numba intrinsics for the bit casts: one LLVM bitcast each (free in scalar and vector registers)."""
    from numba.core import types
    from numba.extending import intrinsic

    @intrinsic
    def as_int(typingctx, x):
        if not isinstance(x, types.Float):
            return None

        def codegen(context, builder, signature, args):
            v = args[0]
            if signature.args[0] != types.float64:
                v = context.cast(builder, v, signature.args[0], types.float64)
            return builder.bitcast(v, context.get_value_type(types.int64))
        return types.int64(x), codegen

    @intrinsic
    def as_float(typingctx, i):
        if not isinstance(i, types.Integer):
            return None

        def codegen(context, builder, signature, args):
            v = context.cast(builder, args[0], signature.args[0], types.int64)
            return builder.bitcast(v, context.get_value_type(types.float64))
        return types.float64(i), codegen

    return as_int, as_float


def compile_functions(njit) -> None:
    """Replace, in this module, every public function and helper by its numba-compiled form (`njit`: the
    kernel's inline decorator) and the bit casts by intrinsics, all names before anything is compiled (numba
    compiles at the first call), so that the functions call each other's compiled forms. Idempotent."""
    g = globals()
    if g["_as_int"] is _PY_BIT_CASTS[0]:
        g["_as_int"], g["_as_float"] = _intrinsics()
    for name in PUBLIC + _HELPERS:
        if not hasattr(g[name], "py_func"):
            g[name] = njit(g[name])
