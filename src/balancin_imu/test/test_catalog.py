"""Catalog loading, SI conversion of the 3DM-GX1 profile, overrides, validation."""

import math

import pytest

from balancin_imu.catalog import (
    AxisErrors,
    SensorProfile,
    load_catalog,
    load_profile,
    profile_names,
    validate,
)

R = math.pi / 180
G0 = 9.80665


def test_every_profile_loads_and_validates():
    names = profile_names()
    assert {'3dm_gx1', 'adis16405', 'adis16488', 'ideal'} <= set(names)
    for name in names:
        p = load_profile(name)
        assert isinstance(p, SensorProfile) and p.name == name
        assert isinstance(p.gyro, AxisErrors) and isinstance(p.accel, AxisErrors)
        assert validate(p) is p
        assert p.description


def test_3dm_gx1_si_values_match_hand_conversion():
    p = load_profile('3dm_gx1')
    g, a = p.gyro, p.accel
    # 3.5 deg/sqrt(h) * pi/180 / 60 = 1.0181e-3 rad/s/sqrt(Hz)
    assert g.noise_density == pytest.approx(1.0181087e-3, rel=1e-7)
    # 0.4 m/s/sqrt(h) / 60 = 6.6667e-3 m/s^2/sqrt(Hz)
    assert a.noise_density == pytest.approx(6.6666667e-3, rel=1e-7)
    assert g.static_bias == pytest.approx(0.7 * R)  # 1.2217e-2 rad/s
    assert a.static_bias == pytest.approx(10e-3 * G0)  # 0.0980665 m/s^2
    assert g.bias_instability == pytest.approx(0.02 * R)  # 3.4907e-4 rad/s
    assert a.bias_instability == pytest.approx(0.2e-3 * G0)  # 1.9613e-3 m/s^2
    assert g.corr_time == 100.0 and a.corr_time == 100.0
    assert g.range == pytest.approx(300 * R)  # 5.2360 rad/s
    assert a.range == pytest.approx(5 * G0)  # 49.033 m/s^2
    assert g.bits == 16 and a.bits == 16 and isinstance(g.bits, int)
    assert 'estimate' in p.sources['gyro.corr_time']
    assert 'estimate' not in p.sources['gyro.noise_density']


def test_navego_adis_figures():
    p = load_profile('adis16488')
    assert p.gyro.noise_density == pytest.approx(0.3 * R / 60)
    assert p.gyro.bias_instability == pytest.approx(6.5 * R / 3600)
    assert p.accel.noise_density == pytest.approx(0.029 / 60)
    q = load_profile('adis16405')
    assert q.gyro.static_bias == pytest.approx(3 * R)
    assert q.accel.static_bias == pytest.approx(50e-3 * G0)


def test_ideal_is_all_off():
    p = load_profile('ideal')
    for e in (p.gyro, p.accel):
        assert e.noise_density == e.static_bias == e.bias_instability == e.random_walk == 0
        assert e.range == math.inf and e.bits == 0


def test_unknown_profile_lists_valid_names():
    with pytest.raises(
        ValueError, match=r"unknown IMU profile 'nope'; valid profiles: .*3dm_gx1.*ideal"
    ):
        load_profile('nope')


def test_overrides_applied_in_si():
    p = load_profile(
        '3dm_gx1',
        {'gyro.noise_density': 1e-3, 'accel.bits': 12, 'gyro.corr_time': [100, 100, math.inf]},
    )
    assert p.gyro.noise_density == 1e-3
    assert p.accel.bits == 12
    assert p.gyro.corr_time == (100.0, 100.0, math.inf)
    assert p.accel.noise_density == pytest.approx(0.4 / 60)  # untouched


@pytest.mark.parametrize(
    'key, value, message',
    [
        ('gyro.noise_density', -1e-3, r'gyro\.noise_density must be >= 0'),
        ('accel.static_bias', -0.1, r'accel\.static_bias must be >= 0'),
        ('gyro.bias_instability', [0, -1, 0], r'gyro\.bias_instability must be >= 0'),
        ('accel.random_walk', -1.0, r'accel\.random_walk must be >= 0'),
        ('gyro.corr_time', 0.0, r'gyro\.corr_time must be > 0 \(inf for random walk\)'),
        ('accel.corr_time', -5, r'accel\.corr_time must be > 0 \(inf for random walk\)'),
        ('gyro.bits', 1, r'gyro\.bits must be 0 \(off\) or >= 2'),
        ('accel.bits', 12.5, r'accel\.bits must be an integer: 0 \(off\) or >= 2'),
        ('gyro.range', 0.0, r'gyro\.range must be > 0'),
        ('accel.range', -3.0, r'accel\.range must be > 0'),
        ('gyro.noise_density', [1, 2], r'gyro\.noise_density must be a scalar or a list of 3'),
        (
            'gyro.noise_densty',
            1.0,
            r"unknown override 'gyro.noise_densty'; valid keys: .*gyro\.noise_density",
        ),
    ],
)
def test_bad_overrides_refused_with_field_and_range(key, value, message):
    with pytest.raises(ValueError, match=message):
        load_profile('3dm_gx1', {key: value})


def test_validate_refuses_quantisation_without_range():
    with pytest.raises(ValueError, match=r'gyro\.bits'):
        load_profile('ideal', {'gyro.bits': 12})


def test_extra_yaml_adds_a_sensor_and_checks_units(tmp_path):
    extra = tmp_path / 'mine.yaml'
    extra.write_text("""
profiles:
  my_imu:
    description: test sensor
    sources: {ds: my datasheet}
    gyro:
      noise_density: {value: [0.1, 0.2, 0.3], unit: deg/sqrt(h), source: ds, estimate: false}
    accel:
      static_bias: {value: 1, unit: mg, source: ds, estimate: true}
""")
    catalog = load_catalog(extra_paths=[extra])
    assert 'my_imu' in catalog and '3dm_gx1' in catalog
    p = load_profile('my_imu', extra_paths=[extra])
    assert p.gyro.noise_density == pytest.approx((0.1 * R / 60, 0.2 * R / 60, 0.3 * R / 60))
    assert p.accel.static_bias == pytest.approx(1e-3 * G0)
    assert p.gyro.corr_time == math.inf and p.accel.bits == 0  # defaults = off

    bad = tmp_path / 'bad.yaml'
    bad.write_text('profiles:\n  b:\n    gyro:\n      noise_density: {value: 1, unit: mg}\n')
    with pytest.raises(ValueError, match=r"gyro\.noise_density unit 'mg' converts to m/s\^2"):
        load_catalog(extra_paths=[bad])
    dup = tmp_path / 'dup.yaml'
    dup.write_text('profiles:\n  ideal: {}\n')
    with pytest.raises(ValueError, match='already defined'):
        load_catalog(extra_paths=[dup])
    unk = tmp_path / 'unk.yaml'
    unk.write_text('profiles:\n  u:\n    gyro:\n      noise_density: {value: 1, unit: parsec}\n')
    with pytest.raises(ValueError, match="unknown unit 'parsec'"):
        load_catalog(extra_paths=[unk])


def test_profiles_are_frozen():
    p = load_profile('3dm_gx1')
    with pytest.raises(Exception):
        p.gyro.noise_density = 0.0
