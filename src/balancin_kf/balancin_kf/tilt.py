"""Tilt measurement theta_M from the accelerometer (specific force); docs/kalman-filter.md.

Frame: x = pivot axis, y = along the bar, z = up when level; at rest on a bar
tilted by theta, f = (0, g sin theta, g cos theta).  Two modes, each giving
``TiltMeasurement(theta, R, flags)`` with equal, independent noise sigma_a on y, z::

    atan2 (default):  theta_M = atan2(f_y, f_z),  sigma_theta = sigma_a / |f|
    asin:             theta_M = asin(f_y / g),    sigma_theta = sigma_a / (g cos theta_M)

asin clips |f_y| > g to +-g (CLIPPED, R at the cosine floor, cos theta >= 0.05)
and cannot tell theta from pi - theta: small tilts only.  Never raises on bad
data: a non-finite input gives NONFINITE with theta = R = NaN; a norm below
``min_norm`` (free fall) gives LOW_NORM with a finite theta and the R of the
floor norm, and the estimator skips that update.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass
from typing import NamedTuple

from balancin_common.constants import STANDARD_GRAVITY
from balancin_common.jit import jit


class TiltFlag(enum.IntFlag):
    """Quality flags of a tilt measurement (bit set)."""

    OK = 0
    NONFINITE = 1  # an input was NaN/Inf; theta, R are NaN: do not use
    CLIPPED = 2  # asin: |f_y| > g, clipped to +-g, R at its maximum
    LOW_NORM = 4  # atan2: |f| < min_norm, direction meaningless


class TiltMeasurement(NamedTuple):
    """theta [rad], R = sigma_theta^2 [rad^2], flags (TiltFlag)."""

    theta: float
    R: float
    flags: TiltFlag


#: the default LOW_NORM floor of |f| [m/s^2]
MIN_NORM = 0.1 * STANDARD_GRAVITY
#: TiltFlag of each flags value, built once (not an IntFlag per call)
FLAGS = tuple(TiltFlag(i) for i in range(8))


@jit
def measure_kernel(asin, f_y, f_z, sigma_a, g, min_norm, cos_floor):
    """(theta, R, flags) of ``measure_tilt`` in asin or atan2 mode: the one
    implementation, compiled (the batch path calls it per sample)."""
    if asin:
        if not math.isfinite(f_y):
            return math.nan, math.nan, 1
        flags = 0
        s = f_y / g
        if s > 1.0 or s < -1.0:
            s = math.copysign(1.0, s)
            flags = 2
        theta = math.asin(s)
        sigma = sigma_a / (g * max(math.cos(theta), cos_floor))
        return theta, sigma * sigma, flags
    if not (math.isfinite(f_y) and math.isfinite(f_z)):
        return math.nan, math.nan, 1
    norm = math.hypot(f_y, f_z)
    flags = 0
    if norm < min_norm:
        flags = 4
        norm = min_norm
    sigma = sigma_a / norm
    return math.atan2(f_y, f_z), sigma * sigma, flags


def measure_tilt(
    mode: str,
    f_y: float,
    f_z: float,
    sigma_a: float,
    g: float = STANDARD_GRAVITY,
    min_norm: float = MIN_NORM,
    cos_floor: float = 0.05,
) -> TiltMeasurement:
    """Tilt of (f_y, f_z) [m/s^2] in ``mode`` ("atan2" or "asin"; module docstring).

    sigma_a: per-sample accelerometer noise std on each axis [m/s^2]; g [m/s^2]
    (asin); min_norm: the LOW_NORM floor of |f| [m/s^2] (atan2); cos_floor: the
    lower bound on cos(theta) in sigma_theta (asin).
    """
    if mode not in ('atan2', 'asin'):
        raise ValueError(f"measurement mode must be 'atan2' or 'asin', got {mode!r}")
    th, r, flags = measure_kernel(mode == 'asin', float(f_y), float(f_z), float(sigma_a), float(g),
                                  float(min_norm), float(cos_floor))  # fmt: skip
    return TiltMeasurement(th, r, FLAGS[flags])


def tilt_with_variances(
    mode: str,
    f_y: float,
    f_z: float,
    var_y: float,
    var_z: float,
    g: float = STANDARD_GRAVITY,
    min_norm: float = MIN_NORM,
) -> TiltMeasurement:
    """Tilt with unequal noise variances var_y, var_z [m^2/s^4] on f_y, f_z.

    atan2: R = (f_z^2 var_y + f_y^2 var_z) / |f|^4 (gradient (f_z, -f_y)/|f|^2);
    asin:  R = var_y / (g cos theta)^2.  Flags as ``measure_tilt`` (used after the
    lever-arm removal, leverarm.py).
    """
    if mode == 'asin':
        return measure_tilt(mode, f_y, 0.0, math.sqrt(var_y), g)
    meas = measure_tilt(mode, f_y, f_z, 1.0, min_norm=min_norm)
    if meas.flags & (TiltFlag.NONFINITE | TiltFlag.LOW_NORM):
        return measure_tilt(mode, f_y, f_z, math.sqrt(max(var_y, var_z)), min_norm=min_norm)
    n2 = f_y * f_y + f_z * f_z
    return TiltMeasurement(
        meas.theta, (f_z * f_z * var_y + f_y * f_y * var_z) / (n2 * n2), meas.flags
    )


def sensitivity(mode: str, f_y: float, f_z: float, g: float = STANDARD_GRAVITY) -> tuple:
    """(d theta_M / d f_y, d theta_M / d f_z) [rad per m/s^2] at the measured force.

    atan2: (f_z, -f_y) / |f|^2;  asin: (1 / (g cos theta_M), 0).  This is
    how an accelerometer bias enters the tilt (consider.py).
    """
    return force_sensitivity(mode == 'asin', float(f_y), float(f_z), float(g))


@jit
def force_sensitivity(asin, f_y, f_z, g):
    """``sensitivity`` compiled, asin a flag (the filters' kernels call it)."""
    if asin:
        s = f_y / g
        return 1.0 / (g * math.sqrt(max(1.0 - s * s, 0.05**2))), 0.0
    n2 = max(f_y * f_y + f_z * f_z, (0.1 * STANDARD_GRAVITY) ** 2)
    return f_z / n2, -f_y / n2


@dataclass(frozen=True)
class TiltSensor:
    """How a filter turns one sample's specific force into a tilt measurement.

    measurement: "atan2" or "asin"; sigma_a: per-sample accelerometer noise std
    on y, z [m/s^2]; g [m/s^2]; midpoint: the sample is the interval mean (the
    simulator's and integrating IMUs' output), so its tilt is the tilt at the
    interval midpoint and ``at_stamp`` moves it to the stamp.
    """

    measurement: str = 'atan2'
    sigma_a: float = 0.01
    g: float = STANDARD_GRAVITY
    midpoint: bool = True

    def __post_init__(self):
        if self.measurement not in ('atan2', 'asin'):
            raise ValueError(f"measurement must be 'atan2' or 'asin', got {self.measurement!r}")

    def measure(self, f_y: float, f_z: float, var_y=None, var_z=None) -> TiltMeasurement:
        """theta_M, R, flags of (f_y, f_z) [m/s^2]; var_y, var_z [m^2/s^4] when the
        two axes' noise differs (after the lever-arm removal), else sigma_a^2."""
        if var_y is None:  # measure_tilt with this sensor's defaults, in one call
            th, r, flags = measure_kernel(
                self.measurement == 'asin', f_y, f_z, self.sigma_a, self.g, MIN_NORM, 0.05
            )
            return TiltMeasurement(th, r, FLAGS[flags])
        if var_y == var_z:
            return measure_tilt(self.measurement, f_y, f_z, math.sqrt(var_y), self.g)
        return tilt_with_variances(self.measurement, f_y, f_z, var_y, var_z, self.g)

    def at_stamp(self, theta: float, rate: float, dt: float) -> float:
        """The measured tilt [rad] moved to the sample's stamp: the interval-mean force
        gives the tilt at the midpoint, so theta + rate dt / 2 with the mean rate
        [rad/s] over dt [s] (+ O(alpha dt^2 / 12), not modelled)."""
        return theta + 0.5 * rate * dt if self.midpoint else theta

    def sensitivity(self, theta: float) -> tuple:
        """h_c = d theta_M / d (f_y, f_z) at the tilt *estimate* theta [rad] (not at the
        noisy force: a jittering H would feed noise into the gyro-bias gain)."""
        g = self.g
        return sensitivity(self.measurement, g * math.sin(theta), g * math.cos(theta), g)
