"""Counter-based random numbers: Philox4x32-10, with uniform and Gaussian deviates, that LLVM can vectorise.

Philox4x32-10 (J. K. Salmon, M. A. Moraes, R. O. Dror and D. E. Shaw, "Parallel random numbers: as easy as 1, 2,
3", SC 2011; the Random123 library, include/Random123/philox.h) maps a 128-bit counter (c0, c1, c2, c3) and a
64-bit key (k0, k1), all in 32-bit words, to four 32-bit words through 10 rounds of two 32 x 32 -> 64-bit
multiplications, xors with the key and a word permutation, the key bumped by the Weyl constants between rounds.
There is no state: a deviate is a pure function of where it is used. So the lanes loop of accplat.kernel draws
the same numbers as the scalar loop, bit for bit, whatever the number of threads, the chunking or the lane a run
lands in.

Counter layout (the simulator's convention; docs/random.md says why):
    key = key(seed)                                       (k0, k1) = the low and the high 32 bits of the seed
    counter = (step, vehicle // 2, member, stream):
        c0 = the time step index k (the state at t = k dt)
        c1 = the vehicle pair (follower index n // 2, 0-based)
        c2 = the ensemble member m
        c3 = the stream s (STREAM_*)
    vehicle n takes output n % 2 of the pair: z0 for even n, z1 for odd n (deviate, uniform).
    STREAM_INITIAL, the initial draw of the stationary Ornstein-Uhlenbeck sensing errors, is the exception: the two
    outputs of counter (0, n, m, STREAM_INITIAL) serve ONE vehicle n, z0 its headway error and z1 its speed-
    difference error (initial_pair).
Member m sees the same numbers in every cell of a sweep (common random numbers), and no two (step, vehicle,
member, stream) share a counter.

Arithmetic: the 32-bit words are held in np.uint64 (numba's uint64 op int64 is float64, so every integer constant
here is an np.uint64). A 32 x 32 product is one 64-bit multiply (hi = p >> 32, lo = p & 0xffffffff); the inputs
are masked to 32 bits first, which also tells LLVM that the operands are 32-bit, so it packs the product as
vpmuludq. Integers become floats through the bits of a double (elementary's magic-number approach), not through a
uint64 -> float conversion instruction (AVX2 has none). The rounds are written out, not looped: LLVM vectorises
innermost loops only, and a loop left inside the lanes loop would keep it scalar.

Deviates:
    uniform_pair  two doubles (2j + 1) 2^-53, j a 52-bit integer from two output words each: open (0, 1) and
                  exact (Random123's u01fixedpt open_open_64_53 grid).
    normal_pair   Box-Muller (G. E. P. Box and M. E. Muller, 1958) of uniform_pair, with elementary's log and
                  sincos (libm's would keep the lanes loop scalar); |z| <= sqrt(106 ln 2) ~ 8.57.

The same source serves plain Python (tests, the slow reference) and, after compile_functions(njit), the kernel's
loops into which numba inlines it, with the same bits. Nothing here imports numba at module import.
"""

from __future__ import annotations

import math

import numpy as np

from . import elementary

# Streams (c3): one per use of noise, so that no two uses share a number.
STREAM_ACCELERATION = 0    # the acceleration noise (Euler-Maruyama increment)
STREAM_HEADWAY = 1         # the headway sensing error's Ornstein-Uhlenbeck innovation
STREAM_SPEED_DIFFERENCE = 2  # the speed-difference sensing error's innovation
STREAM_LOSS = 3            # the lossy link's uniform deviates (Gilbert-Elliott chain)
STREAM_INITIAL = 4         # the sensing errors' stationary initial draw: counter (0, n, m, 4), z0 headway, z1 speed

# Philox4x32 constants, Random123 philox.h: the multipliers PHILOX_M4x32_0/1 and the Weyl key increments
# PHILOX_W32_0 (golden ratio, 2^32 (sqrt 5 - 1)/2) and PHILOX_W32_1 (2^32 (sqrt 3 - 1)).
_M0 = np.uint64(0xD2511F53)
_M1 = np.uint64(0xCD9E8D57)
_W0 = np.uint64(0x9E3779B9)
_W1 = np.uint64(0xBB67AE85)
_MASK32 = np.uint64(0xFFFFFFFF)
_S32 = np.uint64(32)
_S26 = np.uint64(26)
_S6 = np.uint64(6)
_ONE = np.uint64(1)
_ONE_BITS = np.uint64(0x3FF0000000000000)  # the bits of 1.0: with a 52-bit j in the mantissa, 1 + j 2^-52
_ONE_LESS_HALF_ULP = 1.0 - 2.0 ** -53      # 1 - 2^-53: (1 + j 2^-52) - it = (2j + 1) 2^-53, exact (Sterbenz)
_TWO_PI = 6.283185307179586                 # 2 pi rounded


# --- Philox4x32-10 ---

def _round(c0, c1, c2, c3, k0, k1):
    """One Philox4x32 round (Random123's _philox4x32round): lo, hi of M0 c0 and M1 c2, then
    (hi1 ^ c1 ^ k0, lo1, hi0 ^ c3 ^ k1, lo0)."""
    p0 = _M0 * c0  # < 2^64: both factors are below 2^32
    p1 = _M1 * c2
    return (p1 >> _S32) ^ c1 ^ k0, p1 & _MASK32, (p0 >> _S32) ^ c3 ^ k1, p0 & _MASK32


def _bump(k0, k1):
    """The key schedule between rounds (Random123's _philox4x32bumpkey): add the Weyl constants, mod 2^32."""
    return (k0 + _W0) & _MASK32, (k1 + _W1) & _MASK32


def philox4x32(c0, c1, c2, c3, k0, k1):
    """Philox4x32-10 of counter (c0, c1, c2, c3) under key (k0, k1): four 32-bit words (np.uint64). Arguments
    np.uint64; only their low 32 bits count. The first round uses the key as given, each of the other nine
    the key bumped once more (Random123's philox4x32_R)."""
    c0 = c0 & _MASK32
    c1 = c1 & _MASK32
    c2 = c2 & _MASK32
    c3 = c3 & _MASK32
    k0 = k0 & _MASK32
    k1 = k1 & _MASK32
    c0, c1, c2, c3 = _round(c0, c1, c2, c3, k0, k1)
    k0, k1 = _bump(k0, k1)
    c0, c1, c2, c3 = _round(c0, c1, c2, c3, k0, k1)
    k0, k1 = _bump(k0, k1)
    c0, c1, c2, c3 = _round(c0, c1, c2, c3, k0, k1)
    k0, k1 = _bump(k0, k1)
    c0, c1, c2, c3 = _round(c0, c1, c2, c3, k0, k1)
    k0, k1 = _bump(k0, k1)
    c0, c1, c2, c3 = _round(c0, c1, c2, c3, k0, k1)
    k0, k1 = _bump(k0, k1)
    c0, c1, c2, c3 = _round(c0, c1, c2, c3, k0, k1)
    k0, k1 = _bump(k0, k1)
    c0, c1, c2, c3 = _round(c0, c1, c2, c3, k0, k1)
    k0, k1 = _bump(k0, k1)
    c0, c1, c2, c3 = _round(c0, c1, c2, c3, k0, k1)
    k0, k1 = _bump(k0, k1)
    c0, c1, c2, c3 = _round(c0, c1, c2, c3, k0, k1)
    k0, k1 = _bump(k0, k1)
    return _round(c0, c1, c2, c3, k0, k1)


def key(seed):
    """The Philox key (k0, k1) of a seed, an integer 0 <= seed < 2^63: its low and its high 32 bits (np.uint64)."""
    s = np.uint64(seed)
    return s & _MASK32, s >> _S32


# --- deviates ---

def _u01(x0, x1):
    """A double in the open interval (0, 1) from two 32-bit words: j = the high 26 bits of x0, then the high 26
    of x1 (52 bits), u = (2j + 1) 2^-53. Every such value is a double, spaced 2^-52, symmetric about 1/2
    (Random123's u01fixedpt open_open_64_53): from 2^-53 to 1 - 2^-53. A 53rd bit would not fit: (n + 1/2) 2^-53
    for a 53-bit n is not a double for n >= 2^52 and rounds to 1 at the top. Built in the mantissa of 1.0 (a bit
    cast; no integer -> float conversion instruction)."""
    j = ((x0 >> _S6) << _S26) | (x1 >> _S6)
    return elementary._as_float(_ONE_BITS | j) - _ONE_LESS_HALF_ULP


def uniform_pair(c0, c1, c2, c3, k0, k1):
    """Two uniform deviates in (0, 1) of one Philox block: u0 from (x0, x1), u1 from (x2, x3) (_u01)."""
    x0, x1, x2, x3 = philox4x32(c0, c1, c2, c3, k0, k1)
    return _u01(x0, x1), _u01(x2, x3)


def _box_muller(u0, u1):
    """Two independent standard normals from two uniforms in (0, 1) (Box and Muller): r = sqrt(-2 ln u0),
    (r cos 2 pi u1, r sin 2 pi u1). u0 >= 2^-53 bounds r by sqrt(106 ln 2) ~ 8.57."""
    r = math.sqrt(-2.0 * elementary.log(u0))
    s, c = elementary.sincos(_TWO_PI * u1)
    return r * c, r * s


def normal_pair(c0, c1, c2, c3, k0, k1):
    """Two independent standard normal deviates of one Philox block: Box-Muller of uniform_pair."""
    u0, u1 = uniform_pair(c0, c1, c2, c3, k0, k1)
    return _box_muller(u0, u1)


def deviate(k0, k1, step, vehicle, member, stream):
    """The standard normal of one vehicle by the counter layout: normal_pair of (step, vehicle // 2, member,
    stream), z0 for an even vehicle, z1 for an odd one. Integer arguments >= 0. Not for STREAM_INITIAL
    (initial_pair)."""
    n = np.uint64(vehicle)
    z0, z1 = normal_pair(np.uint64(step), n >> _ONE, np.uint64(member), np.uint64(stream), k0, k1)
    return z1 if (n & _ONE) == _ONE else z0


def uniform(k0, k1, step, vehicle, member, stream):
    """The uniform deviate of one vehicle by the counter layout: uniform_pair of (step, vehicle // 2, member,
    stream), u0 for an even vehicle, u1 for an odd one."""
    n = np.uint64(vehicle)
    u0, u1 = uniform_pair(np.uint64(step), n >> _ONE, np.uint64(member), np.uint64(stream), k0, k1)
    return u1 if (n & _ONE) == _ONE else u0


def initial_pair(k0, k1, vehicle, member):
    """The stationary initial draw of one vehicle's two sensing errors: normal_pair of (0, vehicle, member,
    STREAM_INITIAL), (z0 for the headway error, z1 for the speed-difference error)."""
    return normal_pair(np.uint64(0), np.uint64(vehicle), np.uint64(member), np.uint64(STREAM_INITIAL), k0, k1)


# --- compiling ---

PUBLIC = ("philox4x32", "key", "uniform_pair", "normal_pair", "deviate", "uniform", "initial_pair")
_HELPERS = ("_round", "_bump", "_u01", "_box_muller")


def compile_functions(njit) -> None:
    """Replace, in this module, every public function and helper by its numba-compiled form (`njit`: the
    kernel's inline decorator), all names before anything is compiled, so that the functions call each other's
    compiled forms. Compiles elementary first (with the same njit; idempotent there too): the deviates call its
    log, sincos and bit cast, which numba resolves when it compiles them. Idempotent."""
    elementary.compile_functions(njit)
    g = globals()
    for name in PUBLIC + _HELPERS:
        if not hasattr(g[name], "py_func"):
            g[name] = njit(g[name])
