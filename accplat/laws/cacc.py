"""cacc, cooperative ACC: Davis's law plus the predecessor's acceleration, fed forward over a radio link.

Davis's law (accplat.laws.davis) plus feed-forward of the predecessor's acceleration received with delay theta,

    A_n = alpha (V_op(H_n) - v_n) + k (v_{n-1} - v_n) + kappa a_{n-1}(t - theta),

where a_{n-1}(t - theta) is the acceleration vehicle n - 1 applied during the step that began at t - theta
(vehicle 1 receives the leader's; before t = 0 it is 0, the equilibrium). theta = 0 is the predecessor's
acceleration of the same step: vehicles are updated front to back. kappa = 0 is davis, bit for bit. The
feed-forward form is that of the CACC literature, e.g. Ploeg et al., "Design and experimental evaluation of
cooperative adaptive cruise control" (IEEE ITSC 2011) and Naus et al., IEEE Trans. Veh. Technol. 59 (2010); the
gains here are the paper's (docs/laws/cacc.md). Linearised, it adds kappa e^{-s theta} s^2 to G(s)'s numerator,
and with tau = t_d = theta = 0 the string condition becomes alpha + 2k >= 2 (1 - kappa + xi) / h.
"""

from __future__ import annotations

import numpy as np

from ..parameter import Param
from . import davis

PARAMS = davis.PARAMS + (
    Param("kappa", r"\kappa", "", "feed-forward gain kappa on the predecessor's acceleration", 1.0, ge=0.0, le=10.0,
          sweepable=True, fit=(0.0, 2.0)),
    Param("theta", r"\theta", "s", "communication delay theta (a multiple of dt)", 0.0, ge=0.0, le=100.0,
          sweepable=True),
)


def coefficients(m):
    """Davis's coefficients, then kappa."""
    return (*davis.coefficients(m), m.kappa)


def command(alpha, k, inv_h, v_max, kappa, c5, c6, c7, H, v, v_front, a_front):
    """Davis's command plus kappa a_{n-1}(t - theta)."""
    return davis.command(alpha, k, inv_h, v_max, 0.0, 0.0, 0.0, 0.0, H, v, v_front, a_front) + kappa * a_front


def feedforward_delay(m):
    """theta [s]."""
    return m.theta


def equilibrium_headway(m, v):
    """As davis: the feed-forward term vanishes at equilibrium."""
    return davis.equilibrium_headway(m, v)


def dt_bound(m):
    """As davis."""
    return davis.dt_bound(m)


def linearise(m, v):
    """Davis's partial derivatives and dA/da_front = kappa (received theta later: accplat.stability)."""
    f_H, f_v, f_vf, _ = davis.linearise(m, v)
    return f_H, f_v, f_vf, np.asarray(m.kappa, dtype=float) + np.zeros_like(f_H)
