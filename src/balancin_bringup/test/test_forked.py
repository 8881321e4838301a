"""Node processes forked from the launcher: argv, output, exit status, as ``python -m``."""

import os
import signal
import subprocess
import sys

from balancin_bringup import forked


def test_module_command_takes_only_python_dash_m():
    cmd = [sys.executable, '-u', '-m', 'balancin_sim.node', '--ros-args', '-p', 'seed:=1']
    assert forked.module_command(cmd) == ('balancin_sim.node', ['--ros-args', '-p', 'seed:=1'])
    assert forked.module_command(['my_estimator', '--ros-args']) is None  # an outside program
    assert forked.module_command([sys.executable, '-m', 'balancin_sim.node']) is None


def test_a_forked_node_runs_main_with_its_argv_and_ends_with_its_exit_code():
    """The container refuses a negative --drain with exit code 2 and a message on
    stderr: both come back as from a ``python -m`` child (one pipe, Popen's status)."""
    child = forked.ForkedNode(
        'balancin_bringup.container', ['--drain', '-1', '--node', 'm:C'], dict(os.environ), 'probe'
    )
    out = child.stdout.read().decode()
    assert child.wait() == 2, out
    assert '--drain must be >= 0 s, got -1.0' in out
    assert child.poll() == 2  # the status is kept once reaped


#: forks a simulator from a fresh interpreter (the test process may hold DDS participants,
#: which no fork may inherit), prints its first line, its name in /proc and its status
SIM_CHILD = r"""
import os, signal
from balancin_bringup import forked
child = forked.ForkedNode('balancin_sim.node', ['--ros-args'], dict(os.environ), 'sim_probe')
print(child.stdout.readline().decode().strip())
print(open(f'/proc/{child.pid}/comm').read().strip(), child.poll())
child.send_signal(signal.SIGKILL)
print(child.wait())
"""


def test_a_running_forked_node_has_its_name_and_a_signal_status():
    """A simulator node forked with the environment: named after its node in /proc, and
    SIGKILL ends it with Popen's status for a signal."""
    out = subprocess.run(
        [sys.executable, '-c', SIM_CHILD], capture_output=True, text=True, timeout=120
    )
    first, name, status = out.stdout.splitlines()
    assert 'seesaw:' in first, out
    assert name == 'sim_probe None'  # running, named after its node
    assert status == str(-signal.SIGKILL)
