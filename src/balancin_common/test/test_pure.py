"""The pure shared helpers: range checks, stamp conversions, the graph contract."""

import math
from types import SimpleNamespace

import pytest

from balancin_common import graph, stamps
from balancin_common.constants import STANDARD_GRAVITY
from balancin_common.validate import Range, check_range


def test_standard_gravity_is_the_cgpm_value():
    assert STANDARD_GRAVITY == 9.80665


@pytest.mark.parametrize(
    'rng,text',
    [
        (Range(), '(-inf, inf)'),
        (Range(0.0, None, low_open=True), '(0, inf)'),
        (Range(0.0, 10.0), '[0, 10]'),
        (Range(None, 1.0, high_open=True), '(-inf, 1)'),
    ],
)
def test_range_text(rng, text):
    assert rng.text() == text


def test_range_check_accepts_inside_refuses_outside_and_nonfinite():
    r = Range(0.0, 1.0, low_open=True)
    assert r.check('x', 1) == 1.0 and isinstance(r.check('x', 1), float)
    for bad in (0.0, 1.5, math.nan, math.inf, 'a', True, None):
        with pytest.raises(ValueError, match=r'^x must be in \(0, 1\], got'):
            r.check('x', bad)
    assert check_range('y', 5.0, 0.0, math.inf) == 5.0  # inf bound = unbounded
    with pytest.raises(ValueError, match=r'^y must be in \[0, inf\)'):
        check_range('y', -1.0, 0.0, math.inf)


@pytest.mark.parametrize('t', [0.0, 0.5, 1.999999999, 12345.000000001, 1e9 + 0.25])
def test_stamp_round_trip(t):
    sec, nsec = stamps.split_seconds(t)
    assert 0 <= nsec < stamps.NS_PER_S
    st = SimpleNamespace(sec=sec, nanosec=nsec)
    assert stamps.to_seconds(st) == pytest.approx(t, abs=1e-6)
    assert stamps.split_ns(stamps.to_ns(st)) == (sec, nsec)


def test_seconds_rounding_carries_into_the_next_second():
    assert stamps.split_seconds(0.9999999999) == (1, 0)


def test_graph_names_are_unique_and_typed():
    names = [t.name for t in graph.TOPICS]
    assert len(names) == len(set(names))
    assert graph.IMU_RAW.type_name == 'sensor_msgs/msg/Imu'
    assert graph.DIAGNOSTICS.type_name == 'diagnostic_msgs/msg/DiagnosticArray'
    # absolute names stay absolute under a prefix, relative ones move
    assert graph.CLOCK.under('gx1/') == '/clock'
    assert graph.IMU_FILTERED.under(graph.filter_prefix('complementary')) == (
        'complementary/imu/data'
    )
    assert graph.filter_places(['consider', 'mahony']) == [
        ('consider', 'balancin_kf', ''),
        ('mahony', 'balancin_mahony', 'mahony/'),
    ]
    rec = graph.recorded_topics(['complementary'])
    assert rec['complementary/balancin/estimate'] == 'sensor_msgs/msg/JointState'
    assert set(names) - {t.name for t in graph.CONTROL} <= set(rec)
    assert not {t.name for t in graph.CONTROL} & set(rec)


def test_per_sample_topics_under_any_namespace_or_prefix():
    for t in graph.TOPICS:
        for ns in ('/', '/gx1/', '/gx1/complementary/', '/a/b/course/'):
            name = t.name if t.name.startswith('/') else ns + t.name
            assert graph.per_sample(name) is t.per_sample, name
    assert not graph.per_sample('/gx1/clock')  # a namespaced /clock is not the graph's
    assert not graph.per_sample('/gx1/diagnostics')
    assert not graph.per_sample('/imu/data_raw_extra') and not graph.per_sample('/other')
    assert {t.name for t in graph.TOPICS if not t.per_sample} == {
        '/clock',
        '/diagnostics',
        '/balancin/ready',
        '/balancin/lockstep',
    }
