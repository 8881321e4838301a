"""How long a stop takes: SIGTERM (or SIGINT) to the launcher of the whole graph with the recorder.

    ./env.sh python bench/stop_time.py [--runs 8] [--hogs 2] [--signal TERM] [--compose]
        [--run-for 3] [--lock /tmp/balancin-cpu.lock]

Each run starts ``balancin_launch --real-time-factor 1 --record DIR`` (every node its own
process, or ``--compose``), as ``test_stop_signal_leaves_no_process_open_bag_or_shared_memory``
does. It waits until a probe in this process has 100 /clock messages (every node is up then),
lets the graph run ``--run-for`` more wall seconds and sends the signal. It polls /proc every
10 ms for the launcher's children and for the launcher. It prints, per run, the wall seconds
from the signal until each child was gone and until the launcher exited, its exit code, and
whether the launcher escalated to SIGTERM/SIGKILL or named a node whose DDS teardown hit its
deadline (docs/dds-delivery.md, "Stopping within 5 s"). ``--hogs K`` CPU hogs
(``python -c 'while True: pass'``) run for all runs, started and stopped here. Nothing is
asserted; one SUMMARY line; figures to $BENCH_JSON.
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
import _graph  # noqa: E402
import rclpy  # noqa: E402
from _report import emit  # noqa: E402
from graph_sweep import cpu_lock  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402

from balancin_common import graph  # noqa: E402
from balancin_common.runtime import CLOCK_QOS  # noqa: E402
from balancin_common.testing import Collector, child_pids, process_alive, spin_until  # noqa: E402

CLOCK_WAIT = 60.0  # wall s for the graph to come up (its clock starts once all are ready)
RUN_LIMIT = 120.0  # wall s a run may take, for the hogs' own end should this script die


def _wait_for_clock(n: int, timeout: float) -> bool:
    """True once this process received ``n`` /clock messages (within ``timeout`` wall s)."""
    rclpy.init()
    node = rclpy.create_node('stop_time_probe')
    clock = Collector(node, Clock, graph.CLOCK.name, CLOCK_QOS)
    ex = SingleThreadedExecutor()
    ex.add_node(node)
    try:
        return spin_until(ex, lambda: len(clock) >= n, timeout)
    finally:
        ex.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()


def one_run(a, workdir: str, i: int) -> dict:
    """One launch and stop; seconds from the signal to each child's and the launcher's end."""
    cmd = [sys.executable, '-m', 'balancin_bringup.launcher', '--real-time-factor', '1']
    cmd += ['--record', os.path.join(workdir, f'bag{i}')] + (['--compose'] if a.compose else [])
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        if not _wait_for_clock(100, CLOCK_WAIT):
            return {'run': i, 'error': f'no /clock within {CLOCK_WAIT:g} s'}
        time.sleep(a.run_for)
        kids = {k: _graph.node_label(_graph.process_argv(k) or ['?']) for k in child_pids(proc.pid)}
        proc.send_signal(getattr(signal, 'SIG' + a.signal))
        t0, gone = time.monotonic(), {}
        while proc.poll() is None:
            for k, label in kids.items():
                if label not in gone and not process_alive(k):
                    gone[label] = time.monotonic() - t0
            time.sleep(0.01)
        total = time.monotonic() - t0
        out = proc.stdout.read()
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    return {
        'run': i,
        'launcher_s': round(total, 3),
        'children_s': {k: round(v, 3) for k, v in sorted(gone.items())},
        'last_child_s': round(max(gone.values(), default=total), 3),
        'exit_code': proc.returncode,
        'escalated': 'escalating to' in out,
        'deadline_hits': out.count('its DDS teardown did not end within'),
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    p.add_argument('--runs', type=int, default=8)
    p.add_argument('--hogs', type=int, default=2)
    p.add_argument('--signal', choices=('TERM', 'INT'), default='TERM')
    p.add_argument('--compose', action='store_true')
    p.add_argument('--run-for', type=float, default=3.0, help='wall s after the clock started')
    p.add_argument('--lock', help='flock FILE around the whole benchmark')
    a = p.parse_args()
    _graph.domain_env()
    workdir = tempfile.mkdtemp(prefix='stop_time_')
    rows = []
    with cpu_lock(a.lock):
        hogs = _graph.start_hogs(a.hogs, limit=a.runs * RUN_LIMIT + 60)
        try:
            for i in range(a.runs):
                r = one_run(a, workdir, i)
                rows.append(r)
                print(r, flush=True)
        finally:
            _graph.stop_hogs(hogs)
    ok = [r for r in rows if 'error' not in r]
    if not ok:
        emit('stop_time', {'runs': rows}, 'no run came up')
        return
    worst = max(r['launcher_s'] for r in ok)
    summary = (
        f'SIG{a.signal}{" --compose" if a.compose else ""}, {a.hogs} hogs, {len(ok)} runs: '
        f'children gone after {min(r["last_child_s"] for r in ok):.2f}-'
        f'{max(r["last_child_s"] for r in ok):.2f} s, launcher exited after '
        f'{min(r["launcher_s"] for r in ok):.2f}-{worst:.2f} s; '
        f'{sum(r["escalated"] for r in ok)} escalated, '
        f'{sum(r["deadline_hits"] for r in ok)} teardown deadlines, '
        f'exit codes {sorted({r["exit_code"] for r in ok})}'
    )
    emit('stop_time', {'runs': rows}, summary)


if __name__ == '__main__':
    main()
