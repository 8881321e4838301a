"""Mahony's nonlinear complementary filter reduced to the seesaw tilt (kind "mahony").

Frame: x = pivot axis, y along the bar, z up at theta = 0 (REP-103); theta
[rad] is the rotation about +x.  Gyro and bias model (kalman.py)::

    u = omega + b + eta_omega     E[eta_omega eta_omega'] = sigma_v^2 delta   [rad/s/sqrt(Hz)]
    b' = eta_u                    E[eta_u eta_u']         = sigma_u^2 delta   [rad/s^2/sqrt(Hz)]
    z  = theta + v                Var v = R per sample (tilt.py)              [rad^2]

Continuous loop (Mahony, Hamel, Pflimlin 2008, explicit complementary filter
with one vector, gravity; about a fixed axis the rotation error is the angle
z - theta_hat)::

    theta_hat' = u - b_hat + kp (z - theta_hat)       kp [1/s]
    b_hat'     = -ki (z - theta_hat)                  ki [1/s^2]

Sign: the gyro reads omega + b, so b_hat is subtracted from u.  A b_hat below
b makes theta_hat drift up, z - theta_hat < 0, and the integral term raises
b_hat: it settles where the mean tilt innovation is zero, i.e. b_hat = b.

Discrete loop, one sample (predict, then correct with z at the stamp)::

    theta- = theta + (u - b_hat) dt
    nu     = z - theta-,          z = sensor.at_stamp(meas.theta, rate, dt)
    theta  = theta- + kp h nu
    b_hat  = b_hat  - ki h nu,    h = min(dt, 1/kp, 1/(ki dt))

h = dt at any sane rate (3DM-GX1 at 100 Hz: kp dt = 0.015, ki dt^2 = 6.5e-6);
after a long gap the bounds keep kp h <= 1 (no overshoot of z) and
ki h dt <= 1 (the bias step at most cancels the drift rate nu/dt it sees), so
every step's error map A below has its eigenvalues inside the unit circle.

Error e = x - x_hat = (theta - theta_hat, b - b_hat).  Continuous::

    e' = [[-kp, -1], [ki, 0]] e + [-eta_omega - kp v, eta_u + ki v]
    s^2 + kp s + ki = 0:  w_n = sqrt(ki),  zeta = kp / (2 sqrt(ki))

Discrete (F, Q of kalman.py; K = [kp h, -ki h]^T, H = [1, 0])::

    e-_k = F e_{k-1} + w_k,                    Cov w_k = Q(dt)
    e_k  = (I - K H) e-_k - K v_k              nu_k = H e-_k + v_k
    P-   = F P F^T + Q                         S = P-[0, 0] + R
    P    = (I - K H) P- (I - K H)^T + K R K^T  (Joseph: the gain is not the KF's)

so P_k = A P_{k-1} A^T + B_k with A = (I - K H) F and
B = (I - K H) Q (I - K H)^T + K R K^T.  Started at P0 by ``start``, the filter
propagates this each sample with the sample's own dt and R: it is the exact
error covariance of the loop (linear in e) under the model above, from the
first sample on, and converges to the discrete Lyapunov solution
P = A P A^T + B at a constant (dt, R) (``steady_covariance``).

Accelerometer bias (consider augmentation, as consider.py).  A biased
accelerometer gives z = theta + H_p p + v with the consider parameters
p = [s_y, s_z, m_y, m_z] (per axis a static part and a Gauss-Markov / walk
part, consider.consider_prior and consider.consider_transition) and
H_p = [h_y, h_z, h_y, h_z], h_c = sensor.sensitivity(theta-).  The loop
never removes that term (a constant offset passes the type-2 loop whole), so
with an AccelBiasModel that is not zero the filter carries the augmented
error covariance Pa of e_a = (e_theta, e_b, p) (6x6)::

    Phi_a = blkdiag(F, Phi_p)          Q_a = blkdiag(Q, Q_p)
    H_a   = [1, 0, h_y, h_z, h_y, h_z] K_a = [kp h, -ki h, 0, 0, 0, 0]^T
    Pa-   = Phi_a Pa Phi_a^T + Q_a     S = H_a Pa- H_a^T + R
    Pa+   = (I - K_a H_a) Pa- (I - K_a H_a)^T + K_a R K_a^T
          = Pa- - K_a M^T - M K_a^T + S K_a K_a^T,    M = Pa- H_a^T

and publishes P = Pa[:2, :2].  ``start`` sets Ppp = the prior and, as
ConsiderTiltFilter.initialize, correlates the first tilt with p:
Pa[0, 2:] = -H_p Ppp, Pa[0, 0] += H_p Ppp H_p^T (h_c at the first tilt).
The estimate is the same; with no bias model (None or is_zero()) the filter
runs the 2x2 propagation above.  It still ignores what the model leaves out:
accelerometer scale factor and misalignment, a Gauss-Markov rather than
random-walk gyro bias (sigma_u is the equivalent walk, noise.py), the motion
in the specific force, the second-order bias terms of h_c, and the half-step
gyro noise that ``at_stamp`` adds to z (docs/mahony.md).

Default gains (``default_gains``): the steady-state Kalman gain of the
two-state course filter at the nominal (dt, sigma_n = sigma_a / g),
farrenkopf.py, K = [K0, K1]: kp = K0 / dt, ki = -K1 / dt.  At that dt and R
the loop is then the steady-state Kalman filter, and P equals the Riccati
solution.
"""

from __future__ import annotations

import functools
import math
from typing import Any, Mapping, Optional

import numpy as np

from balancin_common.validate import Range

from .consider import augmented_prior, consider_prior
from .farrenkopf import steady_state as _kalman_steady_state
from .kalman import Q_FORMS, TiltCore, fixed_gain_step, process_noise, tilt_constants, transition
from .noise import AccelBiasModel
from .protocol import FilterSetup
from .tilt import TiltMeasurement, TiltSensor

#: the kind's options (kinds.Option fields): name, default, description, unit, low, high
OPTIONS = (
    ('kp', 0.0, 'proportional gain (0 = the steady-state Kalman gain)', '1/s', 0.0, 1e3),
    ('ki', 0.0, 'integral gain, gyro bias (0 = the steady-state Kalman gain)', '1/s^2', 0.0, 1e6),
)

_POSITIVE = Range(0.0, None, low_open=True)
_NON_NEGATIVE = Range(0.0, None)
_FINITE = Range(None, None)


def default_gains(sigma_v: float, sigma_u: float, sigma_n: float, dt: float) -> tuple:
    """(kp [1/s], ki [1/s^2]) from the course filter's steady-state gain (module doc).

    sigma_v [rad/s/sqrt(Hz)], sigma_u [rad/s^2/sqrt(Hz)] (> 0), sigma_n [rad] (> 0),
    dt [s] (> 0); ValueError (farrenkopf.steady_state) otherwise.
    """
    gain = _kalman_steady_state(sigma_v, sigma_u, sigma_n, dt).gain
    return float(gain[0]) / dt, -float(gain[1]) / dt


#: the correction's time step h = min(dt, 1/kp, 1/(ki dt)) [s] (module doc)
_step_h = fixed_gain_step


def error_model(kp, ki, sigma_v, sigma_u, R, dt, q_form='exact') -> tuple:
    """(A, B) of one predict + correct step of the error: P_k = A P_{k-1} A^T + B.

    kp [1/s], ki [1/s^2], sigma_v, sigma_u as the filter, R [rad^2], dt [s].
    """
    h = _step_h(kp, ki, dt)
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
        self.kp = _POSITIVE.check('kp', kp, '1/s')
        self.ki = _NON_NEGATIVE.check('ki', ki, '1/s^2')
        self.sigma_v = _NON_NEGATIVE.check('sigma_v', sigma_v, 'rad/s/sqrt(Hz)')
        self.sigma_u = _NON_NEGATIVE.check('sigma_u', sigma_u, 'rad/s^2/sqrt(Hz)')
        if q_form not in Q_FORMS:
            raise ValueError(f'q_form must be one of {Q_FORMS}, got {q_form!r}')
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
        P0 = np.array(P0, dtype=float).reshape(2, 2)
        theta0 = float(meas.theta)
        if not (math.isfinite(theta0) and math.isfinite(bias0)):
            raise ValueError(f'meas.theta and bias0 must be finite, got {theta0!r}, {bias0!r}')
        if not np.all(np.isfinite(P0)):
            raise ValueError('P0 must be finite')
        if abs(P0[0, 1] - P0[1, 0]) > 1e-12 * max(1.0, abs(P0[0, 1])):
            raise ValueError('P0 must be symmetric')
        if not (P0[0, 0] > 0.0 and P0[0, 0] * P0[1, 1] - P0[0, 1] ** 2 > 0.0):
            raise ValueError('P0 must be positive definite')
        if self.augmented:
            Ppp = consider_prior(self.accel_bias_model)
            P0 = augmented_prior(P0, Ppp, self.sensor.sensitivity(theta0))
        else:
            P0 = 0.5 * (P0 + P0.T)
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
