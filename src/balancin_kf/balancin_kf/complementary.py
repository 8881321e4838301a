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

Reported covariance.  White-noise part (the error the blend itself leaves):
e+ = a (e+ + n_g) + (1 - a) v with Var(n_g) = sigma_v^2 dt, Var(v) = sigma_n^2:

    var+ = [a^2 sigma_v^2 dt + (1 - a)^2 sigma_n^2] / (1 - a^2)
    var- = var+ + sigma_v^2 dt

With ``offsets`` (a BiasOffsets, the default of TiltEstimator): the biases
the CF never removes, *considered* as in consider.py.  Over the filter's
memory tau both are constants, so they pass to the error unfiltered:
a gyro offset db = b - b0 gives e = db tau (above), an accelerometer bias
b_a shifts the measured tilt by h_c . b_a (h_c of consider.py), which the
low-pass passes whole.  db and b_a are independent and zero-mean a priori::

    V_g(t)  = Var[db](t) = gyro_var + gyro_walk t          (t since initialise)
    V_a(t)  = diag(accel_var + accel_walk t)
    P_thth  = var+ + tau^2 V_g(t) + h_c(theta)^T V_a(t) h_c(theta)
    P_bb    = V_g(t)
    S       = var- + R + (tau + dt)^2 V_g(t)

(the accelerometer term cancels in nu = z - theta-, the gyro term does not).
Without offsets: P = diag(var+, P0[1, 1]) and S = var- + R (white noise only).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Optional

import numpy as np

from balancin_common.constants import STANDARD_GRAVITY

from .tilt import TiltMeasurement, TiltSensor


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


@dataclass(frozen=True)
class BiasOffsets:
    """Biases the CF cannot remove, as variances (module docstring).

    gyro_var: Var[b - b0] at turn-on [rad^2/s^2] (None: P0[1, 1] of initialize);
    gyro_walk: its growth rate [rad^2/s^3]; accel_var, accel_walk: the same
    for (b_ay, b_az) [m^2/s^4], [m^2/s^5]; measurement: "atan2" or "asin";
    g [m/s^2].
    """

    gyro_var: Optional[float] = None
    gyro_walk: float = 0.0
    accel_var: tuple = (0.0, 0.0)
    accel_walk: tuple = (0.0, 0.0)
    measurement: str = 'atan2'
    g: float = STANDARD_GRAVITY

    def accel_tilt_var(self, theta, elapsed):
        """h_c(theta)^T V_a(t) h_c(theta) [rad^2]; theta [rad] and elapsed [s]
        scalars or arrays (h_c at the estimate, as consider.py)."""
        vy = self.accel_var[0] + self.accel_walk[0] * elapsed
        vz = self.accel_var[1] + self.accel_walk[1] * elapsed
        if self.measurement == 'asin':
            c = np.maximum(np.cos(theta), 0.05) * self.g
            return vy / (c * c)
        s, c = np.sin(theta) / self.g, np.cos(theta) / self.g
        return c * c * vy + s * s * vz


class ComplementaryFilter:
    """Complementary tilt filter (protocol.TiltFilter); its gyro bias is the fixed b0."""

    estimates_bias = False
    accel_bias = None

    def __init__(
        self,
        tau: float,
        var_plus: float = 0.0,
        var_minus: float | None = None,
        offsets: Optional[BiasOffsets] = None,
        sensor: Optional[TiltSensor] = None,
    ):
        """Args: tau [s] (> 0); var_plus, var_minus: white-noise tilt variances
        after/before the update [rad^2] (see ``steady_variance``); offsets:
        the biases to consider in P and S (None: white noise only); sensor:
        the tilt measurement ``correct`` forms (default TiltSensor())."""
        if not (math.isfinite(tau) and tau > 0.0):
            raise ValueError(f'tau must be finite and > 0, got {tau!r}')
        if not (math.isfinite(var_plus) and var_plus >= 0.0):
            raise ValueError(f'var_plus must be finite and >= 0, got {var_plus!r}')
        self.tau = float(tau)
        self.var_plus = float(var_plus)
        self.var_minus = float(var_plus if var_minus is None else var_minus)
        self.offsets = offsets
        self.sensor = sensor if sensor is not None else TiltSensor()
        self.reset()

    @classmethod
    def from_noise(
        cls,
        sigma_v: float,
        sigma_u: float,
        sigma_n: float,
        dt: float,
        tau: float | None = None,
        offsets: Optional[BiasOffsets] = None,
        sensor: Optional[TiltSensor] = None,
    ) -> 'ComplementaryFilter':
        """CF with tau = crossover_tau(...) unless given, and its steady variances."""
        if tau is None:
            tau = crossover_tau(sigma_v, sigma_u, sigma_n, dt)
        var = steady_variance(tau, sigma_v, sigma_n, dt)
        return cls(tau, *var, offsets=offsets, sensor=sensor)

    def reset(self) -> None:
        """Forget the state; ``initialize`` must be called again."""
        self._theta = 0.0
        self._b = 0.0
        self._var_b = 0.0
        self._dt_acc = 0.0
        self._elapsed = 0.0  # [s] since initialize: the random-walk growth of V_g, V_a
        self.initialized = False

    def initialize(self, theta0: float, bias0: float, P0) -> None:
        """theta0 [rad], fixed bias bias0 [rad/s]; only P0[1, 1] is kept (V_g at
        turn-on unless offsets.gyro_var is set)."""
        P0 = np.asarray(P0, dtype=float).reshape(2, 2)
        if not (math.isfinite(theta0) and math.isfinite(bias0) and np.all(np.isfinite(P0))):
            raise ValueError('initial state and P0 must be finite')
        self._theta = float(theta0)
        self._b = float(bias0)
        o = self.offsets
        self._var_b = float(P0[1, 1] if o is None or o.gyro_var is None else o.gyro_var)
        self._dt_acc = 0.0
        self._elapsed = 0.0
        self.initialized = True

    def start(self, meas: TiltMeasurement, bias0: float, P0) -> None:
        """Protocol: theta0 = meas.theta, fixed bias bias0."""
        self.initialize(meas.theta, bias0, P0)

    def correct(self, meas: TiltMeasurement, f_y, f_z, var_y, var_z, rate, dt) -> tuple:
        """Protocol: ``update`` with the tilt at the stamp."""
        nu, S = self.update(self.sensor.at_stamp(meas.theta, rate, dt), meas.R)
        return nu, S, nu * nu / S

    def gyro_offset_var(self, elapsed):
        """V_g(t) = Var[b - b0] [rad^2/s^2] at elapsed [s] since initialize."""
        walk = 0.0 if self.offsets is None else self.offsets.gyro_walk
        return self._var_b + walk * elapsed

    def tilt_var(self, theta, elapsed):
        """P_thth [rad^2] at tilt estimate theta [rad] and elapsed [s] (arrays too)."""
        if self.offsets is None:
            return self.var_plus + 0.0 * elapsed
        vg = self.gyro_offset_var(elapsed)
        return (
            self.var_plus + self.tau * self.tau * vg + self.offsets.accel_tilt_var(theta, elapsed)
        )

    def innovation_var(self, R, dt, elapsed):
        """S = var- + R (+ (tau + dt)^2 V_g(t) with offsets) [rad^2]."""
        if self.offsets is None:
            return self.var_minus + R
        k = self.tau + dt
        return self.var_minus + R + k * k * self.gyro_offset_var(elapsed)

    @property
    def x(self) -> np.ndarray:
        """State copy [theta rad, bias rad/s] (bias is the fixed b0)."""
        return np.array([self._theta, self._b])

    @property
    def P(self) -> np.ndarray:
        """Reported covariance diag(P_thth, P_bb) (module docstring)."""
        t = self._elapsed
        pbb = self.gyro_offset_var(t) if self.offsets is not None else self._var_b
        return np.array([[float(self.tilt_var(self._theta, t)), 0.0], [0.0, pbb]])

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
        self._elapsed += dt

    def update(self, z: float, R: float) -> tuple[float, float]:
        """Blend with tilt z [rad]; returns (nu = z - theta- [rad], S [rad^2], module doc)."""
        if not self.initialized:
            raise RuntimeError('ComplementaryFilter.initialize() must be called first')
        if not math.isfinite(z):
            raise ValueError(f'z must be finite, got {z!r}')
        if not (math.isfinite(R) and R > 0.0):
            raise ValueError(f'R must be finite and > 0, got {R!r}')
        nu = float(z) - self._theta
        dt = self._dt_acc
        one_minus_a = dt / (self.tau + dt)  # 1 - a
        self._theta += one_minus_a * nu
        self._dt_acc = 0.0
        return nu, float(self.innovation_var(R, dt, self._elapsed))
