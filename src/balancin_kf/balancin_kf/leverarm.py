"""Lever-arm removal for an IMU mounted at r [m] along the bar (body +y).

The accelerometer at r reads (kinematics.py, interval means)::

    f_y = g sin th - r <omega^2>        centripetal
    f_z = g cos th + r <alpha>          tangential

The filter removes both with its own estimates, the bias-corrected gyro
omega_k = u_k - b_hat (mean rate over (t_{k-1}, t_k]) and the mount
distance r (a parameter)::

    f_y' = f_y + r omega_k^2
    f_z' = f_z - r alpha_k,      alpha_k = (omega_k - omega_{k-1}) / dt_k

and adds the variance of what it subtracted to the measurement noise::

    var_y += (2 r omega_k)^2 (sigma_g^2 + P_bb)
    var_z += 2 r^2 sigma_g^2 / dt_k^2          (difference of two samples)

with sigma_g^2 = sigma_v^2 / dt the per-sample gyro white-noise variance
(the bias cancels in the difference).  alpha_k is the difference of two
interval means: it is centred half a sample earlier than <alpha> over the
current interval, an error of about r alpha_dot dt / 2 that stays below the
added noise for the seesaw's motor lag (20 ms) and is not modelled.
"""

from __future__ import annotations

from typing import NamedTuple


class CorrectedForce(NamedTuple):
    """Specific force with the lever arm removed, and its noise variances.

    f_y, f_z [m/s^2]; var_y, var_z [m^2/s^4] (sensor noise + removal noise).
    """

    f_y: float
    f_z: float
    var_y: float
    var_z: float


def remove_lever_arm(
    f_y: float,
    f_z: float,
    rate: float,
    rate_prev: float,
    dt: float,
    r: float,
    sigma_a: float,
    rate_var: float,
    bias_var: float = 0.0,
) -> CorrectedForce:
    """Lever-arm-free specific force (module docstring).

    Args:
        f_y, f_z: measured specific force [m/s^2].
        rate, rate_prev: bias-corrected gyro of this and the previous sample [rad/s].
        dt: time between the two samples [s] (> 0).
        r: mount distance from the pivot along body +y [m].
        sigma_a: per-sample accelerometer noise std [m/s^2].
        rate_var: per-sample gyro white-noise variance sigma_v^2 / dt [rad^2/s^2].
        bias_var: gyro-bias variance P_bb [rad^2/s^2].
    """
    var = sigma_a * sigma_a
    if r == 0.0:
        return CorrectedForce(f_y, f_z, var, var)
    alpha = (rate - rate_prev) / dt
    return CorrectedForce(
        f_y + r * rate * rate,
        f_z - r * alpha,
        var + (2.0 * r * rate) ** 2 * (rate_var + bias_var),
        var + 2.0 * r * r * rate_var / (dt * dt),
    )
