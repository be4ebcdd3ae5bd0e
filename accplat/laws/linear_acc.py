"""linear_acc: the constant-time-gap linear ACC law that the field fits to commercial ACC cars.

    A_n = k1 (H_n - eta - h v_n) + k2 (v_{n-1} - v_n),

with H_n the bumper-to-bumper gap, eta the standstill gap and h the time gap: the ACC of Milanés and Shladover,
"Modeling cooperative and autonomous adaptive cruise control dynamic responses using experimental data",
Transportation Research Part C 48 (2014) 285-300 (Eq. 1; their gains k1 = 0.23 1/s^2, k2 = 0.07 1/s, the defaults
here), and the OVRV model that Gunter et al., "Are commercially implemented adaptive cruise control systems string
stable?", IEEE T-ITS 22 (2021) 6992-7003, fit to seven commercial ACCs. Its equilibrium at speed v is
H = eta + h v; linearised there dA/dH = k1, dA/dv = -(k1 h + k2), dA/dv_{n-1} = k2, and without lag or delay the
chain is string stable iff k1 h^2 + 2 k2 h >= 2 (docs/laws/linear_acc.md derives it).

`h` is Davis's headway time parameter (one declaration, accplat.laws.davis); a fit searches it from 0.1 s
(`FIT_RANGES`), since commercial ACCs' time gaps reach below Davis's range.
"""

from __future__ import annotations

import numpy as np

from ..parameter import Param
from . import davis

PARAMS = (
    Param("k1", "k_1", "1/s^2", "gap gain k1", 0.23, gt=0.0, le=100.0, sweepable=True, fit=(0.005, 2.0)),
    Param("k2", "k_2", "1/s", "relative-speed gain k2", 0.07, ge=-100.0, le=100.0, sweepable=True, fit=(0.0, 2.0)),
    Param("eta", r"\eta", "m", "standstill gap eta", 2.0, ge=-100.0, le=1000.0, fit=(0.0, 30.0)),
    next(p for p in davis.PARAMS if p.name == "h"),
)
# A fit's default search range where this law's data need another than the shared parameter's (accplat.calibrate).
FIT_RANGES = {"h": (0.1, 3.0)}


def coefficients(m):
    """(k1, k2, eta, h)."""
    return m.k1, m.k2, m.eta, m.h


def command(k1, k2, eta, h, c4, c5, c6, c7, H, v, v_front, a_front):
    """Milanés and Shladover (2014), Eq. 1."""
    return k1 * (H - eta - h * v) + k2 * (v_front - v)


def equilibrium_headway(m, v):
    """H = eta + h v."""
    return m.eta + m.h * np.asarray(v, dtype=float)


def dt_bound(m):
    """The fastest time constant: 1/(k1 h + |k2|) of the speed's relaxation and 1/sqrt(k1) of the gap's
    oscillation."""
    return min(1.0 / (m.k1 * m.h + abs(m.k2)), 1.0 / np.sqrt(m.k1))


def string_margin(m):
    """k1 h^2 + 2 k2 h - 2: >= 0 iff the chain is string stable without lag, delay or feedback (docs/laws/
    linear_acc.md); the general analysis (accplat.stability) covers those."""
    k1, k2, h = (np.asarray(x, dtype=float) for x in (m.k1, m.k2, m.h))
    return k1 * h ** 2 + 2.0 * k2 * h - 2.0


def linearise(m, v):
    """(dA/dH, dA/dv, dA/dv_front, dA/da_front): constants, at any speed."""
    k1, k2, h = (np.asarray(x, dtype=float) + 0.0 * np.asarray(v, dtype=float) for x in (m.k1, m.k2, m.h))
    return k1, -(k1 * h + k2), k2, np.zeros_like(k1)
