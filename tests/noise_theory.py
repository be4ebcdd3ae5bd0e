"""Exact second-order theory of the noisy, linearised davis platoon, for tests/test_noise_theory.py.

Behind a steady leader the davis law (accplat/laws/davis.py) is linear while 0 < H/h < v_max and the clip
[-a_max, a_max] does not bind: over deviations from the equilibrium (H = h v0, v = v0), with the perceived headway
H + e_H and perceived speed ahead v_{n-1} + e_dv,

    A_n = alpha/h (h_n + e_H,n) - (alpha + k) u_n + k (u_{n-1} + e_dv,n),     u_0 = 0 (the leader).

The kernel's step k (accplat/kernel.py `_run_one`, simple model) is then an exact linear recursion
x_{k+1} = F x_k + G w_k with w_k standard normal, over the state

    x_k = (h_1..h_N, u_1..u_N, e_H,1..e_H,N, e_dv,1..e_dv,N)      (the sensing errors as used at step k)

    e(k+1) = rho e(k) + sigma sqrt(1 - rho^2) z_{k+1}            (Ornstein-Uhlenbeck, exact; rho = exp(-dt/tau_c))
    u_n(k+1) = u_n + A_n dt + sigma_a sqrt(dt) xi_n,k             (Euler-Maruyama)
    h_n(k+1) = h_n + (u_{n-1} - u_n) dt                          (explicit: the speeds at t_k)
             = h_n + (u_{n-1}(k+1) - u_n(k+1)) dt                (semi-implicit: the new speeds)

and w = (xi_1..xi_N, z_H,1..z_H,N, z_dv,1..z_dv,N). Its covariance obeys P_{k+1} = F P_k F^T + G G^T, whose fixed
point (the stationary covariance) solves the discrete Lyapunov equation P = F P F^T + G G^T. Nothing here is an
approximation: with the same F the simulated second moments are these, to sampling error only.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.linalg import solve_discrete_lyapunov


def linear_map(n, alpha, k, h, dt, sigma_a=0.0, sigma_headway=0.0, sigma_dv=0.0, tau_c=0.0,
               order="explicit"):
    """(F, G) of the kernel's step for an N-vehicle davis platoon (the module docstring), state dimension 4N,
    noise dimension 3N. `order`: "explicit" or "semi_implicit" (numerics.update_order)."""
    rho = math.exp(-dt / tau_c) if tau_c > 0.0 else 0.0
    eye = np.eye(n)
    shift = np.eye(n, k=-1)  # (shift u)_n = u_{n-1}, with u_0 = 0: the steady leader's deviation
    z = np.zeros((n, n))
    # the command's rows over (h, u, e_H, e_dv)
    cmd = np.hstack([alpha / h * eye, -(alpha + k) * eye + k * shift, alpha / h * eye, k * eye])
    u_row = np.hstack([z, eye, z, z]) + dt * cmd  # u(k+1) = u + A dt (+ sigma_a sqrt(dt) xi)
    u_noise = np.hstack([sigma_a * math.sqrt(dt) * eye, z, z])
    diff = shift - eye  # u_{n-1} - u_n
    h_row = np.hstack([eye, z, z, z])
    if order == "explicit":
        h_row = h_row + dt * np.hstack([z, diff, z, z])
        h_noise = np.zeros((n, 3 * n))
    elif order == "semi_implicit":
        h_row = h_row + dt * diff @ u_row
        h_noise = dt * diff @ u_noise
    else:
        raise ValueError(order)
    q = math.sqrt(1.0 - rho * rho)
    eh_row = np.hstack([z, z, rho * eye, z])
    edv_row = np.hstack([z, z, z, rho * eye])
    eh_noise = np.hstack([z, sigma_headway * q * eye, z])
    edv_noise = np.hstack([z, z, sigma_dv * q * eye])
    F = np.vstack([h_row, u_row, eh_row, edv_row])
    G = np.vstack([h_noise, u_noise, eh_noise, edv_noise])
    return F, G


def stationary_covariance(F, G):
    """The fixed point of P = F P F^T + G G^T (scipy's solve_discrete_lyapunov), symmetrised."""
    P = solve_discrete_lyapunov(F, G @ G.T)
    return 0.5 * (P + P.T)


def initial_covariance(n, sigma_headway=0.0, sigma_dv=0.0):
    """The kernel's start: the platoon at equilibrium (h = u = 0 exactly), the sensing errors drawn from their
    stationary law (variance sigma^2, independent)."""
    d = np.r_[np.zeros(2 * n), np.full(n, sigma_headway ** 2), np.full(n, sigma_dv ** 2)]
    return np.diag(d)


def covariance_after(F, G, P0, steps):
    """P_steps of the recursion P_{k+1} = F P_k F^T + G G^T from P0: the exact covariance at the final time, to
    bound the transient left over from the start."""
    Q = G @ G.T
    P = P0
    for _ in range(steps):
        P = F @ P @ F.T + Q
    return P


def spectral_radius(F):
    return float(np.max(np.abs(np.linalg.eigvals(F))))


def headway_speed_variances(P, n):
    """(var h_n, var u_n) for n = 1..N from a covariance over the state of `linear_map`."""
    d = np.diag(P)
    return d[:n].copy(), d[n:2 * n].copy()
