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
``T``: delta-angle / T and delta-velocity / T.  The simulation
(simulation.closed_loop and Simulation.run) gives that output from the physics
sub-steps ``t_{k-1} = s_0 < ... < s_n = t_k``::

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
from balancin_common.jit import jit


class ImuReading(NamedTuple):
    """Perfect IMU output; trailing axis holds the components.

    orientation: quaternion (x, y, z, w), body -> world, shape (..., 4).
    angular_velocity: body-frame rate [rad/s], shape (..., 3).
    specific_force: body-frame specific force [m/s^2], shape (..., 3).
    """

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
    """Perfect IMU reading (``reading``) for an IMU at ``r`` [m] along body +y.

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
