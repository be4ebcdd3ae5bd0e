"""idm: the Intelligent Driver Model of Treiber, Hennecke and Helbing (2000), a model of human drivers.

M. Treiber, A. Hennecke and D. Helbing, "Congested traffic states in empirical
observations and microscopic simulations", Phys. Rev. E 62, 1805 (2000), Eqs. (4)-(5):

    A_n = a [1 - (v_n / v0)^delta - (s*(v_n, dv_n) / H_n)^2],
    s*(v, dv) = s0 + max(0, v T + v dv / (2 sqrt(a b))),    dv_n = v_n - v_{n-1} (the approaching rate),

with the gap H_n = x_{n-1} - x_n - D. Defaults are the paper's published set (its Table I): v0 = 120 km/h,
T = 1.6 s, s0 = 2 m, a = 0.73 m/s^2, b = 1.67 m/s^2, delta = 4 (their s1 = 0). The model's own a is its
maximum acceleration; the shared actuator's clip [-b_max, a_max] still applies after it, and b_max defaults to
a_max as for every law, so set b_max (e.g. 9 m/s^2, a physical limit) for human drivers that may brake hard
(docs/laws/idm.md). The ratio s*/H grows without bound as H -> 0: the command is then clipped to -b_max.
(v/v0)^delta is a product for an integer delta up to 4 and accplat.elementary's pow otherwise, vectorisable
arithmetic both: libm's pow would keep the lanes scalar (docs/performance.md).
"""

from __future__ import annotations

import math

import numpy as np

from .. import elementary
from ..parameter import Param

PARAMS = (
    Param("a_idm", "a", "m/s^2", "IDM maximum acceleration a", 0.73, gt=0.0, le=100.0, sweepable=True,
          fit=(0.1, 4.0)),
    Param("b_idm", "b", "m/s^2", "IDM comfortable deceleration b", 1.67, gt=0.0, le=100.0, sweepable=True,
          fit=(0.1, 5.0)),
    Param("v0", "v_0", "m/s", "IDM desired speed v0", 120.0 / 3.6, gt=0.0, le=1000.0, fit=(5.0, 50.0)),
    Param("T", "T", "s", "IDM safe time headway T", 1.6, gt=0.0, le=100.0, sweepable=True, fit=(0.3, 3.0)),
    Param("s0", "s_0", "m", "IDM jam distance s0", 2.0, ge=0.0, le=1000.0, fit=(0.0, 6.0)),
    Param("delta", r"\delta", "", "IDM acceleration exponent delta", 4.0, gt=0.0, le=100.0, fit=(1.0, 8.0)),
)


def coefficients(m):
    """(a, 1/v0, delta, s0, T, 1/(2 sqrt(a b)))."""
    return m.a_idm, 1.0 / m.v0, m.delta, m.s0, m.T, 1.0 / (2.0 * math.sqrt(m.a_idm * m.b_idm))


def acceleration(a, s0, T, inv_2sqrt_ab, free, H, v, v_front):
    """Treiber et al. (2000), Eqs. (4)-(5), with the free-road term free = (v/v0)^delta given; (s*/H)^2 is a
    product."""
    s_star = s0 + max(0.0, v * T + v * (v - v_front) * inv_2sqrt_ab)
    r = s_star / H
    return a * (1.0 - free - r * r)


def command(a, inv_v0, delta, s0, T, inv_2sqrt_ab, c6, c7, H, v, v_front, a_front):
    """Eqs. (4)-(5) for any delta > 0: (v/v0)^delta by accplat.elementary.pow."""
    return acceleration(a, s0, T, inv_2sqrt_ab, elementary.pow(v * inv_v0, delta), H, v, v_front)


def command_integer_delta(a, inv_v0, delta, s0, T, inv_2sqrt_ab, c6, c7, H, v, v_front, a_front):
    """Eqs. (4)-(5) for an integer delta up to elementary.POWI_MAX (the published 4): (v/v0)^delta as a product,
    ((v/v0)^2)^2 at delta = 4 (elementary.powi), an eighth of pow's cost in the lanes."""
    return acceleration(a, s0, T, inv_2sqrt_ab, elementary.powi(v * inv_v0, delta), H, v, v_front)


VARIANTS = ("command_integer_delta",)
INLINED = ("acceleration",)


def variant(m) -> str:
    """The product for an integer delta in [1, POWI_MAX], pow otherwise."""
    d = float(m.delta)
    return "command_integer_delta" if d == int(d) and 1 <= d <= elementary.POWI_MAX else "command"


def equilibrium_headway(m, v):
    """s_e(v) = (s0 + v T) / sqrt(1 - (v / v0)^delta), for 0 <= v < v0."""
    v = np.asarray(v, dtype=float)
    return (m.s0 + v * m.T) / np.sqrt(1.0 - (v / m.v0) ** m.delta)


def dt_bound(m):
    """The time headway T: the law relaxes on time scales of T and longer near equilibrium."""
    return m.T


def linearise(m, v):
    """At H = s_e(v), dv = 0 (so s* = s0 + v T, inside the max):
    dA/dH = 2 a s*^2 / H^3, dA/dv = -a [delta v^(delta-1) / v0^delta + 2 s* (T + v / (2 sqrt(ab))) / H^2],
    dA/dv_front = a s* v / (H^2 sqrt(ab))."""
    a, b, v0, T, s0, delta = (np.asarray(x, dtype=float) for x in (m.a_idm, m.b_idm, m.v0, m.T, m.s0, m.delta))
    v = np.asarray(v, dtype=float)
    H = (s0 + v * T) / np.sqrt(1.0 - (v / v0) ** delta)
    s_star = s0 + v * T
    sqrt_ab = np.sqrt(a * b)
    f_H = 2 * a * s_star**2 / H**3
    f_v = -a * (delta * v ** (delta - 1) / v0**delta + 2 * s_star * (T + v / (2 * sqrt_ab)) / H**2)
    f_vf = a * s_star * v / (H**2 * sqrt_ab)
    return f_H, f_v, f_vf, np.zeros_like(f_H)
