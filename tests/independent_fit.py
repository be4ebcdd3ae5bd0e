"""An independent fit of one recorded follower, written for the tests from the equations, using nothing of accplat:
a plain forward-Euler loop at dt (the follower's gap and speed from their first recorded values, the leader's
recorded speed linear between samples, the command clipped to [-b_max, a_max], the speed kept >= 0), the gap's
RMSE at the recorded samples (the first included), and SciPy's differential evolution with its L-BFGS-B polish.
numba compiles the loop only so that the global search takes seconds, not hours.

    fit(law, bounds, t, v_lead, gap, speed, a_max, b_max) -> (parameters, rmse)

`law` is "davis" (alpha, k, h; v_max = 32 m/s: Davis Eqs. 2.2-2.3) or "linear_acc" (k1, k2, eta, h: Milanés and
Shladover 2014, Eq. 1); `bounds` {name: (lo, hi)} in that order.
"""

import math

import numba
import numpy as np

ORDER = {"davis": ("alpha", "k", "h"), "linear_acc": ("k1", "k2", "eta", "h")}
V_MAX = 32.0  # davis's v_max, as accplat's default


@numba.njit(cache=True)
def _rmse(law, p, t, v_lead, gap, speed, dt, a_max, b_max):
    """The gap's RMSE of one run (module docstring); law 0 davis, 1 linear_acc."""
    H, v = gap[0], speed[0]
    err, n = 0.0, 1  # the first sample: no error
    k = 1  # the next sample to compare
    steps = int(round((t[-1] - t[0]) / dt))
    j = 0  # the leader's sample interval [j, j + 1] holding the current time
    for s in range(steps):
        now = t[0] + s * dt
        while j < t.size - 2 and t[j + 1] <= now:
            j += 1
        w = (now - t[j]) / (t[j + 1] - t[j])
        vl = v_lead[j] + w * (v_lead[j + 1] - v_lead[j])
        if law == 0:
            A = p[0] * (min(max(H / p[2], 0.0), V_MAX) - v) + p[1] * (vl - v)
        else:
            A = p[0] * (H - p[2] - p[3] * v) + p[1] * (vl - v)
        A = min(max(A, -b_max), a_max)
        H += dt * (vl - v)
        v = max(v + dt * A, 0.0)
        if not (math.isfinite(H) and math.isfinite(v)):
            return 1e6
        later = t[0] + (s + 1) * dt
        while k < t.size and t[k] <= later + 1e-6 * dt:
            if abs(t[k] - later) <= 1e-6 * dt:
                err += (H - gap[k]) ** 2
                n += 1
            k += 1
    return math.sqrt(err / n)


def fit(law, bounds, t, v_lead, gap, speed, a_max, b_max, dt=0.01, seed=0):
    """The best parameters of `law` within `bounds` and their gap RMSE (module docstring)."""
    from scipy.optimize import differential_evolution

    names = ORDER[law]
    args = (0 if law == "davis" else 1, np.asarray(t, float), np.asarray(v_lead, float), np.asarray(gap, float),
            np.asarray(speed, float), dt, a_max, b_max)
    res = differential_evolution(lambda p: _rmse(args[0], np.asarray(p), *args[1:]), [bounds[n] for n in names],
                                 popsize=20, maxiter=400, tol=1e-4, seed=seed, polish=True, init="sobol")
    return dict(zip(names, map(float, res.x))), float(res.fun)
