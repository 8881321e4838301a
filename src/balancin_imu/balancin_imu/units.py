"""Datasheet units -> SI, in one audited place (checked by ``test/test_units.py``).

Conventions: ``G0 = 9.80665 m/s^2`` for every "g"; 1 h = 3600 s, so
``sqrt(h) = 60 sqrt(s)``; a density per sqrt(Hz) equals one "times sqrt(s)"
(``rad/s/sqrt(Hz) == rad/sqrt(s)``), so angle random walk (deg/sqrt(h)) is a rate
noise density.  Rate random walk K (the +1/2 Allan line) is ``rad/s^2/sqrt(Hz)``
for a gyro and ``m/s^3/sqrt(Hz)`` for an accelerometer.

SI labels (:func:`si_unit`): ``rad/s``, ``rad/s/sqrt(Hz)`` (ARW), ``rad/s^2/sqrt(Hz)``
(gyro RRW), ``m/s^2``, ``m/s^2/sqrt(Hz)`` (VRW), ``m/s^3/sqrt(Hz)`` (accel RRW),
``1`` (scale factor, nonlinearity), ``rad`` (misalignment), ``s``, ``bit``.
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
HOUR = 3600.0
SQRT_HOUR = 60.0


def _identity(x):
    return x


#: unit string -> (conversion to SI, SI unit label); the lambda is the formula
UNITS: dict[str, tuple[Callable, str]] = {
    # angular rate (gyro bias, bias instability, range)
    'rad/s': (_identity, 'rad/s'),
    'deg/s': (lambda x: x * DEG, 'rad/s'),
    'deg/h': (lambda x: x * DEG / HOUR, 'rad/s'),
    # gyro white-noise density / angle random walk
    'rad/s/sqrt(Hz)': (_identity, 'rad/s/sqrt(Hz)'),
    'deg/sqrt(h)': (lambda x: x * DEG / SQRT_HOUR, 'rad/s/sqrt(Hz)'),
    'deg/h/sqrt(Hz)': (lambda x: x * DEG / HOUR, 'rad/s/sqrt(Hz)'),
    'deg/s/sqrt(Hz)': (lambda x: x * DEG, 'rad/s/sqrt(Hz)'),
    # gyro rate random walk (NaveGo writes deg/s/sqrt(h) as "deg/root-hour/s")
    'rad/s^2/sqrt(Hz)': (_identity, 'rad/s^2/sqrt(Hz)'),
    'rad/s/sqrt(s)': (_identity, 'rad/s^2/sqrt(Hz)'),
    'deg/h/sqrt(h)': (lambda x: x * DEG / HOUR / SQRT_HOUR, 'rad/s^2/sqrt(Hz)'),
    'deg/s/sqrt(s)': (lambda x: x * DEG, 'rad/s^2/sqrt(Hz)'),
    'deg/s/sqrt(h)': (lambda x: x * DEG / SQRT_HOUR, 'rad/s^2/sqrt(Hz)'),
    # specific force (accel bias, bias instability, range)
    'm/s^2': (_identity, 'm/s^2'),
    'g': (lambda x: x * G0, 'm/s^2'),
    'mg': (lambda x: x * 1e-3 * G0, 'm/s^2'),
    'ug': (lambda x: x * 1e-6 * G0, 'm/s^2'),
    # accel white-noise density / velocity random walk
    'm/s^2/sqrt(Hz)': (_identity, 'm/s^2/sqrt(Hz)'),
    'm/s/sqrt(h)': (lambda x: x / SQRT_HOUR, 'm/s^2/sqrt(Hz)'),
    'mg/sqrt(Hz)': (lambda x: x * 1e-3 * G0, 'm/s^2/sqrt(Hz)'),
    'ug/sqrt(Hz)': (lambda x: x * 1e-6 * G0, 'm/s^2/sqrt(Hz)'),
    # accel rate random walk
    'm/s^3/sqrt(Hz)': (_identity, 'm/s^3/sqrt(Hz)'),
    'm/s^2/sqrt(s)': (_identity, 'm/s^3/sqrt(Hz)'),
    'm/s/h/sqrt(h)': (lambda x: x / HOUR / SQRT_HOUR, 'm/s^3/sqrt(Hz)'),
    'm/s^2/sqrt(h)': (lambda x: x / SQRT_HOUR, 'm/s^3/sqrt(Hz)'),
    'mg/sqrt(h)': (lambda x: x * 1e-3 * G0 / SQRT_HOUR, 'm/s^3/sqrt(Hz)'),
    'ug/sqrt(h)': (lambda x: x * 1e-6 * G0 / SQRT_HOUR, 'm/s^3/sqrt(Hz)'),
    # dimensionless
    '1': (_identity, '1'),
    'fraction': (_identity, '1'),
    '%': (lambda x: x / 100.0, '1'),
    'percent': (lambda x: x / 100.0, '1'),
    'ppm': (lambda x: x * 1e-6, '1'),
    # angle, time, A/D word length
    'rad': (_identity, 'rad'),
    'mrad': (lambda x: x * 1e-3, 'rad'),
    'deg': (lambda x: x * DEG, 'rad'),
    's': (_identity, 's'),
    'h': (lambda x: x * HOUR, 's'),
    'bit': (_identity, 'bit'),
    'bits': (_identity, 'bit'),
}


def _lookup(unit: str):
    try:
        return UNITS[unit.strip()]
    except (KeyError, AttributeError):
        raise ValueError(
            f'unknown unit {unit!r}; valid units: {", ".join(sorted(UNITS))}'
        ) from None


def si_unit(unit: str) -> str:
    """SI label ``unit`` converts to (``'deg/sqrt(h)'`` -> ``'rad/s/sqrt(Hz)'``); ValueError
    for an unknown unit."""
    return _lookup(unit)[1]


def to_si(value, unit: str):
    """``value`` in ``unit`` -> SI: a number (``inf`` stays infinite: the conversions are
    linear) or a sequence (a float ndarray).  ValueError listing the valid units for an
    unknown ``unit``."""
    func, _ = _lookup(unit)
    if np.ndim(value) == 0:
        return float(func(float(value)))
    return func(np.asarray(value, dtype=float))
