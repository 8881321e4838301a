"""Lever-arm removal, unequal-variance tilt, bias sensitivity, accel-bias noise model."""

import math

import numpy as np
import pytest

from balancin_kf.leverarm import remove_lever_arm
from balancin_kf.noise import AccelBiasModel, accel_bias_model, filter_noise
from balancin_kf.tilt import TiltSensor, sensitivity, tilt_with_variances
from balancin_sim.kinematics import imu_reading

G = 9.80665


def test_exact_rates_give_back_the_gravity_components():
    """With the true rates the corrected force is g (sin th, cos th) exactly,
    and the added variances are the propagated gyro noise."""
    th, w0, w1, dt, r = 0.3, 1.0, 1.2, 0.01, 0.25
    alpha = (w1 - w0) / dt
    f = imu_reading(th, w1, alpha, r, G).specific_force
    c = remove_lever_arm(f[1], f[2], w1, w0, dt, r, 0.07, 1e-4, 1e-6)
    assert c.f_y == pytest.approx(G * math.sin(th), rel=1e-12)
    assert c.f_z == pytest.approx(G * math.cos(th), rel=1e-12)
    assert c.var_y == pytest.approx(0.07**2 + (2 * r * w1) ** 2 * (1e-4 + 1e-6), rel=1e-12)
    assert c.var_z == pytest.approx(0.07**2 + 2 * r * r * 1e-4 / dt**2, rel=1e-12)
    z = remove_lever_arm(f[1], f[2], w1, w0, dt, 0.0, 0.07, 1e-4)
    assert (z.f_y, z.f_z, z.var_y, z.var_z) == (f[1], f[2], 0.07**2, 0.07**2)


def test_unequal_variance_tilt_matches_monte_carlo():
    rng = np.random.default_rng(2)
    th, vy, vz = 0.4, 0.004, 0.09
    m = tilt_with_variances('atan2', G * math.sin(th), G * math.cos(th), vy, vz)
    fy = G * math.sin(th) + rng.normal(0, math.sqrt(vy), 200_000)
    fz = G * math.cos(th) + rng.normal(0, math.sqrt(vz), 200_000)
    var = np.var(np.arctan2(fy, fz))
    assert m.theta == pytest.approx(th, abs=1e-12)
    assert m.R == pytest.approx(var, rel=0.02)  # 200k samples: 0.3 % std
    equal = tilt_with_variances('atan2', 1.0, 9.7, 0.01, 0.01)
    assert equal.R == pytest.approx(0.01 / (1.0 + 9.7**2), rel=1e-12)


def test_sensitivity_is_the_bias_derivative_of_the_tilt():
    th, eps = 0.25, 1e-6
    fy, fz = G * math.sin(th), G * math.cos(th)
    h = sensitivity('atan2', fy, fz)
    assert h[0] == pytest.approx(
        (math.atan2(fy + eps, fz) - math.atan2(fy - eps, fz)) / (2 * eps), rel=1e-6
    )
    assert h[1] == pytest.approx(
        (math.atan2(fy, fz + eps) - math.atan2(fy, fz - eps)) / (2 * eps), rel=1e-6
    )
    assert h == pytest.approx((math.cos(th) / G, -math.sin(th) / G), rel=1e-12)
    ha = sensitivity('asin', fy, fz)
    assert ha[0] == pytest.approx(1.0 / (G * math.cos(th)), rel=1e-9) and ha[1] == 0.0


def test_midpoint_shift():
    assert TiltSensor().at_stamp(0.1, 2.0, 0.01) == pytest.approx(0.11)


def test_accel_bias_model_from_the_catalog_fields():
    class Acc:
        noise_density = 0.0067
        static_bias = (0.0, 0.098, 0.05)
        bias_instability = (0.0, 0.002, 0.001)
        corr_time = (math.inf, 100.0, math.inf)
        random_walk = 0.0

    m = accel_bias_model(Acc())
    assert m.static == (0.098, 0.05)
    assert m.prior_var(0) == pytest.approx(0.098**2 + 0.002**2)
    assert m.prior_var(1) == pytest.approx(0.05**2)  # tau = inf: walk starts at 0
    assert m.walk_density(0) == pytest.approx(math.sqrt(2 * 0.002**2 / 100.0))
    assert m.walk_density(1) == pytest.approx(0.001)
    assert not m.is_zero() and AccelBiasModel().is_zero()

    class Prof:
        gyro = Acc()
        accel = Acc()

    assert filter_noise(Prof(), 0.01).accel_bias == m
