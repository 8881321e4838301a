"""Several graph nodes in one process, on one executor: a component container.

Between two processes every message is a loopback ``sendto`` and two thread
wake-ups on a cold cache (docs/dds-delivery.md, "Composition"); nodes in one
process exchange user data in-process, and one executor thread runs a
subscriber's callback right after the publisher's.  The nodes stay separate ROS
nodes, with their own names, parameters, topics and ``/diagnostics``.

    python -m balancin_bringup.container [--drain S] [--params-file FILE] \\
        --node MODULE:CLASS [--ros-args ...] [--node MODULE:CLASS [--ros-args ...]] ...

``--params-file`` is global (each node reads its own key); each ``--node`` is
followed by that node's own ``--ros-args``.  The process ends when one node
finishes (the others spin ``--drain`` wall s more to work off their queues) or on
SIGINT/SIGTERM, with the finishing node's exit code (2 for an invalid parameter).
``balancin_launch --compose`` and ``--single-process`` use :func:`run_nodes`.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from dataclasses import dataclass
from typing import NoReturn

from balancin_common import runtime


@dataclass(frozen=True)
class Member:
    """One node of the container: where its class lives and its own ROS arguments."""

    module: str
    cls: str
    ros_args: tuple[str, ...]


def run_nodes(members, params_file: str | None, drain: float = 0.0) -> NoReturn:
    """Build every member node in this process, spin them on one executor and end the
    process (``runtime.run_nodes``): with the exit code of the spin, or 2 when a node
    refuses a parameter (the message names it and its valid range)."""

    def build():
        classes = [getattr(importlib.import_module(m.module), m.cls) for m in members]
        return [cls(cli_args=list(m.ros_args)) for cls, m in zip(classes, members)]

    # explicit arguments: rclpy would otherwise parse this program's own argv
    runtime.run_nodes(
        build, ['--ros-args', '--params-file', params_file] if params_file else [], drain
    )


def command(members, params_file: str | None, drain: float) -> list[str]:
    """The argument list after ``python -m balancin_bringup.container``."""
    args = ['--drain', repr(float(drain))]
    if params_file:
        args += ['--params-file', params_file]
    for m in members:
        args += ['--node', f'{m.module}:{m.cls}', *m.ros_args]
    return args


def parse(argv) -> tuple[list[Member], str | None, float]:
    """Inverse of :func:`command`; SystemExit(2) with a message on a malformed line."""
    p = argparse.ArgumentParser(prog='balancin_container', description=__doc__.split('\n\n')[0])
    p.add_argument('--drain', type=float, default=0.0, metavar='S')
    p.add_argument('--params-file', metavar='FILE')
    if '--node' not in argv:
        p.parse_args(argv)  # --help, or an unknown option
        p.error('at least one --node MODULE:CLASS is required')
    head = argv.index('--node')
    a = p.parse_args(argv[:head])
    if a.drain < 0:
        p.error(f'--drain must be >= 0 s, got {a.drain}')
    members, rest = [], argv[head:]
    while rest:
        nxt = rest.index('--node', 1) if '--node' in rest[1:] else len(rest)
        if len(rest) < 2 or rest[1].count(':') != 1:
            p.error('--node needs MODULE:CLASS')
        module, cls = rest[1].split(':')
        members.append(Member(module, cls, tuple(rest[2:nxt])))
        rest = rest[nxt:]
    return members, a.params_file, a.drain


def main(argv=None) -> NoReturn:
    """``python -m balancin_bringup.container``."""
    members, params_file, drain = parse(sys.argv[1:] if argv is None else argv)
    run_nodes(members, params_file, drain)


if __name__ == '__main__':
    main()
