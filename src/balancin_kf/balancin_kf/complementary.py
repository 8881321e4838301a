"""First-order complementary filter with the same API as TiltKalmanFilter.

Blend of the integrated gyro (high-passed) and the accelerometer tilt
(low-passed), with time constant tau [s]::

    theta_k = a (theta_{k-1} + (u_k - b0) dt) + (1 - a) theta_M,k
    a       = tau / (tau + dt)

For small dt this is the discrete form of
theta_hat = tau s/(tau s + 1) * (omega_M/s) + 1/(tau s + 1) * theta_M, i.e. the
corner frequency is 1/tau [rad/s].  b0 is a fixed bias (calibration, default
0); the filter does not estimate bias.  Split into the KF-style steps:

    predict:  theta- = theta + (u - b0) dt,   dt accumulated since the update
    update:   theta  = theta- + (1 - a)(z - theta-),  a = tau/(tau + dt_acc)

so a skipped update followed by the next one blends with the whole elapsed
time, as if the two steps were one.

Constant gyro bias b (uncorrected): steady error e = a (e + b dt) -> e = b tau.

Default tau (``crossover_tau``): the corner where the tilt noise coming from
the gyro equals the tilt noise coming from the accelerometer.  Integrated gyro
noise has angle PSD sigma_v^2/w^2 + sigma_u^2/w^4 (angle random walk plus the
integrated bias walk); the accelerometer tilt is white with PSD sigma_n^2 dt.
Equating gives sigma_n^2 dt w^4 - sigma_v^2 w^2 - sigma_u^2 = 0:

    w_c^2 = [sigma_v^2 + sqrt(sigma_v^4 + 4 sigma_n^2 dt sigma_u^2)] / (2 sigma_n^2 dt)
    tau   = 1 / w_c

Reported covariance: a constant.  For the white-noise part of the model
(bias offset excluded: the CF cannot know it) the error obeys
e+ = a (e+ + n_g) + (1 - a) v with Var(n_g) = sigma_v^2 dt, Var(v) = sigma_n^2:

    var+ = [a^2 sigma_v^2 dt + (1 - a)^2 sigma_n^2] / (1 - a^2)
    var- = var+ + sigma_v^2 dt

P = diag(var+, var_b0) where var_b0 = P0[1, 1] is the (never reduced) prior
bias variance; S = var- + R, so NIS is consistent for white noise only.
"""

from __future__ import annotations

import math

import numpy as np


def crossover_tau(sigma_v: float, sigma_u: float, sigma_n: float, dt: float) -> float:
    """Time constant [s] at the gyro/accelerometer noise crossover (see module doc).

    Args: sigma_v [rad/s/sqrt(Hz)], sigma_u [rad/s^2/sqrt(Hz)], sigma_n [rad],
    dt [s].  Raises ValueError if sigma_n or dt <= 0 or the gyro is noiseless.
    """
    if not (sigma_n > 0.0 and dt > 0.0):
        raise ValueError('sigma_n and dt must be > 0')
    if not (sigma_v > 0.0 or sigma_u > 0.0):
        raise ValueError('noiseless gyro: no crossover, choose tau explicitly')
    an = sigma_n**2 * dt
    w2 = (sigma_v**2 + math.sqrt(sigma_v**4 + 4.0 * an * sigma_u**2)) / (2.0 * an)
    return 1.0 / math.sqrt(w2)


def steady_variance(tau: float, sigma_v: float, sigma_n: float, dt: float) -> tuple[float, float]:
    """(var+, var-) [rad^2] of the CF tilt error, white-noise part (module doc)."""
    a = tau / (tau + dt)
    qg = sigma_v**2 * dt
    var_plus = (a * a * qg + (1.0 - a) ** 2 * sigma_n**2) / (1.0 - a * a)
    return var_plus, var_plus + qg


class ComplementaryFilter:
    """Complementary tilt filter; drop-in for TiltKalmanFilter in the estimator."""

    def __init__(self, tau: float, var_plus: float = 0.0, var_minus: float | None = None):
        """Args: tau [s] (> 0); var_plus, var_minus: reported constant tilt
        variances after/before the update [rad^2] (see ``steady_variance``)."""
        if not (math.isfinite(tau) and tau > 0.0):
            raise ValueError(f'tau must be finite and > 0, got {tau!r}')
        if not (math.isfinite(var_plus) and var_plus >= 0.0):
            raise ValueError(f'var_plus must be finite and >= 0, got {var_plus!r}')
        self.tau = float(tau)
        self.var_plus = float(var_plus)
        self.var_minus = float(var_plus if var_minus is None else var_minus)
        self.reset()

    @classmethod
    def from_noise(
        cls, sigma_v: float, sigma_u: float, sigma_n: float, dt: float, tau: float | None = None
    ) -> 'ComplementaryFilter':
        """CF with tau = crossover_tau(...) unless given, and its steady variances."""
        if tau is None:
            tau = crossover_tau(sigma_v, sigma_u, sigma_n, dt)
        return cls(tau, *steady_variance(tau, sigma_v, sigma_n, dt))

    def reset(self) -> None:
        """Forget the state; ``initialize`` must be called again."""
        self._theta = 0.0
        self._b = 0.0
        self._var_b = 0.0
        self._dt_acc = 0.0
        self.initialized = False

    def initialize(self, theta0: float, bias0: float, P0) -> None:
        """theta0 [rad], fixed bias bias0 [rad/s]; only P0[1, 1] is kept."""
        P0 = np.asarray(P0, dtype=float).reshape(2, 2)
        if not (math.isfinite(theta0) and math.isfinite(bias0) and np.all(np.isfinite(P0))):
            raise ValueError('initial state and P0 must be finite')
        self._theta = float(theta0)
        self._b = float(bias0)
        self._var_b = float(P0[1, 1])
        self._dt_acc = 0.0
        self.initialized = True

    @property
    def x(self) -> np.ndarray:
        """State copy [theta rad, bias rad/s] (bias is the fixed b0)."""
        return np.array([self._theta, self._b])

    @property
    def P(self) -> np.ndarray:
        """Constant reported covariance diag(var+, var_b0)."""
        return np.array([[self.var_plus, 0.0], [0.0, self._var_b]])

    @property
    def theta(self) -> float:
        """Tilt estimate [rad]."""
        return self._theta

    @property
    def bias(self) -> float:
        """Fixed bias b0 [rad/s]."""
        return self._b

    def rate_estimate(self, u: float) -> float:
        """u - b0 [rad/s]."""
        return float(u) - self._b

    def predict(self, u: float, dt: float) -> None:
        """theta- = theta + (u - b0) dt; dt [s] > 0 (ValueError otherwise)."""
        if not self.initialized:
            raise RuntimeError('ComplementaryFilter.initialize() must be called first')
        if not (math.isfinite(dt) and dt > 0.0):
            raise ValueError(f'dt must be finite and > 0, got {dt!r}')
        if not math.isfinite(u):
            raise ValueError(f'u must be finite, got {u!r}')
        self._theta += (u - self._b) * dt
        self._dt_acc += dt

    def update(self, z: float, R: float) -> tuple[float, float]:
        """Blend with tilt z [rad]; returns (nu = z - theta- [rad], S = var- + R [rad^2])."""
        if not self.initialized:
            raise RuntimeError('ComplementaryFilter.initialize() must be called first')
        if not math.isfinite(z):
            raise ValueError(f'z must be finite, got {z!r}')
        if not (math.isfinite(R) and R > 0.0):
            raise ValueError(f'R must be finite and > 0, got {R!r}')
        nu = float(z) - self._theta
        one_minus_a = self._dt_acc / (self.tau + self._dt_acc)  # 1 - a
        self._theta += one_minus_a * nu
        self._dt_acc = 0.0
        return nu, self.var_minus + R
