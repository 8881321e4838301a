"""Node processes forked from the launcher, which imported their modules once.

A ``python -m module`` node spends most of its start-up importing numpy, scipy, numba
and rclpy, side by side with the graph's other processes on the same cores.  The
launcher :func:`preload`\\ s the node modules before any DDS participant or thread of
its own exists; :class:`ForkedNode` forks a child that calls ``module.main()`` with
``sys.argv = [module, *argv]``, sharing those modules copy-on-write.  The child's
``/proc/<pid>/comm`` is its node name (``ps -o comm``, ``top``); its command line stays
the launcher's.  Once the launcher has an rclpy context (a respawn after the progress
line started), children are new interpreters again (``subprocess``).
"""

from __future__ import annotations

import ctypes
import importlib
import inspect
import io
import os
import signal
import sys
import traceback

from rcl_interfaces import srv
from rcl_interfaces.msg import ParameterEvent
from rclpy.type_support import check_for_type_support
from type_description_interfaces.srv import GetTypeDescription

from balancin_common import graph, jit, process_exit

PR_SET_NAME = 15  # prctl option: this thread's name, /proc/<pid>/comm (15 bytes)


#: what every rclpy node creates: parameter events and services, type descriptions
_NODE_TYPES = (ParameterEvent, GetTypeDescription, srv.DescribeParameters, srv.GetParameters,
               srv.GetParameterTypes, srv.ListParameters, srv.SetParameters,
               srv.SetParametersAtomically)  # fmt: skip


def preload(modules) -> None:
    """Import ``modules`` here, so that forked children find them loaded, and set up what
    each child would otherwise set up at its first use: numba's CPU target, the type
    support of the graph's messages and of a node's services, and inspect's table of
    module files (rclpy's logger looks up its caller's module at each log call)."""
    for m in dict.fromkeys(modules):
        importlib.import_module(m)
    jit.warm()
    for t in (*(t.type for t in graph.TOPICS), *_NODE_TYPES):
        check_for_type_support(t)
    inspect.getmodule(inspect.currentframe())


def name_process(name: str) -> None:
    """``/proc/<pid>/comm`` of this process (what ``ps -o comm`` and ``top`` show)."""
    ctypes.CDLL('libc.so.6').prctl(PR_SET_NAME, name.encode()[:15], 0, 0, 0)


def module_command(cmd) -> tuple[str, list[str]] | None:
    """(module, argv) of ``[sys.executable, '-u', '-m', module, *argv]``, else None."""
    if len(cmd) > 3 and cmd[:3] == [sys.executable, '-u', '-m']:
        return cmd[3], list(cmd[4:])
    return None


class ForkedNode:
    """What the launcher uses of ``subprocess.Popen`` (``pid``, ``stdout``, ``returncode``,
    ``poll``, ``wait``, ``send_signal``) for ``python -u -m module argv`` in a fork: its
    own session, stdout and stderr into one pipe, stdin /dev/null, environment ``env``,
    ``preexec`` called first."""

    def __init__(self, module: str, argv: list[str], env: dict, name: str, preexec=None):
        read, write = os.pipe()
        sys.stdout.flush()
        sys.stderr.flush()
        self.pid, self.returncode = os.fork(), None
        if self.pid == 0:
            os.close(read)
            _child(module, argv, env, name, write, preexec)  # never returns
        os.close(write)
        self.stdout = os.fdopen(read, 'rb')

    def poll(self) -> int | None:
        if self.returncode is None:
            pid, status = os.waitpid(self.pid, os.WNOHANG)
            if pid:
                self.returncode = os.waitstatus_to_exitcode(status)
        return self.returncode

    def wait(self) -> int:
        if self.returncode is None:
            self.returncode = os.waitstatus_to_exitcode(os.waitpid(self.pid, 0)[1])
        return self.returncode

    def send_signal(self, sig) -> None:
        if self.poll() is None:
            os.kill(self.pid, sig)


def _child(module, argv, env, name, out_fd, preexec) -> None:
    """The forked child: set up as ``python -u -m`` would, run ``module.main()``, exit."""
    code = 1
    try:
        os.setsid()
        if preexec is not None:
            preexec()
        name_process(name)
        os.dup2(out_fd, 1)
        os.dup2(out_fd, 2)
        os.dup2(os.open(os.devnull, os.O_RDONLY), 0)
        # streams of its own: the launcher's may be held by its output threads
        sys.stdout, sys.stderr = (
            io.TextIOWrapper(io.FileIO(fd, 'w', closefd=False), write_through=True) for fd in (1, 2)
        )
        os.environ.clear()
        os.environ.update(env)
        signal.signal(signal.SIGINT, signal.default_int_handler)  # a new interpreter's
        signal.signal(signal.SIGTERM, signal.SIG_DFL)
        sys.argv = [module, *argv]
        importlib.import_module(module).main()
        code = 0
    except SystemExit as exc:  # as the interpreter: None is 0, a text is printed and is 1
        code = exc.code if isinstance(exc.code, int) else int(exc.code is not None)
        if isinstance(exc.code, str):
            print(exc.code, file=sys.stderr)
    except BaseException:  # noqa: BLE001 - reported as python -m reports it
        traceback.print_exc()
    finally:
        process_exit.exit_now(code)
