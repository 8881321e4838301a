"""Datasheet units -> SI, in one audited place.

Every conversion used by the IMU catalog lives here so that it can be checked
against a hand calculation once (see ``test/test_units.py``).

Conventions
-----------
* ``G0 = 9.80665 m/s^2`` (standard gravity, the value datasheets use for "g").
* 1 h = 3600 s, so ``sqrt(h) = 60 sqrt(s)``.
* A noise *density* quoted per sqrt(Hz) is the same SI quantity as one quoted
  "times sqrt(s)":  ``rad/s/sqrt(Hz) == rad/sqrt(s)``.  Angle random walk
  (deg/sqrt(h)) is therefore a rate noise density once converted.
* Rate random walk K is the slope of the +1/2 Allan line.  Its SI unit is
  ``rad/s^2/sqrt(Hz)`` (== ``rad/s/sqrt(s)``) for a gyro and
  ``m/s^3/sqrt(Hz)`` (== ``m/s^2/sqrt(s)``) for an accelerometer.

SI unit labels used by :func:`si_unit` (and checked by the catalog):

====================  =====================================================
``rad/s``             angular rate, gyro bias / bias instability / range
``rad/s/sqrt(Hz)``    gyro white-noise density (ARW)
``rad/s^2/sqrt(Hz)``  gyro rate random walk
``m/s^2``             specific force, accel bias / bias instability / range
``m/s^2/sqrt(Hz)``    accel white-noise density (VRW)
``m/s^3/sqrt(Hz)``    accel rate random walk
``1``                 dimensionless fraction (scale factor, nonlinearity)
``rad``               angle (misalignment)
``s``                 time (correlation time)
``bit``               A/D word length
====================  =====================================================
"""

from __future__ import annotations

import math
from typing import Callable

import numpy as np

from balancin_common.constants import STANDARD_GRAVITY

#: Standard gravity [m/s^2] (CGPM 1901), used for every "g", "mg", "ug".
G0 = STANDARD_GRAVITY
#: Degrees -> radians factor.
DEG = math.pi / 180.0
#: Seconds per hour.
HOUR = 3600.0
#: sqrt(seconds per hour) = 60.
SQRT_HOUR = 60.0


# --------------------------------------------------------------------------
# Explicit, individually documented conversions.
# --------------------------------------------------------------------------
def deg_per_sqrt_h_to_rad_per_s_sqrt_hz(x):
    """Angle random walk deg/sqrt(h) -> rad/s/sqrt(Hz).

    ``N = x * (pi/180) / 60``  because ``1 deg/sqrt(h) = (pi/180) rad /
    sqrt(3600 s) = (pi/180)/60 rad/sqrt(s)`` and ``rad/sqrt(s) == rad/s/sqrt(Hz)``.
    """
    return x * DEG / SQRT_HOUR


def deg_per_h_per_sqrt_hz_to_si(x):
    """Gyro noise density deg/h/sqrt(Hz) -> rad/s/sqrt(Hz).

    ``N = x * (pi/180) / 3600``.  (Equivalently ``x/60`` deg/sqrt(h).)
    """
    return x * DEG / HOUR


def deg_per_s_per_sqrt_hz_to_si(x):
    """Gyro noise density deg/s/sqrt(Hz) -> rad/s/sqrt(Hz): ``N = x * pi/180``."""
    return x * DEG


def m_per_s_per_sqrt_h_to_si(x):
    """Velocity random walk m/s/sqrt(h) -> m/s^2/sqrt(Hz).

    ``N = x / 60``  because ``1 m/s/sqrt(h) = 1 m/s / (60 sqrt(s))`` and
    ``m/s/sqrt(s) == m/s^2/sqrt(Hz)``.
    """
    return x / SQRT_HOUR


def mg_per_sqrt_hz_to_si(x):
    """Accel noise density mg/sqrt(Hz) -> m/s^2/sqrt(Hz): ``N = x * 1e-3 * G0``."""
    return x * 1e-3 * G0


def ug_per_sqrt_hz_to_si(x):
    """Accel noise density ug/sqrt(Hz) -> m/s^2/sqrt(Hz): ``N = x * 1e-6 * G0``."""
    return x * 1e-6 * G0


def deg_s_to_rad_s(x):
    """Angular rate deg/s -> rad/s: ``w = x * pi/180``."""
    return x * DEG


def deg_h_to_rad_s(x):
    """Angular rate deg/h -> rad/s: ``w = x * (pi/180) / 3600``."""
    return x * DEG / HOUR


def g_to_mps2(x):
    """Specific force g -> m/s^2: ``f = x * G0`` (G0 = 9.80665)."""
    return x * G0


def mg_to_mps2(x):
    """Specific force mg -> m/s^2: ``f = x * 1e-3 * G0``."""
    return x * 1e-3 * G0


def ug_to_mps2(x):
    """Specific force ug (micro-g) -> m/s^2: ``f = x * 1e-6 * G0``."""
    return x * 1e-6 * G0


def deg_per_h_per_sqrt_h_to_si(x):
    """Gyro rate random walk deg/h/sqrt(h) -> rad/s^2/sqrt(Hz).

    ``K = x * (pi/180) / 3600 / 60``: a rate (deg/h -> rad/s is /3600) that
    grows per sqrt(h) (per 60 sqrt(s)).  ``rad/s/sqrt(s) == rad/s^2/sqrt(Hz)``.
    """
    return x * DEG / HOUR / SQRT_HOUR


def deg_per_s_per_sqrt_s_to_si(x):
    """Gyro rate random walk deg/s/sqrt(s) -> rad/s^2/sqrt(Hz): ``K = x * pi/180``."""
    return x * DEG


def deg_per_s_per_sqrt_h_to_si(x):
    """Gyro rate random walk deg/s/sqrt(h) -> rad/s^2/sqrt(Hz): ``K = x*(pi/180)/60``.

    NaveGo writes this unit as "deg/root-hour/s" for its ``arrw`` field.
    """
    return x * DEG / SQRT_HOUR


def m_per_s_per_h_per_sqrt_h_to_si(x):
    """Accel rate random walk m/s/h/sqrt(h) -> m/s^3/sqrt(Hz): ``K = x/3600/60``."""
    return x / HOUR / SQRT_HOUR


def m_per_s2_per_sqrt_h_to_si(x):
    """Accel rate random walk m/s^2/sqrt(h) -> m/s^3/sqrt(Hz): ``K = x / 60``."""
    return x / SQRT_HOUR


def mg_per_sqrt_h_to_si(x):
    """Accel rate random walk mg/sqrt(h) -> m/s^3/sqrt(Hz): ``K = x*1e-3*G0/60``."""
    return x * 1e-3 * G0 / SQRT_HOUR


def ug_per_sqrt_h_to_si(x):
    """Accel rate random walk ug/sqrt(h) -> m/s^3/sqrt(Hz): ``K = x*1e-6*G0/60``."""
    return x * 1e-6 * G0 / SQRT_HOUR


def percent_to_fraction(x):
    """Percent -> fraction: ``s = x / 100``."""
    return x / 100.0


def ppm_to_fraction(x):
    """Parts per million -> fraction: ``s = x * 1e-6``."""
    return x * 1e-6


def deg_to_rad(x):
    """Angle deg -> rad: ``a = x * pi/180``."""
    return x * DEG


def mrad_to_rad(x):
    """Angle mrad -> rad: ``a = x * 1e-3``."""
    return x * 1e-3


def hour_to_s(x):
    """Time h -> s: ``t = x * 3600``."""
    return x * HOUR


def _identity(x):
    """Already SI: returned unchanged."""
    return x


# --------------------------------------------------------------------------
# Unit-string table used by the catalog: unit -> (conversion, SI unit label).
# --------------------------------------------------------------------------
UNITS: dict[str, tuple[Callable, str]] = {
    # angular rate (gyro bias, bias instability, range)
    'rad/s': (_identity, 'rad/s'),
    'deg/s': (deg_s_to_rad_s, 'rad/s'),
    'deg/h': (deg_h_to_rad_s, 'rad/s'),
    # gyro white-noise density / angle random walk
    'rad/s/sqrt(Hz)': (_identity, 'rad/s/sqrt(Hz)'),
    'deg/sqrt(h)': (deg_per_sqrt_h_to_rad_per_s_sqrt_hz, 'rad/s/sqrt(Hz)'),
    'deg/h/sqrt(Hz)': (deg_per_h_per_sqrt_hz_to_si, 'rad/s/sqrt(Hz)'),
    'deg/s/sqrt(Hz)': (deg_per_s_per_sqrt_hz_to_si, 'rad/s/sqrt(Hz)'),
    # gyro rate random walk
    'rad/s^2/sqrt(Hz)': (_identity, 'rad/s^2/sqrt(Hz)'),
    'rad/s/sqrt(s)': (_identity, 'rad/s^2/sqrt(Hz)'),
    'deg/h/sqrt(h)': (deg_per_h_per_sqrt_h_to_si, 'rad/s^2/sqrt(Hz)'),
    'deg/s/sqrt(s)': (deg_per_s_per_sqrt_s_to_si, 'rad/s^2/sqrt(Hz)'),
    'deg/s/sqrt(h)': (deg_per_s_per_sqrt_h_to_si, 'rad/s^2/sqrt(Hz)'),
    # specific force (accel bias, bias instability, range)
    'm/s^2': (_identity, 'm/s^2'),
    'g': (g_to_mps2, 'm/s^2'),
    'mg': (mg_to_mps2, 'm/s^2'),
    'ug': (ug_to_mps2, 'm/s^2'),
    # accel white-noise density / velocity random walk
    'm/s^2/sqrt(Hz)': (_identity, 'm/s^2/sqrt(Hz)'),
    'm/s/sqrt(h)': (m_per_s_per_sqrt_h_to_si, 'm/s^2/sqrt(Hz)'),
    'mg/sqrt(Hz)': (mg_per_sqrt_hz_to_si, 'm/s^2/sqrt(Hz)'),
    'ug/sqrt(Hz)': (ug_per_sqrt_hz_to_si, 'm/s^2/sqrt(Hz)'),
    # accel rate random walk
    'm/s^3/sqrt(Hz)': (_identity, 'm/s^3/sqrt(Hz)'),
    'm/s^2/sqrt(s)': (_identity, 'm/s^3/sqrt(Hz)'),
    'm/s/h/sqrt(h)': (m_per_s_per_h_per_sqrt_h_to_si, 'm/s^3/sqrt(Hz)'),
    'm/s^2/sqrt(h)': (m_per_s2_per_sqrt_h_to_si, 'm/s^3/sqrt(Hz)'),
    'mg/sqrt(h)': (mg_per_sqrt_h_to_si, 'm/s^3/sqrt(Hz)'),
    'ug/sqrt(h)': (ug_per_sqrt_h_to_si, 'm/s^3/sqrt(Hz)'),
    # dimensionless
    '1': (_identity, '1'),
    'fraction': (_identity, '1'),
    '%': (percent_to_fraction, '1'),
    'percent': (percent_to_fraction, '1'),
    'ppm': (ppm_to_fraction, '1'),
    # angle
    'rad': (_identity, 'rad'),
    'mrad': (mrad_to_rad, 'rad'),
    'deg': (deg_to_rad, 'rad'),
    # time
    's': (_identity, 's'),
    'h': (hour_to_s, 's'),
    # A/D word length
    'bit': (_identity, 'bit'),
    'bits': (_identity, 'bit'),
}


def valid_units() -> list[str]:
    """All unit strings accepted by :func:`to_si`, sorted."""
    return sorted(UNITS)


def _lookup(unit: str):
    try:
        return UNITS[unit.strip()]
    except (KeyError, AttributeError):
        raise ValueError(
            f'unknown unit {unit!r}; valid units: {", ".join(valid_units())}'
        ) from None


def si_unit(unit: str) -> str:
    """SI unit label that ``unit`` converts to (e.g. ``'deg/sqrt(h)'`` ->
    ``'rad/s/sqrt(Hz)'``).  Raises ValueError for an unknown unit."""
    return _lookup(unit)[1]


def to_si(value, unit: str):
    """Convert ``value`` expressed in ``unit`` to SI.

    ``value`` may be a number, ``inf`` (kept infinite: the conversions are
    linear) or a sequence (returned as a float ndarray).  The formula for each
    unit is the docstring of the function listed in :data:`UNITS`.

    Raises ValueError naming the unit and listing the valid ones if ``unit``
    is unknown.
    """
    func, _ = _lookup(unit)
    if np.ndim(value) == 0:
        return float(func(float(value)))
    return func(np.asarray(value, dtype=float))
