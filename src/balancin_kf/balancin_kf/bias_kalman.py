"""Bias-aware tilt EKF: x = [theta, b_g, b_ay, b_az], u = omega_M, z = (f_y, f_z).

Process (the course model plus two accelerometer-bias states)::

    theta_dot = omega_M - b_g - eta_omega             (kalman.py)
    b_g_dot   = eta_alpha                              sigma_u (noise.py)
    b_a_dot   = eta_a,   E[eta_a eta_a'] = q_a delta   q_a = walk_density^2 (noise.py)

Discrete over dt: F = blkdiag([[1, -dt], [0, 1]], I_2), G = [dt, 0, 0, 0]^T,
Q = blkdiag(Q_course(dt), q_ay dt, q_az dt).  The in-run Gauss-Markov bias is
modelled as the random walk of the same short-term PSD 2 sigma_ba^2 / tau
(noise.py, as for the gyro); the turn-on bias is the prior,
P0(b_a) = B^2 + sigma_ba^2.

Measurement: the interval-mean specific force (simulation.py convention)
corresponds to the tilt at the interval midpoint, to O(alpha dt^2 / 12)::

    theta_m = theta - (u - b_g) dt / 2
    h(x)    = [g sin theta_m + b_ay,  g cos theta_m + b_az]
    H       = dh/dx = [[ g cos theta_m,  g cos theta_m dt/2, 1, 0],
                       [-g sin theta_m, -g sin theta_m dt/2, 0, 1]]
    R       = diag(var_y, var_z)                        [m^2/s^4]

(``midpoint=False``: theta_m = theta, for instantaneous samples.)  EKF update,
Joseph form::

    nu = z - h(x-),  S = H P- H^T + R,  K = P- H^T S^-1
    x+ = x- + K nu,  P+ = (I - K H) P- (I - K H)^T + K R K^T,  NIS = nu^T S^-1 nu ~ chi2(2)

Why the linearisation is benign: h is linear in the biases and the theta
prior is far tighter (< 1 deg) than the curvature scale of sin/cos (1 rad).

Observability (docs/estimation.md): at constant theta the two measurements
fix only g sin th + b_ay and g cos th + b_az, so the direction
d = (1, -g cos th, g sin th) of (theta, b_ay, b_az) is unobservable; a tilt
change to th' rotates d, and only the component of the bias along the change
(0, g sin th, g cos th) dth becomes observable.
"""

from __future__ import annotations

import math

import numpy as np

from .kalman import Q_FORMS, process_noise
from .noise import STANDARD_GRAVITY, AccelBiasModel

#: smallest accelerometer-bias prior variance [m^2/s^4] (keeps P0 definite
#: for a bias-free profile; (1 micro-g)^2 is far below any sensor's bias)
PRIOR_FLOOR = (1e-5) ** 2


def initial_covariance(
    R_theta: float, P_gyro_bias: float, bias_model: AccelBiasModel, hc0
) -> np.ndarray:
    """P0 (4x4) when theta0 is the accelerometer tilt of a biased sensor.

    theta0 = theta + h_c . b_a + eta, so the error theta - theta0 =
    -(h_c . b_a + eta) gives P_thth = R_theta + h_c Pa h_c^T and
    P_th,ba = -h_c Pa (errors are truth - estimate, b_a0 = 0) with Pa = diag(prior_var y, z), floored at PRIOR_FLOOR.
    P_gyro_bias [rad^2/s^2].
    """
    pa = np.maximum([bias_model.prior_var(0), bias_model.prior_var(1)], PRIOR_FLOOR)
    hc = np.asarray(hc0, dtype=float)
    P = np.zeros((4, 4))
    P[0, 0] = R_theta + float(hc @ (pa * hc))
    P[1, 1] = P_gyro_bias
    P[2, 2], P[3, 3] = pa
    P[0, 2:] = P[2:, 0] = -hc * pa
    return P


class BiasAwareTiltFilter:
    """EKF for [theta rad, b_g rad/s, b_ay m/s^2, b_az m/s^2] (module docstring).

    Public API as TiltKalmanFilter except ``update(f_y, f_z, var_y, var_z)``;
    ``P`` is 4x4 (P[0, 0] tilt, P[1, 1] gyro bias), ``accel_bias`` = x[2:].
    """

    def __init__(
        self,
        sigma_v: float,
        sigma_u: float,
        bias_model: AccelBiasModel,
        q_form: str = 'exact',
        g: float = STANDARD_GRAVITY,
        midpoint: bool = True,
    ):
        """Args: sigma_v [rad/s/sqrt(Hz)], sigma_u [rad/s^2/sqrt(Hz)], accelerometer
        AccelBiasModel, q_form (kalman.py), g [m/s^2], midpoint (see module)."""
        for name, val in (('sigma_v', sigma_v), ('sigma_u', sigma_u)):
            if not (math.isfinite(val) and val >= 0.0):
                raise ValueError(f'{name} must be finite and >= 0, got {val!r}')
        if q_form not in Q_FORMS:
            raise ValueError(f'q_form must be one of {Q_FORMS}, got {q_form!r}')
        self.sigma_v, self.sigma_u, self.q_form = float(sigma_v), float(sigma_u), q_form
        self.bias_model, self.g, self.midpoint = bias_model, float(g), bool(midpoint)
        self._qa = np.array([bias_model.walk_density(0) ** 2, bias_model.walk_density(1) ** 2])
        self._cache = (None, None)
        self.reset()

    # Internally x and P (4x4 list of lists) are Python floats and the
    # sparse F and H are written out (~10x faster than numpy at this size);
    # test_bias_kalman.py checks the result against a dense generic EKF.
    def reset(self) -> None:
        """Forget the state; ``initialize`` must be called again."""
        self._x = [0.0, 0.0, 0.0, 0.0]
        self._P = [[float(i == j) for j in range(4)] for i in range(4)]
        self._half_rate = 0.0  # (u - b_g) dt / 2 of the last prediction [rad]
        self._half_dt = 0.0
        self.nis = 0.0  # NIS of the last update (2 dof)
        self.initialized = False

    def initialize(self, theta0: float, bias0: float, P0, accel_bias0=(0.0, 0.0)) -> None:
        """x = [theta0, bias0, *accel_bias0], P = P0 (4x4 SPD, e.g. initial_covariance)."""
        P0 = np.array(P0, dtype=float).reshape(4, 4)
        x0 = np.array([theta0, bias0, *accel_bias0], dtype=float)
        if not np.all(np.isfinite(x0)) or not np.all(np.isfinite(P0)):
            raise ValueError('initial state and P0 must be finite')
        if not np.allclose(P0, P0.T, rtol=0, atol=1e-15 * max(1.0, np.abs(P0).max())):
            raise ValueError('P0 must be symmetric')
        np.linalg.cholesky(P0)  # LinAlgError if not positive definite
        self._x = [float(v) for v in x0]
        self._P = (0.5 * (P0 + P0.T)).tolist()
        self._half_rate = self._half_dt = 0.0
        self.initialized = True

    # ------------------------------------------------------------------ state
    @property
    def x(self) -> np.ndarray:
        """State copy [theta, b_g, b_ay, b_az]."""
        return np.array(self._x)

    @property
    def P(self) -> np.ndarray:
        """Covariance copy (4x4)."""
        return np.array(self._P)

    @property
    def theta(self) -> float:
        """Tilt estimate [rad]."""
        return self._x[0]

    @property
    def bias(self) -> float:
        """Gyro bias estimate [rad/s]."""
        return self._x[1]

    @property
    def accel_bias(self) -> np.ndarray:
        """Accelerometer bias estimate (b_ay, b_az) [m/s^2]."""
        return np.array(self._x[2:])

    def rate_estimate(self, u: float) -> float:
        """Bias-corrected rate u - b_g [rad/s]."""
        return float(u) - self._x[1]

    # ------------------------------------------------------------------- steps
    def _matrices(self, dt: float):
        """(q00, q01, q11, q_ay dt, q_az dt) for dt, cached."""
        if self._cache[0] != dt:
            Q = process_noise(self.sigma_v, self.sigma_u, dt, self.q_form)
            self._cache = (
                dt,
                (
                    float(Q[0, 0]),
                    float(Q[0, 1]),
                    float(Q[1, 1]),
                    float(self._qa[0] * dt),
                    float(self._qa[1] * dt),
                ),
            )
        return self._cache[1]

    def predict(self, u: float, dt: float) -> None:
        """x- = F x + G u, P- = F P F^T + Q (u [rad/s] mean over dt [s])."""
        self._check_ready()
        if not (math.isfinite(dt) and dt > 0.0):
            raise ValueError(f'dt must be finite and > 0, got {dt!r}')
        if not math.isfinite(u):
            raise ValueError(f'u must be finite, got {u!r}')
        q00, q01, q11, qy, qz = self._matrices(dt)
        x = self._x
        rate = u - x[1]
        x[0] += dt * rate
        P = self._P
        r0, r1 = P[0], P[1]
        for j in range(4):  # F P: row 0 -= dt row 1
            r0[j] -= dt * r1[j]
        for row in P:  # (F P) F^T: col 0 -= dt col 1
            row[0] -= dt * row[1]
        r0[0] += q00
        r0[1] += q01
        r1[0] += q01
        r1[1] += q11
        P[2][2] += qy
        P[3][3] += qz
        if self.midpoint:
            self._half_rate, self._half_dt = 0.5 * dt * rate, 0.5 * dt

    def predicted_measurement(self) -> tuple[np.ndarray, np.ndarray]:
        """(h(x-) (2,) [m/s^2], H (2x4)) at the current state."""
        h, H = self._h_and_H()
        return np.array(h), np.array(H)

    def _h_and_H(self):
        g, x = self.g, self._x
        th_m = x[0] - self._half_rate
        s, c = math.sin(th_m), math.cos(th_m)
        hd = self._half_dt
        return (
            (g * s + x[2], g * c + x[3]),
            ((g * c, g * c * hd, 1.0, 0.0), (-g * s, -g * s * hd, 0.0, 1.0)),
        )

    def update(self, f_y: float, f_z: float, var_y: float, var_z: float):
        """EKF update with specific force (f_y, f_z) [m/s^2], variances [m^2/s^4].

        Returns (nu (2,) [m/s^2], S (2x2)); ``self.nis`` = nu^T S^-1 nu (2 dof).
        Covariance: P+ = P- - K M^T - M K^T + K S K^T with M = P- H^T (the
        Joseph form expanded; valid for any gain K).
        """
        self._check_ready()
        if not (math.isfinite(f_y) and math.isfinite(f_z)):
            raise ValueError('f_y, f_z must be finite')
        if not (var_y > 0.0 and var_z > 0.0 and math.isfinite(var_y + var_z)):
            raise ValueError(f'var_y, var_z must be finite and > 0, got {var_y!r}, {var_z!r}')
        (h1, h2), (H1, H2) = self._h_and_H()
        P = self._P
        # M = P H^T, columns m1 = P H1, m2 = P H2 (H1 has entries 0, 1, 2; H2 0, 1, 3)
        m1 = [r[0] * H1[0] + r[1] * H1[1] + r[2] for r in P]
        m2 = [r[0] * H2[0] + r[1] * H2[1] + r[3] for r in P]
        s11 = H1[0] * m1[0] + H1[1] * m1[1] + m1[2] + var_y
        s12 = H1[0] * m2[0] + H1[1] * m2[1] + m2[2]
        s22 = H2[0] * m2[0] + H2[1] * m2[1] + m2[3] + var_z
        det = s11 * s22 - s12 * s12
        if not det > 0.0:
            raise np.linalg.LinAlgError(f'innovation covariance not positive definite: det {det!r}')
        i11, i12, i22 = s22 / det, -s12 / det, s11 / det
        k1 = [a * i11 + b * i12 for a, b in zip(m1, m2)]  # K = M S^-1
        k2 = [a * i12 + b * i22 for a, b in zip(m1, m2)]
        n1, n2 = float(f_y) - h1, float(f_z) - h2
        x = self._x
        for i in range(4):
            x[i] += k1[i] * n1 + k2[i] * n2
        for i in range(4):
            row = P[i]
            a1, a2, b1, b2 = k1[i], k2[i], m1[i], m2[i]
            # (K S)_i = (a1 s11 + a2 s12, a1 s12 + a2 s22)
            c1, c2 = a1 * s11 + a2 * s12, a1 * s12 + a2 * s22
            for j in range(i, 4):
                v = (
                    row[j]
                    - (a1 * m1[j] + a2 * m2[j])
                    - (b1 * k1[j] + b2 * k2[j])
                    + (c1 * k1[j] + c2 * k2[j])
                )
                row[j] = v
                P[j][i] = v
        self.nis = n1 * (i11 * n1 + i12 * n2) + n2 * (i12 * n1 + i22 * n2)
        if not (P[0][0] > 0.0 and P[1][1] >= 0.0 and P[2][2] >= 0.0 and P[3][3] >= 0.0):
            raise np.linalg.LinAlgError(f'P lost positive definiteness: {self.P!r}')
        return np.array([n1, n2]), np.array([[s11, s12], [s12, s22]])

    def is_spd(self) -> bool:
        """True if P is positive definite (Cholesky)."""
        try:
            np.linalg.cholesky(np.array(self._P))
        except np.linalg.LinAlgError:
            return False
        return True

    def _check_ready(self) -> None:
        if not self.initialized:
            raise RuntimeError('BiasAwareTiltFilter.initialize() must be called first')
