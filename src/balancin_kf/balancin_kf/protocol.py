"""The tilt-filter protocol: what TiltEstimator needs of every filter kind.

The estimator owns the sample checks and the time line (estimator.py); a
filter owns its state and forms its own measurement from the specific force.
Per accepted sample at stamp t_k, after ``start`` on the first one::

    predict(u = gyro_x(t_k), dt = t_k - t_{k-1})        x-, P-
    correct(meas, f_y, f_z, var_y, var_z, rate, dt)     x+, P+ -> (nu, S, nis)

``meas`` is the sensor's tilt of (f_y, f_z) (``TiltSensor.measure``, already
checked for free fall); a filter may use it (z = ``sensor.at_stamp(meas.theta,
rate, dt)``, R = meas.R) or the force itself (the bias-aware EKF).  ``rate`` is
the bias-corrected rate of this sample [rad/s].  Frames: x = pivot axis, y
along the bar, z up at theta = 0 (REP-103); theta [rad] about +x.

Every kind publishes theta [rad], the gyro-x bias [rad/s] (a constant for a
filter that does not estimate it) and ``P``, the covariance of the errors of
its registered ``states`` (theta first, then the gyro bias when estimated):
the NEES runs over exactly those (kinds.py).

A kind writes its per-sample arithmetic once, as compiled steps on its state
arrays (balancin_common.jit), and may offer two optional methods built on them:
``step(u, dt, f_y, f_z)`` (predict, the tilt of (f_y, f_z), correct unless it
is LOW_NORM, in one call, returning the state after it as the properties give
it: what TiltEstimator uses per sample when there is no lever arm) and
``run_span(u, f_y, f_z, theta_M, R, dt, out)`` (the same steps looped in
compiled code over a run of regular samples: the batch path, batch.py).  A
kind without them runs through predict / correct, streaming, with the same
results.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Mapping, Optional, Protocol

import numpy as np

from balancin_common.validate import Range

from .noise import FilterNoise
from .tilt import TiltMeasurement, TiltSensor

#: the process-noise forms (kalman.process_noise)
Q_FORMS = ('exact', 'first_order')
NON_NEGATIVE = Range(0.0, None)
POSITIVE = Range(0.0, None, low_open=True)


class TiltFilter(Protocol):
    """One filter kind's state and steps (module docstring)."""

    #: the gyro bias is a state: P[1, 1] is its variance (the lever-arm removal uses it)
    estimates_bias: bool
    initialized: bool

    @property
    def theta(self) -> float:
        """Tilt estimate [rad]."""

    @property
    def bias(self) -> float:
        """Gyro-x bias estimate [rad/s]."""

    @property
    def P(self) -> np.ndarray:
        """Published covariance over the kind's states (copy), P[0, 0] the tilt's [rad^2]."""

    @property
    def accel_bias(self) -> Optional[tuple]:
        """(b_ay, b_az) [m/s^2] (a pair of floats) for a kind that estimates them, else None."""

    def reset(self) -> None:
        """Forget the state; ``start`` must be called again."""

    def start(self, meas: TiltMeasurement, bias0: float, P0: np.ndarray) -> None:
        """Initialise from the first sample's tilt: theta0 = meas.theta, gyro bias
        bias0 [rad/s], P0 the 2x2 prior of (theta, gyro bias)."""

    def predict(self, u: float, dt: float) -> None:
        """Time update with the gyro rate u [rad/s] held over dt [s] > 0."""

    def correct(self, meas: TiltMeasurement, f_y, f_z, var_y, var_z, rate, dt) -> tuple:
        """Measurement update; returns (nu, S, nis): the innovation, its covariance
        and nu^T S^-1 nu (arrays for a multi-dimensional innovation)."""

    def rate_estimate(self, u: float) -> float:
        """Bias-corrected rate u - b_hat [rad/s]."""

    # optional (module docstring):
    # def step(self, u, dt, f_y, f_z)
    #     -> (flags, error or None, nu, S, nis, theta, bias, P, accel_bias)
    # def run_span(self, u, f_y, f_z, theta_M, R, dt, out: dict of arrays) -> samples done


@dataclass(frozen=True)
class FilterSetup:
    """What a kind's factory gets: the noise of the sensor profile at the filter
    rate, the sensor's tilt measurement, the process-noise form and the kind's
    own options (kinds.Option names -> values; an option left out takes its
    default)."""

    noise: FilterNoise
    sensor: TiltSensor = field(default_factory=TiltSensor)
    q_form: str = 'exact'
    options: Mapping[str, Any] = field(default_factory=dict)


def check_noise(sigma_v, sigma_u, q_form: str) -> tuple[float, float]:
    """(sigma_v [rad/s/sqrt(Hz)], sigma_u [rad/s^2/sqrt(Hz)]) as floats, each finite
    and >= 0, and q_form one of Q_FORMS; ValueError naming the argument otherwise."""
    if q_form not in Q_FORMS:
        raise ValueError(f'q_form must be one of {Q_FORMS}, got {q_form!r}')
    sigma_v = NON_NEGATIVE.check('sigma_v', sigma_v, 'rad/s/sqrt(Hz)')
    return sigma_v, NON_NEGATIVE.check('sigma_u', sigma_u, 'rad/s^2/sqrt(Hz)')


def check_prior(theta0: float, bias0: float, P0) -> np.ndarray:
    """P0 of (theta, gyro bias) as a symmetric 2x2 array after checking theta0 [rad],
    bias0 [rad/s] (finite) and P0 (finite, symmetric, positive definite)."""
    P0 = np.array(P0, dtype=float).reshape(2, 2)
    if not (math.isfinite(theta0) and math.isfinite(bias0)):
        raise ValueError(f'theta0 (meas.theta) and bias0 must be finite, got {theta0!r}, {bias0!r}')
    if not np.all(np.isfinite(P0)):
        raise ValueError('P0 must be finite')
    if abs(P0[0, 1] - P0[1, 0]) > 1e-12 * max(1.0, abs(P0[0, 1])):
        raise ValueError('P0 must be symmetric')
    if not (P0[0, 0] > 0.0 and P0[0, 0] * P0[1, 1] - P0[0, 1] ** 2 > 0.0):
        raise ValueError('P0 must be positive definite')
    return 0.5 * (P0 + P0.T)


class FilterBase:
    """What every kind's class shares: the state views of a state array ``_x`` that
    starts with (theta, gyro bias) and the checks of the streaming steps."""

    estimates_bias = True
    accel_bias = None

    @property
    def x(self) -> np.ndarray:
        """State copy [theta rad, bias rad/s]."""
        return self._x[:2].copy()

    @property
    def theta(self) -> float:
        """Tilt estimate [rad]."""
        return self._x.item(0)

    @property
    def bias(self) -> float:
        """Gyro bias estimate [rad/s]."""
        return self._x.item(1)

    def rate_estimate(self, u: float) -> float:
        """Bias-corrected rate omega_hat = u - b_hat [rad/s]."""
        return float(u) - self.bias

    def _ready(self) -> None:
        """RuntimeError unless ``initialize`` / ``start`` came first."""
        if not self.initialized:
            raise RuntimeError(
                f'{type(self).__name__}: initialize() / start() must be called first'
            )

    def _check_predict(self, u: float, dt: float) -> None:
        """ValueError for dt <= 0 or a non-finite u [rad/s] or dt [s] (the estimator
        refuses those earlier: here it is a programming error)."""
        self._ready()
        if not (math.isfinite(dt) and dt > 0.0):
            raise ValueError(f'dt must be finite and > 0, got {dt!r}')
        if not math.isfinite(u):
            raise ValueError(f'u must be finite, got {u!r}')
