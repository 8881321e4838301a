"""KalmanFilterNode spun in-process, fed hand-made Imu messages by a test node.

The expected outputs come from an offline TiltEstimator built from the node's
own parameter values (``build_estimator``) and fed the same samples: the node
must reproduce it exactly (it only wires messages), so every comparison of
state, covariance and stamps is exact (or 1e-12 for the quaternion round trip).
"""

import math
import pathlib
import subprocess
import sys

import numpy as np
import pytest
import rclpy
import yaml
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import Vector3Stamped
from rclpy.parameter import Parameter
from sensor_msgs.msg import Imu, JointState

from balancin_common.params import ParameterError
from balancin_common.runtime import SENSOR_QOS
from balancin_imu.catalog import load_profile
from balancin_kf.bias_kalman import BiasAwareTiltFilter
from balancin_kf.config import build_estimator
from balancin_kf.consider import ConsiderTiltFilter
from balancin_kf.estimator import Rejection
from balancin_kf.kalman import TiltKalmanFilter
from balancin_kf.kinds import KINDS
from balancin_kf.node import SPECS, UNOBSERVED_VARIANCE, KalmanFilterNode

pytestmark = pytest.mark.ros

G = 9.80665
RATE = 100.0
THETA = 0.1  # rad, static tilt
BIAS = 0.01  # rad/s, gyro bias of the synthetic data
PROFILE = load_profile('3dm_gx1')
ACC_RANGE = float(np.asarray(PROFILE.accel.range).reshape(-1)[0])  # scalar in the catalog
GYRO_RANGE = float(np.asarray(PROFILE.gyro.range).reshape(-1)[0])
_uid = [0]

from balancin_common.testing import Collector, spin_until, stamp_s  # noqa: E402


def make_imu(t, gx, fy, fz, frame='imu_link', var_w=1e-4, var_a=4e-3):
    m = Imu()
    m.header.frame_id = frame
    sec = math.floor(t)
    m.header.stamp.sec = int(sec)
    m.header.stamp.nanosec = int(round((t - sec) * 1e9))
    m.orientation_covariance[0] = -1.0
    m.angular_velocity.x = gx
    m.angular_velocity.y = 0.001
    m.angular_velocity.z = -0.002
    m.linear_acceleration.x = 0.01
    m.linear_acceleration.y = fy
    m.linear_acceleration.z = fz
    for i in range(3):
        m.angular_velocity_covariance[4 * i] = var_w
        m.linear_acceleration_covariance[4 * i] = var_a
    return m


def static_samples(n, t0=1000.0, seed=1, theta=THETA):
    """(t, gx, fy, fz) of a static tilt with the 3DM-GX1 white-noise levels."""
    rng = np.random.default_rng(seed)
    sw = 1.02e-3 * math.sqrt(RATE)  # rad/s per sample
    sa = 0.0667  # m/s^2 per sample
    return [
        (
            t0 + k / RATE,
            BIAS + sw * rng.standard_normal(),
            G * math.sin(theta) + sa * rng.standard_normal(),
            G * math.cos(theta) + sa * rng.standard_normal(),
        )
        for k in range(n)
    ]


class Rig:
    """KF node(s) + a test node publishing imu/data_raw and collecting outputs."""

    def __init__(self, executor, nodes, prefixes=('',)):
        _uid[0] += 1
        self.ex = executor
        self.nodes = nodes
        self.test = rclpy.create_node(f'kf_test_{_uid[0]}')
        self.pub = self.test.create_publisher(Imu, 'imu/data_raw', SENSOR_QOS)
        self.out = {}
        for p in prefixes:
            self.out[p] = dict(
                imu=Collector(self.test, Imu, p + 'imu/data'),
                est=Collector(self.test, JointState, p + 'balancin/estimate'),
                bias=Collector(self.test, Vector3Stamped, p + 'imu/gyro_bias'),
            )
        self.diag = Collector(self.test, DiagnosticArray, '/diagnostics')
        for n in nodes:
            executor.add_node(n)
        executor.add_node(self.test)
        assert spin_until(executor, self.connected, 10.0), 'graph did not connect'

    def connected(self):
        if self.pub.get_subscription_count() < len(self.nodes):
            return False
        return all(
            n.pub_imu.get_subscription_count() >= 1
            and n.pub_est.get_subscription_count() >= 1
            and n.pub_bias.get_subscription_count() >= 1
            for n in self.nodes
        )

    def send(self, msgs, expect_out, prefix='', timeout=10.0):
        for m in msgs:
            self.pub.publish(m)
        c = self.out[prefix]
        ok = spin_until(self.ex, lambda: all(len(x) >= expect_out for x in c.values()), timeout)
        assert ok, {k: len(v) for k, v in c.items()}

    def diag_status(self, name, predicate, timeout=4.0):
        """The first status of ``name`` arriving after now that satisfies predicate."""
        start = len(self.diag)
        found = []

        def check():
            for arr in self.diag.msgs[start:]:
                for st in arr.status:
                    if st.name == name and predicate(st):
                        found.append(st)
                        return True
            return False

        assert spin_until(self.ex, check, timeout), f'no matching diagnostics for {name}'
        return found[0]

    def close(self):
        for n in self.nodes + [self.test]:
            self.ex.remove_node(n)
            n.destroy_node()


def values(st):
    return {kv.key: kv.value for kv in st.values}


def offline(node, samples):
    """Run the estimator the node would build on (t, gx, fy, fz) tuples."""
    est, _, _ = build_estimator(node.params.values)
    out = []
    for t, gx, fy, fz in samples:
        sat = abs(fy) >= ACC_RANGE * (1 - 1e-9) or abs(fz) >= ACC_RANGE * (1 - 1e-9)
        out.append(est.process(t, gx, fy, fz, sat))
    return [r for r in out if not isinstance(r, Rejection)], est


def finite_msg(imu):
    vals = [
        imu.orientation.x,
        imu.orientation.y,
        imu.orientation.z,
        imu.orientation.w,
        imu.angular_velocity.x,
        imu.angular_velocity.y,
        imu.angular_velocity.z,
        imu.linear_acceleration.x,
        imu.linear_acceleration.y,
        imu.linear_acceleration.z,
    ]
    vals += list(imu.orientation_covariance) + list(imu.angular_velocity_covariance)
    vals += list(imu.linear_acceleration_covariance)
    return all(math.isfinite(v) for v in vals)


@pytest.fixture
def kf_node(ros):
    # these tests send bursts and then read the diagnostics: input stops between
    # bursts by design, so the stale-input report is kept out of their way
    return KalmanFilterNode(parameter_overrides=[Parameter('stale_after', value=60.0)])


def test_stale_input_reported_at_once_and_cleared_when_input_returns(executor, ros):
    node = KalmanFilterNode(parameter_overrides=[Parameter('stale_after', value=0.3)])
    rig = Rig(executor, [node])
    try:
        samples = static_samples(200, seed=11)
        rig.send([make_imu(*s) for s in samples[:100]], 100)
        assert not node.monitor.stale
        st = rig.diag_status('balancin_kf: tilt filter', lambda s: values(s)['stale'] == 'true')
        assert st.level == DiagnosticStatus.WARN and 'stale input' in st.message
        assert float(values(st)['input_age_s']) >= 0.3
        rig.send([make_imu(*s) for s in samples[100:]], 200)
        st = rig.diag_status('balancin_kf: tilt filter', lambda s: values(s)['stale'] == 'false')
        assert 'stale' not in st.message
    finally:
        rig.close()


# --------------------------------------------------------------------------- outputs
def test_outputs_match_estimator_static_tilt(executor, kf_node):
    samples = static_samples(300)
    rig = Rig(executor, [kf_node])
    try:
        rig.send([make_imu(*s) for s in samples], 300)
        expected, _ = offline(kf_node, samples)
        o = rig.out['']
        assert len(expected) == 300
        for m_imu, m_est, m_b, r, s in zip(
            o['imu'].msgs, o['est'].msgs, o['bias'].msgs, expected, samples
        ):
            # header: stamp and frame of the input, exactly
            assert stamp_s(m_imu) == pytest.approx(s[0], abs=1e-9)
            assert m_imu.header.frame_id == 'imu_link' == m_b.header.frame_id
            assert m_imu.header.stamp == m_est.header.stamp == m_b.header.stamp
            # orientation: rotation theta_hat about x
            q = m_imu.orientation
            assert (q.y, q.z) == (0.0, 0.0)
            assert math.hypot(q.x, q.w) == pytest.approx(1.0, abs=1e-12)
            assert 2.0 * math.atan2(q.x, q.w) == pytest.approx(r.theta, abs=1e-12)
            oc = m_imu.orientation_covariance
            assert oc[0] == r.P[0, 0]
            assert oc[4] == oc[8] == UNOBSERVED_VARIANCE
            assert m_imu.angular_velocity.x == r.omega
            assert m_imu.angular_velocity_covariance[0] == 1e-4 + r.P[1, 1]
            assert (m_imu.angular_velocity.y, m_imu.angular_velocity.z) == (0.001, -0.002)
            assert m_imu.linear_acceleration.y == s[2]
            assert list(m_imu.linear_acceleration_covariance) == [
                4e-3,
                0,
                0,
                0,
                4e-3,
                0,
                0,
                0,
                4e-3,
            ]
            assert m_est.name == ['seesaw_joint']
            assert (m_est.position[0], m_est.velocity[0]) == (r.theta, r.omega)
            assert m_b.vector.x == r.bias
        # and the filter did its job on this data: tilt within 5 sigma, bias moving to 0.01
        last = expected[-1]
        assert abs(last.theta - THETA) < 5 * math.sqrt(last.P[0, 0])
        st = rig.diag_status('balancin_kf: tilt filter', lambda s: values(s)['received'] == '300')
        v = values(st)
        assert v['filter_type'] == 'bias_kalman' and v['count.updates'] == '299'
        assert float(v['sigma_theta_rad']) == pytest.approx(math.sqrt(last.P[0, 0]), rel=1e-5)
        assert float(v['sigma_b_rad_s']) == pytest.approx(math.sqrt(last.P[1, 1]), rel=1e-5)
    finally:
        rig.close()


def test_clean_data_reports_ok_and_consistent_nis(executor, kf_node):
    rig = Rig(executor, [kf_node])
    try:
        rig.send([make_imu(*s) for s in static_samples(400, seed=7)], 400)
        st = rig.diag_status(
            'balancin_kf: tilt filter', lambda s: int(values(s)['nis_samples']) > 0
        )
        v = values(st)
        n = int(v['nis_samples'])
        lo, hi = map(float, v['nis_band'].split())
        # matched model: the window mean NIS lies in its 99.9 % chi2 band -> OK
        dof = int(v['nis_expected'])
        assert lo < dof < hi and lo <= float(v['mean_nis']) <= hi, v
        assert st.level == DiagnosticStatus.OK, st.message
        assert n <= 399
    finally:
        rig.close()


# --------------------------------------------------------------------------- bad input
def test_every_bad_input_counted_and_never_nan(executor, kf_node):
    good = static_samples(400, seed=3)
    seq, to_estimator, dropped_node = [], [], 0

    def add(s, reaches_estimator=True, msg=None):
        seq.append(msg if msg is not None else make_imu(*s))
        if reaches_estimator:
            to_estimator.append(s)

    for s in good[:100]:
        add(s)
    t = good[99][0]
    add((t + 0.005, math.nan, 1.0, G))  # NaN gyro -> estimator nonfinite
    add((t + 0.006, 0.0, math.inf, G))  # Inf accel -> estimator nonfinite
    m = make_imu(t + 0.007, 0.0, 1.0, G)
    m.angular_velocity.y = math.nan  # unused axis: node refuses it
    add(None, False, m)
    m = make_imu(t + 0.008, 0.0, 1.0, G)
    m.linear_acceleration_covariance[4] = math.inf  # covariance passes through: refused
    add(None, False, m)
    dropped_node = 2
    add(good[99])  # duplicate stamp
    for s in good[100:150]:
        add(s)
    # saturated accelerometer (y beyond 5 g): predicted, update skipped
    add((good[150][0], BIAS, 50.0, G))
    # saturated gyro: counted, still used
    add((good[151][0], GYRO_RANGE, G * math.sin(THETA), G * math.cos(THETA)))
    for s in good[152:200]:
        add(s)
    # gap 1 s > max_gap (predict policy): P grows, the filter goes on
    gap = [(s[0] + 1.0,) + s[1:] for s in good[200:250]]
    for s in gap:
        add(s)
    # bag loops: time jumps back 3 s (reset), then carries on from there
    back = [(s[0] - 3.0,) + s[1:] for s in good[250:400]]
    for s in back:
        add(s)

    rig = Rig(executor, [kf_node])
    try:
        expected, est = offline(kf_node, to_estimator)
        diag0 = len(rig.diag)
        rig.send(seq, len(expected))
        o = rig.out['']
        assert len(o['imu']) == len(expected)
        assert all(finite_msg(m) for m in o['imu'].msgs)
        assert all(
            math.isfinite(m.position[0]) and math.isfinite(m.velocity[0]) for m in o['est'].msgs
        )
        assert all(math.isfinite(m.vector.x) for m in o['bias'].msgs)
        assert [stamp_s(m) for m in o['imu'].msgs] == pytest.approx(
            [r.stamp for r in expected], abs=1e-9
        )
        assert [m.position[0] for m in o['est'].msgs] == [r.theta for r in expected]
        events = [r.event for r in expected]
        assert events.count('reset') == 1 and events[0] == 'init'
        # after the backwards jump the filter keeps working and re-converges
        assert abs(o['est'].msgs[-1].position[0] - THETA) < 0.02
        assert abs(stamp_s(o['imu'].msgs[-1]) - back[-1][0]) < 1e-9

        st = rig.diag_status(
            'balancin_kf: tilt filter', lambda s: values(s)['received'] == str(len(seq))
        )
        v = values(st)
        counts = {k: int(x) for k, x in v.items() if k.startswith('count.')}
        assert counts['count.nonfinite'] == 2 + dropped_node
        assert counts['count.duplicate_stamp'] == 1
        assert counts['count.saturated'] == 1
        assert counts['count.saturated_gyro'] == 1
        assert counts['count.gap'] == 1
        assert counts['count.time_backwards'] == 1
        assert counts['count.resets'] == 1
        assert counts['count.numerical'] == 0
        assert counts['count.accepted'] == len(expected)
        assert v['published'] == str(len(expected))
        # the offline estimator counted the same (the node only adds its own 2 + gyro)
        assert est.counters['nonfinite'] == 2 and est.counters['gap'] == 1
        # the timer may have split the burst over several windows: every
        # window that saw a bad input is WARN and names it
        sts = [x for a in rig.diag.msgs[diag0:] for x in a.status if x.name == st.name]
        warned = ' '.join(x.message for x in sts if x.level == DiagnosticStatus.WARN)
        for reason in (
            'nonfinite',
            'duplicate_stamp',
            'time_backwards',
            'gap',
            'saturated',
            'saturated_gyro',
            'resets',
        ):
            assert reason in warned, (reason, warned)
    finally:
        rig.close()


# --------------------------------------------------------------------------- parameters
@pytest.mark.parametrize(
    'name,value',
    [
        ('max_gap', 0.0),
        ('max_gap', -1.0),
        ('rate', 0.0),
        ('sigma_a', -0.5),
        ('sigma_a', 0.0),
        ('sigma_v', -2.0),
        ('sigma_u', -0.1),
        ('complementary.tau', -1.0),
        ('P0_theta', 0.0),
        ('P0_bias', -3.0),
        ('gravity', 0.0),
        ('filter_type', 'particle'),
        ('measurement', 'acos'),
        ('q_form', 'second_order'),
        ('gap_policy', 'ignore'),
        ('profile', 'no_such_imu'),
        ('bias0', 11.0),
        ('max_gap', 'large'),
    ],
)
def test_bad_start_up_parameter_refused_with_its_name(ros, name, value):
    with pytest.raises(ParameterError, match=f"'{name}'"):
        KalmanFilterNode(parameter_overrides=[Parameter(name, value=value)])


@pytest.mark.parametrize(
    'name,valid',
    [
        ('sigma_v', 'valid: -1 (default) or [0, inf)'),
        ('sigma_a', 'valid: -1 (default) or (0, inf)'),
        ('max_gap', 'valid: (0, 1e+06]'),
    ],
)
def test_descriptor_states_what_validation_accepts(ros, name, valid):
    """ros2 param describe shows the range the node enforces, sentinel included."""
    node = KalmanFilterNode()
    try:
        assert valid in node.describe_parameter(name).description
        if 'default' in valid:  # the sentinel is accepted, a value outside the range is not
            assert node.set_parameters([Parameter(name, value=-1.0)])[0].successful
            res = node.set_parameters([Parameter(name, value=-0.5)])[0]
            assert not res.successful and valid.split(': ')[1] in res.reason
    finally:
        node.destroy_node()


def test_start_up_exit_code_2_names_the_parameter():
    r = subprocess.run(
        [sys.executable, '-m', 'balancin_kf.node', '--ros-args', '-p', 'sigma_a:=-7.0'],
        capture_output=True,
        text=True,
        timeout=30,
    )
    assert r.returncode == 2, r.stderr
    assert "'sigma_a'" in r.stderr and '-1 (default)' in r.stderr


def test_runtime_parameter_changes(executor, ros):
    node = KalmanFilterNode()
    rig = Rig(executor, [node])
    try:
        res = node.set_parameters([Parameter('max_gap', value=-1.0)])[0]
        # refused by rclpy's descriptor range check: names it and its range
        assert not res.successful and 'max_gap' in res.reason and 'range' in res.reason
        res = node.set_parameters([Parameter('P0_bias', value=-0.5)])[0]  # our own check
        assert not res.successful and "'P0_bias'" in res.reason and '-1 (default)' in res.reason
        res = node.set_parameters([Parameter('filter_type', value='complementary')])[0]
        assert not res.successful  # read-only
        assert node.params['filter_type'] == 'bias_kalman'
        # through the real parameter services
        from rclpy.parameter_client import AsyncParameterClient

        client = AsyncParameterClient(rig.test, 'balancin_kf')
        assert client.wait_for_services(timeout_sec=5.0)
        fut = client.set_parameters([Parameter('sigma_a', value=-0.25)])
        assert spin_until(executor, fut.done, 5.0)
        r = fut.result().results[0]
        assert not r.successful and "'sigma_a'" in r.reason
        fut = client.set_parameters(
            [Parameter('sigma_a', value=0.1), Parameter('max_gap', value=0.5)]
        )
        assert spin_until(executor, fut.done, 5.0)
        assert all(x.successful for x in fut.result().results)
        assert node.params['max_gap'] == 0.5 and node.est.noise.sigma_a == 0.1
        assert node.est.max_gap == 0.5
        # an integer for a double is accepted
        assert node.set_parameters([Parameter('rate', value=200)])[0].successful
        assert node.params['rate'] == 200.0
        # the rebuilt filter works
        rig.send([make_imu(*s) for s in static_samples(20)], 20)
    finally:
        rig.close()


def test_params_file_defaults_match_the_spec_table():
    path = pathlib.Path(__file__).resolve().parents[1] / 'config' / 'kf.yaml'
    doc = yaml.safe_load(path.read_text())
    kf = doc['balancin_kf']['ros__parameters']
    kind_options = {f'{k}.{o.name}' for k in KINDS for o in KINDS[k].options}
    assert kf == {s.name: s.default for s in SPECS if s.name not in kind_options}
    assert doc['balancin_complementary']['ros__parameters']['filter_type'] == 'complementary'


# --------------------------------------------------------------------------- two instances
def test_kalman_and_complementary_side_by_side(executor, ros):
    kf = KalmanFilterNode()
    cf = KalmanFilterNode(
        'balancin_complementary',
        parameter_overrides=[Parameter('filter_type', value='complementary')],
        cli_args=[
            '--ros-args',
            '-r',
            'imu/data:=complementary/imu/data',
            '-r',
            'balancin/estimate:=complementary/balancin/estimate',
            '-r',
            'imu/gyro_bias:=complementary/imu/gyro_bias',
        ],
    )
    rig = Rig(executor, [kf, cf], prefixes=('', 'complementary/'))
    try:
        samples = static_samples(200, seed=11)
        rig.send([make_imu(*s) for s in samples], 200, prefix='')
        rig.send([], 200, prefix='complementary/')
        k, c = rig.out[''], rig.out['complementary/']
        assert len(k['imu']) == len(c['imu']) == 200  # nobody gets the other's output twice
        assert [m.header.stamp for m in k['imu'].msgs] == [m.header.stamp for m in c['imu'].msgs]
        exp_cf, _ = offline(cf, samples)
        assert [m.position[0] for m in c['est'].msgs] == [r.theta for r in exp_cf]
        assert all(m.vector.x == 0.0 for m in c['bias'].msgs)  # CF: fixed bias0
        assert k['bias'].msgs[-1].vector.x != 0.0  # KF estimates it
        names = set()
        spin_until(
            executor,
            lambda: (
                names.update(st.name for a in rig.diag.msgs for st in a.status)
                or {'balancin_kf: tilt filter', 'balancin_complementary: tilt filter'} <= names
            ),
            4.0,
        )
        assert {'balancin_kf: tilt filter', 'balancin_complementary: tilt filter'} <= names
    finally:
        rig.close()


# --------------------------------------------------------------------------- bias-aware filter
def test_bias_kalman_node_publishes_accel_bias_and_2_dof_nis(executor, ros):
    node = KalmanFilterNode(parameter_overrides=[Parameter('filter_type', value='bias_kalman')])
    rig = Rig(executor, [node])
    abias = Collector(rig.test, Vector3Stamped, 'imu/accel_bias')
    try:
        assert spin_until(executor, lambda: node.pub_abias.get_subscription_count() >= 1, 5.0)
        samples = static_samples(300, seed=3)
        rig.send([make_imu(*s) for s in samples], 300)
        assert spin_until(executor, lambda: len(abias) >= 300, 5.0)
        expected, _ = offline(node, samples)
        for m, r in zip(abias.msgs, expected):
            assert (m.vector.y, m.vector.z) == r.accel_bias and m.vector.x == 0.0
        assert expected[-1].P.shape == (4, 4) and expected[-1].nis_dof == 2
        st = rig.diag_status(
            'balancin_kf: tilt filter', lambda s: int(values(s)['nis_samples']) > 0
        )
        v = values(st)
        assert v['filter_type'] == 'bias_kalman' and v['nis_expected'] == '2'
        lo, hi = map(float, v['nis_band'].split())
        assert lo < 2.0 < hi and lo <= float(v['mean_nis']) <= hi, v
    finally:
        rig.close()


def test_filter_type_and_kind_options_reach_the_estimator():
    vals = {s.name: s.default for s in SPECS}
    est, noise, _ = build_estimator(vals)
    assert isinstance(est.filter, BiasAwareTiltFilter)  # the graph's main filter
    assert noise.accel_bias is not None and not noise.accel_bias.is_zero()
    vals['filter_type'] = 'consider'
    assert isinstance(build_estimator(vals)[0].filter, ConsiderTiltFilter)
    vals['filter_type'] = 'kalman'
    assert isinstance(build_estimator(vals)[0].filter, TiltKalmanFilter)
    vals.update({'filter_type': 'complementary', 'complementary.tau': 0.7})
    assert build_estimator(vals)[0].filter.tau == 0.7
    vals.update(filter_type='bias_kalman', imu_offset=0.1, imu_output='instantaneous')
    est = build_estimator(vals)[0]
    assert est.kind == 'bias_kalman' and est.imu_offset == 0.1 and not est.midpoint


def test_clock_going_back_restarts_the_filter(executor, ros):
    """A /clock that jumps back (a looping bag) confirms the time jump at once."""
    from builtin_interfaces.msg import Time
    from rosgraph_msgs.msg import Clock

    node = KalmanFilterNode(parameter_overrides=[Parameter('stale_after', value=60.0)])
    rig = Rig(executor, [node])
    clock = rig.test.create_publisher(Clock, '/clock', 10)
    try:
        rig.send([make_imu(*s) for s in static_samples(50, seed=5)], 50)
        assert node.est.filter.initialized
        assert spin_until(executor, lambda: clock.get_subscription_count() > 0, 10.0)
        for sec in (10, 11, 5):
            clock.publish(Clock(clock=Time(sec=sec)))
            spin_until(executor, lambda: False, 0.2)
        assert spin_until(executor, lambda: node.est.counters['time_backwards'] == 1, 5.0)
        assert not node.est.filter.initialized  # restarts on the next sample
    finally:
        rig.close()


# --------------------------------------------------------------------------- input accounting
def test_missing_input_samples_are_counted_from_the_stamps(executor, kf_node):
    """Samples removed from the stream (single holes, a 0.3 s run beyond max_gap) are
    counted as input_missing, exactly; isolated stray stamps and rejected samples are
    received, so they add nothing; the window that saw a hole is WARN and says so."""
    good = static_samples(600, seed=5)
    rng = np.random.default_rng(9)
    keep = rng.random(len(good)) > 0.05
    keep[[0, -1]] = True
    keep[300:330] = False  # 0.3 s > max_gap: held, then confirmed as a gap
    seq = [make_imu(*s) for s, k in zip(good, keep) if k]
    removed = int(np.count_nonzero(~keep))
    # strays, each alone between good samples: stamped 0, 1e5 s later, and a NaN sample
    for pos, msg in ((50, make_imu(0.0, BIAS, 1.0, G)), (120, make_imu(1e5, BIAS, 1.0, G))):
        seq.insert(pos, msg)
    t_nan = stamp_s(seq[200]) + 0.5 / RATE
    seq.insert(201, make_imu(t_nan, math.nan, 1.0, G))
    rig = Rig(executor, [kf_node])
    try:
        for m in seq:
            rig.pub.publish(m)
        name = 'balancin_kf: tilt filter'
        st = rig.diag_status(name, lambda s: values(s)['received'] == str(len(seq)), 10.0)
        v = values(st)
        assert int(v['input_missing']) == removed, (v['input_missing'], removed)
        assert int(v['count.stamp_jump']) == 2 + 1  # the two strays + the sample after the run
        assert int(v['count.gap']) == 1
        warned = ' '.join(
            x.message
            for a in rig.diag.msgs
            for x in a.status
            if x.name == name and x.level == DiagnosticStatus.WARN
        )
        assert 'input samples missing' in warned, warned
    finally:
        rig.close()


def test_a_complete_stream_reports_nothing_missing(executor, kf_node):
    rig = Rig(executor, [kf_node])
    try:
        rig.send([make_imu(*s) for s in static_samples(300, seed=2)], 300)
        st = rig.diag_status(
            'balancin_kf: tilt filter', lambda s: values(s)['received'] == '300', 10.0
        )
        assert values(st)['input_missing'] == '0'
    finally:
        rig.close()


def test_only_the_final_report_is_marked_final(executor, kf_node):
    rig = Rig(executor, [kf_node])
    try:
        name = 'balancin_kf: tilt filter'
        st = rig.diag_status(name, lambda s: True)
        assert 'final' not in values(st)
        start = len(rig.diag)
        kf_node.final_report()
        rig.diag_status(name, lambda s: values(s).get('final') == 'true')
        marks = [values(x).get('final') for a in rig.diag.msgs[start:] for x in a.status]
        assert marks.count('true') == 1, marks  # (a 1 Hz report may come in between)
        assert all(m in (None, 'true') for m in marks), marks
    finally:
        rig.close()
