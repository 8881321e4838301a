"""Hostile input, property-based (hypothesis): never a crash, never a non-finite output,
every rejection counted by reason, and the filter node keeps publishing finite messages.

Inputs mix ordinary samples with NaN, +-Inf, 1e308, stamps backwards, duplicated,
zero or far in the future, and huge or empty frame ids.  Seeds are fixed
(derandomize), so every run draws the same examples.
"""

import math

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from rclpy.serialization import serialize_message
from sensor_msgs.msg import Imu

from balancin_common.testing import Collector, spin_until
from balancin_kf.estimator import REASONS, Rejection, Result, TiltEstimator
from balancin_kf.kinds import KINDS
from balancin_kf.node import KalmanFilterNode
from balancin_kf.noise import FilterNoise

G = 9.80665
NOISE = FilterNoise(sigma_v=1e-3, sigma_u=5e-5, sigma_a=0.067, dt=0.01)
HOSTILE = [math.nan, math.inf, -math.inf, 1e308, -1e308, 0.0, 1e-300]
SETTINGS = dict(
    derandomize=True,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
)

value = st.one_of(st.sampled_from(HOSTILE), st.floats(-20.0, 20.0))
step = st.one_of(st.just(0.01), st.sampled_from([0.0, -0.5, 1e5, -1e5, 0.3]))
sample = st.tuples(step, value, value, value, st.booleans())


def _finite_result(r: Result) -> bool:
    vals = [
        r.theta,
        r.omega,
        r.bias,
        *np.ravel(r.P),
        *np.ravel(r.innovation),
        *np.ravel(r.S),
        r.nis,
    ]
    return all(math.isfinite(v) for v in vals)


@settings(max_examples=150, **SETTINGS)
@given(kind=st.sampled_from(tuple(KINDS)), samples=st.lists(sample, min_size=1, max_size=60))
def test_estimator_never_crashes_nor_outputs_non_finite(kind, samples):
    est = TiltEstimator(kind=kind, noise=NOISE)
    t, rejected = 100.0, {}
    for dt, gx, fy, fz, sat in samples:
        t = 0.0 if dt == -1e5 else t + dt  # -1e5 stands for "stamped 0"
        r = est.process(t, gx, fy, fz, sat)
        if isinstance(r, Rejection):
            assert r.reason in REASONS
            rejected[r.reason] = rejected.get(r.reason, 0) + 1
        else:
            assert _finite_result(r), r
    for reason, n in rejected.items():
        assert est.counters[reason] >= n, (reason, n, est.counters)


def _imu(t_ns, gx, fy, fz, frame):
    m = Imu()
    m.header.frame_id = frame
    m.header.stamp.sec, m.header.stamp.nanosec = divmod(int(t_ns), 1_000_000_000)
    m.angular_velocity.x, m.linear_acceleration.y, m.linear_acceleration.z = gx, fy, fz
    return m


stamp_ns = st.one_of(st.just(None), st.sampled_from([0, 2**31 * 10**9 - 1]))
frame = st.one_of(st.just('imu_link'), st.just(''), st.text(min_size=200, max_size=300))
#: None: the whole message; n: its first n bytes only (the node takes bytes)
cut = st.one_of(st.none(), st.none(), st.integers(0, 200))


@settings(max_examples=40, **SETTINGS)
@given(msgs=st.lists(st.tuples(stamp_ns, value, value, value, frame, cut), min_size=5, max_size=40))
def test_filter_node_publishes_only_finite_messages(ros, executor, msgs):
    node = KalmanFilterNode()
    probe = ros.create_node('hostile_probe')
    out = Collector(probe, Imu, 'imu/data')
    for n in (node, probe):
        executor.add_node(n)
    try:
        assert spin_until(executor, lambda: node.pub_imu.get_subscription_count() > 0, 10.0)
        t = 10**12
        for forced, gx, fy, fz, fr, n in msgs:
            t += 10_000_000
            data = serialize_message(_imu(forced if forced is not None else t, gx, fy, fz, fr))
            node.take(data if n is None else data[:n])
        assert not node.done.done(), 'a callback failed'
        assert node.monitor.received == len(msgs)
        assert spin_until(executor, lambda: len(out) == node.published, 10.0)
        for m in out.msgs:
            vals = [
                m.orientation.x,
                m.orientation.w,
                m.angular_velocity.x,
                m.orientation_covariance[0],
                m.angular_velocity_covariance[0],
            ]
            assert all(math.isfinite(v) for v in vals), vals
        dropped = node.monitor.received - node.published
        own = node.monitor.rejected  # the node's own rejects: malformed, nonfinite
        assert own['malformed'] == sum(n is not None for *_, n in msgs)
        counted = sum(node.est.counters[r] for r in REASONS) + sum(own.values())
        assert counted >= dropped
    finally:
        for n in (node, probe):
            executor.remove_node(n)
            n.destroy_node()
