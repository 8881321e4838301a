"""ImuNode spun in-process over real DDS: fed by the real simulator and by a
hand-made ground-truth publisher.

Statistical tolerances are derived in the test that uses them; seeds are fixed,
so every run sees the same numbers.
"""

import math
import os
import pathlib
import subprocess
import sys

import numpy as np
import pytest
import yaml
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import Vector3Stamped
from rclpy.parameter import Parameter
from sensor_msgs.msg import Imu

from balancin_common.params import ParameterError
from balancin_common.runtime import SENSOR_QOS
from balancin_common.testing import Collector, spin_until
from balancin_imu.error_model import ErrorOptions, ImuErrorModel
from balancin_imu.node import DIAG_NAME, SPECS, TRUTH_TOPIC, ImuNode

G = 9.80665
RCLPY_OWN = {'use_sim_time', 'start_type_description_service'}  # rclpy declares these
CONFIG = pathlib.Path(__file__).resolve().parents[1] / 'config' / 'imu.yaml'


def _imu_node(**overrides):
    return ImuNode(parameter_overrides=[Parameter(k, value=v) for k, v in overrides.items()])


def _ns(msg):
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


def _vec(v):
    return (v.x, v.y, v.z)


class Rig:
    """An ImuNode plus a probe node collecting its outputs (and feeding truth)."""

    def __init__(self, ros, executor, **params):
        self.executor = executor
        self.node = _imu_node(**params)
        self.probe = ros.create_node('imu_probe')
        self.truth_pub = self.probe.create_publisher(Imu, TRUTH_TOPIC, SENSOR_QOS)
        self.out = Collector(self.probe, Imu, 'imu/data_raw')
        self.gbias = Collector(self.probe, Vector3Stamped, 'imu/gyro_bias_true')
        self.abias = Collector(self.probe, Vector3Stamped, 'imu/accel_bias_true')
        self.diag = Collector(self.probe, DiagnosticArray, '/diagnostics', 10)
        executor.add_node(self.node)
        executor.add_node(self.probe)
        # discovery (same process: fast) before anything is published
        assert spin_until(
            executor,
            lambda: (
                self.truth_pub.get_subscription_count() >= 1
                and self.node.pub_imu.get_subscription_count() >= 1
                and self.node.pub_gbias.get_subscription_count() >= 1
                and self.node.pub_abias.get_subscription_count() >= 1
            ),
            10.0,
        )

    def feed(self, samples, expect):
        """Publish ``samples`` = [(stamp_ns, w3, f3)]; spin until ``expect`` outputs."""
        for t_ns, w, f in samples:
            m = Imu()
            m.header.stamp.sec, m.header.stamp.nanosec = divmod(int(t_ns), 1_000_000_000)
            m.header.frame_id = 'imu_link'
            m.angular_velocity.x, m.angular_velocity.y, m.angular_velocity.z = map(float, w)
            m.linear_acceleration.x, m.linear_acceleration.y, m.linear_acceleration.z = map(
                float, f
            )
            self.truth_pub.publish(m)
        assert spin_until(
            self.executor,
            lambda: (
                len(self.out) >= expect and len(self.gbias) >= expect and len(self.abias) >= expect
            ),
            20.0,
        )
        spin_until(self.executor, lambda: False, 0.2)  # drain: nothing extra may arrive

    def close(self):
        for n in (self.node, self.probe):
            self.executor.remove_node(n)
            n.destroy_node()


def _inputs(n, seed=0, rate=100.0):
    """n truth samples at ``rate``: a swinging bar with some random wobble."""
    r = np.random.default_rng(seed)
    t = np.arange(1, n + 1) / rate
    w = np.stack([0.5 * np.sin(2 * t), r.normal(0, 0.01, n), np.zeros(n)], axis=1)
    th = 0.3 * np.sin(t)
    f = np.stack([np.zeros(n), G * np.sin(th), G * np.cos(th)], axis=1) + r.normal(0, 0.1, (n, 3))
    stamps = [k * round(1e9 / rate) for k in range(1, n + 1)]
    return list(zip(stamps, w, f))


# --------------------------------------------------------------- fed by the simulator
def test_fed_by_simulator_one_output_per_truth_sample_and_static_statistics(ros, executor):
    from balancin_sim.node import SimulatorNode

    theta, duration, rate = 0.2, 10.0, 100.0
    sim = SimulatorNode(
        parameter_overrides=[
            Parameter(k, value=v)
            for k, v in {
                'duration': duration,
                'real_time_factor': 50.0,
                'imu_offset': 0.0,
                'theta0': theta,
                'reference.profile': 'hold',
                'reference.value': theta,
                'seed': 1,
            }.items()
        ]
    )
    rig = Rig(ros, executor, seed=11)
    truth = Collector(rig.probe, Imu, TRUTH_TOPIC)
    assert spin_until(executor, lambda: sim.pub_imu.get_subscription_count() >= 2, 10.0)
    executor.add_node(sim)
    n = round(duration * rate)
    try:
        assert spin_until(
            executor,
            lambda: (
                sim.done.done()
                and len(rig.out) >= n
                and len(rig.abias) >= n
                and len(rig.gbias) >= n
            ),
            60.0,
        )
        spin_until(executor, lambda: False, 0.2)
    finally:
        executor.remove_node(sim)
        sim.destroy_node()
    node, model = rig.node, rig.node.model
    out, gb, ab = rig.out.msgs, rig.gbias.msgs, rig.abias.msgs
    # exactly one output per truth sample, same stamp (latency 0), in order
    assert len(truth) == len(out) == len(gb) == len(ab) == n == node.published
    assert [_ns(m) for m in out] == [_ns(m) for m in truth.msgs]
    assert [_ns(m) for m in gb] == [_ns(m) for m in ab] == [_ns(m) for m in out]
    assert all(v == 0 for v in node.rejected.values())
    # REP-145 data_raw: frame, no orientation, diagonal white-noise covariances
    sg, sa = model.white_sigma()
    cov_w = [0.0] * 9
    cov_f = [0.0] * 9
    for i in range(3):
        cov_w[4 * i], cov_f[4 * i] = sg[i] ** 2, sa[i] ** 2
    for m in out:
        assert m.header.frame_id == 'imu_link'
        assert m.orientation_covariance[0] == -1.0
        assert list(m.orientation_covariance[1:]) == [0.0] * 8
        assert (m.orientation.x, m.orientation.y, m.orientation.z, m.orientation.w) == (0, 0, 0, 0)
        assert list(m.angular_velocity_covariance) == cov_w
        assert list(m.linear_acceleration_covariance) == cov_f
    assert all(c > 0 for c in cov_w + cov_f if c != 0.0) and cov_w[0] > 0
    # the bar is static at theta: the perfect IMU reads (0, g sin th, g cos th), w = 0
    f_true = np.array([_vec(m.linear_acceleration) for m in truth.msgs])
    w_true = np.array([_vec(m.angular_velocity) for m in truth.msgs])
    f0 = np.array([0.0, G * math.sin(theta), G * math.cos(theta)])
    assert np.abs(f_true - f0).max() < 1e-9 and np.abs(w_true).max() < 1e-9
    y_f = np.array([_vec(m.linear_acceleration) for m in out])
    y_w = np.array([_vec(m.angular_velocity) for m in out])
    b_f = np.array([_vec(m.vector) for m in ab])
    b_w = np.array([_vec(m.vector) for m in gb])
    # the accel nonlinearity k u^2/R is a deterministic offset at a constant input
    # (3DM-GX1: 0.2 % FS, ~4 mm/s^2 on z): part of the expected mean
    kr = model.profile.accel.axis('nonlinearity') / model.profile.accel.axis('range')
    expect_f = f0 + kr * f0**2
    # mean(y) - expect - mean(b) = mean(white + quantisation error): zero-mean with
    # std sqrt(sigma^2 + LSB^2/12)/sqrt(n) per axis (quantisation dithered by the
    # white noise, sigma/LSB ~ 44 accel, ~63 gyro).  4.5 std: a false failure with
    # another seed has probability ~7e-6 per axis.
    lsb_w, lsb_f = model.lsb()
    for y, e, b, s, q in ((y_f, expect_f, b_f, sa, lsb_f), (y_w, np.zeros(3), b_w, sg, lsb_w)):
        se = np.sqrt(s**2 + q**2 / 12.0) / math.sqrt(n)
        resid = y.mean(axis=0) - e - b.mean(axis=0)
        assert np.all(np.abs(resid) < 4.5 * se), (resid, se)
    # and the bias is large against that tolerance (the check has teeth): the static
    # accel bias of 10 mg ~ 0.098 m/s^2 is ~45 standard errors
    assert np.all(np.abs(b_f.mean(axis=0)) > 20 * np.sqrt(sa**2 + lsb_f**2 / 12) / math.sqrt(n))
    # the published bias is the model's (static + GM + RRW): last one equals it now
    assert np.array_equal(b_f[-1], model.accel_bias()) and np.array_equal(
        b_w[-1], model.gyro_bias()
    )
    rig.close()


# --------------------------------------------------------------- hand-fed truth
def test_bit_exact_streaming_model_latency_and_determinism(ros, executor):
    samples = _inputs(300, seed=5)
    lat = 0.0125

    def run(seed):
        rig = Rig(ros, executor, seed=seed, latency=lat)
        rig.feed(samples, len(samples))
        res = (
            [(_vec(m.angular_velocity), _vec(m.linear_acceleration)) for m in rig.out.msgs],
            [_ns(m) for m in rig.out.msgs],
            [_vec(m.vector) for m in rig.gbias.msgs],
        )
        assert len(rig.out) == len(samples)
        rig.close()
        return res

    a, b, c = run(3), run(3), run(4)
    assert a[0] == b[0] and a[2] == b[2]  # same seed: identical values
    assert a[0] != c[0] and a[2] != c[2]  # another seed: different
    # stamps: truth + latency, exactly (integer nanoseconds)
    assert a[1] == [t + 12_500_000 for t, _, _ in samples]
    # bit-for-bit the streaming model on the same samples
    m = ImuErrorModel('3dm_gx1', 0.01, seed=3, options=ErrorOptions())
    for (t, w, f), (wo, fo) in zip(samples, a[0]):
        ws, fs = m.step(w, f)
        assert tuple(ws) == wo and tuple(fs) == fo


def test_bad_input_counted_warned_dropped_and_never_nan(ros, executor):
    ms = 1_000_000
    nan, inf = math.nan, math.inf
    w, f = (0.1, -0.2, 0.3), (0.0, 1.0, 9.8)
    seq = [
        (10 * ms, w, f, 'ok'),
        (20 * ms, w, f, 'ok'),
        (30 * ms, (0.1, nan, 0.3), f, 'nonfinite'),
        (30 * ms, w, f, 'ok'),  # the NaN sample did not take the stamp
        (25 * ms, w, f, 'stamp_jump'),  # back: held; the next sample does not confirm it
        (30 * ms, w, f, 'duplicate_stamp'),
        (40 * ms, w, (0.0, 1.0, inf), 'nonfinite'),
        (40 * ms, w, f, 'ok'),
        (50 * ms, (nan,) * 3, (-inf,) * 3, 'nonfinite'),
        (50 * ms, w, f, 'ok'),
        (70 * ms, w, f, 'ok'),  # 20 ms gap: kept, counted as a mismatch
    ]
    good = [s for s in seq if s[3] == 'ok']
    rig = Rig(ros, executor, seed=2)
    rig.feed([s[:3] for s in seq], len(good))
    node = rig.node
    assert node.published == len(rig.out) == len(good) == 6
    assert node.rejected == {
        'malformed': 0,
        'nonfinite': 3,
        'stamp_jump': 1,
        'duplicate_stamp': 1,
        'nonfinite_output': 0,
    }
    assert node.stamp_mismatches == 1
    assert [_ns(m) for m in rig.out.msgs] == [s[0] for s in good]
    # the model did not advance on the dropped samples: same output as the model
    # stepped on the good samples only
    ref = ImuErrorModel('3dm_gx1', 0.01, seed=2)
    for s, m in zip(good, rig.out.msgs):
        ws, fs = ref.step(s[1], s[2])
        assert tuple(ws) == _vec(m.angular_velocity) and tuple(fs) == _vec(m.linear_acceleration)
    for m in rig.out.msgs:
        vals = (
            list(_vec(m.angular_velocity))
            + list(_vec(m.linear_acceleration))
            + list(m.angular_velocity_covariance)
            + list(m.linear_acceleration_covariance)
        )
        assert all(math.isfinite(v) for v in vals)
    assert all(
        math.isfinite(v) for c in (rig.gbias, rig.abias) for m in c.msgs for v in _vec(m.vector)
    )

    # /diagnostics (1 Hz wall timer) reports the same counts
    def latest():
        for arr in reversed(rig.diag.msgs):
            for st in arr.status:
                if st.name == DIAG_NAME:
                    return {kv.key: kv.value for kv in st.values}, st
        return None, None

    assert spin_until(
        executor, lambda: latest()[0] is not None and latest()[0].get('published') == '6', 5.0
    )
    kv, st = latest()
    assert kv['rejected.nonfinite'] == '3' and kv['rejected.stamp_jump'] == '1'
    assert kv['rejected.duplicate_stamp'] == '1' and kv['stamp_interval_mismatch'] == '1'
    # the 60 ms sample never came; the rejected ones came and are not missing
    assert kv['input_missing'] == '1'
    assert all(kv[f'saturated.{s}.{a}'] == '0' for s in ('gyro', 'accel') for a in 'xyz')
    assert st.level == st.WARN and '5 input samples dropped' in st.message
    rig.close()


def test_truth_samples_missing_from_the_stream_are_counted_exactly(ros, executor):
    samples = _inputs(800, seed=4)
    keep = np.random.default_rng(8).random(len(samples)) > 0.1
    keep[[0, -1]] = True
    keep[400:470] = False  # a 0.7 s hole, as a stalled reader leaves it
    sent = [s for s, k in zip(samples, keep) if k]
    rig = Rig(ros, executor, seed=3)
    rig.feed(sent, len(sent))
    n = rig.node
    assert n.counters()['input_missing'] == int(np.count_nonzero(~keep))
    assert n.received == n.published == len(sent)
    rig.close()


def test_one_stray_stamp_is_held_and_the_time_line_kept(ros, executor):
    """A single stamp 1e5 s ahead (or 0) is rejected as a possible jump; every sample
    after it, back on the line, is published (before: every one was time_backwards)."""
    samples = _inputs(60, seed=5)
    w, f = samples[0][1], samples[0][2]
    fed = samples[:20] + [(100_000 * 10**9, w, f)] + samples[20:40] + [(0, w, f)] + samples[40:]
    rig = Rig(ros, executor, seed=1)
    rig.feed(fed, 60)
    n = rig.node
    assert n.published == 60 and n.rejected['stamp_jump'] == 2
    assert n.jumps == {'time_backwards': 0, 'gap': 0}
    assert [_ns(m) for m in rig.out.msgs] == [s[0] for s in samples]
    assert n.counters()['input_missing'] == 0  # the strays opened no hole
    rig.close()


def test_a_confirmed_jump_back_restarts_the_time_line(ros, executor):
    """A looping bag: stamps start again from the beginning.  The first sample of the
    new line is held, the second confirms the jump, and the stream goes on."""
    first, again = _inputs(50, seed=6), _inputs(50, seed=7)
    rig = Rig(ros, executor, seed=1)
    rig.feed(first + again, 99)
    n = rig.node
    assert n.published == 99 and n.rejected['stamp_jump'] == 1
    assert n.jumps == {'time_backwards': 1, 'gap': 0}
    assert [_ns(m) for m in rig.out.msgs] == [s[0] for s in first + again[1:]]
    assert n.counters()['input_missing'] == 0  # the held sample came: not missing
    rig.close()


def test_a_hole_up_to_max_hole_is_the_streams_own_a_longer_one_is_confirmed(ros, executor):
    """A 5 s hole (a stalled reader) is taken at once and counted as missing; a
    20 s jump ahead is held until the next sample confirms it."""
    samples = _inputs(3000, seed=8)  # 100 Hz, 30 s
    sent = samples[:100] + samples[600:700] + samples[2700:]  # holes of 5 s and 20 s
    rig = Rig(ros, executor, seed=1)
    rig.feed(sent, len(sent) - 1)
    n = rig.node
    assert n.published == len(sent) - 1 and n.rejected['stamp_jump'] == 1
    assert n.jumps == {'time_backwards': 0, 'gap': 1}
    assert n.counters()['input_missing'] == 500 + 2000
    rig.close()


def test_saturation_counted_per_axis_in_diagnostics(ros, executor):
    # 3DM-GX1 gyro range 300 deg/s = 5.24 rad/s: 10 rad/s on x saturates every sample
    samples = [(k * 10_000_000, (10.0, 0.0, 0.0), (0.0, 0.0, G)) for k in range(1, 21)]
    rig = Rig(ros, executor, seed=1)
    rig.feed(samples, 20)
    c = rig.node.counters()
    assert c['saturated.gyro.x'] == 20 and c['saturated.gyro.y'] == 0
    rng = rig.node.model.profile.gyro.axis('range')[0]
    assert all(abs(m.angular_velocity.x) <= rng for m in rig.out.msgs)
    rig.close()


def test_all_terms_off_passes_truth_through_exactly(ros, executor):
    samples = _inputs(50, seed=9)
    rig = Rig(
        ros,
        executor,
        **{
            f'enable.{t}': False
            for t in (
                'white',
                'static_bias',
                'bias_instability',
                'rate_random_walk',
                'scale_factor',
                'nonlinearity',
                'misalignment',
                'saturation',
                'quantisation',
            )
        },
        frame_id='imu_x',
    )
    rig.feed(samples, 50)
    for (t, w, f), m, b in zip(samples, rig.out.msgs, rig.gbias.msgs):
        assert _vec(m.angular_velocity) == tuple(w) and _vec(m.linear_acceleration) == tuple(f)
        assert _vec(b.vector) == (0.0, 0.0, 0.0)
        assert m.header.frame_id == b.header.frame_id == 'imu_x'
        # white off: covariance all zero (REP-145 reads it as "unknown")
        assert list(m.angular_velocity_covariance) == [0.0] * 9
    rig.close()


# --------------------------------------------------------------- parameters
@pytest.mark.parametrize(
    'name,value,needle',
    [
        ('gyro.noise_density', -1e-3, "'gyro.noise_density' must be >= 0"),
        ('accel.noise_density', [1e-3, -1e-3, 1e-3], "'accel.noise_density' must be >= 0"),
        ('gyro.corr_time', 0.0, "'gyro.corr_time' must be > 0"),
        ('accel.corr_time', -5.0, "'accel.corr_time' must be > 0"),
        ('profile', 'nope', "'profile' must be one of 3dm_gx1"),
        ('gyro.bits', 1, "'gyro.bits' must be 0 (off) or >= 2"),
        ('accel.bits', 1.0, "'accel.bits' must be 0 (off) or >= 2"),
        ('gyro.bits', 2.5, 'gyro.bits'),
        ('gyro.range', math.inf, "'gyro.bits' must be 0 (off) when range is inf"),
        ('gyro.scale_factor', 'big', "'gyro.scale_factor' must be a number or a list of 3"),
        ('gyro.misalignment', [1e-3, 1e-3], "'gyro.misalignment' must be a number or a list of 3"),
        ('rate', 0.0, "'rate' must be (0, 1e+06]"),
        ('latency', -0.01, "'latency' must be [0, 10]"),
        ('static_bias_mode', 'uniform', "'static_bias_mode' must be one of random_sign"),
        ('seed', -1, "'seed' must be [0, 2.14748e+09]"),
    ],
)
def test_bad_parameters_refused_at_startup(ros, name, value, needle):
    with pytest.raises(ParameterError) as exc:
        _imu_node(**{name: value})
    assert needle in str(exc.value)


def test_overrides_reach_the_model_and_ints_are_accepted(ros):
    node = _imu_node(
        **{
            'gyro.corr_time': [100.0, 100.0, math.inf],
            'accel.bits': 12,
            'gyro.noise_density': 0,
            'rate': 200,
            'gyro.static_bias': 0.01,
        }
    )
    p = node.model.profile
    assert p.gyro.corr_time == (100.0, 100.0, math.inf)
    assert p.accel.bits == 12 and p.gyro.bits == 16  # profile value kept
    assert p.gyro.static_bias == 0.01 and node.model.dt == 1 / 200.0
    assert np.all(node.model.white_sigma()[0] == 0.0)
    node.destroy_node()


def test_every_parameter_is_read_only(ros):
    node = _imu_node()
    names = [n for n in node.list_parameters([], 0).names if n not in RCLPY_OWN]
    assert len(names) == len(SPECS)  # the 20 <sensor>.<field> overrides among them
    assert all(node.describe_parameter(n).read_only for n in names)
    res = node.set_parameters([Parameter('latency', value=0.5)])
    assert not res[0].successful and node.params['latency'] == 0.0
    node.destroy_node()


def _flatten(d, prefix=''):
    out = {}
    for k, v in d.items():
        key = f'{prefix}{k}'
        out.update(_flatten(v, key + '.') if isinstance(v, dict) else {key: v})
    return out


def test_config_file_lists_every_parameter_with_its_default(ros):
    cfg = _flatten(yaml.safe_load(CONFIG.read_text())['balancin_imu']['ros__parameters'])
    node = _imu_node()
    declared = {
        n: node.get_parameter(n).value
        for n in node.list_parameters([], 0).names
        if n not in RCLPY_OWN
    }
    node.destroy_node()
    assert set(cfg) == set(declared)
    for k, v in declared.items():
        same = (isinstance(v, float) and math.isnan(v) and math.isnan(cfg[k])) or cfg[k] == v
        assert same, (k, cfg[k], v)


@pytest.mark.parametrize(
    'arg,needle',
    [
        ('profile:=nope', "'profile' must be one of"),
        ('gyro.noise_density:=-0.001', "'gyro.noise_density' must be >= 0"),
    ],
)
def test_process_exits_2_naming_the_bad_parameter(arg, needle):
    # the shipped params file is parsed by rcl first: it must be valid YAML for it
    proc = subprocess.run(
        [
            sys.executable,
            '-m',
            'balancin_imu.node',
            '--ros-args',
            '--params-file',
            str(CONFIG),
            '-p',
            arg,
        ],
        env=dict(os.environ),
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 2, proc.stderr
    assert needle in proc.stderr
