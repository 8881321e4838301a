"""Seeded closed-loop runs (simulator core -> error model batch -> TiltEstimator):
the maneuver fix, the consider filter's honest sigma, the lever-arm removal.

Statistical tolerance of a std / sigma ratio: the steady-state tilt error of
the course filter is close to an AR(1) sequence with rho = 1 - K_theta
(Farrenkopf gain), so N samples carry N_eff = N (1 - rho) / (1 + rho)
independent ones and the sample std has a relative std of 1 / sqrt(2 N_eff).
The tests use 4 of those (two-sided p ~ 6e-5), which must fit in the
issue's band [0.8, 1.25].
"""

import math

import numpy as np
import pytest

from balancin_imu.catalog import load_profile
from balancin_imu.error_model import ImuErrorModel
from balancin_kf.estimator import Result, TiltEstimator
from balancin_kf.farrenkopf import steady_state
from balancin_kf.noise import filter_noise
from balancin_sim.simulation import Simulation

DURATION, CUT, DT = 60.0, 20.0, 0.01
SEEDS = range(8)
NO_ACCEL_BIAS = {'accel.static_bias': 0.0, 'accel.bias_instability': 0.0}


@pytest.fixture(scope='module')
def runs():
    """Perfect-IMU data of the default scenario (square wave +-10 deg, 8 s)."""
    return {
        key: Simulation(output_rate=100.0, imu_output=out, imu_offset=r).run(DURATION)
        for key, out, r in (
            ('mean', 'mean', 0.0),
            ('inst', 'instantaneous', 0.0),
            ('offset', 'mean', 0.2),
        )
    }


def errors(truth, profile, seeds=SEEDS, **kw):
    """(tilt errors, published sigmas) after the cut, concatenated over seeds, per seed."""
    noise = filter_noise(profile, DT)
    keep = truth['t'] >= CUT
    out = []
    for seed in seeds:
        gyro, force = ImuErrorModel(profile, DT, seed=seed).generate(
            truth['imu_gyro'], truth['imu_specific_force']
        )
        est = TiltEstimator(noise=noise, **kw)
        th, sg = np.empty(len(gyro)), np.empty(len(gyro))
        for k, t in enumerate(truth['t']):
            r = est.process(t, gyro[k, 0], force[k, 1], force[k, 2])
            assert isinstance(r, Result)
            th[k], sg[k] = r.theta, math.sqrt(r.P[0, 0])
        out.append(((th - truth['theta'])[keep], sg[keep]))
    return out


def std_ratio(per_seed):
    """Error std (each seed's mean removed) over the rms published sigma."""
    e = np.concatenate([x - x.mean() for x, _ in per_seed])
    s = np.concatenate([s for _, s in per_seed])
    return math.sqrt(np.mean(e * e) / np.mean(s * s))


def tolerance(profile, n):
    noise = filter_noise(profile, DT)
    k = steady_state(noise.sigma_v, noise.sigma_u, noise.sigma_theta_level(), DT).gain[0]
    rho = 1.0 - k
    n_eff = n * (1.0 - rho) / (1.0 + rho)
    tol = 4.0 / math.sqrt(2.0 * n_eff)
    assert tol < 0.2  # the test can tell 0.8 and 1.25 from 1
    return tol


def test_course_filter_std_matches_sigma_after_the_maneuver_fix(runs):
    """No accelerometer bias: error std / published sigma within 4 sampling sigmas
    of 1 with the interval-mean convention; the old instantaneous data (with the
    filter's mean-rate integration) are outside, so the test sees the spikes."""
    prof = load_profile('3dm_gx1', NO_ACCEL_BIAS)
    fixed = errors(runs['mean'], prof, kind='consider')
    tol = tolerance(prof, sum(len(e) for e, _ in fixed))
    ratio = std_ratio(fixed)
    assert abs(ratio - 1.0) <= tol, (ratio, tol)
    old = errors(runs['inst'], prof, seeds=range(3), kind='consider', imu_output='instantaneous')
    assert std_ratio(old) > 1.0 + tol
    # and the midpoint alignment is part of the fix: mean data without it are off too
    unaligned = errors(
        runs['mean'], prof, seeds=range(3), kind='consider', imu_output='instantaneous'
    )
    assert std_ratio(unaligned) > 1.0 + tol


def test_consider_keeps_97_percent_within_3_sigma_on_3dm_gx1(runs):
    """Full 3DM-GX1 profile (10 mg accelerometer bias): with consider on the
    published sigma covers the bias floor; without it almost nothing is inside."""
    prof = load_profile('3dm_gx1')
    on = errors(runs['mean'], prof, seeds=range(5), kind='consider')
    e = np.concatenate([x for x, _ in on])
    s = np.concatenate([s for _, s in on])
    assert np.mean(np.abs(e) <= 3.0 * s) >= 0.97
    off = errors(runs['mean'], prof, seeds=range(2), kind='kalman')
    e = np.concatenate([x for x, _ in off])
    s = np.concatenate([s for _, s in off])
    assert np.mean(np.abs(e) <= 3.0 * s) < 0.5


def test_bias_aware_filter_beats_the_bias_floor(runs):
    """Full profile: the bias-aware EKF removes most of the 0.58 deg floor and
    keeps >= 97 % of its samples within its own 3 sigma."""
    prof = load_profile('3dm_gx1')
    per = errors(runs['mean'], prof, seeds=range(3), kind='bias_kalman')
    e = np.concatenate([x for x, _ in per])
    s = np.concatenate([s for _, s in per])
    assert math.degrees(math.sqrt(np.mean(e * e))) < 0.2
    assert np.mean(np.abs(e) <= 3.0 * s) >= 0.97


@pytest.mark.parametrize('kind', ['consider', 'bias_kalman'])
def test_lever_arm_removed_for_an_offset_imu(runs, kind):
    """IMU 0.2 m from the pivot, no accelerometer bias: with imu_offset the
    filter's std / sigma stays within tolerance; ignoring the offset it does not."""
    prof = load_profile('3dm_gx1', NO_ACCEL_BIAS)
    good = errors(runs['offset'], prof, kind=kind, imu_offset=0.2)
    tol = tolerance(prof, sum(len(e) for e, _ in good))
    assert abs(std_ratio(good) - 1.0) <= tol
    bad = errors(runs['offset'], prof, seeds=range(2), kind=kind)
    assert std_ratio(bad) > 1.0 + tol
