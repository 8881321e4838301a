"""How the launcher's stop reads its children's exit statuses.

A child whose DDS teardown hit its deadline after a clean stop ends by SIGALRM
(``process_exit.ENDED_BY_DEADLINE``): the launcher names it and still counts the
stop as clean.  Any other signal or a non-zero code fails the stop.

The children are real processes that act on the launcher's SIGINT as a node
process does (the deadlock they stand for cannot be produced on demand).
"""

import subprocess
import sys
import threading
from types import SimpleNamespace

import pytest

from balancin_bringup.launcher import Launcher
from balancin_common import process_exit

#: what a child does on SIGINT: exit 0, exit 1, or end by its deadline (SIGALRM)
ON_SIGINT = {
    'clean': 'sys.exit(0)',
    'failing': 'sys.exit(1)',
    'deadline': 'signal.setitimer(signal.ITIMER_REAL, 0.05)',
}
CHILD = r"""
import signal, sys, time
signal.signal(signal.SIGINT, lambda *_: {action})
print('ready', flush=True)
while True:
    time.sleep(0.01)
"""


class _Child:
    """A stand-in for ``launcher.Child`` around a real process."""

    def __init__(self, label, behaviour):
        self.label = label
        self.spec = SimpleNamespace(cls='ImuNode')
        self.proc = subprocess.Popen(
            [sys.executable, '-c', CHILD.format(action=ON_SIGINT[behaviour])],
            stdout=subprocess.PIPE,
            text=True,
        )
        assert self.proc.stdout.readline().strip() == 'ready'
        self.pump = threading.Thread(target=self.proc.stdout.read, daemon=True)
        self.pump.start()

    def signal(self, sig):
        if self.proc.poll() is None:
            self.proc.send_signal(sig)


@pytest.mark.parametrize(
    'behaviours,code,named',
    [
        (('clean', 'clean'), 0, None),
        (('clean', 'deadline'), 0, '/b: its DDS teardown did not end within'),
        (('failing', 'deadline'), 1, '/a exited with code 1 while stopping'),
    ],
)
def test_stop_counts_a_child_ended_by_its_deadline_as_clean(behaviours, code, named):
    lines = []
    launcher = Launcher([], None, stop_timeout=4.0, log=lines.append)
    children = [_Child(label, b) for label, b in zip(('/a', '/b'), behaviours)]
    try:
        assert launcher.stop(children, 0) == code, lines
    finally:
        for c in children:
            if c.proc.poll() is None:
                c.proc.kill()
    statuses = {'clean': 0, 'failing': 1, 'deadline': process_exit.ENDED_BY_DEADLINE}
    assert [c.proc.returncode for c in children] == [statuses[b] for b in behaviours]
    if named is None:
        assert lines == []
    else:
        assert any(named in line for line in lines), lines
