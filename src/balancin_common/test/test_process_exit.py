"""A node process ends soon after it stops, even when its DDS teardown hangs.

Fast DDS 2.14 can deadlock while a node or the context is destroyed
(eProsima/Fast-DDS#6502), inside an rclpy call that holds the GIL; a CI run saw
the simulator stay alive for 5 s after SIGINT.  ``runtime.run_node`` bounds that
teardown (``process_exit.arm_deadline``) and then skips the interpreter's
finalisation (``process_exit.exit_now``).

Each case runs a real node through ``run_node`` in a child process.  The node stops
itself from a timer; in the hanging cases its ``destroy_node`` first calls libc's
``sleep(60)`` through ``ctypes.PyDLL``, which keeps the GIL the whole time, as the
deadlocked rclpy call did: no Python signal handler or thread can run then.
"""

import os
import signal
import subprocess
import sys

import pytest

from balancin_common import process_exit

#: the child: MODE is clean, hang (a clean stop, then a hung teardown) or failure
#: (a failing callback, then a hung teardown)
CHILD = r"""
import atexit, ctypes, sys
from balancin_common.runtime import GraphNode, run_node

MODE = sys.argv[1]

class Probe(GraphNode):
    def __init__(self):
        super().__init__('process_exit_probe')
        self.create_timer(0.2, self.guarded(self.tick))

    def tick(self):
        if MODE == 'failure':
            raise RuntimeError('a failing callback')
        self.finish()

    def close_outputs(self):
        print('outputs closed', flush=True)

    def destroy_node(self):
        if MODE != 'clean':
            ctypes.PyDLL(None).sleep(60)  # holds the GIL, as a hung rclpy call does
        super().destroy_node()

atexit.register(lambda: print('interpreter finalised', flush=True))
run_node(Probe)
"""


def _run(mode):
    return subprocess.run(
        [sys.executable, '-c', CHILD, mode],
        env=dict(os.environ),
        capture_output=True,
        text=True,
        timeout=45,  # the hang is 60 s: ending before it is the deadline's doing
    )


def test_a_clean_stop_closes_outputs_and_skips_finalisation(ros_domain):
    r = _run('clean')
    assert r.returncode == 0, r.stderr
    assert 'outputs closed' in r.stdout
    # os._exit: no atexit handler, no module teardown, no last garbage collection
    assert 'interpreter finalised' not in r.stdout, r.stdout
    assert 'Timeout' not in r.stderr, r.stderr


def test_a_hung_teardown_after_a_clean_stop_ends_by_sigalrm_with_the_stack(ros_domain):
    r = _run('hang')
    assert r.returncode == process_exit.ENDED_BY_DEADLINE == -signal.SIGALRM, r.stderr
    assert 'outputs closed' in r.stdout  # closed before the teardown that hung
    # faulthandler's dump names where the main thread was stuck
    assert 'Timeout' in r.stderr and 'destroy_node' in r.stderr, r.stderr


def test_a_hung_teardown_after_a_failure_still_exits_1(ros_domain):
    r = _run('failure')
    assert r.returncode == 1, r.stderr
    assert 'a failing callback' in r.stderr
    assert 'destroy_node' in r.stderr, r.stderr


def test_the_deadline_refuses_a_non_positive_limit():
    with pytest.raises(ValueError, match='seconds must be > 0'):
        process_exit.arm_deadline(0.0, 0)
