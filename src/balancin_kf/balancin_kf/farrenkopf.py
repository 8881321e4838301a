"""Closed-form steady state of the two-state tilt/gyro-bias Kalman filter (Farrenkopf 1978).

Model of kalman.py, exact Q, constant dt; derivation and the DARE check in
docs/kalman-filter.md ("Farrenkopf steady state")::

    S_u = sigma_u dt^(3/2) / sigma_n,   S_v = sigma_v dt^(1/2) / sigma_n     [-]
    gamma = 1/4 [S_u + sqrt(16 + 4 S_v^2 + S_u^2/3)],  xi = gamma + sqrt(gamma^2 - 1)
    P-_thth = sigma_n^2 (xi^2 - 1)         P+_thth = sigma_n^2 (1 - xi^-2)
    P+_thb  = -sigma_n^2 S_u / (xi dt)     P+_bb = (sigma_n^2 / dt^2) S_u (xi - xi^-1 - S_u/2)
    K       = [1 - xi^-2, -S_u / (xi dt)]

For MEMS at high rate xi -> 1: gamma^2 - 1 and 1 - xi^-2 come from the quadratic
4 gamma^2 - 2 S_u gamma - (4 + S_v^2 - S_u^2/6) = 0, without cancellation.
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


def steady_state(sigma_v: float, sigma_u: float, sigma_n: float, dt: float) -> SteadyState:
    """Farrenkopf steady-state covariance and gain.

    Args:
        sigma_v: gyro white-noise density [rad/s/sqrt(Hz)] (>= 0).
        sigma_u: gyro bias random-walk density [rad/s^2/sqrt(Hz)] (> 0).
        sigma_n: tilt measurement standard deviation per sample [rad] (> 0).
        dt: sample period [s] (> 0).

    Raises ValueError for sigma_n <= 0 (singular), sigma_u <= 0 (a constant bias
    has no steady state: P_bb decays like 1/k), dt <= 0 or a non-finite input.
    """
    sigma_v = _NON_NEGATIVE.check('sigma_v', sigma_v)
    sigma_n = _POSITIVE.check('sigma_n', sigma_n)
    dt = _POSITIVE.check('dt', dt)
    if float(sigma_u) == 0.0:
        raise ValueError(
            'sigma_u == 0: a constant gyro bias has no Kalman steady state '
            '(its variance decays like 1/k and never settles); use a small '
            'positive bias random-walk density'
        )
    sigma_u = _POSITIVE.check('sigma_u', sigma_u)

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


def steady_sigma(noise, dt: float) -> float:
    """sqrt(P+_thth) [rad] of ``steady_state`` for a noise.FilterNoise at the sample period
    dt [s], the tilt std sigma_a / g at level (FilterNoise.sigma_theta_level)."""
    ss = steady_state(noise.sigma_v, noise.sigma_u, noise.sigma_theta_level(), dt)
    return math.sqrt(ss.P_plus[0, 0])
