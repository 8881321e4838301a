"""Perfect (error-free) IMU reading at a mount point on the seesaw bar.

Derivation
----------
World frame: origin at the pivot, x along the pivot axis, z up; gravity
``g_w = (0, 0, -g)``.  The body frame is the world frame rotated by
``theta`` about x, ``R = Rx(theta)``.  An IMU at distance ``r`` [m] along
body +y sits at::

    p = R (0, r, 0) = r (0, cos th, sin th)

Differentiating twice with ``omega = th'``, ``alpha = th''``::

    a = r (0, -alpha sin th - omega^2 cos th, alpha cos th - omega^2 sin th)

The accelerometer measures the specific force ``f_w = a - g_w`` and reports
it in the body frame, ``f_b = R^T f_w``; with
``R^T (0, y, z) = (0, y cos th + z sin th, -y sin th + z cos th)``::

    f_b = (0,  g sin th - r omega^2,  g cos th + r alpha)

(centripetal term along -y, tangential term along +z).  The gyro measures
the body angular velocity ``(omega, 0, 0)``, and the orientation of the
body in the world is the quaternion ``(x, y, z, w) =
(sin(th/2), 0, 0, cos(th/2))``.

Output convention (interval mean)
---------------------------------
An integrating MEMS IMU (and most data sheets) defines the sample stamped
``t_k`` as the *mean* over the sample interval ``(t_{k-1}, t_k]`` of length
``T``: delta-angle / T and delta-velocity / T.  :func:`interval_mean_reading`
gives that output from the physics sub-steps ``t_{k-1} = s_0 < ... < s_n =
t_k``::

    gyro_x = (th(t_k) - th(t_{k-1})) / T                      exact
    f_y    = g <sin th> - r <omega^2>                          trapezoid
    f_z    = g <cos th> + r (omega(t_k) - omega(t_{k-1})) / T  exact, r alpha

``<.>`` is the trapezoid mean over the sub-steps (error O(h^2) per step).
The filter side (balancin_kf) integrates the gyro sample as the mean rate
over the interval, and reads the accelerometer tilt as the tilt at the
interval's midpoint, ``th(t_k) - gyro_x T / 2`` to O(alpha T^2 / 12).
:func:`imu_reading` is the instantaneous value at one instant.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from balancin_common.constants import STANDARD_GRAVITY


class ImuReading(NamedTuple):
    """Perfect IMU output; trailing axis holds the components.

    orientation: quaternion (x, y, z, w), body -> world, shape (..., 4).
    angular_velocity: body-frame rate [rad/s], shape (..., 3).
    specific_force: body-frame specific force [m/s^2], shape (..., 3).
    """

    orientation: np.ndarray
    angular_velocity: np.ndarray
    specific_force: np.ndarray


def imu_reading(theta, omega, alpha, r: float = 0.0, g: float = STANDARD_GRAVITY) -> ImuReading:
    """Perfect IMU reading for an IMU at ``r`` [m] along body +y.

    Args:
        theta: angle [rad], scalar or array.
        omega: angular rate [rad/s], broadcastable with theta.
        alpha: angular acceleration [rad/s^2], broadcastable with theta.
        r: mount distance from the pivot along body +y [m] (negative is
            toward rotor 2).
        g: gravitational acceleration [m/s^2].

    Returns:
        ImuReading with arrays of shape ``broadcast_shape + (4,)`` and
        ``broadcast_shape + (3,)``; for scalar inputs (4,) and (3,).
    """
    th, w, a = np.broadcast_arrays(
        np.asarray(theta, dtype=float),
        np.asarray(omega, dtype=float),
        np.asarray(alpha, dtype=float),
    )
    zero = np.zeros_like(th)
    half = 0.5 * th
    quat = np.stack([np.sin(half), zero, zero, np.cos(half)], axis=-1)
    gyro = np.stack([w, zero, zero], axis=-1)
    f_y = g * np.sin(th) - r * w * w
    f_z = g * np.cos(th) + r * a
    force = np.stack([zero, f_y, f_z], axis=-1)
    return ImuReading(quat, gyro, force)


def mount_position(theta, r: float):
    """World position [m] of the mount point ``r`` along body +y."""
    th = np.asarray(theta, dtype=float)
    return np.stack([np.zeros_like(th), r * np.cos(th), r * np.sin(th)], axis=-1)


def interval_mean_reading(
    theta, omega, h: float, r: float = 0.0, g: float = STANDARD_GRAVITY
) -> ImuReading:
    """Interval-mean IMU output from sub-step samples (module docstring).

    Args:
        theta: angles [rad] at the sub-step instants s_0 .. s_n (n >= 1),
            equally spaced by ``h``; s_0 = t_{k-1}, s_n = t_k.
        omega: rates [rad/s] at the same instants.
        h: sub-step [s]; the interval is T = n h.
        r: mount distance from the pivot along body +y [m].
        g: gravitational acceleration [m/s^2].

    Returns:
        ImuReading of shapes (4,), (3,), (3,): orientation at t_k (an
        instant, like the ground truth), mean body rate and mean specific
        force over (t_{k-1}, t_k].
    """
    th = np.asarray(theta, dtype=float)
    w = np.asarray(omega, dtype=float)
    if th.ndim != 1 or th.shape != w.shape or th.size < 2:
        raise ValueError('theta and omega must be 1-D, same length >= 2')
    n = th.size - 1
    T = n * float(h)

    def mean(x):  # trapezoid mean over the n sub-steps
        return (0.5 * (x[0] + x[-1]) + x[1:-1].sum()) / n

    half = 0.5 * th[-1]
    quat = np.array([math.sin(half), 0.0, 0.0, math.cos(half)])
    gyro = np.array([(th[-1] - th[0]) / T, 0.0, 0.0])
    f_y = g * mean(np.sin(th)) - r * mean(w * w)
    f_z = g * mean(np.cos(th)) + r * (w[-1] - w[0]) / T
    return ImuReading(quat, gyro, np.array([0.0, f_y, f_z]))
