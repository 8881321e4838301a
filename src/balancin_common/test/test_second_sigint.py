"""A second Ctrl-C while a node sends its final report stops nothing halfway.

spin_until_done keeps its flag handlers for SIGINT/SIGTERM through the teardown
(final reports, then the DDS part): a signal arriving then must not raise
KeyboardInterrupt inside the report, and the previous handlers come back after.
In a child process: spin_until_done shuts its rclpy context down.
"""

import json
import os
import subprocess
import sys

CHILD = r"""
import json, os, signal
from balancin_common.runtime import EXIT_OK, GraphNode, init, make_executor, spin_until_done

class StopsThenInterrupted(GraphNode):
    # finishes at once; a SIGINT reaches its process during its final report
    def __init__(self):
        super().__init__('second_sigint')
        self.reported = False
        self.create_timer(0.01, self.guarded(self.finish))

    def final_report(self):
        os.kill(os.getpid(), signal.SIGINT)  # the second Ctrl-C, during the report
        self.reported = True

init()
before = signal.getsignal(signal.SIGINT)
node = StopsThenInterrupted()
code = spin_until_done(make_executor(), [node])
print(json.dumps({'code': code, 'reported': node.reported,
                  'restored': signal.getsignal(signal.SIGINT) is before}))
"""


def test_sigint_during_the_final_report_is_not_raised(ros_domain):
    r = subprocess.run(
        [sys.executable, '-c', CHILD],
        env=dict(os.environ),
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert r.returncode == 0 and 'KeyboardInterrupt' not in r.stderr, r.stderr
    assert json.loads(r.stdout.splitlines()[-1]) == {'code': 0, 'reported': True, 'restored': True}
