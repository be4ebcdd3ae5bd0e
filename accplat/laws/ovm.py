"""ovm: the optimal-velocity model of Bando et al. (1995), with Helbing and Tilch's calibrated V.

M. Bando, K. Hasebe, A. Nakayama, A. Shibata and Y. Sugiyama, "Dynamical model of
traffic congestion and numerical simulation", Phys. Rev. E 51, 1035 (1995):

    A_n = a_ov (V(H_n) - v_n),    V(H) = V1 + V2 tanh(C1 H - C2),

with the calibrated optimal-velocity function of D. Helbing and B. Tilch, "Generalized force model of traffic
dynamics", Phys. Rev. E 58, 133 (1998): V1 = 6.75 m/s, V2 = 7.91 m/s, C1 = 0.13 1/m, C2 = 1.57. Helbing and
Tilch write V(dx) = V1 + V2 tanh(C1 (dx - l) - C2) with dx the front-to-front distance and l = 5 m the vehicle
length, so their argument dx - l is our gap H (our V(H) is their V at D = l; D itself only shifts positions).
Equilibrium: V(H) = v; the chain is string stable iff V'(H) <= a_ov / 2 (Bando et al.); docs/laws/ovm.md.
"""

from __future__ import annotations


import numpy as np

from .. import elementary
from ..parameter import Param

PARAMS = (
    Param("a_ov", "a", "1/s", "OVM sensitivity a", 2.0, gt=0.0, le=1000.0, sweepable=True, fit=(0.1, 5.0)),
    Param("V1", "V_1", "m/s", "OVM V1", 6.75, ge=-1000.0, le=1000.0, fit=(0.0, 20.0)),
    Param("V2", "V_2", "m/s", "OVM V2", 7.91, gt=0.0, le=1000.0, fit=(1.0, 20.0)),
    Param("C1", "C_1", "1/m", "OVM C1", 0.13, gt=0.0, le=100.0, fit=(0.02, 1.0)),
    Param("C2", "C_2", "", "OVM C2", 1.57, ge=-100.0, le=100.0, fit=(0.0, 5.0)),
)


def coefficients(m):
    """(a_ov, V1, V2, C1, C2)."""
    return m.a_ov, m.V1, m.V2, m.C1, m.C2


def command(a_ov, V1, V2, C1, C2, c5, c6, c7, H, v, v_front, a_front):
    """Bando et al. (1995) with Helbing and Tilch's V; tanh from accplat.elementary (libm's would keep the lanes
    scalar)."""
    return a_ov * (V1 + V2 * elementary.tanh(C1 * H - C2) - v)


def equilibrium_headway(m, v):
    """V^{-1}(v) = (artanh((v - V1) / V2) + C2) / C1, for |v - V1| < V2."""
    v = np.asarray(v, dtype=float)
    return (np.arctanh((v - m.V1) / m.V2) + m.C2) / m.C1


def dt_bound(m):
    """The relaxation time 1/a_ov."""
    return 1.0 / m.a_ov


def linearise(m, v):
    """dA/dH = a_ov V'(H) = a_ov V2 C1 (1 - tanh^2(C1 H - C2)) at V(H) = v; dA/dv = -a_ov; no dv_front term."""
    a, V1, V2, C1 = (np.asarray(x, dtype=float) for x in (m.a_ov, m.V1, m.V2, m.C1))
    t = (np.asarray(v, dtype=float) - V1) / V2  # tanh(C1 H - C2) at equilibrium
    f_H = a * V2 * C1 * (1 - t**2)
    return f_H, -a + np.zeros_like(f_H), np.zeros_like(f_H), np.zeros_like(f_H)
