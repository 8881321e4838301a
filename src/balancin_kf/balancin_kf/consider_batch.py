"""Compiled span of the consider filter (consider.py), equal to its streaming calls.

For every k of a span of regular samples, the TiltEstimator runs::

    predict(u_k, dt_k)                                 x- = F x + G u,  Pa- = Phi_a Pa Phi_a^T + Q_a
    z_k = theta_M,k + (u_k - b) dt_k / 2               (midpoint to stamp, tilt.py; mid = 0.5)
    h_c = sensitivity(theta-)                          atan2: (cos th, -sin th) / g;  asin: (1/(g cos th), 0)
    update(z_k, R_k, h_c)                              Schmidt: K_p = 0, Joseph form

The gain depends on the state only through h_c(theta-), so there is no
data-independent gain sequence to precompute (batch.py); the kernel is the
streaming recursion itself, on the same scalar expansion of the sparse
Phi_a and H_a as ``ConsiderTiltFilter``, compiled by numba.  (Phi_p, Q_p) are
recomputed whenever dt changes, as the filter's cache is.
"""

from __future__ import annotations

import math

import numpy as np

from balancin_common.constants import STANDARD_GRAVITY
from balancin_common.jit import jit

from .consider import ConsiderTiltFilter


@jit
def _gm(dt, tau, sb, k):
    """(a, q) of one axis's Gauss-Markov consider state over dt (consider_transition)."""
    if math.isfinite(tau):
        a = math.exp(-dt / tau)
        q = sb * sb * -math.expm1(-2.0 * dt / tau)
    else:
        a = 1.0
        q = sb * sb * dt
    return a, q + k * k * dt


@jit
def _sensitivity(theta, asin, g, min_n2):
    """tilt.sensitivity at the force g (sin th, cos th) of the estimate."""
    fy = g * math.sin(theta)
    fz = g * math.cos(theta)
    if asin:
        c = math.sqrt(max(1.0 - (fy / g) ** 2, 0.05**2))
        return 1.0 / (g * c), 0.0
    n2 = max(fy * fy + fz * fz, min_n2)
    return fz / n2, -fy / n2


@jit
def _consider_span(
    theta, b, P, u, z, R, dt, mid, qv, qu, exact_q, tau, sb, k, asin, g, min_n2, o_x, o_P, o_nu, o_S
):
    """predict + midpoint + update for every k (module docstring), on the 6x6
    P in place.  o_x (n, 2) = [theta, b]; o_P (n, 3) = Pxx [00, 01, 11].
    Returns the number of samples done; sample ``done`` < n failed its SPD
    check and is left undone (P and the state as after sample done - 1)."""
    n = u.shape[0]
    cdt = -1.0
    q00 = q01 = q11 = ay = az = qy = qz = 0.0
    keep = np.empty((6, 6))
    M = np.empty(6)
    for s in range(n):
        h = dt[s]
        if h != cdt:  # kalman.process_noise and consider_transition at h
            if exact_q:
                q00 = qv * h + qu * h**3 / 3.0
                q01 = -qu * h**2 / 2.0
            else:
                q00 = qv * h
                q01 = 0.0
            q11 = qu * h
            ay, qy = _gm(h, tau[0], sb[0], k[0])
            az, qz = _gm(h, tau[1], sb[1], k[1])
            cdt = h
        keep[:, :] = P
        rate = u[s] - b
        th = theta + h * rate
        for j in range(6):  # Phi_a P: row 0 -= dt row 1
            P[0, j] -= h * P[1, j]
        for i in range(6):  # (Phi_a P) Phi_a^T: col 0 -= dt col 1
            P[i, 0] -= h * P[i, 1]
        for j in range(6):  # Gauss-Markov rows and columns scaled by a
            P[4, j] *= ay
            P[5, j] *= az
        for i in range(6):
            P[i, 4] *= ay
            P[i, 5] *= az
        P[0, 0] += q00
        P[0, 1] += q01
        P[1, 0] += q01
        P[1, 1] += q11
        P[4, 4] += qy
        P[5, 5] += qz
        zs = z[s] + mid * rate * h
        hy, hz = _sensitivity(th, asin, g, min_n2)
        for i in range(6):  # M = Pa- H_a^T, H_a = [1, 0, hy, hz, hy, hz]
            M[i] = P[i, 0] + hy * (P[i, 2] + P[i, 4]) + hz * (P[i, 3] + P[i, 5])
        S = M[0] + hy * (M[2] + M[4]) + hz * (M[3] + M[5]) + R[s]
        k0 = M[0] / S
        k1 = M[1] / S
        nu = zs - th
        for i in range(2):  # only rows / cols 0, 1 change (K_p = 0)
            ki = k0 if i == 0 else k1
            for j in range(6):
                kj = k0 if j == 0 else (k1 if j == 1 else 0.0)
                P[i, j] -= ki * M[j] + M[i] * kj - S * ki * kj
        for j in range(2, 6):
            P[j, 0] = P[0, j]
            P[j, 1] = P[1, j]
        sym = 0.5 * (P[0, 1] + P[1, 0])
        P[0, 1] = sym
        P[1, 0] = sym
        if not (P[0, 0] > 0.0 and P[0, 0] * P[1, 1] - P[0, 1] ** 2 > 0.0):
            P[:, :] = keep
            return s
        theta = th + k0 * nu
        b += k1 * nu
        o_x[s, 0] = theta
        o_x[s, 1] = b
        o_P[s, 0] = P[0, 0]
        o_P[s, 1] = P[0, 1]
        o_P[s, 2] = P[1, 1]
        o_nu[s] = nu
        o_S[s] = S
    return n


def consider_span(
    f: ConsiderTiltFilter, u, z, R, dt, mid: float, asin: bool = False, g: float = STANDARD_GRAVITY
) -> dict:
    """Advance ``f`` over arrays (n,) of rate u [rad/s], measured tilt z [rad]
    (interval mean when mid = 0.5), R [rad^2] and dt [s], as the estimator's
    streaming calls would; asin: the estimator's measurement mode, g [m/s^2] its
    gravity (h_c is evaluated with both).  Returns dict(done, theta, bias, p00, p01, p11, nu, S)
    with the first ``done`` entries written; f is left after sample done - 1."""
    n = len(u)
    P = np.array(f._Pa)
    o_x, o_P = np.empty((n, 2)), np.empty((n, 3))
    o_nu, o_S = np.empty(n), np.empty(n)
    m = f.bias_model
    done = _consider_span(
        f.theta,
        f.bias,
        P,
        np.ascontiguousarray(u, dtype=float),
        np.ascontiguousarray(z, dtype=float),
        np.ascontiguousarray(R, dtype=float),
        np.ascontiguousarray(dt, dtype=float),
        float(mid),
        f.sigma_v**2,
        f.sigma_u**2,
        f.q_form == 'exact',
        np.array(m.corr_time, dtype=float),
        np.array(m.instability, dtype=float),
        np.array(m.random_walk, dtype=float),
        bool(asin),
        float(g),
        (0.1 * STANDARD_GRAVITY) ** 2,
        o_x,
        o_P,
        o_nu,
        o_S,
    )
    f._Pa = P.tolist()
    if done:
        f._theta, f._b = float(o_x[done - 1, 0]), float(o_x[done - 1, 1])
        f._matrices(float(dt[done - 1]))  # the cache as streaming leaves it
    return dict(
        done=done,
        theta=o_x[:, 0],
        bias=o_x[:, 1],
        p00=o_P[:, 0],
        p01=o_P[:, 1],
        p11=o_P[:, 2],
        nu=o_nu,
        S=o_S,
    )
