"""How a balancin process ends: a DDS teardown with a deadline, then an immediate exit.

Two costs of ending a Python ROS 2 process (docs/dds-delivery.md, "Stopping within 5 s"):

- **Interpreter finalisation.** Once every node and the rcl context are gone, the
  process still spends a second or more in ``Py_FinalizeEx``: module teardown and a
  last full garbage collection over numpy, scipy and rclpy. Nothing in it is needed:
  files are closed, the rcl logging was flushed by the context's shutdown, and stdout
  and stderr are flushed here. :func:`exit_now` skips it.
- **DDS teardown.** Destroying a node or the context can deadlock inside Fast DDS 2.14
  when another participant leaves at that moment (eProsima/Fast-DDS#6502, open). Those
  rclpy calls hold the GIL, so neither a Python signal handler nor a Python thread can
  end the process then. :func:`arm_deadline` uses two mechanisms that need no GIL:
  faulthandler's watchdog thread (written in C), which prints every thread's Python
  stack, and a kernel timer (``setitimer``, SIGALRM at its default action), which ends
  the process.

A process ended by its deadline after a clean stop has exit status ``-SIGALRM``
(:data:`ENDED_BY_DEADLINE`; 142 in a shell). The launcher reads that as "stopped
cleanly, DDS teardown cut short": by then the node has sent its final report and
closed its outputs. A process that was already failing exits 1 instead.

The part before, final reports and ``close_outputs`` (the recorder's last take and
its bag), has a deadline of its own, :data:`STOP_LIMIT` (:func:`arm_stop_deadline`):
a process still in it then did not stop cleanly, and exits 1 with a line that says so.
"""

from __future__ import annotations

import faulthandler
import os
import signal
import sys
from typing import NoReturn

#: wall s from the start of a process's DDS teardown to its exit, at most
TEARDOWN_LIMIT = 2.0
#: wall s from the start of a process's stop to the end of its final reports and
#: ``close_outputs``, at most (the nodes' own waits end STOP_MARGIN before it)
STOP_LIMIT = 3.0
STOP_MARGIN = 0.5
#: wall s between faulthandler's stack dump and SIGALRM, so the dump is complete
_DUMP_LEAD = 0.2
#: wall s from a process's first SIGINT to its exit, at most, its own deadlines included
STOP_BOUND = STOP_LIMIT + TEARDOWN_LIMIT + _DUMP_LEAD
#: the exit status (``Popen.returncode``) of a clean stop whose teardown hit the limit
ENDED_BY_DEADLINE = -signal.SIGALRM


def arm_deadline(seconds: float, code: int) -> None:
    """End this process at the latest ``seconds`` [wall s] from now, whatever it is doing.

    At ``seconds`` faulthandler prints every thread's stack on stderr. After a clean stop
    (``code == 0``) the kernel then ends the process with SIGALRM (:data:`ENDED_BY_DEADLINE`);
    otherwise faulthandler exits with code 1, so a failure stays a failure. SIGINT is
    ignored from now on: the process is already stopping, and a second SIGINT would only
    interrupt its teardown with a KeyboardInterrupt (SIGTERM only sets the stop flag,
    runtime.py).

    Only for a process's own ``main``: never in a process that must outlive the call.
    """
    if seconds <= 0.0:
        raise ValueError(f'seconds must be > 0, got {seconds}')
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    faulthandler.dump_traceback_later(seconds, exit=code != 0, file=sys.stderr)
    signal.signal(signal.SIGALRM, signal.SIG_DFL)  # replaces arm_stop_deadline's timer
    signal.setitimer(signal.ITIMER_REAL, seconds + _DUMP_LEAD if code == 0 else 0.0)


def arm_stop_deadline(seconds: float, what: str) -> None:
    """Exit 1 if the final reports and ``close_outputs`` are not done ``seconds`` [wall s]
    from now (:func:`arm_deadline` takes over once they are): SIGALRM's handler says
    ``what`` did not stop in time and prints every thread's stack; if a hung call holds
    the GIL, faulthandler's watchdog does it ``_DUMP_LEAD`` later ("Timeout")."""

    def cut_short(_signum, _frame):
        msg = f'[ERROR] {what}: final report and outputs not done within {seconds:g} s'
        print(f'{msg} of the stop: exiting 1', file=sys.stderr)
        faulthandler.dump_traceback(file=sys.stderr)
        exit_now(1)

    signal.signal(signal.SIGALRM, cut_short)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    faulthandler.dump_traceback_later(seconds + _DUMP_LEAD, exit=True, file=sys.stderr)


def exit_now(code: int | str | None) -> NoReturn:
    """Flush stdout and stderr and end the process with ``code``, skipping the interpreter's
    finalisation (``os._exit``). As for SystemExit: None is 0, a text is printed on stderr
    and exits 1.

    Call it only once everything the process writes is closed: its DDS entities destroyed
    and the rcl context shut down (which flushes the ROS log), its files closed.
    """
    if isinstance(code, str):
        print(code, file=sys.stderr)
        code = 1
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):  # a closed or broken pipe: nothing left to save
            pass
    os._exit(0 if code is None else int(code))
