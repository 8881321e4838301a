"""Course filter x = [theta, b] with the accelerometer bias as a *consider* state.

The accelerometer tilt theta_M = atan2(f_y, f_z) of a biased accelerometer
f = (g sin th + b_y, g cos th + b_z) is, to first order in the bias::

    theta_M = theta + h_c . (b_y, b_z) + eta_theta
    h_c     = d atan2 / d(f_y, f_z) = (f_z, -f_y) / |f|^2 ~ (cos th, -sin th) / g

(asin mode: h_c = (1 / (g cos th), 0)).  The two-state filter cannot estimate
this term (with theta constant it is indistinguishable from theta), so it
*considers* it (Schmidt-Kalman): the bias parameters p sit in the covariance
but never receive a correction.  Each axis bias is b = s + m, s constant (the
turn-on bias, prior B^2) and m Gauss-Markov (sigma_ba, tau_a), so::

    p = [s_y, s_z, m_y, m_z]          H_p = [h_c,y, h_c,z, h_c,y, h_c,z]
    p_{k+1} = Phi_p p_k + w_p         Phi_p = diag(1, 1, a_y, a_z), a = exp(-dt/tau_a)
    Q_p = diag(0, 0, sigma_ba,y^2 (1 - a_y^2), sigma_ba,z^2 (1 - a_z^2)) (+ K_a^2 dt)

(tau_a = inf: a = 1, Q = sigma_ba^2 dt, prior 0 -- the catalog's random walk.)

Augmented covariance Pa = [[Pxx, Pxp], [Pxp^T, Ppp]] (6x6), x the course
state.  Time update, with F, G, Q of kalman.py::

    x-  = F x + G u
    Pa- = blkdiag(F, Phi_p) Pa blkdiag(F, Phi_p)^T + blkdiag(Q, Q_p)

Measurement update (z = theta_M, scalar), H_a = [H, H_p] with H = [1, 0]::

    S   = H_a Pa- H_a^T + R
    K_x = (Pxx H^T + Pxp H_p^T) / S        the gain of the estimated states
    K_p = 0                                 the consider states are not corrected
    x+  = x- + K_x (z - H x-)
    Pa+ = Pa- - K M^T - M K^T + K S K^T,   K = [K_x; 0],  M = Pa- H_a^T

(the Joseph form (I - K H_a) Pa (I - K H_a)^T + K R K^T expanded; it holds for
any gain, in particular for the Schmidt gain with K_p = 0).  It leaves
Ppp unchanged and gives Pxx+ = Pxx- - K_x S K_x^T.  The published covariance is
Pxx: it contains the tilt error the filter cannot remove (for a 10 mg bias
about 0.58 deg), so RMS / sigma stays about 1 instead of about 12.

With no consider variance (Ppp = 0, Q_p = 0) every equation reduces to the
plain course filter (kalman.TiltKalmanFilter).
"""

from __future__ import annotations

import math

import numpy as np

from .kalman import Q_FORMS, process_noise
from .noise import STANDARD_GRAVITY, AccelBiasModel
from .tilt import TiltMeasurement, TiltSensor


def consider_prior(model: AccelBiasModel) -> np.ndarray:
    """Prior covariance Ppp of p = [s_y, s_z, m_y, m_z] [m^2/s^4]."""
    gm = [model.instability[i] ** 2 if math.isfinite(model.corr_time[i]) else 0.0 for i in (0, 1)]
    return np.diag([model.static[0] ** 2, model.static[1] ** 2, gm[0], gm[1]])


def consider_transition(model: AccelBiasModel, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """(Phi_p, Q_p) of p over dt [s] (module docstring)."""
    a = np.ones(2)
    q = np.zeros(2)
    for i in (0, 1):
        tau, sb, k = model.corr_time[i], model.instability[i], model.random_walk[i]
        if math.isfinite(tau):
            a[i] = math.exp(-dt / tau)
            q[i] = sb * sb * -math.expm1(-2.0 * dt / tau)
        else:
            q[i] = sb * sb * dt
        q[i] += k * k * dt
    return np.diag([1.0, 1.0, a[0], a[1]]), np.diag([0.0, 0.0, q[0], q[1]])


def level_sensitivity(theta: float, g: float = STANDARD_GRAVITY) -> np.ndarray:
    """h_c = (cos th, -sin th) / g [rad per m/s^2] of atan2 at rest."""
    return np.array([math.cos(theta), -math.sin(theta)]) / g


class ConsiderTiltFilter:
    """Two-state tilt filter (kalman.py equations) + Schmidt consider of b_a.

    Same public API as TiltKalmanFilter (predict, update, x, P, theta, bias,
    rate_estimate, initialize, reset, is_spd); ``P`` is the 2x2 Pxx including
    the considered error, ``P_aug`` the 6x6 augmented covariance.  Implements
    protocol.TiltFilter, with h_c from the sensor at the tilt estimate.
    """

    estimates_bias = True
    accel_bias = None

    def __init__(
        self,
        sigma_v: float,
        sigma_u: float,
        bias_model: AccelBiasModel,
        q_form: str = 'exact',
        sensor: TiltSensor | None = None,
    ):
        """Args: sigma_v [rad/s/sqrt(Hz)], sigma_u [rad/s^2/sqrt(Hz)], the
        accelerometer AccelBiasModel, q_form (kalman.py), sensor (its g [m/s^2]
        and measurement give h_c; default TiltSensor())."""
        for name, val in (('sigma_v', sigma_v), ('sigma_u', sigma_u)):
            if not (math.isfinite(val) and val >= 0.0):
                raise ValueError(f'{name} must be finite and >= 0, got {val!r}')
        if q_form not in Q_FORMS:
            raise ValueError(f'q_form must be one of {Q_FORMS}, got {q_form!r}')
        self.sigma_v, self.sigma_u, self.q_form = float(sigma_v), float(sigma_u), q_form
        self.sensor = sensor if sensor is not None else TiltSensor()
        self.bias_model, self.g = bias_model, self.sensor.g
        self._Ppp0 = consider_prior(bias_model)
        self._cache = (None, None, None)  # dt -> (Phi_a, Q_a)
        self.reset()

    # Internally P_a is a 6x6 list of lists of Python floats and the sparse
    # structure of Phi_a and H_a is written out: on 6x6 matrices this is ~10x
    # faster than numpy.  test_consider.py checks it against dense matrices.
    def reset(self) -> None:
        """Forget the state; ``initialize`` must be called again."""
        self._theta = self._b = 0.0
        self._Pa = [[float(i == j) for j in range(6)] for i in range(6)]
        self.initialized = False

    def initialize(self, theta0: float, bias0: float, P0, hc0=None) -> None:
        """x = [theta0, bias0], Pxx = P0, Ppp = prior.

        ``hc0``: sensitivity h_c (2,) of the accelerometer tilt theta0 came
        from.  Then theta0 = theta + H_p p + eta, so the error
        theta - theta0 = -(H_p p + eta) gives Pxp[0] = -H_p Ppp and
        Pxx[0, 0] += H_p Ppp H_p^T.  None: theta0 independent of b_a.
        (Errors are truth - estimate; the consider estimate is p_hat = 0.)
        """
        P0 = np.array(P0, dtype=float).reshape(2, 2)
        if not (math.isfinite(theta0) and math.isfinite(bias0)):
            raise ValueError('theta0 and bias0 must be finite')
        if not (
            np.all(np.isfinite(P0))
            and P0[0, 0] > 0
            and np.linalg.det(P0) > 0
            and abs(P0[0, 1] - P0[1, 0]) <= 1e-12 * max(1.0, abs(P0[0, 1]))
        ):
            raise ValueError('P0 must be finite, symmetric and positive definite')
        Pa = np.zeros((6, 6))
        Pa[:2, :2] = 0.5 * (P0 + P0.T)
        Pa[2:, 2:] = self._Ppp0
        if hc0 is not None:
            hp = np.tile(np.asarray(hc0, dtype=float), 2)
            row = self._Ppp0 @ hp
            Pa[0, 2:] = Pa[2:, 0] = -row
            Pa[0, 0] += hp @ row
        self._theta, self._b = float(theta0), float(bias0)
        self._Pa = Pa.tolist()
        self.initialized = True

    @property
    def x(self) -> np.ndarray:
        """State copy [theta rad, bias rad/s]."""
        return np.array([self._theta, self._b])

    @property
    def P(self) -> np.ndarray:
        """Pxx (2x2) including the considered accelerometer-bias error."""
        P = self._Pa
        return np.array([[P[0][0], P[0][1]], [P[1][0], P[1][1]]])

    @property
    def P_aug(self) -> np.ndarray:
        """Augmented covariance of [theta, b, s_y, s_z, m_y, m_z] (6x6)."""
        return np.array(self._Pa)

    @property
    def theta(self) -> float:
        """Tilt estimate [rad]."""
        return self._theta

    @property
    def bias(self) -> float:
        """Gyro bias estimate [rad/s]."""
        return self._b

    def rate_estimate(self, u: float) -> float:
        """Bias-corrected rate u - b_hat [rad/s]."""
        return float(u) - self._b

    def _matrices(self, dt: float):
        """(q00, q01, q11, a_y, a_z, q_my, q_mz) for dt, cached."""
        if self._cache[0] != dt:
            Q = process_noise(self.sigma_v, self.sigma_u, dt, self.q_form)
            Phi_p, Q_p = consider_transition(self.bias_model, dt)
            self._cache = (
                dt,
                (
                    float(Q[0, 0]),
                    float(Q[0, 1]),
                    float(Q[1, 1]),
                    float(Phi_p[2, 2]),
                    float(Phi_p[3, 3]),
                    float(Q_p[2, 2]),
                    float(Q_p[3, 3]),
                ),
                None,
            )
        return self._cache[1]

    def predict(self, u: float, dt: float) -> None:
        """x- = F x + G u;  Pa- = Phi_a Pa Phi_a^T + Q_a  (u [rad/s], dt [s])."""
        self._check_ready()
        if not (math.isfinite(dt) and dt > 0.0):
            raise ValueError(f'dt must be finite and > 0, got {dt!r}')
        if not math.isfinite(u):
            raise ValueError(f'u must be finite, got {u!r}')
        q00, q01, q11, ay, az, qy, qz = self._matrices(dt)
        self._theta += dt * (u - self._b)
        P = self._Pa
        r0, r1 = P[0], P[1]
        for j in range(6):  # Phi_a P: row 0 -= dt row 1
            r0[j] -= dt * r1[j]
        for row in P:  # (Phi_a P) Phi_a^T: col 0 -= dt col 1
            row[0] -= dt * row[1]
        r4, r5 = P[4], P[5]
        for j in range(6):  # Gauss-Markov rows/cols scaled by a
            r4[j] *= ay
            r5[j] *= az
        for row in P:
            row[4] *= ay
            row[5] *= az
        r0[0] += q00
        r0[1] += q01
        r1[0] += q01
        r1[1] += q11
        r4[4] += qy
        r5[5] += qz

    def update(self, z: float, R: float, hc=None) -> tuple[float, float]:
        """Schmidt update with tilt z [rad], variance R [rad^2].

        ``hc``: h_c (2,) [rad per m/s^2] at this measurement; None ->
        level_sensitivity(theta-).  Returns (nu [rad], S [rad^2]).
        """
        self._check_ready()
        if not math.isfinite(z):
            raise ValueError(f'z must be finite, got {z!r}')
        if not (math.isfinite(R) and R > 0.0):
            raise ValueError(f'R must be finite and > 0, got {R!r}')
        if hc is None:
            hc = level_sensitivity(self._theta, self.g)
        hy, hz = float(hc[0]), float(hc[1])
        P = self._Pa
        # M = Pa- H_a^T with H_a = [1, 0, hy, hz, hy, hz]
        M = [r[0] + hy * (r[2] + r[4]) + hz * (r[3] + r[5]) for r in P]
        S = M[0] + hy * (M[2] + M[4]) + hz * (M[3] + M[5]) + R
        k0, k1 = M[0] / S, M[1] / S  # K_p = 0 (Schmidt)
        nu = float(z) - self._theta
        self._theta += k0 * nu
        self._b += k1 * nu
        # Pa+ = Pa- - K M^T - M K^T + S K K^T: only rows/cols 0, 1 change
        K = (k0, k1)
        for i in (0, 1):
            ki = K[i]
            row = P[i]
            for j in range(6):
                kj = K[j] if j < 2 else 0.0
                row[j] -= ki * M[j] + M[i] * kj - S * ki * kj
        for j in range(2, 6):  # mirror the changed rows
            P[j][0], P[j][1] = P[0][j], P[1][j]
        P[1][0] = P[0][1] = 0.5 * (P[0][1] + P[1][0])
        if not self.is_spd():
            raise np.linalg.LinAlgError(f'Pxx lost positive definiteness: {self.P!r}')
        return nu, S

    def start(self, meas: TiltMeasurement, bias0: float, P0) -> None:
        """Protocol: ``initialize`` with h_c of the first tilt."""
        self.initialize(meas.theta, bias0, P0, self.sensor.sensitivity(meas.theta))

    def correct(self, meas: TiltMeasurement, f_y, f_z, var_y, var_z, rate, dt) -> tuple:
        """Protocol: ``update`` with the tilt at the stamp and h_c at the prediction."""
        z = self.sensor.at_stamp(meas.theta, rate, dt)
        nu, S = self.update(z, meas.R, self.sensor.sensitivity(self._theta))
        return nu, S, nu * nu / S

    def is_spd(self) -> bool:
        """True if Pxx is symmetric positive definite (Sylvester)."""
        P = self._Pa
        return bool(P[0][0] > 0.0 and P[0][0] * P[1][1] - P[0][1] ** 2 > 0.0)

    def _check_ready(self) -> None:
        if not self.initialized:
            raise RuntimeError('ConsiderTiltFilter.initialize() must be called first')
