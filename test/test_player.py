"""balancin_play: replaying a recorded imu/data_raw into a fresh Kalman node reproduces the live outputs.

Live run: SimulatorNode + ImuNode + KalmanFilterNode in this process (one
executor, real_time_factor 20, 6 simulated s) recorded by the recorder
subprocess (the simulator waits for the IMU and the recorder).  Replay: the
player subprocess publishes the bag's /imu/data_raw (``--fast``: paced by the
subscriber's acknowledgements) into a new KalmanFilterNode; its imu/data must
equal the recorded imu/data message for message (same stamps, bit-identical
orientation and covariance), since the filter is a deterministic function of
its input sequence.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time

import pytest
import rclpy
from rclpy.parameter import Parameter
from sensor_msgs.msg import Imu

from balancin_bringup import bagio
from balancin_common.testing import Collector, spin_until

pytestmark = [pytest.mark.ros]

DURATION, RTF = 6.0, 20.0


def _start(cmd):
    p = subprocess.Popen(
        cmd, env=os.environ, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True
    )
    lines = []
    t = threading.Thread(target=lambda: lines.extend(p.stdout), daemon=True)
    t.start()
    return p, lines, t


def _key(m):
    return m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec


@pytest.fixture(scope='module')
def live_bag(ros, tmp_path_factory):
    pytest.importorskip('balancin_kf.node')
    pytest.importorskip('balancin_imu.node')
    from balancin_common.runtime import make_executor
    from balancin_imu.node import ImuNode
    from balancin_kf.node import KalmanFilterNode
    from balancin_sim.node import SimulatorNode

    bag = tmp_path_factory.mktemp('play') / 'bag'
    rec, rec_out, rec_t = _start(
        [
            sys.executable,
            '-u',
            '-m',
            'balancin_bringup.recorder',
            '--output',
            str(bag),
            '--reliability',
            'reliable',
            '--topics',
            '/imu/data_raw',
            '/imu/data',
            '/balancin/ground_truth/imu',
            '/balancin/ground_truth',
        ]
    )
    ex = make_executor()
    kf = KalmanFilterNode(parameter_overrides=[Parameter('profile', value='3dm_gx1')])
    imu = ImuNode(
        parameter_overrides=[Parameter('profile', value='3dm_gx1'), Parameter('seed', value=5)]
    )
    sim = SimulatorNode(
        parameter_overrides=[
            Parameter('duration', value=DURATION),
            Parameter('real_time_factor', value=RTF),
            Parameter('wait_for_subscribers', value=2),
            Parameter('start_delay', value=1.0),
        ]
    )
    for n in (kf, imu, sim):
        ex.add_node(n)
    try:
        assert spin_until(ex, lambda: sim.done.done(), 60.0), 'simulator did not finish'
        # let the chain drain (the KF publishes after the IMU, after the simulator)
        spin_until(ex, lambda: False, 1.5)
        assert sim.done.result() == 0
    finally:
        rec.send_signal(signal.SIGINT)
        rec.wait(timeout=20)
        rec_t.join(timeout=2)
        ex.shutdown()
        for n in (kf, imu, sim):
            n.destroy_node()
    assert rec.returncode == 0, ''.join(rec_out)
    return bag


def test_replay_into_a_fresh_kf_reproduces_the_recorded_estimate(ros, executor, live_bag):
    from balancin_kf.node import KalmanFilterNode

    _, data = bagio.read_typed(live_bag, ['/imu/data_raw', '/imu/data'])
    raw, live = data['/imu/data_raw'], data['/imu/data']
    n_sim = int(round(DURATION * 100))
    assert len(raw) == n_sim, 'the recording lost input samples'
    assert len(live) == n_sim, 'the recording lost filter outputs'

    kf = KalmanFilterNode(parameter_overrides=[Parameter('profile', value='3dm_gx1')])
    test = rclpy.create_node('play_test')
    out = Collector(test, Imu, 'imu/data')
    executor.add_node(kf)
    executor.add_node(test)
    play, play_out, play_t = _start(
        [
            sys.executable,
            '-u',
            '-m',
            'balancin_bringup.player',
            str(live_bag),
            '--topics',
            '/imu/data_raw',
            '--fast',
            '--wait-for-subscribers',
            '15',
        ]
    )
    try:
        spin_until(executor, lambda: len(out) >= n_sim or play.poll() is not None, 60.0)
        spin_until(executor, lambda: len(out) >= n_sim, 5.0)
        assert play.wait(timeout=20) == 0, ''.join(play_out)
    finally:
        if play.poll() is None:
            play.kill()
        play_t.join(timeout=2)
        kf.destroy_node()
        test.destroy_node()
    assert len(out) == n_sim, (len(out), ''.join(play_out))
    replay = {_key(m): m for m in out.msgs}
    assert sorted(replay) == [_key(m) for _, m in live]
    diffs = 0
    for _, m in live:
        r = replay[_key(m)]
        same = (
            r.orientation.x,
            r.orientation.w,
            r.orientation_covariance[0],
            r.angular_velocity.x,
        ) == (m.orientation.x, m.orientation.w, m.orientation_covariance[0], m.angular_velocity.x)
        diffs += not same
    assert diffs == 0, f'{diffs} of {n_sim} replayed outputs differ from the live ones'


def test_player_rejects_unknown_topics_and_missing_bags(live_bag, tmp_path):
    r = subprocess.run(
        [sys.executable, '-m', 'balancin_bringup.player', str(live_bag), '--topics', '/nope'],
        env=os.environ,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert r.returncode == 2 and 'not in the bag' in r.stderr
    r = subprocess.run(
        [sys.executable, '-m', 'balancin_bringup.player', str(tmp_path / 'none')],
        env=os.environ,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert r.returncode == 2 and 'no such bag' in r.stderr


def test_player_paces_by_bag_time(ros, executor, live_bag):
    """--rate 4 on 6 s of bag time takes about 1.5 s; /clock follows the bag time."""
    from rosgraph_msgs.msg import Clock

    test = rclpy.create_node('play_rate_test')
    clk = Collector(test, Clock, '/clock')
    got = Collector(test, Imu, '/imu/data_raw')
    executor.add_node(test)
    t0 = time.monotonic()
    play, play_out, play_t = _start(
        [
            sys.executable,
            '-u',
            '-m',
            'balancin_bringup.player',
            str(live_bag),
            '--topics',
            '/imu/data_raw',
            '--rate',
            '4',
            '--clock',
            '--wait-for-subscribers',
            '15',
        ]
    )
    try:
        spin_until(executor, lambda: play.poll() is not None, 60.0)
        assert play.wait(timeout=10) == 0, ''.join(play_out)
    finally:
        if play.poll() is None:
            play.kill()
        play_t.join(timeout=2)
        spin_until(executor, lambda: False, 0.3)
        test.destroy_node()
    assert time.monotonic() - t0 >= DURATION / 4 * 0.9
    span = got.recv[-1] - got.recv[0]
    assert DURATION / 4 * 0.8 <= span <= DURATION / 4 * 2.0, span
    c = [m.clock.sec + 1e-9 * m.clock.nanosec for m in clk.msgs]
    assert c == sorted(c) and c[-1] == pytest.approx(DURATION, abs=0.02)
