"""Soak: the whole graph at 1 kHz with the recorder, in lockstep; zero loss, flat memory.

``make test`` runs BALANCIN_SOAK_S = 30 simulated seconds; ``make soak`` runs 600.
Checks: every message every publisher sent is in the bag (report's delivery
table), the bag is complete, the resident set of each node grows by less than
5 MB between the first and the last quarter of the run, and the launcher stops
cleanly (exit 0, no child left).
"""

import json
import os
import signal
import subprocess
import sys
import time

import pytest

from balancin_bringup.launcher import build_graph, parse_args
from balancin_common.testing import child_pids

pytestmark = pytest.mark.ros
SOAK_S = float(os.environ.get('BALANCIN_SOAK_S', '30'))
RSS_GROWTH_LIMIT_KB = 5 * 1024


def _rss_kb(pid):
    try:
        with open(f'/proc/{pid}/status') as f:
            for line in f:
                if line.startswith('VmRSS:'):
                    return int(line.split()[1])
    except OSError:
        return None
    return None


def _name(pid):
    """The node a graph process runs: its /proc comm (balancin_bringup.forked)."""
    try:
        with open(f'/proc/{pid}/comm') as f:
            return f.read().strip()
    except OSError:
        return str(pid)


def test_soak_at_1khz_loses_nothing_and_keeps_memory_flat(tmp_path):
    bag = tmp_path / 'bag'
    args = [
        '--rate',
        '1000',
        '--duration',
        str(SOAK_S),
        '--real-time-factor',
        '0',
        '--lockstep',
        '--record',
        str(bag),
    ]
    n_nodes = len(build_graph(parse_args(args)))
    proc = subprocess.Popen(
        [sys.executable, '-m', 'balancin_bringup.launcher', *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        env=dict(os.environ),
    )
    samples = {}  # pid -> [(t, rss kB)]
    names = {}
    out = ''
    try:
        t0 = time.monotonic()
        while proc.poll() is None and time.monotonic() - t0 < 60 * SOAK_S + 300:
            for pid in child_pids(proc.pid):
                rss = _rss_kb(pid)
                if rss is not None:
                    samples.setdefault(pid, []).append((time.monotonic(), rss))
                    names.setdefault(pid, _name(pid))
            time.sleep(0.5)
        out, _ = proc.communicate(timeout=60)
        wall = time.monotonic() - t0
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
            proc.communicate(timeout=30)
    assert proc.returncode == 0, out[-3000:]
    assert not child_pids(proc.pid)
    assert len(samples) == n_nodes, samples.keys()
    delivery = json.loads((bag / 'run.json').read_text())['delivery']
    assert delivery['sent'] and not delivery['shortfall'], delivery['shortfall']
    assert delivery['not_final'] == []  # every node's final counts reached the bag
    sent = {t: d['sent'] for t, d in delivery['sent'].items()}
    n = int(SOAK_S * 1000)
    assert sent['/imu/data_raw'] == sent['/imu/data'] == sent['/balancin/ground_truth'] == n
    # every node inside the graph took its whole input: nothing missing from the stamps
    readers = delivery['readers']
    assert readers and all(r['lost'] == 0 and r.get('missing') == 0 for r in readers.values()), (
        readers
    )
    print(f'soak: {SOAK_S:g} simulated s in {wall:.0f} s wall, {sum(sent.values())} messages sent')
    for pid, series in samples.items():
        k = max(1, len(series) // 4)
        first = max(r for _, r in series[:k])  # after start-up
        last = max(r for _, r in series[-k:])
        print(f'soak: {names[pid]}: RSS {first} -> {last} kB ({last - first:+d} kB)')
        assert last - first < RSS_GROWTH_LIMIT_KB, (pid, first, last)
