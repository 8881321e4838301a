"""A node behind its input stops at once on SIGINT, not after working off its backlog.

rclpy 7.1.6's EventsExecutor ignores the timeout of a bounded spin while its
event queue is not empty, so a node thousands of samples behind kept taking
them for seconds after SIGINT, and the launcher escalated to SIGTERM/SIGKILL
before its final /diagnostics went out (runtime.py, docs/dds-and-executors.md).

One child process publishes a reliable topic at 3 kHz; another spins a
subscriber that needs 1 ms per message, so a backlog builds, and sends itself
SIGINT at its 500th message (or ends itself there with ``finish()``, as the
simulator does at its duration).  It prints how many messages the subscriber took
and how many were still waiting in its reader when the spin ended; without
the fix, the spin only ends once nothing waits.
"""

import json
import os
import subprocess
import sys

import pytest

SENT, STOP_AT = 3000, 500

#: the source: publishes SENT messages at 3 kHz once the slow reader matched
SOURCE = r"""
import sys, time
import rclpy
from sensor_msgs.msg import Imu
from balancin_common.runtime import SENSOR_QOS, init
init()
node = rclpy.create_node('stop_backlog_source')
pub = node.create_publisher(Imu, 'stop_backlog', SENSOR_QOS)
deadline = time.monotonic() + 30.0
while pub.get_subscription_count() < 1 and time.monotonic() < deadline:
    time.sleep(0.05)
msg, t = Imu(), time.monotonic()
for k in range(int(sys.argv[1])):
    msg.header.stamp.nanosec = k
    pub.publish(msg)
    t += 1.0 / 3000.0
    time.sleep(max(0.0, t - time.monotonic()))
time.sleep(5.0)  # stay matched while the reader stops
"""

#: the slow reader: 1 ms per message; at its STOP_AT-th, SIGINT to itself or finish()
READER = r"""
import json, os, signal, sys, time
from sensor_msgs.msg import Imu
from balancin_common.runtime import INPUT_QOS, GraphNode, init, make_executor, spin_until_done

STOP_AT, HOW = int(sys.argv[1]), sys.argv[2]

class Slow(GraphNode):
    def __init__(self):
        super().__init__('stop_backlog_slow')
        self.taken = self.waiting = 0
        self.sub = self.create_subscription(
            Imu, 'stop_backlog', self.guarded(self.take), INPUT_QOS, raw=True)

    def take(self, data):
        self.taken += 1
        end = time.perf_counter() + 1e-3
        while time.perf_counter() < end:
            pass
        if self.taken == STOP_AT:
            if HOW == 'sigint':
                os.kill(os.getpid(), signal.SIGINT)  # what the launcher sends
            else:
                self.finish()  # what the simulator does at its duration

    def destroy_node(self):
        with self.sub.handle:  # what the reader still holds, not taken
            while self.sub.handle.take_message(Imu, True) is not None:
                self.waiting += 1
        super().destroy_node()

init()
slow = Slow()
code = spin_until_done(make_executor(), [slow])
print(json.dumps({'code': code, 'taken': slow.taken, 'waiting': slow.waiting}))
"""


@pytest.mark.parametrize('how', ['sigint', 'finish'])
def test_a_stop_ends_the_spin_within_a_callback_of_a_backlog(ros_domain, how):
    env = dict(os.environ)
    source = subprocess.Popen([sys.executable, '-c', SOURCE, str(SENT)], env=env)
    try:
        r = subprocess.run(
            [sys.executable, '-c', READER, str(STOP_AT), how],
            env=env,
            capture_output=True,
            text=True,
            timeout=120,
        )
    finally:
        source.kill()
        source.wait()
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout.strip().splitlines()[-1])
    assert out['code'] == 0
    # the spin ended with the callback that saw the stop, not after the backlog:
    # what waited in the reader then is the backlog (at 3 kHz in, 1 kHz out, about
    # 2 messages waiting per message taken; at least 100 even when the source is
    # starved too), never taken
    assert out['taken'] == STOP_AT, out
    assert out['waiting'] >= 100, out
