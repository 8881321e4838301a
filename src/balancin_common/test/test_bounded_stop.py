"""A node process's whole stop is bounded: a final report that hangs ends it with code 1.

``runtime.teardown`` arms ``process_exit.arm_stop_deadline`` (STOP_LIMIT) before the
final reports and ``close_outputs``, and ``arm_deadline`` after them for the DDS part.
Each case runs a real node through ``run_node`` in a child process; it stops itself
from a timer, and its final report then hangs: in Python (``time.sleep(60)``:
SIGALRM's handler names the node) or deadlocked in a C call that keeps the GIL (a
pthread mutex locked twice through ``ctypes.PyDLL``, as a deadlocked rclpy call
would: faulthandler's watchdog ends the process).
"""

import os
import subprocess
import sys

import pytest

from balancin_common import process_exit

CHILD = r"""
import ctypes, sys, time
from balancin_common.runtime import GraphNode, run_node

class Hangs(GraphNode):
    def __init__(self):
        super().__init__('hung_report')
        self.create_timer(0.2, self.guarded(self.finish))

    def final_report(self):
        if sys.argv[1] == 'python':
            time.sleep(60)
        else:  # a self-deadlock (glibc's default mutex) that keeps the GIL
            libc, mutex = ctypes.PyDLL(None), ctypes.create_string_buffer(64)
            libc.pthread_mutex_lock(mutex)
            libc.pthread_mutex_lock(mutex)

    def close_outputs(self):
        print('outputs closed', flush=True)

run_node(Hangs)
"""


@pytest.mark.parametrize('where', ['python', 'deadlock'])
def test_a_hung_final_report_ends_the_process_with_code_1(ros_domain, where):
    r = subprocess.run(
        [sys.executable, '-c', CHILD, where],
        env=dict(os.environ),
        capture_output=True,
        text=True,
        timeout=45,  # the hang is 60 s or forever: ending is the deadline's doing
    )
    assert r.returncode == 1, r.stderr
    assert 'outputs closed' not in r.stdout  # the stop never got past the report
    assert 'final_report' in r.stderr, r.stderr  # the stack shows where it hung
    if where == 'python':
        limit = f'{process_exit.STOP_LIMIT:g} s'
        line = f'[ERROR] /hung_report: final report and outputs not done within {limit}'
        assert line in r.stderr, r.stderr
    else:
        assert 'Timeout' in r.stderr, r.stderr
