"""Replay a recorded chain's raw IMU through a filter core (no ROS).

A node publishes what REP-145 has room for: the tilt variance in
``imu/data`` and the bias estimates, but not the rest of its covariance.  The
report needs more (the accelerometer-bias sigma over time, which shows where
the biases become observable), so it runs the same core
(``balancin_kf.batch.estimator_batch``, equal to TiltEstimator.process) on
the recorded ``imu/data_raw`` with the node's defaults and saturation rule.
The replay is only used if its tilt equals the published estimate: the caller
checks ``max |theta_replay - theta_published|``.
"""

from __future__ import annotations

import numpy as np

from balancin_imu.catalog import load_profile
from balancin_kf.batch import estimator_batch
from balancin_kf.estimator import SATURATION_FRACTION, TiltEstimator
from balancin_kf.noise import filter_noise


def replay(kind: str, profile: str, t, gyro_x, f_y, f_z, **options) -> dict:
    """estimator_batch output of filter ``kind`` on the arrays (stamps [s],
    gyro x [rad/s], f_y, f_z [m/s^2]) with the profile's noise at the median
    sample period (``profile``: a catalog name or a loaded profile); options go to
    TiltEstimator (node parameters)."""
    t = np.asarray(t, dtype=float)
    prof = load_profile(profile) if isinstance(profile, str) else profile
    noise = filter_noise(prof, float(np.median(np.diff(t))))
    est = TiltEstimator(kind=kind, noise=noise, **options)
    rng = prof.accel.axis('range') * SATURATION_FRACTION
    fy, fz = np.asarray(f_y, dtype=float), np.asarray(f_z, dtype=float)
    sat = (np.abs(fy) >= rng[1]) | (np.abs(fz) >= rng[2])
    return estimator_batch(est, t, np.asarray(gyro_x, dtype=float), fy, fz, sat)
