"""IMU catalog profile -> filter noise parameters (the single source of truth).

Reads a ``balancin_imu.catalog.SensorProfile`` by attribute name only, so any
object with the same attributes works; fields are SI, a scalar or 3 per-axis
values (x = pivot axis, y = along the bar, z = up).  Why each term: docs/kalman-filter.md
("Catalog to Q and R").  Gyro on ``axis`` (default x), accelerometer on y and z::

    sigma_v   = N_g                                               [rad/s/sqrt(Hz)]
    sigma_u^2 = q*: the equivalent walk, E[NEES] = 2 (equivalent_walk.py), below the
                short-term match q0 = K^2 + 2 sigma_b^2 / tau       (tau finite)
    sigma_u^2 = K^2 + sigma_b^2                                   (tau = inf)  [rad^2/s^3]
    sigma_a   = mean(N_a,y, N_a,z) / sqrt(dt)                     [m/s^2]

Accelerometer bias (y, z), :class:`AccelBiasModel`, for consider.py and
bias_kalman.py: b_a = b_s + b_gm, b_s constant (prior B^2), b_gm Gauss-Markov::

    prior variance = B^2 + sigma_ba^2 (tau_a finite; 0 for tau_a = inf)
    walk density   = sqrt(K_a^2 + 2 sigma_ba^2 / tau_a)   (bias_walk_density)
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Optional

import numpy as np

from balancin_common.constants import STANDARD_GRAVITY

from .equivalent_walk import equivalent_walk_density


@dataclass(frozen=True)
class AccelBiasModel:
    """Accelerometer bias model on the y (index 0) and z (index 1) axes, SI.

    static: turn-on bias B, 1 sigma [m/s^2]; instability: Gauss-Markov sigma
    [m/s^2] (a random-walk intensity [m/s^2/sqrt(s)] when corr_time = inf);
    corr_time: tau [s]; random_walk: K [m/s^3/sqrt(Hz)]; scale_factor: s [1] and
    curvature: k / range [s^2/m] of the transfer curve f + s f + k (G f)^2 / range the
    error model applies (known from the catalog, not a bias: bias_kalman.py models it).
    """

    static: tuple = (0.0, 0.0)
    instability: tuple = (0.0, 0.0)
    corr_time: tuple = (math.inf, math.inf)
    random_walk: tuple = (0.0, 0.0)
    scale_factor: tuple = (0.0, 0.0)
    curvature: tuple = (0.0, 0.0)

    def prior_var(self, i: int) -> float:
        """Variance of the bias at turn-on, axis i (0 = y, 1 = z) [m^2/s^4]."""
        return bias_prior(self.static[i], self.instability[i], self.corr_time[i])

    def walk_density(self, i: int) -> float:
        """Random-walk density of the in-run bias, axis i [m/s^2/sqrt(s)]."""
        return bias_walk_density(self.random_walk[i], self.instability[i], self.corr_time[i])

    def walk_rate(self, i: int) -> float:
        """Growth rate of the unbounded part of the bias variance, axis i [m^2/s^5]."""
        return random_walk_rate(self.random_walk[i], self.instability[i], self.corr_time[i])

    def is_zero(self) -> bool:
        """True if the model has no bias at all (nothing to consider)."""
        return not any(self.static + self.instability + self.random_walk)


@dataclass(frozen=True)
class FilterNoise:
    """Noise parameters of the tilt filter.

    sigma_v: gyro white-noise density [rad/s/sqrt(Hz)].
    sigma_u: gyro bias random-walk density the two-state filters run with
        [rad/s^2/sqrt(Hz)]: the equivalent walk of a Gauss-Markov bias.
    sigma_a: per-sample accelerometer noise std on each of y, z [m/s^2].
    dt: nominal sample period sigma_a was computed for [s] (None if unknown).
    accel_bias: AccelBiasModel of the y, z accelerometer axes (None = no bias).
    gyro_bias_var: variance of the gyro bias at turn-on, B^2 + sigma_b^2
        (Gauss-Markov part stationary) [rad^2/s^2]; None = unknown.
    gyro_bias_walk: growth rate of the unbounded (random-walk) part of the
        gyro bias variance, K^2 (+ sigma_b^2 when tau = inf) [rad^2/s^3].

    gyro_gm: the Gauss-Markov part of the gyro bias, (sigma_b [rad/s], tau [s]);
        tau = inf: none (the instability is then in gyro_bias_walk).

    gyro_bias_var and gyro_bias_walk feed the complementary filter's honest
    covariance (it never estimates the bias, so its error carries b tau,
    complementary.py); gyro_gm and gyro_bias_walk the bias-aware filter's
    exact Gauss-Markov states (bias_kalman.py).
    """

    sigma_v: float
    sigma_u: float
    sigma_a: float
    dt: Optional[float] = None
    accel_bias: Optional[AccelBiasModel] = None
    gyro_bias_var: Optional[float] = None
    gyro_bias_walk: float = 0.0
    gyro_gm: tuple = (0.0, math.inf)

    def sigma_theta_level(self, g: float = STANDARD_GRAVITY) -> float:
        """Tilt std sigma_a / g at small tilt and no acceleration [rad]."""
        return self.sigma_a / g


_ABSENT = {'corr_time': math.inf, 'range': math.inf}  # fields missing on a duck-typed profile


def _axis_value(errors, name: str, axis: int) -> float:
    """Field ``name`` of an AxisErrors-like object on ``axis`` (scalar broadcast)."""
    value = np.asarray(getattr(errors, name, _ABSENT.get(name, 0.0)), dtype=float)
    if value.ndim == 0:
        return float(value)
    return float(value.reshape(-1)[axis])


def bias_walk_density(random_walk: float, bias_instability: float, corr_time: float) -> float:
    """sigma_u [rad/s^2/sqrt(Hz)] from K, sigma_b, tau (see module docstring)."""
    if corr_time <= 0.0 or math.isnan(corr_time):
        raise ValueError(f'corr_time must be > 0 (inf for random walk), got {corr_time!r}')
    if math.isinf(corr_time):
        gm_psd = bias_instability**2
    else:
        gm_psd = 2.0 * bias_instability**2 / corr_time
    return math.sqrt(random_walk**2 + gm_psd)


def random_walk_rate(random_walk: float, bias_instability: float, corr_time: float) -> float:
    """d Var[b] / dt of the unbounded part of a catalog bias: K^2, plus sigma_b^2
    when tau = inf (the catalog's random-walk bias instability).  The
    Gauss-Markov part is bounded (its variance is in the turn-on prior)."""
    return random_walk**2 + (bias_instability**2 if math.isinf(corr_time) else 0.0)


def bias_prior(static_bias: float, bias_instability: float, corr_time: float) -> float:
    """Turn-on variance B^2 + sigma_b^2 of a catalog bias (its GM part stationary;
    nothing of it when tau = inf, a random walk that starts at 0)."""
    return static_bias**2 + (bias_instability**2 if math.isfinite(corr_time) else 0.0)


def filter_noise(profile, dt: float, axis: int = 0, sigma_a: Optional[float] = None) -> FilterNoise:
    """Filter noise for the seesaw from a catalog ``SensorProfile``.

    Args:
        profile: object with ``.gyro`` and ``.accel`` AxisErrors-like members.
        dt: sample period [s] (> 0), used for the per-sample accel sigma.
        axis: gyro axis index measuring the seesaw rate (0 = x, pivot axis).
        sigma_a: per-sample accelerometer std [m/s^2] replacing the profile's
            (a user override); the equivalent walk is computed with it.
    """
    if not (math.isfinite(dt) and dt > 0.0):
        raise ValueError(f'dt must be finite and > 0, got {dt!r}')
    gyro, accel = profile.gyro, profile.accel
    sigma_v = _axis_value(gyro, 'noise_density', axis)
    k_g, sb_g, tau_g = (
        _axis_value(gyro, name, axis) for name in ('random_walk', 'bias_instability', 'corr_time')
    )
    sigma_u = bias_walk_density(k_g, sb_g, tau_g)
    n_a = 0.5 * (_axis_value(accel, 'noise_density', 1) + _axis_value(accel, 'noise_density', 2))
    sigma_a = n_a / math.sqrt(dt) if sigma_a is None else float(sigma_a)
    if sb_g > 0.0 and math.isfinite(tau_g) and sigma_a > 0.0:
        sigma_u = equivalent_walk_density(sigma_v, sigma_a / STANDARD_GRAVITY, dt, sb_g, tau_g, k_g)
    for name, val in (('sigma_v', sigma_v), ('sigma_u', sigma_u), ('sigma_a', sigma_a)):
        if not (math.isfinite(val) and val >= 0.0):
            raise ValueError(f'{name} from the profile is not a finite >= 0 value: {val!r}')
    return FilterNoise(
        sigma_v=sigma_v,
        sigma_u=sigma_u,
        sigma_a=sigma_a,
        dt=float(dt),
        accel_bias=accel_bias_model(accel),
        gyro_bias_var=bias_prior(_axis_value(gyro, 'static_bias', axis), sb_g, tau_g),
        gyro_bias_walk=random_walk_rate(k_g, sb_g, tau_g),
        gyro_gm=(sb_g, tau_g) if math.isfinite(tau_g) else (0.0, math.inf),
    )


def accel_bias_model(accel) -> AccelBiasModel:
    """AccelBiasModel of the y, z axes of an AxisErrors-like ``accel``."""

    def yz(name):
        return tuple(_axis_value(accel, name, i) for i in (1, 2))

    nl, rng = yz('nonlinearity'), yz('range')
    return AccelBiasModel(
        static=yz('static_bias'),
        instability=yz('bias_instability'),
        corr_time=yz('corr_time'),
        random_walk=yz('random_walk'),
        scale_factor=yz('scale_factor'),
        curvature=tuple(k / r if k and math.isfinite(r) else 0.0 for k, r in zip(nl, rng)),
    )
