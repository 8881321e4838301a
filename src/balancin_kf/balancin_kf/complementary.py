"""First-order complementary filter (protocol.TiltFilter); docs/kalman-filter.md and
docs/estimation.md sec. 5 derive what follows.

Gyro integration high-passed, accelerometer tilt low-passed, time constant tau [s];
b0 [rad/s] is a fixed bias (not estimated).  As KF-style steps::

    predict:  theta- = theta + (u - b0) dt,   dt accumulated since the update
    update:   theta  = theta- + (1 - a)(z - theta-),  a = tau / (tau + dt_acc)

Default tau (``crossover_tau``): the gyro and accelerometer tilt noise PSDs cross at::

    w_c^2 = [sigma_v^2 + sqrt(sigma_v^4 + 4 sigma_n^2 dt sigma_u^2)] / (2 sigma_n^2 dt),  tau = 1 / w_c

Reported covariance, white-noise part, and with ``offsets`` (BiasOffsets) the
biases it never removes, considered (t since initialise, h_c of consider.py)::

    var+ = [a^2 sigma_v^2 dt + (1 - a)^2 sigma_n^2] / (1 - a^2),   var- = var+ + sigma_v^2 dt
    V_g(t) = gyro_var + gyro_walk t,   V_a(t) = diag(accel_var + accel_walk t)
    P_thth = var+ + tau^2 V_g(t) + h_c^T V_a(t) h_c,   P_bb = V_g(t)
    S      = var- + R + (tau + dt)^2 V_g(t)

Without offsets: P = diag(var+, P0[1, 1]) and S = var- + R.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Optional

import numpy as np

from balancin_common.constants import STANDARD_GRAVITY
from balancin_common.jit import jit

from .kalman import SPAN_FIELDS, rerun_span
from .protocol import NON_NEGATIVE, POSITIVE, FilterBase
from .tilt import MIN_NORM, TiltMeasurement, TiltSensor, measure_kernel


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


# constants of the compiled steps (``_constants``) and the state x
# (ASIN, G: the offsets' h_c; the S_ ones: the sensor's tilt measurement)
TAU, VP, VM, OFF, GW, AVY, AVZ, AWY, AWZ, ASIN, G, MID = range(12)
S_ASIN, S_G, S_SIGMA_A, S_MIN_NORM = range(12, 16)
THETA, B, VB, DT_ACC, ELAPSED = range(5)


@jit
def _predict(x, u, dt):
    """theta- = theta + (u - b0) dt; dt accumulated since the update and since start."""
    x[THETA] += (u - x[B]) * dt
    x[DT_ACC] += dt
    x[ELAPSED] += dt


@jit
def _covariance(x, c):
    """(P_thth, P_bb) [rad^2, rad^2/s^2] at the state's tilt and elapsed time (module doc)."""
    t = x[ELAPSED]
    if not c[OFF]:
        return c[VP] + 0.0 * t, x[VB]
    vg = x[VB] + c[GW] * t
    vy = c[AVY] + c[AWY] * t
    vz = c[AVZ] + c[AWZ] * t
    th, g = x[THETA], c[G]
    if c[ASIN]:
        cc = max(math.cos(th), 0.05) * g
        va = vy / (cc * cc)
    else:
        sn, cs = math.sin(th) / g, math.cos(th) / g
        va = cs * cs * vy + sn * sn * vz
    return c[VP] + c[TAU] * c[TAU] * vg + va, vg


@jit
def _update(x, c, z, R):
    """Blend with tilt z [rad]: returns (code, nu = z - theta-, S); code 1: z or R
    not finite (R > 0), nothing changed."""
    if not (math.isfinite(z) and math.isfinite(R) and R > 0.0):
        return 1, 0.0, 0.0
    nu = z - x[THETA]
    dt = x[DT_ACC]
    one_minus_a = dt / (c[TAU] + dt)  # 1 - a
    x[THETA] += one_minus_a * nu
    x[DT_ACC] = 0.0
    S = c[VM] + R
    if c[OFF]:
        k = c[TAU] + dt
        S += k * k * (x[VB] + c[GW] * x[ELAPSED])
    return 0, nu, S


@jit
def _correct(x, c, theta_m, R, rate, dt):
    """protocol correct: ``_update`` with the tilt at the stamp; (code, nu, S, nis)."""
    z = theta_m + c[MID] * rate * dt if c[MID] != 0.0 else theta_m
    code, nu, S = _update(x, c, z, R)
    return code, nu, S, (nu * nu / S if code == 0 else 0.0)


@jit
def _step(x, c, u, dt, f_y, f_z):
    """_predict, the tilt (tilt.measure_kernel), _correct unless LOW_NORM:
    (flags, code, nu, S, nis, theta, b0, P_thth, P_bb)."""
    _predict(x, u, dt)
    th, R, flags = measure_kernel(
        c[S_ASIN] != 0.0, f_y, f_z, c[S_SIGMA_A], c[S_G], c[S_MIN_NORM], 0.05
    )
    code, nu, S, nis = 0, 0.0, 0.0, 0.0
    if not flags & 4:  # TiltFlag.LOW_NORM: predict only
        code, nu, S, nis = _correct(x, c, th, R, u - x[B], dt)
    ptt, pbb = _covariance(x, c)
    return flags, code, nu, S, nis, x[THETA], x[B], ptt, pbb


@jit
def _span(x, c, u, zm, R, dt, o_theta, o_b, o_p00, o_p01, o_p11, o_nu, o_S, o_nis):
    """_predict + _correct for every k, outputs per sample; returns the samples done
    (stops at a failed sample, kalman.rerun_span puts the state back)."""
    for k in range(u.shape[0]):
        _predict(x, u[k], dt[k])
        code, nu, S, nis = _correct(x, c, zm[k], R[k], u[k] - x[B], dt[k])
        if code != 0:
            return k
        o_theta[k], o_b[k], o_nu[k], o_S[k], o_nis[k] = x[THETA], x[B], nu, S, nis
        o_p00[k], o_p11[k] = _covariance(x, c)
        o_p01[k] = 0.0
    return u.shape[0]


class ComplementaryFilter(FilterBase):
    """Complementary tilt filter (protocol.TiltFilter); its gyro bias is the fixed b0."""

    estimates_bias = False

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
        self.tau = POSITIVE.check('tau', tau, 's')
        self.var_plus = NON_NEGATIVE.check('var_plus', var_plus, 'rad^2')
        self.var_minus = float(var_plus if var_minus is None else var_minus)
        self.offsets = offsets
        self.sensor = sensor if sensor is not None else TiltSensor()
        o = offsets if offsets is not None else BiasOffsets()
        c = np.zeros(16)
        c[TAU], c[VP], c[VM], c[OFF] = self.tau, self.var_plus, self.var_minus, offsets is not None
        c[GW], (c[AVY], c[AVZ]), (c[AWY], c[AWZ]) = o.gyro_walk, o.accel_var, o.accel_walk
        c[ASIN], c[G], c[MID] = o.measurement == 'asin', o.g, 0.5 * self.sensor.midpoint
        sn = self.sensor
        c[S_ASIN], c[S_G] = sn.measurement == 'asin', sn.g
        c[S_SIGMA_A], c[S_MIN_NORM] = sn.sigma_a, MIN_NORM
        self._c, self._x = c, np.zeros(5)
        self.reset()
        _span(self._x.copy(), c, *(np.zeros(1),) * 4, *(np.empty(1),) * 8)  # compile now
        _predict(self._x.copy(), 0.0, 1.0)
        _correct(self._x.copy(), c, 0.0, 1.0, 0.0, 1.0)
        _covariance(self._x, c)
        _step(self._x.copy(), c, 0.0, 1.0, 0.0, 9.8)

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
        self._x[:] = 0.0
        self.initialized = False

    def initialize(self, theta0: float, bias0: float, P0) -> None:
        """theta0 [rad], fixed bias bias0 [rad/s]; only P0[1, 1] is kept (V_g at
        turn-on unless offsets.gyro_var is set)."""
        P0 = np.asarray(P0, dtype=float).reshape(2, 2)
        if not (math.isfinite(theta0) and math.isfinite(bias0) and np.all(np.isfinite(P0))):
            raise ValueError('initial state and P0 must be finite')
        o = self.offsets
        var_b = float(P0[1, 1] if o is None or o.gyro_var is None else o.gyro_var)
        self._x[:] = (float(theta0), float(bias0), var_b, 0.0, 0.0)
        self.initialized = True

    def start(self, meas: TiltMeasurement, bias0: float, P0) -> None:
        """Protocol: theta0 = meas.theta, fixed bias bias0."""
        self.initialize(meas.theta, bias0, P0)

    def correct(self, meas: TiltMeasurement, f_y, f_z, var_y, var_z, rate, dt) -> tuple:
        """Protocol: ``update`` with the tilt at the stamp."""
        self._ready()
        code, nu, S, nis = _correct(self._x, self._c, meas.theta, meas.R, rate, dt)
        if code:
            raise ValueError(f'z and R must be finite, R > 0, got {meas!r}')
        return nu, S, nis

    def step(self, u: float, dt: float, f_y: float, f_z: float) -> tuple:
        """Protocol (optional): predict + measure + correct in one call (``_step``)."""
        flags, code, nu, S, nis, th, b, ptt, pbb = _step(self._x, self._c, u, dt, f_y, f_z)
        err = ValueError('z and R must be finite, R > 0') if code else None
        P = np.zeros((2, 2))
        P[0, 0], P[1, 1] = ptt, pbb
        return flags, err, nu, S, nis, th, b, P, None

    def run_span(self, u, fy, fz, zm, R, dt, out) -> int:
        """Protocol (batch): predict + correct over arrays (``_span``); returns the
        number of samples done."""
        fields = (out[k] for k in SPAN_FIELDS)
        return rerun_span(_span, (self._x, self._c), u, zm, R, dt, *fields)

    def tilt_var(self, theta: float, elapsed: float) -> float:
        """P_thth [rad^2] at tilt estimate theta [rad] and elapsed [s] since initialize."""
        x = self._x.copy()
        x[THETA], x[ELAPSED] = theta, elapsed
        return _covariance(x, self._c)[0]

    @property
    def P(self) -> np.ndarray:
        """Reported covariance diag(P_thth, P_bb) (module docstring)."""
        P = np.zeros((2, 2))
        P[0, 0], P[1, 1] = _covariance(self._x, self._c)
        return P

    def predict(self, u: float, dt: float) -> None:
        """theta- = theta + (u - b0) dt; dt [s] > 0 (ValueError otherwise)."""
        self._check_predict(u, dt)
        _predict(self._x, u, dt)

    def update(self, z: float, R: float) -> tuple[float, float]:
        """Blend with tilt z [rad]; returns (nu = z - theta- [rad], S [rad^2], module doc)."""
        self._ready()
        code, nu, S = _update(self._x, self._c, float(z), float(R))
        if code:
            raise ValueError(f'z and R must be finite, R > 0, got {z!r}, {R!r}')
        return nu, S
