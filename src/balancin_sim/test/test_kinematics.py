"""Perfect IMU kinematics: static values and lever-arm terms."""

import math

import numpy as np
import pytest

from balancin_sim.kinematics import imu_reading, mount_position

G = 9.80665


def test_static_level():
    """Level and at rest: identity quaternion, f = (0, 0, g)."""
    q, w, f = imu_reading(0.0, 0.0, 0.0, r=0.2, g=G)
    assert np.array_equal(q, [0, 0, 0, 1])
    assert np.array_equal(w, [0, 0, 0])
    assert np.allclose(f, [0, 0, G], rtol=0, atol=1e-15)


def test_static_tilted():
    """At rest, tilted 30 deg: f = (0, g sin th, g cos th), any r."""
    th = math.radians(30.0)
    q, w, f = imu_reading(th, 0.0, 0.0, r=0.3, g=G)
    assert np.allclose(q, [math.sin(th / 2), 0, 0, math.cos(th / 2)])
    assert np.allclose(f, [0, G * 0.5, G * math.sqrt(3) / 2], atol=1e-14)
    assert math.isclose(np.linalg.norm(q), 1.0)


def test_gyro_and_lever_terms():
    """omega on x; -r omega^2 on y; +r alpha on z (level bar)."""
    q, w, f = imu_reading(0.0, 2.0, 3.0, r=0.5, g=G)
    assert np.array_equal(w, [2.0, 0, 0])
    assert np.allclose(f, [0, -0.5 * 4.0, G + 0.5 * 3.0])


def _rot_x_transpose(th, v):
    """Rotate world vector v into the body frame (R_x(th)^T v)."""
    c, s = math.cos(th), math.sin(th)
    return np.array([v[0], c * v[1] + s * v[2], -s * v[1] + c * v[2]])


@pytest.mark.parametrize('r', [0.25, -0.1])
def test_lever_arm_against_finite_differences(r):
    """Specific force vs central 2nd difference of the mount position.

    theta(t) = 0.6 sin(1.7 t) + 0.3 t; h = 1e-4 s gives truncation error
    ~ h^2/12 * |p''''| ~ 1e-9 * 10 and round-off ~ 4 eps r / h^2 ~ 1e-8
    m/s^2, well inside the 1e-6 tolerance.
    """

    def th(t):
        return 0.6 * math.sin(1.7 * t) + 0.3 * t

    h = 1e-4
    for t in (0.0, 0.4, 1.3, 2.9):
        theta = th(t)
        omega = 0.6 * 1.7 * math.cos(1.7 * t) + 0.3
        alpha = -0.6 * 1.7**2 * math.sin(1.7 * t)
        acc = (
            mount_position(th(t + h), r)
            - 2 * mount_position(theta, r)
            + mount_position(th(t - h), r)
        ) / h**2
        f_world = acc + np.array([0.0, 0.0, G])
        expected = _rot_x_transpose(theta, f_world)
        _, _, f = imu_reading(theta, omega, alpha, r=r, g=G)
        assert np.allclose(f, expected, rtol=0, atol=1e-6)


def test_vectorised_matches_scalar():
    """Array inputs give the stacked scalar readings, shapes (N, 4/3)."""
    th = np.linspace(-1, 1, 7)
    w = np.linspace(2, -2, 7)
    a = np.linspace(-5, 5, 7)
    q, gy, f = imu_reading(th, w, a, r=0.15, g=G)
    assert q.shape == (7, 4) and gy.shape == (7, 3) and f.shape == (7, 3)
    for i in range(7):
        qi, gi, fi = imu_reading(th[i], w[i], a[i], r=0.15, g=G)
        assert np.array_equal(q[i], qi)
        assert np.array_equal(gy[i], gi)
        assert np.array_equal(f[i], fi)
