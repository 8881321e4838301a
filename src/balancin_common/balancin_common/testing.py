"""pytest plugin for in-process tests of balancin nodes (entry point ``pytest11``).

Fixtures:

* ``ros_domain`` (session): this process's own ROS domain, an id in 1..100 held by
  an exclusive lock file in the temp directory (``BALANCIN_TEST_DOMAIN_ID`` forces
  one), with loopback-only DDS (:func:`balancin_common.dds.apply_defaults`); set in
  ``os.environ`` for the session (child processes inherit it), restored afterwards;
* ``ros`` (session): rclpy initialised once on that domain;
* ``executor``: a fresh EventsExecutor (the nodes' own), shut down after the test;
* ``collector``: ``collector(node, MsgType, topic, qos=None)`` makes a
  :class:`Collector` keeping every message with its receive time.

Ini option ``balancin_hang_limit`` [wall s] (0, the default: off): a test whose
setup, call and teardown take longer prints every thread's stack and exits 1.
faulthandler's watchdog is a C thread, so it fires even when a hang inside rclpy
or Fast DDS never returns to Python (where SIGALRM would run) or holds the GIL;
it shares faulthandler's one timer with ``faulthandler_timeout`` (set only one).

Importing the plugin changes nothing (no environment variable, lock or rclpy
context) until a test asks for a fixture.
"""

from __future__ import annotations

import faulthandler
import fcntl
import os
import signal
import subprocess
import tempfile
import time

import pytest
import rclpy

from balancin_common import dds
from balancin_common.runtime import SENSOR_QOS, limit_blas_threads, make_executor
from balancin_common.stamps import header_seconds

DOMAIN_IDS = range(1, 101)
HANG_LIMIT_INI = 'balancin_hang_limit'
_HANG_FILE = pytest.StashKey()
FORCE_VARIABLE = 'BALANCIN_TEST_DOMAIN_ID'
_ENV_KEYS = (
    'ROS_DOMAIN_ID',
    'RMW_IMPLEMENTATION',
    'FASTRTPS_DEFAULT_PROFILES_FILE',
    'ROS_AUTOMATIC_DISCOVERY_RANGE',
)


class DomainLock:
    """An exclusive lock on one ROS domain id, held until :meth:`release`."""

    def __init__(self, environ=None):
        env = os.environ if environ is None else environ
        self._file = None
        forced = env.get(FORCE_VARIABLE)
        self.domain_id = int(forced) if forced else self._acquire()

    def _acquire(self) -> int:
        start = os.getpid() % len(DOMAIN_IDS)
        for i in range(len(DOMAIN_IDS)):
            dom = DOMAIN_IDS[(start + i) % len(DOMAIN_IDS)]
            path = os.path.join(tempfile.gettempdir(), f'balancin-ros-domain-{dom}.lock')
            f = open(path, 'a+')
            try:
                fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError:
                f.close()
                continue
            self._file = f
            return dom
        raise RuntimeError(f'no free ROS domain id in {DOMAIN_IDS.start}..{DOMAIN_IDS.stop - 1}')

    def release(self) -> None:
        """Unlock the domain id (closing the file drops the flock)."""
        if self._file is not None:
            self._file.close()
            self._file = None


def pytest_addoption(parser):
    parser.addini(
        HANG_LIMIT_INI,
        'wall seconds one test (setup, call and teardown) may take before every '
        "thread's stack is printed and the process exits 1 (0, the default: no limit)",
        default='0',
    )


def pytest_configure(config):
    limit = float(config.getini(HANG_LIMIT_INI))
    if limit < 0:
        raise pytest.UsageError(f'{HANG_LIMIT_INI} must be >= 0 s (0 = no limit), got {limit}')
    if limit > 0:
        # a copy of the real stderr: a test's own stderr is captured to a temporary
        # file, whose content is lost when the process exits from the watchdog
        config.stash[_HANG_FILE] = (limit, os.fdopen(os.dup(2), 'w'))


def pytest_unconfigure(config):
    limit_file = config.stash.get(_HANG_FILE, None)
    if limit_file is not None:
        limit_file[1].close()


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_protocol(item, nextitem):
    limit_file = item.config.stash.get(_HANG_FILE, None)
    if limit_file is None:
        yield
        return
    limit, out = limit_file
    # the stack of the main thread names the test (its file, function and line)
    faulthandler.dump_traceback_later(limit, exit=True, file=out)
    try:
        yield
    finally:
        faulthandler.cancel_dump_traceback_later()


@pytest.fixture(scope='session')
def ros_domain():
    """This test session's own ROS domain id, with loopback-only DDS in os.environ."""
    saved = {k: os.environ.get(k) for k in _ENV_KEYS}
    lock = DomainLock()
    os.environ['ROS_DOMAIN_ID'] = str(lock.domain_id)
    dds.apply_defaults()
    yield lock.domain_id
    for k, v in saved.items():
        if v is None:
            os.environ.pop(k, None)
        else:
            os.environ[k] = v
    lock.release()


@pytest.fixture(scope='session')
def ros(ros_domain):
    """rclpy initialised once for the session on the session's domain, one BLAS
    thread, as in every node process (runtime.limit_blas_threads)."""
    limit_blas_threads()
    if not rclpy.ok():
        rclpy.init(domain_id=ros_domain)
    yield rclpy
    rclpy.try_shutdown()


@pytest.fixture
def executor(ros):
    """A fresh EventsExecutor (the one the nodes use), shut down after the test."""
    ex = make_executor()
    yield ex
    ex.shutdown()


@pytest.fixture
def collector(ros):
    """Factory of :class:`Collector` subscriptions: ``collector(node, Imu, 'imu/data')``."""
    return Collector


def spin_until(executor, predicate, timeout: float, step: float = 0.05) -> bool:
    """Spin ``executor`` until ``predicate()`` is true or ``timeout`` wall seconds pass."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        executor.spin_once(timeout_sec=step)
    return bool(predicate())


class Collector:
    """Subscribes to a topic and keeps every message with its receive time."""

    def __init__(self, node, msg_type, topic, qos=None):
        self.msgs = []
        self.recv = []
        self.sub = node.create_subscription(msg_type, topic, self._cb, qos or SENSOR_QOS)

    def _cb(self, msg):
        self.msgs.append(msg)
        self.recv.append(time.monotonic())

    def __len__(self):
        return len(self.msgs)


#: header.stamp of a message in seconds (kept under this name for existing tests)
stamp_s = header_seconds


def kill_group(proc, sig=signal.SIGINT, wait: float = 10.0) -> None:
    """Signal the process group of Popen ``proc`` (started with
    ``start_new_session=True``); SIGKILL after ``wait`` s if it is still there."""
    if proc.poll() is not None:
        return
    try:
        os.killpg(proc.pid, sig)
        proc.wait(timeout=wait)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
    except ProcessLookupError:
        pass


def child_pids(pid: int) -> list[int]:
    """PIDs whose parent is ``pid`` (from /proc): the nodes a launcher started."""
    out = []
    for d in os.listdir('/proc'):
        if d.isdigit():
            try:
                with open(f'/proc/{d}/stat') as f:
                    if int(f.read().rsplit(')', 1)[1].split()[1]) == pid:
                        out.append(int(d))
            except (OSError, IndexError, ValueError):
                pass
    return out


def socket_inodes(pid: int) -> set[str]:
    """Inodes of the sockets ``pid`` holds open (its /proc/<pid>/fd links ``socket:[N]``),
    the keys of the kernel's socket tables (/proc/net/udp column 9); empty once it is gone."""
    found = set()
    try:
        fds = os.listdir(f'/proc/{pid}/fd')
    except OSError:
        return found
    for fd in fds:
        try:
            link = os.readlink(f'/proc/{pid}/fd/{fd}')
        except OSError:
            continue
        if link.startswith('socket:['):
            found.add(link[len('socket:[') : -1])
    return found


def process_alive(pid: int) -> bool:
    """True while ``pid`` exists and is not a zombie."""
    try:
        with open(f'/proc/{pid}/stat') as f:
            return f.read().rsplit(')', 1)[1].split()[0] != 'Z'
    except OSError:
        return False
