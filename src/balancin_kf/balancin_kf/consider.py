"""Course filter x = [theta, b] with the accelerometer bias as a Schmidt *consider* state.

Derivation and figures: docs/estimation.md sec. 1.  To first order in the bias
b_a = (b_y, b_z) [m/s^2] the accelerometer tilt is::

    theta_M = theta + h_c . b_a + eta_theta,   h_c = (f_z, -f_y) / |f|^2   [rad per m/s^2]

(asin: h_c = (1 / (g cos th), 0)).  Each axis bias is s + m (s constant, prior B^2;
m Gauss-Markov sigma_ba, tau_a), held in the covariance, never corrected::

    p = [s_y, s_z, m_y, m_z]      H_p = [h_y, h_z, h_y, h_z]      Pa = [[Pxx, Pxp], [Pxp^T, Ppp]]
    Phi_p = diag(1, 1, a_y, a_z), a = exp(-dt/tau_a)
    Q_p = diag(0, 0, sigma_ba^2 (1 - a^2), ...) (+ K_a^2 dt)      (tau_a = inf: a = 1, Q = sigma_ba^2 dt)
    Pa- = blkdiag(F, Phi_p) Pa blkdiag(F, Phi_p)^T + blkdiag(Q, Q_p)
    S = H_a Pa- H_a^T + R,  H_a = [1, 0, H_p],  K = [K_x; 0],  K_x = (Pa- H_a^T)[:2] / S
    Pa+ = Pa- - K M^T - M K^T + S K K^T,  M = Pa- H_a^T     (Joseph form, any gain)

The published P is Pxx, which includes the tilt error the filter cannot remove.
With Ppp = 0 and Q_p = 0 it is the plain course filter.
"""

from __future__ import annotations

import math

import numpy as np

from .kalman import TiltCore, gm_transition, tilt_constants, tilt_update
from .noise import STANDARD_GRAVITY, AccelBiasModel
from .protocol import check_noise, check_prior
from .tilt import TiltMeasurement, TiltSensor


def consider_prior(model: AccelBiasModel) -> np.ndarray:
    """Prior covariance Ppp of p = [s_y, s_z, m_y, m_z] [m^2/s^4]."""
    gm = [model.instability[i] ** 2 if math.isfinite(model.corr_time[i]) else 0.0 for i in (0, 1)]
    return np.diag([model.static[0] ** 2, model.static[1] ** 2, gm[0], gm[1]])


def consider_transition(model: AccelBiasModel, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """(Phi_p, Q_p) of p over dt [s] (module docstring; kalman.gm_transition)."""
    aq = [gm_transition(dt, model.corr_time[i], model.instability[i], model.random_walk[i])
          for i in (0, 1)]  # fmt: skip
    return np.diag([1.0, 1.0, aq[0][0], aq[1][0]]), np.diag([0.0, 0.0, aq[0][1], aq[1][1]])


def level_sensitivity(theta: float, g: float = STANDARD_GRAVITY) -> np.ndarray:
    """h_c = (cos th, -sin th) / g [rad per m/s^2] of atan2 at rest."""
    return np.array([math.cos(theta), -math.sin(theta)]) / g


def augmented_prior(P0, Ppp, hc0=None) -> np.ndarray:
    """Pa (6x6) from the 2x2 prior P0 of (theta, b) and the consider prior Ppp.

    ``hc0``: sensitivity h_c (2,) of the accelerometer tilt theta0 came from.
    Then theta0 = theta + H_p p + eta, so the error theta - theta0 =
    -(H_p p + eta) gives Pxp[0] = -H_p Ppp and Pxx[0, 0] += H_p Ppp H_p^T.
    None: theta0 independent of b_a.  (Errors are truth - estimate; the
    consider estimate is p_hat = 0.)
    """
    Pa = np.zeros((6, 6))
    Pa[:2, :2] = 0.5 * (P0 + P0.T)
    Pa[2:, 2:] = Ppp
    if hc0 is not None:
        hp = np.tile(np.asarray(hc0, dtype=float), 2)
        row = Ppp @ hp
        Pa[0, 2:] = Pa[2:, 0] = -row
        Pa[0, 0] += hp @ row
    return Pa


class ConsiderTiltFilter(TiltCore):
    """Two-state tilt filter (kalman.py equations) + Schmidt consider of b_a.

    Same public API as TiltKalmanFilter (predict, update, x, P, theta, bias,
    rate_estimate, initialize, reset, is_spd); ``P`` is the 2x2 Pxx including
    the considered error, ``P_aug`` the 6x6 augmented covariance.  Implements
    protocol.TiltFilter, with h_c from the sensor at the tilt estimate; the
    arithmetic is the tilt core's (kalman.tilt_predict, tilt_correct).
    """

    augmented = True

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
        self.sigma_v, self.sigma_u = check_noise(sigma_v, sigma_u, q_form)
        self.q_form = q_form
        self.sensor = sensor if sensor is not None else TiltSensor()
        self.bias_model, self.g = bias_model, self.sensor.g
        self._Ppp0 = consider_prior(bias_model)
        self._init_core(tilt_constants(self.sigma_v, self.sigma_u, q_form, self.sensor, bias_model))

    def initialize(self, theta0: float, bias0: float, P0, hc0=None) -> None:
        """x = [theta0, bias0], Pxx = P0, Ppp = prior, Pxp from ``hc0``
        (``augmented_prior``)."""
        P0 = check_prior(theta0, bias0, P0)
        self._set(float(theta0), float(bias0), augmented_prior(P0, self._Ppp0, hc0))

    @property
    def P_aug(self) -> np.ndarray:
        """Augmented covariance of [theta, b, s_y, s_z, m_y, m_z] (6x6)."""
        return self._P.copy()

    def update(self, z: float, R: float, hc=None) -> tuple[float, float]:
        """Schmidt update with tilt z [rad], variance R [rad^2].

        ``hc``: h_c (2,) [rad per m/s^2] at this measurement; None ->
        level_sensitivity(theta-).  Returns (nu [rad], S [rad^2]).
        """
        self._ready()
        if hc is None:
            hc = level_sensitivity(self.theta, self.g)
        code, nu, S = tilt_update(self._x, self._P, float(z), float(R), float(hc[0]),
                                  float(hc[1]), False, 0.0, 0.0, self._w)  # fmt: skip
        if code:
            raise self._error(code)
        return nu, S

    def start(self, meas: TiltMeasurement, bias0: float, P0) -> None:
        """Protocol: ``initialize`` with h_c of the first tilt."""
        self.initialize(meas.theta, bias0, P0, self.sensor.sensitivity(meas.theta))
