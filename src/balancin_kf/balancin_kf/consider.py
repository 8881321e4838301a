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

from .kalman import Q_FORMS, process_noise, transition
from .noise import STANDARD_GRAVITY, AccelBiasModel


def consider_prior(model: AccelBiasModel) -> np.ndarray:
    """Prior covariance Ppp of p = [s_y, s_z, m_y, m_z] [m^2/s^4]."""
    gm = [model.instability[i] ** 2 if math.isfinite(model.corr_time[i]) else 0.0
          for i in (0, 1)]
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
    the considered error, ``P_aug`` the 6x6 augmented covariance.
    """

    def __init__(self, sigma_v: float, sigma_u: float, bias_model: AccelBiasModel,
                 q_form: str = "exact", g: float = STANDARD_GRAVITY):
        """Args: sigma_v [rad/s/sqrt(Hz)], sigma_u [rad/s^2/sqrt(Hz)], the
        accelerometer AccelBiasModel, q_form (kalman.py), g [m/s^2]."""
        for name, val in (("sigma_v", sigma_v), ("sigma_u", sigma_u)):
            if not (math.isfinite(val) and val >= 0.0):
                raise ValueError(f"{name} must be finite and >= 0, got {val!r}")
        if q_form not in Q_FORMS:
            raise ValueError(f"q_form must be one of {Q_FORMS}, got {q_form!r}")
        self.sigma_v, self.sigma_u, self.q_form = float(sigma_v), float(sigma_u), q_form
        self.bias_model, self.g = bias_model, float(g)
        self._Ppp0 = consider_prior(bias_model)
        self._cache = (None, None, None)          # dt -> (Phi_a, Q_a)
        self.reset()

    def reset(self) -> None:
        """Forget the state; ``initialize`` must be called again."""
        self._x = np.zeros(2)
        self._Pa = np.eye(6)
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
            raise ValueError("theta0 and bias0 must be finite")
        if not (np.all(np.isfinite(P0)) and P0[0, 0] > 0
                and np.linalg.det(P0) > 0 and abs(P0[0, 1] - P0[1, 0]) <= 1e-12 * max(1.0, abs(P0[0, 1]))):
            raise ValueError("P0 must be finite, symmetric and positive definite")
        Pa = np.zeros((6, 6))
        Pa[:2, :2] = 0.5 * (P0 + P0.T)
        Pa[2:, 2:] = self._Ppp0
        if hc0 is not None:
            hp = np.tile(np.asarray(hc0, dtype=float), 2)
            row = self._Ppp0 @ hp
            Pa[0, 2:] = Pa[2:, 0] = -row
            Pa[0, 0] += hp @ row
        self._x = np.array([float(theta0), float(bias0)])
        self._Pa = Pa
        self.initialized = True

    @property
    def x(self) -> np.ndarray:
        """State copy [theta rad, bias rad/s]."""
        return self._x.copy()

    @property
    def P(self) -> np.ndarray:
        """Pxx (2x2) including the considered accelerometer-bias error."""
        return self._Pa[:2, :2].copy()

    @property
    def P_aug(self) -> np.ndarray:
        """Augmented covariance of [theta, b, s_y, s_z, m_y, m_z] (6x6)."""
        return self._Pa.copy()

    @property
    def theta(self) -> float:
        """Tilt estimate [rad]."""
        return float(self._x[0])

    @property
    def bias(self) -> float:
        """Gyro bias estimate [rad/s]."""
        return float(self._x[1])

    def rate_estimate(self, u: float) -> float:
        """Bias-corrected rate u - b_hat [rad/s]."""
        return float(u) - float(self._x[1])

    def _matrices(self, dt: float):
        if self._cache[0] != dt:
            Phi = np.zeros((6, 6))
            Q = np.zeros((6, 6))
            Phi[:2, :2] = transition(dt)
            Q[:2, :2] = process_noise(self.sigma_v, self.sigma_u, dt, self.q_form)
            Phi[2:, 2:], Q[2:, 2:] = consider_transition(self.bias_model, dt)
            self._cache = (dt, Phi, Q)
        return self._cache[1], self._cache[2]

    def predict(self, u: float, dt: float) -> None:
        """x- = F x + G u;  Pa- = Phi_a Pa Phi_a^T + Q_a  (u [rad/s], dt [s])."""
        self._check_ready()
        if not (math.isfinite(dt) and dt > 0.0):
            raise ValueError(f"dt must be finite and > 0, got {dt!r}")
        if not math.isfinite(u):
            raise ValueError(f"u must be finite, got {u!r}")
        Phi, Q = self._matrices(dt)
        self._x[0] += dt * (u - self._x[1])
        self._Pa = Phi @ self._Pa @ Phi.T + Q

    def update(self, z: float, R: float, hc=None) -> tuple[float, float]:
        """Schmidt update with tilt z [rad], variance R [rad^2].

        ``hc``: h_c (2,) [rad per m/s^2] at this measurement; None ->
        level_sensitivity(theta-).  Returns (nu [rad], S [rad^2]).
        """
        self._check_ready()
        if not math.isfinite(z):
            raise ValueError(f"z must be finite, got {z!r}")
        if not (math.isfinite(R) and R > 0.0):
            raise ValueError(f"R must be finite and > 0, got {R!r}")
        if hc is None:
            hc = level_sensitivity(self._x[0], self.g)
        h = np.zeros(6)
        h[0] = 1.0
        h[2:4] = hc
        h[4:6] = hc
        Pa = self._Pa
        M = Pa @ h                               # Pa- H_a^T
        S = float(h @ M) + R
        K = np.zeros(6)
        K[:2] = M[:2] / S                        # K_p = 0 (Schmidt)
        nu = float(z) - float(self._x[0])
        self._x += K[:2] * nu
        KM = np.outer(K, M)
        Pa = Pa - KM - KM.T + S * np.outer(K, K)
        self._Pa = 0.5 * (Pa + Pa.T)
        if not self.is_spd():
            raise np.linalg.LinAlgError(f"Pxx lost positive definiteness: {self.P!r}")
        return nu, S

    def is_spd(self) -> bool:
        """True if Pxx is symmetric positive definite (Sylvester)."""
        P = self._Pa
        return bool(P[0, 0] > 0.0 and P[0, 0] * P[1, 1] - P[0, 1] ** 2 > 0.0)

    def _check_ready(self) -> None:
        if not self.initialized:
            raise RuntimeError("ConsiderTiltFilter.initialize() must be called first")
