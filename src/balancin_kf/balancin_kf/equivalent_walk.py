"""The random walk that makes the two-state filter honest on a Gauss-Markov gyro bias.

The course filter models the gyro bias as a walk of PSD q; the catalog's bias is
a K-walk plus Gauss-Markov (sigma_b, tau), and the short-term match
q0 = K^2 + 2 sigma_b^2 / tau overstates the drift over the filter's bias memory.
Covariance analysis of the mismatched filter (Gelb 1974, sec. 7.2; derivation in
docs/kalman-filter.md, "Catalog to Q and R"): with the filter's steady-state gain
K(q), the true error e = [e_theta, e_b, m] obeys::

    e_theta' = -e_b - eta_omega,   e_b' = -m/tau + w + eta_K,   m' = -m/tau + w
    P_true = A_c P_true A_c^T + B,  A_c = (I - K H) Phi,  B = (I - K H) Q_d (I - K H)^T + K sigma_n^2 K^T
    ENEES(q) = tr(P_f(q)^-1 P_true(q)[:2, :2])

and the equivalent walk q* solves ENEES(q*) = 2 (bisection on (0, q0]: scipy.optimize
would add 0.3 s of import to every filter process for this one root).
"""

from __future__ import annotations

import functools
import math

import numpy as np
import scipy.linalg

from .farrenkopf import steady_state


def truth_error_model(
    sigma_v: float, bias_instability: float, corr_time: float, random_walk: float, dt: float
) -> tuple[np.ndarray, np.ndarray]:
    """(Phi, Q_d) of the error e = [e_theta, e_b, m] over dt (module docstring).

    sigma_v [rad/s/sqrt(Hz)], bias_instability sigma_b [rad/s], corr_time tau [s]
    (finite), random_walk K [rad/s^2/sqrt(Hz)], dt [s].
    """
    inv = 1.0 / corr_time
    A = np.array([[0.0, -1.0, 0.0], [0.0, 0.0, -inv], [0.0, 0.0, -inv]])
    L = np.array([[-1.0, 0.0, 0.0], [0.0, 1.0, 1.0], [0.0, 0.0, 1.0]])
    Qc = L @ np.diag([sigma_v**2, random_walk**2, 2.0 * bias_instability**2 * inv]) @ L.T
    # Van Loan: expm([[-A, Qc], [0, A^T]] dt) = [[., Phi^-1 Q_d], [0, Phi^T]]
    M = np.zeros((6, 6))
    M[:3, :3], M[:3, 3:], M[3:, 3:] = -A, Qc, A.T
    E = scipy.linalg.expm(M * dt)
    Phi = E[3:, 3:].T
    Qd = Phi @ E[:3, 3:]
    return Phi, 0.5 * (Qd + Qd.T)


def true_error_covariance(
    sigma_u: float,
    sigma_v: float,
    sigma_n: float,
    dt: float,
    bias_instability: float,
    corr_time: float,
    random_walk: float = 0.0,
) -> tuple[np.ndarray, np.ndarray]:
    """(P_true 3x3, P_f 2x2): steady updated error covariance of the filter with
    walk density sigma_u [rad/s^2/sqrt(Hz)] on catalog-model data, and the P+
    it publishes.  sigma_n: tilt measurement std per sample [rad]."""
    ss = steady_state(sigma_v, sigma_u, sigma_n, dt)
    Phi, Qd = truth_error_model(sigma_v, bias_instability, corr_time, random_walk, dt)
    K = np.array([[ss.gain[0]], [ss.gain[1]], [0.0]])
    IKH = np.eye(3) - K @ np.array([[1.0, 0.0, 0.0]])
    B = IKH @ Qd @ IKH.T + (sigma_n**2) * (K @ K.T)
    P = scipy.linalg.solve_discrete_lyapunov(IKH @ Phi, B)
    return 0.5 * (P + P.T), np.array(ss.P_plus)


def expected_nees(sigma_u: float, *args, **kwargs) -> float:
    """tr(P_f^-1 P_true[:2, :2]) in steady state (arguments of true_error_covariance)."""
    P_true, P_f = true_error_covariance(sigma_u, *args, **kwargs)
    return float(np.trace(np.linalg.solve(P_f, P_true[:2, :2])))


@functools.lru_cache(maxsize=64)  # a pure function of floats, asked again for every run
def equivalent_walk_density(
    sigma_v: float,
    sigma_n: float,
    dt: float,
    bias_instability: float,
    corr_time: float,
    random_walk: float = 0.0,
) -> float:
    """q*^(1/2) [rad/s^2/sqrt(Hz)]: the walk density with E[NEES] = 2 on a bias
    K-walk + Gauss-Markov (sigma_b > 0, finite tau > 0).  Returns the short-term
    sqrt(q0) when q0 is not conservative (nothing to correct)."""
    if not (bias_instability > 0.0 and 0.0 < corr_time < math.inf):
        raise ValueError(
            f'needs bias_instability > 0 and 0 < corr_time < inf, got '
            f'{bias_instability!r}, {corr_time!r} (a pure walk is exact: no equivalent needed)'
        )
    q0 = random_walk**2 + 2.0 * bias_instability**2 / corr_time
    args = (sigma_v, sigma_n, dt, bias_instability, corr_time, random_walk)

    def excess(ratio: float) -> float:
        return expected_nees(math.sqrt(ratio * q0), *args) - 2.0

    if excess(1.0) >= 0.0:
        return math.sqrt(q0)
    lo = 1e-6
    if excess(lo) <= 0.0:  # never overconfident: the walk cannot be made honest
        return math.sqrt(q0)
    hi = 1.0
    while hi - lo > 1e-12 * hi:  # excess(lo) > 0 > excess(hi)
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if excess(mid) > 0.0 else (lo, mid)
    return math.sqrt(0.5 * (lo + hi) * q0)
