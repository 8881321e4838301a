"""balancin_demo (``make demo``) as a user runs it: the graph forked from the demo's own
process, the bag, the report and the run directory; Ctrl-C ends it early and cleanly."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from balancin_common.testing import child_pids, process_alive


def _demo(tmp_path, *args):
    return subprocess.Popen(
        [sys.executable, '-m', 'balancin_bringup.demo', '--out-root', str(tmp_path), *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        start_new_session=True,  # its own group, as a shell job: Ctrl-C goes to the group
    )


def _comm(pid: int) -> str:
    try:
        return Path(f'/proc/{pid}/comm').read_text().strip()
    except OSError:
        return ''


def _descendants(pid: int) -> set[int]:
    out, todo = set(), [pid]
    while todo:
        kids = child_pids(todo.pop())
        out.update(kids)
        todo.extend(kids)
    return out


def test_demo_records_a_complete_bag_and_writes_the_report(tmp_path):
    proc = _demo(tmp_path, '--duration', '4')
    out, _ = proc.communicate(timeout=300)
    assert proc.returncode == 0, out
    assert '[balancin_demo] bag complete: yes' in out, out
    run = (tmp_path / 'latest').resolve()
    assert run.parent == tmp_path.resolve()
    info = json.loads((run / 'run.json').read_text())
    assert info['launcher_exit_code'] == 0 and info['graph_wall_s'] > 0, info
    metrics = json.loads((run / 'metrics.json').read_text())
    assert list(metrics['chains']) == ['/'], metrics.keys()
    assert (run / 'report.md').stat().st_size > 0
    assert sorted(p.name for p in run.glob('*.png')), 'no figure was written'


def test_ctrl_c_stops_the_graph_and_reports_what_was_recorded(tmp_path):
    proc = _demo(tmp_path, '--duration', '3600', '--real-time-factor', '1')
    try:
        launchers, nodes = [], set()
        deadline = time.monotonic() + 120.0
        while time.monotonic() < deadline and len(nodes) < 6:
            launchers = [k for k in child_pids(proc.pid) if _comm(k) == 'balancin_launch']
            nodes = _descendants(proc.pid) - set(launchers)
            time.sleep(0.1)
        assert launchers and len(nodes) >= 6, (launchers, nodes)
        bag = next(tmp_path.glob('*/bag'), None)
        while time.monotonic() < deadline and not (bag and list(bag.glob('*.mcap'))):
            time.sleep(0.1)
            bag = next(tmp_path.glob('*/bag'), None)
        time.sleep(2.0)  # some samples into the bag
        os.killpg(proc.pid, signal.SIGINT)  # what the terminal does on Ctrl-C
        out, _ = proc.communicate(timeout=180)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 0, out
    assert 'Traceback' not in out, out
    assert not [p for p in nodes | set(launchers) if process_alive(p)], (
        'a process outlived the demo'
    )
    info = json.loads(((tmp_path / 'latest') / 'run.json').read_text())
    assert info['launcher_exit_code'] == 0, info
    assert (tmp_path / 'latest' / 'report.md').exists(), out
