"""Two-state tilt Kalman filter: x = [theta, b_omega]^T, u = omega_M, z = theta_M.

Continuous model (Farrenkopf error model of a rate-integrating gyro)::

    theta_dot = omega_T = omega_M - b - eta_omega
    b_dot     = eta_alpha
    theta_M   = theta + eta_theta

    E[eta_omega(t) eta_omega(s)] = sigma_v^2 delta(t - s)   sigma_v [rad/s/sqrt(Hz)]
    E[eta_alpha(t) eta_alpha(s)] = sigma_u^2 delta(t - s)   sigma_u [rad/s^2/sqrt(Hz)]

Discrete model over one step of length dt, gyro held constant over the step::

    x_{k+1} = F x_k + G u_k + L w_k        z_k = H x_k + v_k

    F = [[1, -dt],      G = [[dt],     H = [[1, 0]]
         [0,   1]]           [ 0]]

    L = [[-dt,  0],     w_k = [eta_omega_k, eta_alpha_k]^T
         [  0, dt]]

``w_k`` are the per-sample noises: the white processes averaged over the step,
so Var(eta_omega_k) = sigma_v^2/dt [rad^2/s^2] and Var(eta_alpha_k) =
sigma_u^2/dt [rad^2/s^4].  The minus sign in L[0, 0] is the sign of the rate
noise in theta_dot = omega_M - b - eta_omega.

Process noise Q (``q_form``):

* ``"exact"`` (default): Q = int_0^dt e^{A s} L_c Qc L_c^T e^{A^T s} ds with
  A = [[0, -1], [0, 0]], L_c = diag(-1, 1), Qc = diag(sigma_v^2, sigma_u^2)::

      Q = [[sigma_v^2 dt + sigma_u^2 dt^3/3, -sigma_u^2 dt^2/2],
           [-sigma_u^2 dt^2/2,               sigma_u^2 dt     ]]

* ``"first_order"``: Q = L diag(sigma_v^2/dt, sigma_u^2/dt) L^T
  = diag(sigma_v^2 dt, sigma_u^2 dt): drops the dt^3 and the cross term (the
  bias walk *during* the step), i.e. it is Euler-discretised.

Measurement noise R = sigma_theta^2 [rad^2] is given per update because the
accelerometer tilt variance depends on the measured specific force.

This is the course filter as posed.  Its z = theta_M also carries the
accelerometer-bias term (cos th b_y - sin th b_z)/g, which x cannot
represent: consider.py keeps these equations and adds that term to P as a
Schmidt consider state (the TiltEstimator default); bias_kalman.py estimates
it.  See docs/estimation.md.
"""

from __future__ import annotations

import math

import numpy as np

from .tilt import TiltMeasurement, TiltSensor

Q_FORMS = ('exact', 'first_order')


def transition(dt: float) -> np.ndarray:
    """State transition F(dt) = [[1, -dt], [0, 1]] (dt in s)."""
    return np.array([[1.0, -dt], [0.0, 1.0]])


def input_matrix(dt: float) -> np.ndarray:
    """Input matrix G(dt) = [dt, 0]^T: theta gains u*dt [rad per rad/s]."""
    return np.array([dt, 0.0])


def noise_matrix(dt: float) -> np.ndarray:
    """Noise input L(dt) = [[-dt, 0], [0, dt]] for w = [eta_omega_k, eta_alpha_k]."""
    return np.array([[-dt, 0.0], [0.0, dt]])


def process_noise(sigma_v: float, sigma_u: float, dt: float, q_form: str = 'exact') -> np.ndarray:
    """Discrete process-noise covariance Q(dt) [[rad^2, rad^2/s], [., rad^2/s^2]].

    Args:
        sigma_v: gyro white-noise density [rad/s/sqrt(Hz)].
        sigma_u: bias random-walk density [rad/s^2/sqrt(Hz)].
        dt: step [s].
        q_form: "exact" (Van Loan integral) or "first_order" (L W L^T).
    """
    qv, qu = sigma_v**2, sigma_u**2
    if q_form == 'exact':
        return np.array(
            [[qv * dt + qu * dt**3 / 3.0, -qu * dt**2 / 2.0], [-qu * dt**2 / 2.0, qu * dt]]
        )
    if q_form == 'first_order':
        L = noise_matrix(dt)
        W = np.diag([qv / dt, qu / dt])  # per-sample variances of w_k
        return L @ W @ L.T
    raise ValueError(f'q_form must be one of {Q_FORMS}, got {q_form!r}')


class TiltKalmanFilter:
    """Linear KF for tilt theta [rad] and gyro bias b [rad/s].

    The caller supplies dt from message stamps; the filter never reads a clock.
    Implements protocol.TiltFilter (``start``, ``correct``).
    """

    estimates_bias = True
    accel_bias = None

    def __init__(
        self,
        sigma_v: float,
        sigma_u: float,
        q_form: str = 'exact',
        sensor: TiltSensor | None = None,
    ):
        """Args: sigma_v [rad/s/sqrt(Hz)], sigma_u [rad/s^2/sqrt(Hz)], q_form,
        sensor: the tilt measurement ``correct`` forms (default TiltSensor())."""
        for name, val in (('sigma_v', sigma_v), ('sigma_u', sigma_u)):
            if not (math.isfinite(val) and val >= 0.0):
                raise ValueError(f'{name} must be finite and >= 0, got {val!r}')
        if q_form not in Q_FORMS:
            raise ValueError(f'q_form must be one of {Q_FORMS}, got {q_form!r}')
        self.sigma_v = float(sigma_v)
        self.sigma_u = float(sigma_u)
        self.q_form = q_form
        self.sensor = sensor if sensor is not None else TiltSensor()
        self.reset()

    # ------------------------------------------------------------------ state
    # Internally x = (theta, b) and P = [[p00, p01], [p01, p11]] are plain
    # floats: the 2x2 algebra written out is ~10x faster than numpy on tiny
    # arrays.  The matrix equations are in the docstrings; the scalar
    # expansions are checked against them in test_kalman.py.
    def reset(self) -> None:
        """Forget the state; ``initialize`` must be called again."""
        self._theta = 0.0
        self._b = 0.0
        self._p00, self._p01, self._p11 = 1.0, 0.0, 1.0
        self.initialized = False

    def initialize(self, theta0: float, bias0: float, P0) -> None:
        """Set x = [theta0 rad, bias0 rad/s] and P = P0 (2x2 SPD)."""
        P0 = np.array(P0, dtype=float).reshape(2, 2)
        if not (math.isfinite(theta0) and math.isfinite(bias0)):
            raise ValueError('theta0 and bias0 must be finite')
        _require_spd(P0, 'P0')
        self._theta = float(theta0)
        self._b = float(bias0)
        self._p00 = float(P0[0, 0])
        self._p01 = 0.5 * float(P0[0, 1] + P0[1, 0])
        self._p11 = float(P0[1, 1])
        self.initialized = True

    @property
    def x(self) -> np.ndarray:
        """State copy [theta rad, bias rad/s]."""
        return np.array([self._theta, self._b])

    @property
    def P(self) -> np.ndarray:
        """Covariance copy (2x2, exactly symmetric)."""
        return np.array([[self._p00, self._p01], [self._p01, self._p11]])

    @property
    def theta(self) -> float:
        """Tilt estimate [rad]."""
        return self._theta

    @property
    def bias(self) -> float:
        """Gyro bias estimate [rad/s]."""
        return self._b

    def rate_estimate(self, u: float) -> float:
        """Bias-corrected rate omega_hat = u - b_hat [rad/s]."""
        return float(u) - self._b

    # ------------------------------------------------------------------- steps
    def predict(self, u: float, dt: float) -> None:
        """Time update with gyro rate u [rad/s] held over dt [s].

            x- = F x+ + G u   ->  theta- = theta+ + dt (u - b+),  b- = b+
            P- = F P+ F^T + Q(dt)

        Raises ValueError for dt <= 0 or non-finite u/dt (the wrapper rejects
        those earlier; here it is a programming error).
        """
        self._check_ready()
        if not (math.isfinite(dt) and dt > 0.0):
            raise ValueError(f'dt must be finite and > 0, got {dt!r}')
        if not math.isfinite(u):
            raise ValueError(f'u must be finite, got {u!r}')
        self._theta += dt * (u - self._b)
        qv, qu = self.sigma_v**2, self.sigma_u**2
        if self.q_form == 'exact':
            q00 = qv * dt + qu * dt**3 / 3.0
            q01 = -0.5 * qu * dt**2
        else:  # first_order: L diag(sigma_v^2/dt, sigma_u^2/dt) L^T
            q00 = qv * dt
            q01 = 0.0
        q11 = qu * dt
        p00, p01, p11 = self._p00, self._p01, self._p11
        # F P F^T with F = [[1, -dt], [0, 1]]
        self._p00 = p00 - 2.0 * dt * p01 + dt * dt * p11 + q00
        self._p01 = p01 - dt * p11 + q01
        self._p11 = p11 + q11

    def update(self, z: float, R: float) -> tuple[float, float]:
        """Measurement update with tilt z [rad], variance R [rad^2].

            nu = z - H x-              S = H P- H^T + R
            K  = P- H^T / S
            x+ = x- + K nu
            P+ = (I - K H) P- (I - K H)^T + K R K^T     (Joseph form)

        Returns (nu [rad], S [rad^2]); NIS = nu^2 / S.
        Raises ValueError on non-finite z or R <= 0, and
        numpy.linalg.LinAlgError if P is no longer SPD afterwards.
        """
        self._check_ready()
        if not math.isfinite(z):
            raise ValueError(f'z must be finite, got {z!r}')
        if not (math.isfinite(R) and R > 0.0):
            raise ValueError(f'R must be finite and > 0, got {R!r}')
        p00, p01, p11 = self._p00, self._p01, self._p11
        nu = float(z) - self._theta
        S = p00 + R
        k0, k1 = p00 / S, p01 / S
        self._theta += k0 * nu
        self._b += k1 * nu
        # Joseph form with I - K H = [[1 - k0, 0], [-k1, 1]], expanded:
        a = 1.0 - k0
        self._p00 = a * a * p00 + R * k0 * k0
        self._p01 = a * (p01 - k1 * p00) + R * k0 * k1
        self._p11 = p11 - 2.0 * k1 * p01 + k1 * k1 * p00 + R * k1 * k1
        if not self.is_spd():
            # Joseph form is a sum of PSD terms, so this only fires on
            # overflow/NaN or a covariance already at machine precision.
            raise np.linalg.LinAlgError(f'P lost positive definiteness: {self.P!r}')
        return nu, S

    def start(self, meas: TiltMeasurement, bias0: float, P0) -> None:
        """Protocol: x = [meas.theta, bias0], P = P0."""
        self.initialize(meas.theta, bias0, P0)

    def correct(self, meas: TiltMeasurement, f_y, f_z, var_y, var_z, rate, dt) -> tuple:
        """Protocol: ``update`` with z = the tilt at the stamp, R = meas.R."""
        nu, S = self.update(self.sensor.at_stamp(meas.theta, rate, dt), meas.R)
        return nu, S, nu * nu / S

    def is_spd(self) -> bool:
        """True if P is symmetric positive definite (Sylvester criterion)."""
        return bool(self._p00 > 0.0 and self._p00 * self._p11 - self._p01**2 > 0.0)

    def _check_ready(self) -> None:
        if not self.initialized:
            raise RuntimeError('TiltKalmanFilter.initialize() must be called first')


def _require_spd(P: np.ndarray, name: str) -> None:
    if not np.all(np.isfinite(P)):
        raise ValueError(f'{name} must be finite')
    if abs(P[0, 1] - P[1, 0]) > 1e-12 * max(1.0, abs(P[0, 1])):
        raise ValueError(f'{name} must be symmetric')
    if not (P[0, 0] > 0.0 and P[0, 0] * P[1, 1] - P[0, 1] ** 2 > 0.0):
        raise ValueError(f'{name} must be positive definite')
