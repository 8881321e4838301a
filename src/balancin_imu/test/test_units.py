"""Every datasheet -> SI conversion against a hand calculation.

pi/180 = 0.017453292519943295, g0 = 9.80665, sqrt(1 h) = 60 sqrt(s).
rel=1e-12 because the hand numbers are written with ~14 digits.
"""

import math

import pytest

from balancin_imu import units as u

R = 0.017453292519943295  # pi/180


@pytest.mark.parametrize(
    'value, unit, expected, dim',
    [
        # ARW: 3.5 deg/sqrt(h) = 3.5*pi/180/60 = 0.061086524/60 = 1.0181087e-3 rad/s/sqrt(Hz)
        (3.5, 'deg/sqrt(h)', 1.0181087303300e-3, 'rad/s/sqrt(Hz)'),
        # VRW: 0.4 m/s/sqrt(h) = 0.4/60 = 6.6666667e-3 m/s^2/sqrt(Hz)
        (0.4, 'm/s/sqrt(h)', 6.666666666667e-3, 'm/s^2/sqrt(Hz)'),
        # 0.7 deg/s = 0.7*0.0174532925 = 1.2217305e-2 rad/s
        (0.7, 'deg/s', 1.2217304763960e-2, 'rad/s'),
        # 6.5 deg/h = 6.5*pi/180/3600 = 0.113446401/3600 = 3.1512889e-5 rad/s
        (6.5, 'deg/h', 3.151288925308e-5, 'rad/s'),
        # 10 mg = 10e-3*9.80665 = 0.0980665 m/s^2
        (10, 'mg', 0.0980665, 'm/s^2'),
        # 50 ug = 50e-6*9.80665 = 4.903325e-4 m/s^2
        (50, 'ug', 4.903325e-4, 'm/s^2'),
        # 5 g = 49.03325 m/s^2
        (5, 'g', 49.03325, 'm/s^2'),
        # RRW 2 deg/h/sqrt(h) = 2*pi/180/3600/60 = 0.034906585/216000 = 1.6160456e-7 rad/s^2/sqrt(Hz)
        (2, 'deg/h/sqrt(h)', 1.616045613581e-7, 'rad/s^2/sqrt(Hz)'),
        # 0.01 deg/s/sqrt(s) = 1.7453293e-4 rad/s^2/sqrt(Hz)
        (0.01, 'deg/s/sqrt(s)', 1.7453292519943e-4, 'rad/s^2/sqrt(Hz)'),
        # 0.6 deg/s/sqrt(h) = 0.6*pi/180/60 = 1.7453293e-4
        (0.6, 'deg/s/sqrt(h)', 1.7453292519943e-4, 'rad/s^2/sqrt(Hz)'),
        # 0.005 deg/s/sqrt(Hz) = 8.7266463e-5 rad/s/sqrt(Hz)
        (0.005, 'deg/s/sqrt(Hz)', 8.726646259972e-5, 'rad/s/sqrt(Hz)'),
        # 18 deg/h/sqrt(Hz) = 18*pi/180/3600 = 8.7266463e-5 rad/s/sqrt(Hz)
        (18, 'deg/h/sqrt(Hz)', 8.726646259972e-5, 'rad/s/sqrt(Hz)'),
        # 0.2 mg/sqrt(Hz) = 0.2e-3*9.80665 = 1.96133e-3 m/s^2/sqrt(Hz)
        (0.2, 'mg/sqrt(Hz)', 1.96133e-3, 'm/s^2/sqrt(Hz)'),
        # 100 ug/sqrt(Hz) = 1e-4*9.80665 = 9.80665e-4 m/s^2/sqrt(Hz)
        (100, 'ug/sqrt(Hz)', 9.80665e-4, 'm/s^2/sqrt(Hz)'),
        # accel RRW 36 m/s/h/sqrt(h) = 36/3600/60 = 1.6666667e-4 m/s^3/sqrt(Hz)
        (36, 'm/s/h/sqrt(h)', 1.666666666667e-4, 'm/s^3/sqrt(Hz)'),
        # 0.3 m/s^2/sqrt(h) = 0.3/60 = 5e-3
        (0.3, 'm/s^2/sqrt(h)', 5e-3, 'm/s^3/sqrt(Hz)'),
        # 6 mg/sqrt(h) = 6e-3*9.80665/60 = 9.80665e-4
        (6, 'mg/sqrt(h)', 9.80665e-4, 'm/s^3/sqrt(Hz)'),
        # 60 ug/sqrt(h) = 60e-6*9.80665/60 = 9.80665e-6
        (60, 'ug/sqrt(h)', 9.80665e-6, 'm/s^3/sqrt(Hz)'),
        # 0.2 % = 2e-3 ; 150 ppm = 1.5e-4
        (0.2, '%', 2e-3, '1'),
        (150, 'ppm', 1.5e-4, '1'),
        # 3 mrad = 3e-3 rad ; 0.5 deg = 8.7266463e-3 rad
        (3, 'mrad', 3e-3, 'rad'),
        (0.5, 'deg', 8.726646259972e-3, 'rad'),
        # 2 h = 7200 s
        (2, 'h', 7200.0, 's'),
        (16, 'bit', 16.0, 'bit'),
    ],
)
def test_to_si_against_hand_calculation(value, unit, expected, dim):
    assert u.to_si(value, unit) == pytest.approx(expected, rel=1e-12)
    assert u.si_unit(unit) == dim


def test_table_formulas():
    assert u.to_si(3.5, 'deg/sqrt(h)') == pytest.approx(3.5 * R / 60, rel=1e-15)
    assert u.to_si(0.4, 'm/s/sqrt(h)') == pytest.approx(0.4 / 60, rel=1e-15)
    assert u.to_si(1.0, 'mg') == pytest.approx(9.80665e-3, rel=1e-15)
    assert u.to_si(3600.0, 'deg/h') == pytest.approx(R, rel=1e-15)
    assert u.G0 == 9.80665


def test_inf_and_vectors_pass_through():
    assert u.to_si(math.inf, 'deg/s') == math.inf
    v = u.to_si([1, 2, 3], 'mg')
    assert v.shape == (3,) and v[2] == pytest.approx(3 * 9.80665e-3, rel=1e-15)


def test_unknown_unit_is_refused_with_list():
    with pytest.raises(ValueError) as exc:
        u.to_si(1.0, 'furlong/fortnight')
    msg = str(exc.value)
    assert 'furlong/fortnight' in msg and 'deg/sqrt(h)' in msg and 'mg' in msg
