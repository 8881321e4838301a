"""Mahony's nonlinear complementary filter reduced to the seesaw tilt (kind "mahony").

Model, gains and the covariance derivation: docs/kalman-filter.md, "Mahony filter".  Frames as
protocol.py; gyro u = omega + b + eta_omega (sigma_v), b' = eta_u (sigma_u),
z = theta + v (Var v = R, tilt.py).  One sample (predict, then correct)::

    theta- = theta + (u - b_hat) dt
    nu     = z - theta-,          z = sensor.at_stamp(meas.theta, rate, dt)
    theta  = theta- + kp h nu                       kp [1/s]
    b_hat  = b_hat  - ki h nu,    h = min(dt, 1/kp, 1/(ki dt))     ki [1/s^2]

(h = dt at any working rate; after a long gap the bounds keep the step stable.)
The published P is the exact error covariance of this linear loop, propagated
with the Joseph form of the fixed gain K = [kp h, -ki h]^T (F, Q of kalman.py)::

    P- = F P F^T + Q,   S = P-[0, 0] + R,   P = (I - K H) P- (I - K H)^T + K R K^T

so P_k = A P_{k-1} A^T + B with A = (I - K H) F: at a constant (dt, R) it tends to
the discrete Lyapunov solution (``steady_covariance``).  With a non-zero
AccelBiasModel, P is the (theta, b) block of the 6x6 consider-augmented
covariance, as consider.py (the loop passes a constant tilt offset whole).
Default gains: the course filter's steady-state Kalman gain K = [K0, K1] at the
nominal (dt, sigma_a / g), kp = K0 / dt, ki = -K1 / dt (farrenkopf.py).
"""

from __future__ import annotations

import functools
from typing import Any, Mapping, Optional

import numpy as np

from balancin_common.validate import Range

from .consider import augmented_prior, consider_prior
from .farrenkopf import steady_state as _kalman_steady_state
from .kalman import TiltCore, fixed_gain_step, process_noise, tilt_constants, transition
from .noise import AccelBiasModel
from .protocol import NON_NEGATIVE, POSITIVE, FilterSetup, check_noise, check_prior
from .tilt import TiltMeasurement, TiltSensor

#: the kind's options (kinds.Option fields): name, default, description, unit, low, high
OPTIONS = (
    ('kp', 0.0, 'proportional gain (0 = the steady-state Kalman gain)', '1/s', 0.0, 1e3),
    ('ki', 0.0, 'integral gain, gyro bias (0 = the steady-state Kalman gain)', '1/s^2', 0.0, 1e6),
)

_FINITE = Range(None, None)


def default_gains(sigma_v: float, sigma_u: float, sigma_n: float, dt: float) -> tuple:
    """(kp [1/s], ki [1/s^2]) from the course filter's steady-state gain (module doc).

    sigma_v [rad/s/sqrt(Hz)], sigma_u [rad/s^2/sqrt(Hz)] (> 0), sigma_n [rad] (> 0),
    dt [s] (> 0); ValueError (farrenkopf.steady_state) otherwise.
    """
    gain = _kalman_steady_state(sigma_v, sigma_u, sigma_n, dt).gain
    return float(gain[0]) / dt, -float(gain[1]) / dt


def error_model(kp, ki, sigma_v, sigma_u, R, dt, q_form='exact') -> tuple:
    """(A, B) of one predict + correct step of the error: P_k = A P_{k-1} A^T + B.

    kp [1/s], ki [1/s^2], sigma_v, sigma_u as the filter, R [rad^2], dt [s].
    """
    h = fixed_gain_step(kp, ki, dt)
    F, Q = transition(dt), process_noise(sigma_v, sigma_u, dt, q_form)
    K = np.array([[kp * h], [-ki * h]])
    M = np.eye(2) - K @ np.array([[1.0, 0.0]])
    return M @ F, M @ Q @ M.T + R * (K @ K.T)


@functools.lru_cache(maxsize=256)
def steady_covariance(kp, ki, sigma_v, sigma_u, R, dt, q_form='exact') -> tuple:
    """Steady state (P, P-) at a constant dt [s] and R [rad^2] (read-only 2x2).

    P solves the discrete Lyapunov equation P = A P A^T + B (``error_model``),
    P- = F P F^T + Q.  Cached per argument tuple.  ValueError if the loop has
    no steady state (ki = 0: the bias error is never corrected).
    """
    import scipy.linalg  # the hot path never needs it

    A, B = error_model(kp, ki, sigma_v, sigma_u, R, dt, q_form)
    if not max(abs(np.linalg.eigvals(A))) < 1.0:
        raise ValueError(f'no steady state: the loop is not stable (kp={kp!r}, ki={ki!r})')
    P = scipy.linalg.solve_discrete_lyapunov(A, B)
    P = 0.5 * (P + P.T)
    F = transition(dt)
    Pm = F @ P @ F.T + process_noise(sigma_v, sigma_u, dt, q_form)
    P.setflags(write=False)
    Pm.setflags(write=False)
    return P, Pm


class MahonyTiltFilter(TiltCore):
    """Fixed-gain tilt/gyro-bias loop with its exact error covariance (module doc).

    Implements protocol.TiltFilter on the tilt core of kalman.py (the same
    predict, the update with the fixed gain K = [kp h, -ki h]): P is the 2x2
    error covariance, or with a non-zero ``accel_bias_model`` the 2x2 block of
    the 6x6 consider-augmented covariance (module doc), as consider.py.
    """

    def __init__(
        self,
        kp: float,
        ki: float,
        sigma_v: float,
        sigma_u: float,
        q_form: str = 'exact',
        sensor: Optional[TiltSensor] = None,
        accel_bias_model: Optional[AccelBiasModel] = None,
    ):
        """Args: kp [1/s] (> 0), ki [1/s^2] (>= 0; 0 = gyro bias held at bias0),
        sigma_v [rad/s/sqrt(Hz)], sigma_u [rad/s^2/sqrt(Hz)] (>= 0: the noise P
        is computed for), q_form ("exact" or "first_order", kalman.py), sensor:
        the tilt measurement ``correct`` forms (default TiltSensor()),
        accel_bias_model: the y, z accelerometer bias P considers (None or
        is_zero(): none, the plain 2x2 loop)."""
        self.kp = POSITIVE.check('kp', kp, '1/s')
        self.ki = NON_NEGATIVE.check('ki', ki, '1/s^2')
        self.sigma_v, self.sigma_u = check_noise(sigma_v, sigma_u, q_form)
        self.q_form = q_form
        self.sensor = sensor if sensor is not None else TiltSensor()
        if accel_bias_model is not None and accel_bias_model.is_zero():
            accel_bias_model = None
        self.accel_bias_model = accel_bias_model
        self.augmented = accel_bias_model is not None
        self._init_core(
            tilt_constants(
                self.sigma_v, self.sigma_u, q_form, self.sensor, accel_bias_model,
                (self.kp, self.ki),
            )
        )  # fmt: skip

    def start(self, meas: TiltMeasurement, bias0: float, P0) -> None:
        """theta = meas.theta [rad], b_hat = bias0 [rad/s], P = P0 (2x2 SPD prior
        of the (theta, gyro bias) errors).  With a bias model, Ppp = the prior and
        the first tilt's bias error enters P (module doc; h_c at meas.theta)."""
        theta0 = float(meas.theta)
        P0 = check_prior(theta0, bias0, P0)
        if self.augmented:
            Ppp = consider_prior(self.accel_bias_model)
            P0 = augmented_prior(P0, Ppp, self.sensor.sensitivity(theta0))
        self._set(theta0, float(bias0), P0)

    @property
    def P_aug(self) -> Optional[np.ndarray]:
        """Augmented covariance of [theta, b, s_y, s_z, m_y, m_z] (6x6), None without
        a bias model (or before ``start``)."""
        return self._P.copy() if self.augmented and self.initialized else None

    def steady_state(self, dt: float, R: float) -> tuple:
        """(P, P-) this loop settles to at a constant dt [s] and R [rad^2] (the 2x2
        loop: without the considered accelerometer bias)."""
        return steady_covariance(
            self.kp, self.ki, self.sigma_v, self.sigma_u, float(R), float(dt), self.q_form
        )


def _option(options: Mapping[str, Any], name: str) -> float:
    """Option ``name`` as a float; missing or <= 0 -> 0.0 (derive); ValueError if not a number."""
    value = options.get(name)
    return 0.0 if value is None else max(_FINITE.check(f'mahony option {name}', value), 0.0)


def make(setup: FilterSetup) -> MahonyTiltFilter:
    """The kind's factory: gains from ``setup.options`` ('kp' [1/s], 'ki' [1/s^2]),
    each missing or <= 0 one from ``default_gains`` at setup.noise's (sigma_v,
    sigma_u, sigma_a / g, dt).  P considers setup.noise.accel_bias (module doc)."""
    n = setup.noise
    kp, ki = _option(setup.options, 'kp'), _option(setup.options, 'ki')
    if kp == 0.0 or ki == 0.0:
        if n.dt is None:
            raise ValueError('mahony: deriving the gains needs noise.dt; give options kp and ki')
        if not (n.sigma_a > 0.0 and n.sigma_u > 0.0):
            raise ValueError(
                f'mahony: no Kalman steady state to take the gains from '
                f'(sigma_a={n.sigma_a!r}, sigma_u={n.sigma_u!r} must be > 0); give options kp and ki'
            )
        dkp, dki = default_gains(n.sigma_v, n.sigma_u, n.sigma_theta_level(setup.sensor.g), n.dt)
        kp = kp or dkp
        ki = ki or dki
    return MahonyTiltFilter(
        kp,
        ki,
        n.sigma_v,
        n.sigma_u,
        q_form=setup.q_form,
        sensor=setup.sensor,
        accel_bias_model=n.accel_bias,
    )
