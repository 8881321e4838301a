"""Highest real_time_factor at which a subscriber in another process gets every ground-truth message.

Runs ``balancin_launch --nodes sim`` (its own processes) at increasing factors for
a fixed simulated duration at 100 Hz output, subscribes to /balancin/ground_truth
from this process and prints received/expected and the wall time.  Run with
``./env.sh python bench/bench_sim_rtf.py``.
"""

import os
import subprocess
import sys
import tempfile
import time

import rclpy  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402

from balancin_common import testing  # noqa: F401  (loopback DDS + private domain id)
from balancin_common.runtime import make_executor  # noqa: E402
from balancin_common.testing import Collector, spin_until  # noqa: E402

DURATION = float(os.environ.get('BENCH_DURATION', '20'))
FACTORS = [1, 10, 50, 100, 200, 400, 800, 1600]


def one(executor, node, factor, params):
    got = Collector(node, JointState, '/balancin/ground_truth')
    t0 = time.monotonic()
    proc = subprocess.Popen(
        [
            sys.executable,
            '-m',
            'balancin_bringup.launcher',
            '--nodes',
            'sim',
            '--duration',
            str(DURATION),
            '--real-time-factor',
            str(factor),
            '--params',
            params,
        ],
        stdout=subprocess.DEVNULL,
    )
    spin_until(executor, lambda: proc.poll() is not None, DURATION / factor + 60)
    spin_until(executor, lambda: len(got) >= DURATION * 100, 2.0)
    wall = time.monotonic() - t0
    span = (got.recv[-1] - got.recv[0]) if len(got) > 1 else float('nan')
    node.destroy_subscription(got.sub)
    return len(got), wall, span, proc.returncode


def main():
    rclpy.init()
    node = rclpy.create_node('bench_rtf')
    ex = make_executor()
    ex.add_node(node)
    with tempfile.NamedTemporaryFile('w', suffix='.yaml', delete=False) as f:
        f.write('balancin_sim:\n  ros__parameters:\n    wait_for_subscribers: 1\n')
    expected = int(DURATION * 100)
    best = None
    print(
        f'{"factor":>7} {"received":>9} {"expected":>9} {"wall s":>7} {"stream s":>8} '
        f'{"achieved x":>10}   (stream = first to last message received)'
    )
    for factor in FACTORS:
        n, wall, span, rc = one(ex, node, factor, f.name)
        print(
            f'{factor:7g} {n:9d} {expected:9d} {wall:7.2f} {span:8.2f} '
            f'{DURATION / span:10.1f}  rc={rc}'
        )
        if n == expected and rc == 0:
            best = factor
    print(f'highest real_time_factor with every message received: {best}')
    ex.shutdown()
    rclpy.shutdown()


if __name__ == '__main__':
    main()
