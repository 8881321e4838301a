"""balancin_report on a synthetic bag whose metrics are known, and on bad input."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys

import numpy as np
import pytest
from geometry_msgs.msg import Vector3Stamped
from rclpy.serialization import serialize_message
from sensor_msgs.msg import Imu, JointState

from balancin_bringup import bagio

RATE, N, G = 100.0, 3000, 9.80665
LOST = (1200, 1201, 1202, 2500)  # truth samples left out of the bag
CHAIN_TOPICS = (
    '/balancin/ground_truth',
    '/imu/data_raw',
    '/imu/data',
    '/balancin/estimate',
    '/imu/gyro_bias',
    '/imu/gyro_bias_true',
)
TYPES = {
    '/balancin/ground_truth': 'sensor_msgs/msg/JointState',
    '/balancin/estimate': 'sensor_msgs/msg/JointState',
    '/imu/data_raw': 'sensor_msgs/msg/Imu',
    '/imu/data': 'sensor_msgs/msg/Imu',
    **{
        t: 'geometry_msgs/msg/Vector3Stamped'
        for t in (
            '/imu/gyro_bias',
            '/imu/gyro_bias_true',
            '/imu/accel_bias',
            '/imu/accel_bias_true',
        )
    },
}


def stamp(m, i):
    sec, nsec = divmod(int(round(i * 1e9 / RATE)), 1_000_000_000)
    m.header.stamp.sec, m.header.stamp.nanosec = sec, nsec


def truth(i):
    t = i / RATE
    return 0.1 * math.sin(0.5 * t), 0.05 * math.cos(0.5 * t)


def est_error(i):
    return 0.002 * math.sin(1.3 * i / RATE) + 0.001  # deterministic, known


def write_bag(path, with_imu=True):
    rng = np.random.default_rng(1)
    w = bagio.BagWriter(path)
    for topic in CHAIN_TOPICS:
        if with_imu or 'imu' not in topic:
            w.add_topic(topic, TYPES[topic])
    for i in range(N):
        th, om = truth(i)
        if i not in LOST:
            js = JointState(name=['seesaw_joint'], position=[th], velocity=[om], effort=[0.0])
            stamp(js, i)
            w.write('/balancin/ground_truth', serialize_message(js), recv_ns=10**9 + i * 10**7)
        est = JointState(name=['seesaw_joint'], position=[th + est_error(i)], velocity=[om])
        stamp(est, i)
        if not with_imu:
            continue
        raw = Imu()
        stamp(raw, i)
        raw.angular_velocity.x = om + 0.01
        raw.linear_acceleration.y = G * math.sin(th) + rng.normal(0, 0.05)
        raw.linear_acceleration.z = G * math.cos(th) + rng.normal(0, 0.05)
        w.write('/imu/data_raw', serialize_message(raw))
        out = Imu()
        stamp(out, i)
        out.orientation_covariance[0] = (0.002) ** 2
        w.write('/imu/data', serialize_message(out))
        # the estimate arrives 3 ms (wall) after the truth of the same stamp
        w.write('/balancin/estimate', serialize_message(est), recv_ns=10**9 + i * 10**7 + 3_000_000)
        for topic, b in (('/imu/gyro_bias', 0.01 - 0.001), ('/imu/gyro_bias_true', 0.01)):
            v = Vector3Stamped()
            stamp(v, i)
            v.vector.x = b
            w.write(topic, serialize_message(v))
    w.close()


def run_report(*args):
    return subprocess.run(
        [sys.executable, '-m', 'balancin_bringup.report', *map(str, args)],
        env=os.environ,
        capture_output=True,
        text=True,
        timeout=120,
    )


@pytest.fixture(scope='module')
def report_run(tmp_path_factory):
    d = tmp_path_factory.mktemp('rep')
    write_bag(d / 'bag')
    (d / 'run.json').write_text(
        json.dumps({'profile': '3dm_gx1', 'filters': ['kalman', 'complementary']})
    )
    r = run_report(d / 'bag', '--out', d / 'out')
    assert r.returncode == 0, r.stderr
    return d


def test_every_file_and_metrics_match_a_direct_computation(report_run):
    d = report_run
    for f in (
        'metrics.json',
        'report.md',
        'theta.png',
        'error.png',
        'bias.png',
        'innovation.png',
        'chains.png',
    ):
        assert (d / 'out' / f).stat().st_size > 500, f
    m = json.loads((d / 'out' / 'metrics.json').read_text())
    k = m['chains']['/']['kalman']
    # direct computation from the deserialised bag messages
    _, data = bagio.read_typed(d / 'bag')
    tr = {
        msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec: msg.position[0]
        for _, msg in data['/balancin/ground_truth']
    }
    errs = []
    for _, msg in data['/balancin/estimate']:
        t = msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec
        if t >= 10 * 10**9 and t in tr:  # the first stamp is 0, cut 10 s
            errs.append(msg.position[0] - tr[t])
    rms = math.sqrt(sum(e * e for e in errs) / len(errs))
    assert k['rms_error_rad'] == pytest.approx(rms, rel=2e-3)
    want = [est_error(i) for i in range(N) if i / RATE >= 10.0 and i not in LOST]
    assert k['rms_error_rad'] == pytest.approx(math.sqrt(np.mean(np.square(want))), rel=2e-3)
    assert k['max_abs_error_rad'] == pytest.approx(max(abs(e) for e in want), rel=1e-3)
    assert k['bias_rms_error_rad_s'] == pytest.approx(0.001, rel=1e-6)
    assert k['fraction_within_3sigma'] == 1.0  # |e| <= 3 mrad < 6 mrad
    assert k['latency_ms']['p50'] == pytest.approx(3.0)
    assert m['topics']['/balancin/ground_truth']['lost'] == len(LOST)
    assert m['topics']['/imu/data_raw']['lost'] == 0
    assert m['topics']['/imu/data_raw']['messages'] == N
    ch = m['chains']['/']
    assert ch['profile'] == '3dm_gx1' and ch['convergence_cut_s'] == 10.0
    from balancin_imu.catalog import load_profile
    from balancin_kf.farrenkopf import steady_state
    from balancin_kf.noise import filter_noise

    nz = filter_noise(load_profile('3dm_gx1'), 0.01)
    sig = math.sqrt(steady_state(nz.sigma_v, nz.sigma_u, nz.sigma_theta_level(), 0.01).P_plus[0, 0])
    assert ch['farrenkopf_sigma_rad'] == pytest.approx(sig, rel=1e-6)
    assert k['rms_over_farrenkopf'] == pytest.approx(rms / sig, rel=2e-3)
    # the tilt PCRB on the bag's true trajectory, directly: midpoint tilts of the truth
    from balancin_analysis.bound import tilt_bound

    tm = (np.arange(1, N) - 0.5) / RATE
    raw0 = (G * math.sin(truth(0)[0]), G * math.cos(truth(0)[0]))
    P = tilt_bound(load_profile('3dm_gx1'), nz, 0.01, 0.1 * np.sin(0.5 * tm), raw0)
    pcrb = math.sqrt(np.mean(P[tm + 0.005 >= 10.0]))
    assert ch['pcrb_rms_rad'] == pytest.approx(pcrb, rel=1e-3)
    assert sig < ch['pcrb_rms_rad'] and k['rms_over_pcrb'] == pytest.approx(rms / pcrb, rel=2e-3)
    # accelerometer-only tilt: noise 0.05 m/s^2 per axis -> about 0.05/g rad
    assert ch['accel_only']['rms_error_rad'] == pytest.approx(0.05 / G, rel=0.1)
    md = (d / 'out' / 'report.md').read_text()
    assert '![error.png](error.png)' in md and '| `/` | 3dm_gx1 | kalman |' in md


def test_bad_input_is_a_clear_error_and_writes_nothing(tmp_path, report_run):
    out = tmp_path / 'out'
    out.mkdir()
    (out / 'keep.txt').write_text('mine')
    cases = []
    cases.append((tmp_path / 'missing', 'no such bag'))
    corrupt = tmp_path / 'corrupt'
    corrupt.mkdir()
    (corrupt / 'metadata.yaml').write_text('rosbag2_bagfile_information: [unclosed')
    cases.append((corrupt, 'cannot read'))
    garbage = tmp_path / 'garbage'
    garbage.mkdir()
    (garbage / 'garbage.mcap').write_bytes(b'\x00' * 100)
    cases.append((garbage, 'not an MCAP'))
    noimu = tmp_path / 'noimu'
    write_bag(noimu, with_imu=False)
    cases.append((noimu, 'no */imu/data_raw'))
    for bag, why in cases:
        r = run_report(bag, '--out', out)
        assert r.returncode == 1, (bag, r.stdout, r.stderr)
        assert why in r.stderr, (why, r.stderr)
        assert sorted(p.name for p in out.iterdir()) == ['keep.txt']
        assert not [p for p in tmp_path.iterdir() if p.name.startswith('.report-')]
    r = run_report(report_run / 'bag', '--out', out, '--chains', '/gx9')
    assert r.returncode == 1 and 'not in the bag' in r.stderr
    # an existing report is not overwritten without --force
    r = run_report(report_run / 'bag', '--out', report_run / 'out')
    assert r.returncode == 1 and '--force' in r.stderr


def write_bias_bag(path, shift_mg=0.0, seconds=40.0):
    """A bias-aware chain made by the real cores (simulator, error model, the
    bias_kalman estimator): raw IMU, truth, accelerometer-bias truth and the
    filter's outputs.  Returns the reference arrays the test computes itself."""
    from balancin_imu.catalog import load_profile
    from balancin_imu.error_model import ImuErrorModel
    from balancin_kf.estimator import Result, TiltEstimator
    from balancin_kf.noise import filter_noise
    from balancin_sim.simulation import Simulation

    prof = load_profile('3dm_gx1')
    s = Simulation(output_rate=RATE).run(seconds)
    gyro, force, _, abias = ImuErrorModel(prof, 1.0 / RATE, seed=2).generate_with_bias(
        s['imu_gyro'], s['imu_specific_force']
    )
    est = TiltEstimator(kind='bias_kalman', noise=filter_noise(prof, 1.0 / RATE))
    w = bagio.BagWriter(path)
    for topic in (*CHAIN_TOPICS[:4], '/imu/accel_bias', '/imu/accel_bias_true'):
        w.add_topic(topic, TYPES[topic])
    ref = dict(t=[], e=[], p00=[], eb=[], sb=[])
    for i in range(len(s['t'])):
        raw = Imu()
        stamp(raw, i)
        t = raw.header.stamp.sec + raw.header.stamp.nanosec * 1e-9  # what the report reads
        raw.angular_velocity.x = gyro[i, 0]
        raw.linear_acceleration.y, raw.linear_acceleration.z = force[i, 1], force[i, 2]
        w.write('/imu/data_raw', serialize_message(raw))
        js = JointState(name=['seesaw_joint'], position=[s['theta'][i]], velocity=[s['omega'][i]])
        stamp(js, i)
        w.write('/balancin/ground_truth', serialize_message(js))
        bt = Vector3Stamped()
        stamp(bt, i)
        bt.vector.y, bt.vector.z = abias[i, 1], abias[i, 2]
        w.write('/imu/accel_bias_true', serialize_message(bt))
        r = est.process(t, gyro[i, 0], force[i, 1], force[i, 2])
        assert isinstance(r, Result)
        out = Imu()
        stamp(out, i)
        out.orientation_covariance[0] = r.P[0, 0]
        w.write('/imu/data', serialize_message(out))
        e = JointState(name=['seesaw_joint'], position=[r.theta], velocity=[r.omega])
        stamp(e, i)
        w.write('/balancin/estimate', serialize_message(e))
        ab = Vector3Stamped()
        stamp(ab, i)
        ab.vector.y = r.accel_bias[0] + shift_mg * G / 1e3
        ab.vector.z = r.accel_bias[1]
        w.write('/imu/accel_bias', serialize_message(ab))
        ref['t'].append(t)
        ref['e'].append(r.theta - s['theta'][i])
        ref['p00'].append(r.P[0, 0])
        ref['eb'].append(np.array(r.accel_bias) - abias[i, 1:3] + [shift_mg * G / 1e3, 0.0])
        ref['sb'].append(np.sqrt(np.diag(r.P)[2:4]))
    w.close()
    return {k: np.array(v) for k, v in ref.items()}


@pytest.mark.parametrize('shift_mg', [0.0, 5.0])
def test_accel_bias_panel_and_tilt_nees_follow_the_filter(tmp_path, shift_mg):
    """The bias panel's sigma comes from a replay of the raw IMU through the
    core: it must reproduce the filter (here run by the test itself), and the
    fractions within 3 sigma and the tilt NEES must equal the direct ones.  An
    estimate shifted by 5 mg (15 sigma) must be reported and explained."""
    ref = write_bias_bag(tmp_path / 'bag', shift_mg)
    (tmp_path / 'run.json').write_text(
        json.dumps({'profile': '3dm_gx1', 'filters': ['bias_kalman']})
    )
    r = run_report(tmp_path / 'bag', '--out', tmp_path / 'out')
    assert r.returncode == 0, r.stderr
    assert (tmp_path / 'out' / 'accel_bias.png').stat().st_size > 500
    m = json.loads((tmp_path / 'out' / 'metrics.json').read_text())
    e = m['chains']['/']['bias_kalman']
    ab = e['accel_bias']
    assert ab['replay_max_theta_diff_rad'] < 1e-9
    late = ref['t'] >= 10.0
    want = np.mean(np.abs(ref['eb'][late]) <= 3 * ref['sb'][late], axis=0)
    assert ab['fraction_within_3sigma'] == pytest.approx(want.tolist(), abs=1e-12)
    mg = 1e3 / G
    rms = np.sqrt(np.mean(ref['eb'][late] ** 2, axis=0)) * mg
    assert ab['rms_error_mg'] == pytest.approx(rms.tolist(), rel=1e-9)
    nees = np.mean(ref['e'][late] ** 2 / ref['p00'][late])
    assert e['nees_theta']['mean'] == pytest.approx(nees, rel=1e-9)
    lo, hi = e['nees_theta']['band']
    assert lo < 1.0 < hi
    md = (tmp_path / 'out' / 'report.md').read_text()
    assert '![accel_bias.png](accel_bias.png)' in md
    flagged = 'accelerometer-bias error within +-3 sigma' in md
    assert flagged == bool(min(want) < 0.97)
    if shift_mg:
        assert want[0] < 0.5 and flagged  # the shifted axis is caught
