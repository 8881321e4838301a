"""Sustained message rate of the balancin_imu node in its own process, with zero loss.

For each input rate R it starts ``python -m balancin_imu.node -p rate:=R`` (a
fresh process, environment from os.environ after the loopback-DDS defaults and
a private domain id), publishes ground-truth sensor_msgs/Imu at R Hz for
BENCH_SECONDS (default 3) from this process, counts the ``imu/data_raw``
messages that come back (raw subscription: no deserialisation cost here), and
prints sent / processed by the node (its /diagnostics count) / received / loss, the rate actually achieved by the publisher and
the node's CPU share.  The highest rate with zero loss is reported.  No
assertions: this is a measurement.

Run with ``./env.sh python bench/bench_imu_node.py`` (BENCH_RATES=500,1000 to choose).
"""

import ctypes
import os
import signal
import subprocess
import sys
import time

import rclpy  # noqa: E402
from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy  # noqa: E402
from sensor_msgs.msg import Imu  # noqa: E402

from balancin_common import testing  # noqa: F401  (loopback DDS + private domain id)
from balancin_common.runtime import SENSOR_QOS, make_executor  # noqa: E402
from balancin_imu.node import DIAG_NAME  # noqa: E402

SECONDS = float(os.environ.get('BENCH_SECONDS', '3'))
RATES = [int(r) for r in os.environ.get('BENCH_RATES', '500,1000,2000,3000,4000,6000').split(',')]
RECV_QOS = QoSProfile(
    reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST, depth=100000
)
CLK_TCK = os.sysconf('SC_CLK_TCK')


def cpu_seconds(pid: int) -> float:
    """utime + stime of process ``pid`` [s]."""
    with open(f'/proc/{pid}/stat') as fh:
        fields = fh.read().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / CLK_TCK


def _die_with_parent() -> None:
    # the node must not outlive a bench that crashed or was killed
    try:
        ctypes.CDLL('libc.so.6', use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
    except OSError:
        pass


def stop(proc) -> None:
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(5)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def one(node, ex, rate: int):
    proc = subprocess.Popen(
        [
            sys.executable,
            '-m',
            'balancin_imu.node',
            '--ros-args',
            '-p',
            f'rate:={float(rate)}',
            '--log-level',
            'warn',
        ],
        env=dict(os.environ),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
        preexec_fn=_die_with_parent,
    )
    pub = node.create_publisher(Imu, 'balancin/ground_truth/imu', SENSOR_QOS)
    count = [0]

    def on_raw(_):
        count[0] += 1

    # deep receive queue here, so a slow bench process is not counted as node loss
    sub = node.create_subscription(Imu, 'imu/data_raw', on_raw, RECV_QOS, raw=True)
    diag = {}

    def on_diag(arr):
        for st in arr.status:
            if st.name == DIAG_NAME:
                diag.update({kv.key: kv.value for kv in st.values}, t=time.monotonic())

    dsub = node.create_subscription(DiagnosticArray, '/diagnostics', on_diag, 10)
    try:
        deadline = time.monotonic() + 30
        while pub.get_subscription_count() < 1 or node.count_publishers('imu/data_raw') < 1:
            if time.monotonic() > deadline or proc.poll() is not None:
                raise RuntimeError(f'node did not come up (rc {proc.poll()}): {proc.stderr.read()}')
            ex.spin_once(timeout_sec=0.05)
        spin_for(ex, 0.5)  # let the subscriber side match too
        n = int(rate * SECONDS)
        period_ns = round(1e9 / rate)
        msg = Imu()
        msg.header.frame_id = 'imu_link'
        msg.linear_acceleration.z = 9.80665
        cpu0 = cpu_seconds(proc.pid)
        t0 = time.monotonic()
        k = 0
        # one thread (rclpy's EventsExecutor deadlocks when entities are made while
        # another thread spins it): publish what is due, then serve one event
        while k < n:
            due = min(n, int((time.monotonic() - t0) * rate) + 1)
            while k < due:
                t_ns = (k + 1) * period_ns
                msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(t_ns, 1_000_000_000)
                msg.angular_velocity.x = 1e-3 * (k % 100)
                pub.publish(msg)
                k += 1
            ex.spin_once(timeout_sec=min(0.001, 0.5 / rate))
        t_send = time.monotonic() - t0
        # drain: until everything is back or nothing came for 1 s
        last, last_change = count[0], time.monotonic()
        while count[0] < n and time.monotonic() - last_change < 1.0:
            ex.spin_once(timeout_sec=0.01)
            if count[0] != last:
                last, last_change = count[0], time.monotonic()
        t_all = time.monotonic() - t0
        cpu = (cpu_seconds(proc.pid) - cpu0) / t_all
        # the node's own count (1 Hz diagnostics): input loss vs output loss
        t_ask = time.monotonic()
        while time.monotonic() - t_ask < 2.5 and diag.get('t', 0) < t_ask:
            ex.spin_once(timeout_sec=0.02)
        processed = int(diag.get('published', -1))
        alive = proc.poll() is None
        return n, processed, count[0], n / t_send, cpu, alive
    finally:
        stop(proc)
        node.destroy_subscription(sub)
        node.destroy_subscription(dsub)
        node.destroy_publisher(pub)


def spin_for(ex, seconds: float) -> None:
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        ex.spin_once(timeout_sec=0.01)


def main():
    rclpy.init()
    node = rclpy.create_node('bench_imu_node')
    ex = make_executor()
    ex.add_node(node)
    print(
        f'{SECONDS:g} s per rate; node = python -m balancin_imu.node (own process, profile 3dm_gx1)'
    )
    print(
        f'{"rate Hz":>8} {"sent":>7} {"node in":>8} {"received":>9} {"loss %":>7} '
        f'{"achieved Hz":>11} {"node CPU %":>10}'
    )
    best = None
    for rate in RATES:
        sent, processed, got, achieved, cpu, alive = one(node, ex, rate)
        loss = 100.0 * (sent - got) / sent
        print(
            f'{rate:>8} {sent:>7} {processed:>8} {got:>9} {loss:>7.2f} {achieved:>11.0f} '
            f'{100 * cpu:>10.0f}'
            f'{"" if alive else "  (node died)"}',
            flush=True,
        )
        if got == sent and achieved >= 0.99 * rate:
            best = rate
    print(
        f'highest zero-loss rate: {best if best is not None else "none"} Hz '
        f'(publisher pacing within 1 % of the target)'
    )
    ex.shutdown()
    node.destroy_node()
    rclpy.try_shutdown()


if __name__ == '__main__':
    main()
