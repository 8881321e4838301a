"""Whole estimation chain in one process: simulator -> IMU error model -> KF and CF.

SimulatorNode (square-wave reference, IMU at the pivot) + ImuNode (3DM-GX1,
fixed seed) + KalmanFilterNode (kind consider, the course filter) + a complementary
KalmanFilterNode named balancin_complementary with remapped outputs, spun on one EventsExecutor; 90 simulated s
at real_time_factor 100 (~10-15 s wall on 2 cores; measured without loss).
Outputs are joined to the ground truth by stamp (the IMU adds no latency).

Bounds (all computed from the run's own model values, none tuned to the result):

* Tilt floor.  The accelerometer bias b_a (static 10 mg, random sign per
  axis, + 0.2 mg Gauss-Markov) shifts the measured tilt by
  delta_a = atan2(g sin th + b_ay, g cos th + b_az) - th ~ b_ay/g = 0.57 deg.
  A constant measurement offset is indistinguishable from a tilt: no filter
  can remove it.  delta_a is computed exactly from imu/accel_bias_true.
* Filter error.  On top of the floor the KF error has the Farrenkopf steady
  std sqrt(P+_thth) (3 sigma allowed) and a dynamics allowance: the
  simulator's gyro is the instantaneous rate while the filter holds each
  sample over the previous dt (lag ~ dt/2 * omega), plus the lever arm
  r (|alpha| + omega^2) / g (zero here: imu_offset = 0).
  RMS(KF - truth) <= RMS(delta_a) + 3 sqrt(P+) + dt/2 RMS(omega) + lever.
* Bias.  b is observable through the tilt (theta_dot = omega_M - b); a
  constant accelerometer offset maps into theta, not b.  What leaks into b is
  the *change* of delta_a when the tilt switches (the z-axis bias times
  sin th): a step d in the measurement moves the overdamped steady-state loop's
  bias estimate by about (k2/k1) d, k1 = K0/dt, k2 = -K1/dt (Farrenkopf gain).
  RMS(b_hat - b_true) after convergence <= 3 sqrt(P+_bb) + (k2/k1) d.
* KF vs CF.  The CF does not estimate the gyro bias: its error carries
  b_g tau (0.012 rad/s * 0.66 s ~ 0.45 deg) on top of the shared floor.
  Against the truth the two offsets b_ay/g and b_g tau add or cancel
  depending on the random signs of the static biases, so the raw RMS
  ranking is luck; the filter-attributable error (estimate minus the
  accelerometer-implied tilt th + delta_a) is not, and there the KF must win.
  Both raw RMS values are printed.
"""

import math

import numpy as np
import pytest
import rclpy
from geometry_msgs.msg import Vector3Stamped
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState

from balancin_common.testing import Collector, spin_until

pytestmark = [pytest.mark.ros, pytest.mark.slow]

DURATION = 90.0  # simulated s
RTF = 100.0
SETTLE = 30.0  # s: bias convergence (slow pole k2/k1 ~ 0.07/s, P0 1 deg/s)
SEED = 3
G = 9.80665
DT = 0.01
CF_REMAP = [
    '--ros-args',
    '-r',
    'imu/data:=complementary/imu/data',
    '-r',
    'balancin/estimate:=complementary/balancin/estimate',
    '-r',
    'imu/gyro_bias:=complementary/imu/gyro_bias',
]


def _ns(m):
    return m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec


@pytest.fixture(scope='module')
def run(ros):
    pytest.importorskip('balancin_imu.node')
    from balancin_common.runtime import make_executor
    from balancin_imu.node import ImuNode
    from balancin_kf.node import KalmanFilterNode
    from balancin_sim.node import SimulatorNode

    ex = make_executor()
    imu = ImuNode(
        parameter_overrides=[Parameter('profile', value='3dm_gx1'), Parameter('seed', value=SEED)]
    )
    # the course filter (kind consider: tilt + gyro bias, the accelerometer bias in P);
    # the node's default kind, bias_kalman, estimates that bias instead
    kf = KalmanFilterNode(
        parameter_overrides=[
            Parameter('profile', value='3dm_gx1'),
            Parameter('filter_type', value='consider'),
        ]
    )
    cf = KalmanFilterNode(
        'balancin_complementary',
        cli_args=CF_REMAP,
        parameter_overrides=[
            Parameter('profile', value='3dm_gx1'),
            Parameter('filter_type', value='complementary'),
        ],
    )
    test = rclpy.create_node('graph_test')
    c = dict(
        truth=Collector(test, JointState, 'balancin/ground_truth'),
        kf=Collector(test, JointState, 'balancin/estimate'),
        cf=Collector(test, JointState, 'complementary/balancin/estimate'),
        b_true=Collector(test, Vector3Stamped, 'imu/gyro_bias_true'),
        a_true=Collector(test, Vector3Stamped, 'imu/accel_bias_true'),
        b_hat=Collector(test, Vector3Stamped, 'imu/gyro_bias'),
    )
    nodes = [imu, kf, cf, test]
    for n in nodes:
        ex.add_node(n)
    assert spin_until(
        ex,
        lambda: (
            kf.sub.get_publisher_count() >= 1
            and cf.sub.get_publisher_count() >= 1
            and kf.pub_est.get_subscription_count() >= 1
            and cf.pub_est.get_subscription_count() >= 1
        ),
        10.0,
    )
    sim = SimulatorNode(
        parameter_overrides=[
            Parameter('real_time_factor', value=RTF),
            Parameter('duration', value=DURATION),
            Parameter('seed', value=SEED),
            Parameter('reference.profile', value='square'),
        ]
    )
    ex.add_node(sim)
    nodes.append(sim)
    assert spin_until(ex, lambda: sim.done.done(), 3 * DURATION / RTF + 60.0), (
        'simulator did not finish'
    )
    n = sim.published
    spin_until(ex, lambda: all(len(x) >= n for x in c.values()), 10.0)
    data = {k: v.msgs for k, v in c.items()}
    data.update(n=n, kf_node=kf, cf_node=cf, imu=imu, offset=sim.params['imu_offset'])
    yield data
    for nd in nodes:
        ex.remove_node(nd)
        nd.destroy_node()
    ex.shutdown()


@pytest.fixture(scope='module')
def series(run):
    truth = {_ns(m): (m.position[0], m.velocity[0]) for m in run['truth']}
    kf = {_ns(m): m.position[0] for m in run['kf']}
    cf = {_ns(m): m.position[0] for m in run['cf']}
    bt = {_ns(m): m.vector.x for m in run['b_true']}
    bh = {_ns(m): m.vector.x for m in run['b_hat']}
    at = {_ns(m): (m.vector.y, m.vector.z) for m in run['a_true']}
    keys = sorted(set(truth) & set(kf) & set(cf) & set(bt) & set(bh) & set(at))
    t = np.array(keys) * 1e-9
    th = np.array([truth[k][0] for k in keys])
    om = np.array([truth[k][1] for k in keys])
    by = np.array([at[k][0] for k in keys])
    bz = np.array([at[k][1] for k in keys])
    delta_a = np.arctan2(G * np.sin(th) + by, G * np.cos(th) + bz) - th
    return dict(
        t=t,
        th=th,
        om=om,
        kf=np.array([kf[k] for k in keys]),
        cf=np.array([cf[k] for k in keys]),
        b_true=np.array([bt[k] for k in keys]),
        b_hat=np.array([bh[k] for k in keys]),
        delta_a=delta_a,
        bz=bz,
        n=len(keys),
    )


def _rms(x):
    return float(np.sqrt(np.mean(np.square(x))))


def _steady(run):
    from balancin_kf.farrenkopf import steady_state

    nz = run['kf_node'].noise
    return steady_state(nz.sigma_v, nz.sigma_u, nz.sigma_a / G, DT)


def test_nothing_lost_and_no_rejections(run, series):
    n = run['n']
    assert n == round(DURATION / DT)
    # at this factor the single executor keeps up; allow 1 % in case of a loaded host
    assert series['n'] >= 0.99 * n, {k: len(run[k]) for k in ('truth', 'kf', 'cf', 'b_true')}
    c = run['kf_node'].counts()
    assert c['nonfinite'] == c['duplicate_stamp'] == c['time_backwards'] == c['numerical'] == 0


def test_kf_tilt_rms_under_the_accel_bias_floor_plus_filter_error(run, series):
    s, ss = series, _steady(run)
    m = s['t'] > SETTLE
    err = s['kf'][m] - s['th'][m]
    floor = _rms(s['delta_a'][m])
    alpha = np.gradient(s['om'], s['t'])
    lever = abs(run['offset']) * _rms(np.abs(alpha[m]) + s['om'][m] ** 2) / G
    dyn = 0.5 * DT * _rms(s['om'][m])
    bound = floor + 3.0 * math.sqrt(ss.P_plus[0, 0]) + dyn + lever
    rms = _rms(err)
    print(
        f'\nKF tilt RMS {math.degrees(rms):.3f} deg (mean {math.degrees(err.mean()):+.3f}); '
        f'floor RMS(delta_a) {math.degrees(floor):.3f} deg, sqrt(P+) '
        f'{math.degrees(math.sqrt(ss.P_plus[0, 0])):.3f} deg, dynamics {math.degrees(dyn):.4f} deg, '
        f'lever {math.degrees(lever):.4f} deg -> bound {math.degrees(bound):.3f} deg'
    )
    assert rms <= bound
    # and the floor is really what is left: the error is the accel offset, not lag
    assert rms >= 0.5 * floor


def test_bias_converges_to_the_true_gyro_bias(run, series):
    s, ss = series, _steady(run)
    m = s['t'] > SETTLE
    eb = s['b_hat'][m] - s['b_true'][m]
    k1, k2 = ss.gain[0] / DT, -ss.gain[1] / DT
    # largest measurement step from the z-axis accelerometer bias at a tilt switch
    d = float(
        np.max(np.abs(s['bz'][m])) * (np.max(np.sin(s['th'][m])) - np.min(np.sin(s['th'][m]))) / G
    )
    tol = 3.0 * math.sqrt(ss.P_plus[1, 1]) + (k2 / k1) * d
    rms = _rms(eb)
    print(
        f'\nbias: true {math.degrees(s["b_true"][-1]):.4f} deg/s, estimate '
        f'{math.degrees(s["b_hat"][-1]):.4f} deg/s; RMS error after {SETTLE:g} s '
        f'{math.degrees(rms):.4f} deg/s (mean {math.degrees(eb.mean()):+.4f}), tolerance '
        f'{math.degrees(tol):.4f} deg/s (3 sqrt(P+_bb) {math.degrees(3 * math.sqrt(ss.P_plus[1, 1])):.4f} '
        f'+ accel-switch {math.degrees((k2 / k1) * d):.4f})'
    )
    assert rms <= tol
    # the bias is really estimated: the true one is ~ 0.7 deg/s, far above the tolerance
    assert abs(s['b_true'][-1]) > 5 * tol


def test_kalman_beats_complementary(run, series):
    s = series
    m = s['t'] > SETTLE
    ref = s['th'][m] + s['delta_a'][m]  # what a bias-free-gyro filter would converge to
    kf_f, cf_f = _rms(s['kf'][m] - ref), _rms(s['cf'][m] - ref)
    kf_raw, cf_raw = _rms(s['kf'][m] - s['th'][m]), _rms(s['cf'][m] - s['th'][m])
    print(
        f'\nfilter-attributable RMS: KF {math.degrees(kf_f):.3f} deg, CF {math.degrees(cf_f):.3f} deg; '
        f'vs truth: KF {math.degrees(kf_raw):.3f} deg, CF {math.degrees(cf_raw):.3f} deg '
        f'(CF tau {run["cf_node"].est.filter.tau:.3f} s, gyro bias '
        f'{math.degrees(s["b_true"][-1]):+.3f} deg/s, b_ay/g {math.degrees(np.mean(s["delta_a"][m])):+.3f} deg)'
    )
    assert kf_f < 0.5 * cf_f
