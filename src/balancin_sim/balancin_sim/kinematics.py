"""Perfect (error-free) IMU reading at a mount point on the seesaw bar.

World frame: origin at the pivot, x along the pivot axis, z up, gravity
``g_w = (0, 0, -g)``; body = world rotated by ``theta`` about x, ``R = Rx(theta)``.
An IMU at ``r`` [m] along body +y sits at ``p = r (0, cos th, sin th)``, so with
``omega = th'``, ``alpha = th''`` its acceleration is
``a = r (0, -alpha sin th - omega^2 cos th, alpha cos th - omega^2 sin th)`` and the
accelerometer reports the specific force ``f_b = R^T (a - g_w)``::

    f_b = (0,  g sin th - r omega^2,  g cos th + r alpha)

The gyro reads ``(omega, 0, 0)``; the orientation is ``(x, y, z, w) = (sin(th/2), 0,
0, cos(th/2))``.

Output convention: an integrating MEMS IMU defines the sample stamped ``t_k`` as the
mean over ``(t_{k-1}, t_k]`` (length ``T``).  simulation.closed_loop forms it from the
physics sub-steps, with ``<.>`` their trapezoid mean (error O(h^2) per step)::

    gyro_x = (th(t_k) - th(t_{k-1})) / T                      exact
    f_y    = g <sin th> - r <omega^2>                          trapezoid
    f_z    = g <cos th> + r (omega(t_k) - omega(t_{k-1})) / T  exact, r alpha

balancin_kf integrates the gyro sample as the interval's mean rate and reads the
accelerometer tilt as that of its midpoint.  :func:`imu_reading` is the value at one
instant.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from balancin_common.constants import STANDARD_GRAVITY
from balancin_common.jit import jit


class ImuReading(NamedTuple):
    """Perfect IMU output, components on the trailing axis: quaternion (x, y, z, w) body
    -> world (..., 4), body rate [rad/s] (..., 3), body specific force [m/s^2] (..., 3)."""

    orientation: np.ndarray
    angular_velocity: np.ndarray
    specific_force: np.ndarray


@jit
def reading(theta, omega, alpha, r, g):
    """Perfect IMU at ``r`` [m] along body +y at one instant (module docstring):
    ``(q_x, q_w, gyro_x, f_y, f_z)``, the other components being 0."""
    half = 0.5 * theta
    f_y = g * math.sin(theta) - r * omega * omega
    return math.sin(half), math.cos(half), omega, f_y, g * math.cos(theta) + r * alpha


@jit
def interval_mean(theta0, omega0, theta, omega, mean_sin, mean_cos, mean_w2, T, r, g):
    """Interval-mean ``(gyro_x, f_y, f_z)`` (module docstring) of an interval of T [s]
    from theta, omega at its start and end and the trapezoid means of sin(theta),
    cos(theta) and omega^2 over its sub-steps."""
    f_z = g * mean_cos + r * (omega - omega0) / T
    return (theta - theta0) / T, g * mean_sin - r * mean_w2, f_z


def imu_reading(theta, omega, alpha, r: float = 0.0, g: float = STANDARD_GRAVITY) -> ImuReading:
    """Perfect IMU reading (``reading``) at ``r`` [m] along body +y (negative: toward
    rotor 2) for broadcastable theta [rad], omega [rad/s], alpha [rad/s^2] and g
    [m/s^2]: arrays of shape ``broadcast_shape + (4,)`` and ``+ (3,)``."""
    th, w, a = np.broadcast_arrays(
        np.asarray(theta, dtype=float),
        np.asarray(omega, dtype=float),
        np.asarray(alpha, dtype=float),
    )
    qx, qw, gx, fy, fz = np.vectorize(reading, otypes=[float] * 5)(th, w, a, float(r), float(g))
    zero = np.zeros_like(th)
    return ImuReading(
        np.stack([qx, zero, zero, qw], axis=-1),
        np.stack([gx, zero, zero], axis=-1),
        np.stack([zero, fy, fz], axis=-1),
    )


def mount_position(theta, r: float):
    """World position [m] of the mount point ``r`` along body +y."""
    th = np.asarray(theta, dtype=float)
    return np.stack([np.zeros_like(th), r * np.cos(th), r * np.sin(th)], axis=-1)
