"""Analytic steady state of the 2-state tilt/gyro-bias Kalman filter.

Model (see ``kalman.py`` and docs/kalman-filter.md)::

    theta_M = theta_T + eta_theta            eta_theta ~ N(0, sigma_n^2)   [rad]
    omega_M = omega_T + b + eta_omega        E[eta_omega eta_omega'] = sigma_v^2 delta(t-t')
    b_dot   = eta_alpha                      E[eta_alpha eta_alpha'] = sigma_u^2 delta(t-t')

discretised exactly (``q_form="exact"``) at a constant step ``dt``.  For that
model the discrete algebraic Riccati equation has a closed-form solution
(Farrenkopf 1978).  With the non-dimensional noise ratios::

    S_u = sigma_u dt^(3/2) / sigma_n
    S_v = sigma_v dt^(1/2) / sigma_n
    gamma = 1/4 [S_u + sqrt(16 + 4 S_v^2 + S_u^2/3)]
    xi    = gamma + sqrt(gamma^2 - 1)                 (xi >= 1)

the steady-state covariances and gain are::

    P-_thth = sigma_n^2 (xi^2 - 1)                    (predicted, before update)
    P+_thth = sigma_n^2 (1 - xi^-2)
    P+_thb  = -sigma_n^2 S_u / (xi dt)
    P+_bb   = (sigma_n^2 / dt^2) S_u (xi - xi^-1 - S_u/2)
    K       = [1 - xi^-2, -S_u / (xi dt)]

The negative cross term follows from theta_dot = omega_M - b: a bias estimate
that is too high makes the tilt estimate too low.  These formulas were checked
against ``scipy.linalg.solve_discrete_are`` (tests/test_farrenkopf.py); no
correction was needed for this sign convention.

Numerics: for MEMS sensors at high rate S_u, S_v << 1 and xi -> 1, so
``gamma^2 - 1`` and ``1 - xi^-2`` are evaluated without cancellation, using the
quadratic that gamma solves: 4 gamma^2 - 2 S_u gamma - (4 + S_v^2 - S_u^2/6) = 0.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from balancin_common.validate import Range

_POSITIVE = Range(0.0, None, low_open=True)
_NON_NEGATIVE = Range(0.0, None)


@dataclass(frozen=True)
class SteadyState:
    """Closed-form steady state of the tilt Kalman filter.

    Attributes:
        P_plus: 2x2 updated (a-posteriori) covariance, [[rad^2, rad^2/s],
            [rad^2/s, rad^2/s^2]].
        P_minus_thth: predicted (a-priori) tilt variance [rad^2].
        gain: steady-state Kalman gain (2,), [-, 1/s].
        xi, gamma: Farrenkopf auxiliary quantities [-].
        S_u, S_v: non-dimensional bias-walk and rate-noise ratios [-].
    """

    P_plus: np.ndarray
    P_minus_thth: float
    gain: np.ndarray
    xi: float
    gamma: float
    S_u: float
    S_v: float


def _check_positive(name: str, value: float, allow_zero: bool = False) -> float:
    return (_NON_NEGATIVE if allow_zero else _POSITIVE).check(name, value)


def steady_state(sigma_v: float, sigma_u: float, sigma_n: float, dt: float) -> SteadyState:
    """Farrenkopf steady-state covariance and gain.

    Args:
        sigma_v: gyro white-noise density [rad/s/sqrt(Hz)] (>= 0).
        sigma_u: gyro bias random-walk density [rad/s^2/sqrt(Hz)] (> 0).
        sigma_n: tilt measurement standard deviation per sample [rad] (> 0).
        dt: sample period [s] (> 0).

    Raises:
        ValueError: sigma_n <= 0 (a perfect measurement makes every ratio
            infinite: P+_thth = 0 and the problem is singular), or
            sigma_u <= 0 (a constant bias has no steady state: P_bb decays like
            1/k forever and the closed form collapses to P+_bb = 0, gain_b = 0),
            or dt <= 0, or any non-finite input.
    """
    sigma_v = _check_positive('sigma_v', sigma_v, allow_zero=True)
    sigma_n = _check_positive('sigma_n', sigma_n)
    dt = _check_positive('dt', dt)
    if float(sigma_u) == 0.0:
        raise ValueError(
            'sigma_u == 0: a constant gyro bias has no Kalman steady state '
            '(its variance decays like 1/k and never settles); use a small '
            'positive bias random-walk density'
        )
    sigma_u = _check_positive('sigma_u', sigma_u)

    S_u = sigma_u * dt**1.5 / sigma_n
    S_v = sigma_v * math.sqrt(dt) / sigma_n
    gamma = 0.25 * (S_u + math.sqrt(16.0 + 4.0 * S_v**2 + S_u**2 / 3.0))
    # gamma^2 - 1 from the quadratic, no cancellation when gamma ~ 1.
    # (2 S_u gamma - S_u^2/6 >= 0 always since gamma >= 1 > S_u/12.)
    g2m1 = (2.0 * S_u * gamma + S_v**2 - S_u**2 / 6.0) / 4.0
    root = math.sqrt(g2m1)  # sqrt(gamma^2 - 1) = (xi - 1/xi)/2
    xi = gamma + root
    xi_m1 = g2m1 / (gamma + 1.0) + root  # xi - 1 = (gamma - 1) + root
    xi2_m1 = xi_m1 * (xi + 1.0)  # xi^2 - 1
    one_m_xim2 = xi2_m1 / xi**2  # 1 - xi^-2
    xi_minus_inv = 2.0 * root  # xi - 1/xi

    n2 = sigma_n**2
    p_thth = n2 * one_m_xim2
    p_thb = -n2 * S_u / (xi * dt)
    p_bb = n2 / dt**2 * S_u * (xi_minus_inv - 0.5 * S_u)
    P_plus = np.array([[p_thth, p_thb], [p_thb, p_bb]])
    gain = np.array([one_m_xim2, -S_u / (xi * dt)])
    P_plus.setflags(write=False)
    gain.setflags(write=False)
    return SteadyState(
        P_plus=P_plus, P_minus_thth=n2 * xi2_m1, gain=gain, xi=xi, gamma=gamma, S_u=S_u, S_v=S_v
    )
