"""davis: the paper's adaptive cruise control law (Davis, Eqs. 2.2-2.3).

With the optimal velocity V_op of Eq. 2.3,

    A_n = alpha (V_op(H_n) - v_n) + k (v_{n-1} - v_n),    V_op(H) = min(max(H / h, 0), v_max).

Its equilibrium at speed v is H = h v (Eq. 3.3); linearised there, dA/dH = alpha/h, dA/dv = -(alpha + k),
dA/dv_{n-1} = k, which gives Eq. 4.10's transfer function (docs/laws/davis.md).
"""

from __future__ import annotations

import numpy as np

from ..parameter import Param

PARAMS = (
    Param("alpha", r"\alpha", "1/s", "sensitivity alpha", 2.0, gt=0.0, le=1000.0, sweepable=True,
          fit=(0.05, 5.0)),
    Param("k", "k", "1/s", "relative-velocity gain k", 1.0, ge=-100.0, le=100.0, sweepable=True,
          fit=(0.0, 5.0)),
    Param("h", "h", "s", "headway time h", 1.0, gt=0.0, le=100.0, fit=(0.3, 3.0)),
    Param("v_max", "v_{max}", "m/s", "speed limit v_max of V_op", 32.0, gt=0.0, le=1000.0, per_vehicle=False),
)


def coefficients(m):
    """(alpha, k, 1/h, v_max): 1/h once, as the kernel has always multiplied by it."""
    return m.alpha, m.k, 1.0 / m.h, m.v_max


def command(alpha, k, inv_h, v_max, c4, c5, c6, c7, H, v, v_front, a_front):
    """Eqs. 2.2-2.3."""
    return alpha * (min(max(H * inv_h, 0.0), v_max) - v) + k * (v_front - v)


def equilibrium_headway(m, v):
    """Eq. 3.3: H = h V_op^{-1}(v) = h v, with v capped at v_max."""
    return m.h * np.minimum(v, m.v_max)


def dt_bound(m):
    """The fastest time constant of the law, min(h, 1/(alpha + |k|))."""
    return min(m.h, 1.0 / (m.alpha + abs(m.k)))


def linearise(m, v):
    """(dA/dH, dA/dv, dA/dv_front, dA/da_front) at H = h v, 0 < v < v_max."""
    alpha, k, h = (np.asarray(x, dtype=float) for x in (m.alpha, m.k, m.h))
    return alpha / h, -(alpha + k), k, np.zeros_like(alpha + k)
