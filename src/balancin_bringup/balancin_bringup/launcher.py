"""balancin_launch: start the balancin graph (the ROS ``launch`` package is not available).

Each node runs as its own process by default (``python -m <module> --ros-args ...``,
forked from the launcher once it imported the node modules: balancin_bringup.forked);
``--compose`` runs the simulator and the IMU nodes in one component container
(:func:`compose`), and ``--single-process`` runs every node in the launcher's own
process.  The launcher
forwards SIGINT/SIGTERM to its children, waits ``--stop-timeout`` seconds, then
escalates to SIGTERM and SIGKILL; children also get SIGKILL if the launcher
itself dies (PR_SET_PDEATHSIG), so no process is left behind.  Each child's
output is prefixed with its node name.  Exit code: 0 when the run ended (the
simulator reached ``--duration`` or the user stopped it) and every node exited
cleanly; otherwise the failing node's code (1 if it was killed by a signal).
"""

from __future__ import annotations

import argparse
import ctypes
import importlib.util
import json
import os
import shlex
import signal
import subprocess
import sys
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from typing import NoReturn

from balancin_bringup import bagio, estimator_proxy, forked, foxglove_bridge, report
from balancin_bringup.container import Member, command, run_nodes
from balancin_bringup.progress import ClockWatcher, ProgressLine
from balancin_common import dds, graph, process_exit
from balancin_common.readiness import format_readers
from balancin_common.runtime import EXIT_INTERRUPTED
from balancin_imu.catalog import profile_names
from balancin_kf.kinds import KINDS
from balancin_sim.seesaw import SeesawParams


@dataclass
class NodeSpec:
    """One node of the graph: its name, where it lives and its ROS arguments."""

    name: str
    module: str  # python -m target (multi-process)
    cls: str  # class in that module (single process)
    params: dict = field(default_factory=dict)
    remaps: dict = field(default_factory=dict)
    namespace: str = ''
    extra_args: list = field(default_factory=list)  # program options before --ros-args
    command: list | None = None  # an outside program (--estimator), run as it is

    def argv(self, params_file: str | None) -> list[str]:
        """The process's command line: ``python -m module`` with its ROS arguments, or
        an outside ``command`` with only its namespace added."""
        if self.command is not None:
            ns = ['--ros-args', '-r', f'__ns:={self.namespace}'] if self.namespace else []
            return [*self.command, *ns]
        return [sys.executable, '-u', '-m', self.module, *self.extra_args] + self.ros_args(
            params_file
        )

    @property
    def label(self) -> str:
        """Fully qualified node name, e.g. /gx1/balancin_kf."""
        return f'{self.namespace}/{self.name}'

    def ros_args(self, params_file: str | None) -> list[str]:
        """``--ros-args`` list: node name, namespace, params file, -p and -r."""
        args = ['--ros-args', '-r', f'__node:={self.name}']
        if self.namespace:
            args += ['-r', f'__ns:={self.namespace}']
        if params_file:
            args += ['--params-file', params_file]
        for k, v in self.params.items():
            args += ['-p', f'{k}:={_ros_value(v)}']
        for k, v in self.remaps.items():
            args += ['-r', f'{k}:={v}']
        return args

    def member(self) -> Member:
        """This node as a member of a component container (its own ROS arguments)."""
        return Member(self.module, self.cls, tuple(self.ros_args(None)))


def _ros_value(v) -> str:
    if isinstance(v, bool):
        return 'true' if v else 'false'
    if isinstance(v, float):
        return repr(v)
    if v == '':
        return "''"  # rcl reads -p values as YAML: an empty string must be quoted
    return str(v)


def _ns(ns: str) -> str:
    ns = ns.strip()
    if not ns or ns == '/':
        return ''
    return '/' + ns.strip('/')


DEFAULT_RATE = 100.0  # Hz: the simulator's output_rate default


def parse_args(argv=None) -> argparse.Namespace:
    p = argparse.ArgumentParser(prog='balancin_launch', description=__doc__.split('\n\n')[0])
    add = p.add_argument
    fox = foxglove_bridge.DEFAULT_PORT
    kind_help = (
        f'filters per chain, comma list of {", ".join(KINDS)}; the first is node '
        f'{graph.KF_NODE} on {graph.IMU_FILTERED.name}, each other one of kind K is node '
        f'{graph.filter_node("K")} publishing under {graph.filter_prefix("K")} (default: %(default)s)'
    )
    # fmt: off
    add('--duration', type=float, default=0.0, help='simulated seconds to run, then stop cleanly (0 = until Ctrl-C)')
    add('--seed', type=int, default=0, help='seed of every random draw (default 0)')
    add('--params', metavar='FILE', help='ROS params YAML file passed to every node')
    add('--rate', type=float, default=None, metavar='HZ', help='output / IMU rate (simulator output_rate; default 100)')
    add('--real-time-factor', type=float, default=None, metavar='X',
        help='simulated seconds per wall second (1 = wall clock, 0 = as fast as the CPU allows, no wall-clock pacing)')
    add('--lockstep', action='store_true',
        help='the simulator publishes a sample only when every consumer (IMU nodes, filters, recorder) is at most '
        'lockstep_window samples behind: nothing is lost at any load; the run goes as fast as the slowest consumer, '
        '--real-time-factor an upper bound')
    add('--respawn', type=int, default=0, metavar='N',
        help='restart a node that dies (not the simulator, which is the clock) up to N times each (default 0: a '
        'dying node stops the graph)')
    add('--single-process', action='store_true', help='run every node in this process on one executor')
    add('--compose', action='store_true',
        help='run the simulator and the IMU nodes in one process (a component container); every other node keeps '
        'its own (docs/dds-delivery.md, Composition)')
    add('--namespace', default='', metavar='NS', help='namespace of every node')
    add('--profile', default='3dm_gx1', metavar='NAME', help='IMU sensor profile (catalog key) for the IMU node')
    add('--nodes', default='auto', metavar='LIST', help='comma list among sim,imu,kf (default auto: every installed one)')
    add('--filters', default=','.join(graph.DEFAULT_FILTERS), metavar='LIST', help=kind_help)
    add('--estimator', action='append', default=[], metavar='TOPIC[=COMMAND]',
        help='an outside estimator that publishes sensor_msgs/Imu on TOPIC (relative to each chain), scored by '
        'balancin_report next to the filters; with =COMMAND the launcher runs COMMAND once per chain (--ros-args -r '
        '__ns:=<chain> appended), without it you start it yourself; the clock waits for it and --lockstep keeps it '
        'in step (repeatable; docs/interfaces.md, External estimators)')
    add('--chain', action='append', default=[], metavar='NS:PROFILE',
        help='an IMU + filter chain in namespace NS with IMU profile PROFILE, fed by the one simulator; repeat for '
        'several (default: one chain, no extra namespace, --profile)')
    add('--record', metavar='DIR', help='record every balancin topic into the rosbag2 (MCAP) bag DIR')
    add('--record-reliability', choices=('reliable', 'best_effort'), default=None,
        help="the recorder's readers toward reliable publishers in real time (default: the recorder's, "
        'best_effort; --lockstep always records reliably)')
    add('--foxglove', type=int, nargs='?', const=fox, metavar='PORT',
        help=f'serve every topic of the graph live over the Foxglove WebSocket protocol on 127.0.0.1:PORT (default '
        f'{fox}; node {foxglove_bridge.NODE_NAME}, docs/interfaces.md)')
    add('--drain', type=float, default=2.0, metavar='S',
        help='wall seconds the graph gets after the simulation ends to process what is still queued (filters, '
        'recorder) before it is stopped (default 2; none with --lockstep and no --estimator: the simulator ends '
        'only once every consumer took the last sample)')
    add('--stop-timeout', type=float, default=5.0, metavar='S', help='seconds to wait after SIGINT before escalating (default 5)')
    # fmt: on
    a = p.parse_args(argv)
    _check_numbers(p, a)
    _parse_lists(p, a)
    _check_before_start(p, a)
    if a.record and os.path.exists(a.record):
        p.error(f'--record: {a.record} exists; choose a new directory (nothing is overwritten)')
    if a.lockstep and not a.estimators:  # nothing is queued when the simulator ends
        a.drain = 0.0
    return a


def _check_numbers(p: argparse.ArgumentParser, a: argparse.Namespace) -> None:
    """The ranges of the numeric options and the options that exclude each other."""
    if a.duration < 0:
        p.error('--duration must be >= 0 simulated seconds')
    if a.respawn < 0:
        p.error('--respawn must be >= 0 restarts')
    if a.drain < 0:
        p.error('--drain must be >= 0 s')
    if a.foxglove is not None and not 0 <= a.foxglove <= 65535:
        p.error('--foxglove: PORT must be in 0..65535 (0 = any free port)')
    if a.compose and a.single_process:
        p.error('--compose and --single-process exclude each other (one process is one container)')
    if a.rate is not None and a.rate <= 0:
        p.error('--rate must be > 0 Hz')
    if a.real_time_factor is not None and a.real_time_factor < 0:
        p.error('--real-time-factor must be >= 0 (0 = as fast as possible)')
    if a.params and not os.path.isfile(a.params):
        p.error(f'--params: no such file: {a.params}')


def _parse_lists(p: argparse.ArgumentParser, a: argparse.Namespace) -> None:
    """--filters, --estimator and --chain into a.filters, a.estimators and a.chains."""
    filters = [f.strip() for f in a.filters.split(',') if f.strip()]
    bad = [f for f in filters if f not in KINDS]
    if bad or not filters:
        p.error(f'--filters: unknown {bad}; valid: ' + ', '.join(KINDS))
    if len(set(filters)) != len(filters):
        p.error('--filters: each filter at most once')
    a.filters = filters
    a.estimators = []
    for e in a.estimator:
        topic, sep, cmd = e.partition('=')
        topic = topic.strip()
        if not topic or topic.startswith('/') or not all(c.isalnum() or c in '_/' for c in topic):
            p.error(
                f'--estimator: TOPIC must be a relative ROS name like external/imu/data, got {e!r}'
            )
        if sep and not cmd.strip():
            p.error(f'--estimator {e!r}: COMMAND after "=" is empty')
        a.estimators.append((topic, shlex.split(cmd) if sep else None))
    if len({t for t, _ in a.estimators}) != len(a.estimators):
        p.error('--estimator: each TOPIC at most once')
    if a.single_process and any(cmd for _, cmd in a.estimators):
        p.error('--estimator TOPIC=COMMAND runs a program of its own: not with --single-process')
    chains = []
    for c in a.chain:
        ns, sep, profile = c.partition(':')
        if not sep or not ns.strip('/') or not profile:
            p.error(f'--chain must be NS:PROFILE, got {c!r}')
        chains.append((ns.strip('/'), profile))
    if len({ns for ns, _ in chains}) != len(chains):
        p.error('--chain namespaces must be distinct')
    a.chains = chains or [('', a.profile)]


def _check_before_start(p: argparse.ArgumentParser, a: argparse.Namespace) -> None:
    """Refuse, before any node starts, what a node would refuse at start-up: an unknown
    profile, a rate that does not divide the physics rate (unless --params may change it).
    A node's refusal would bury its one line among the others' interrupted start-ups."""
    known = profile_names()
    for _, profile in a.chains:
        if profile not in known:
            p.error(f'unknown IMU profile {profile!r}; valid: {", ".join(known)}')
    physics = SeesawParams().physics_rate
    if a.rate is not None and not a.params:
        steps = physics / a.rate
        if abs(steps - round(steps)) > 1e-9 or round(steps) < 1:
            p.error(
                f'--rate must divide the physics rate {physics:g} Hz into whole steps '
                f'(e.g. 1000, 500, 250, 200, 100, 50), got {a.rate:g}'
            )


#: the launcher's log line when the simulator reached its duration (a reader of
#: the log, bench/repro_delivery.py, times the stop from it)
SIM_FINISHED = 'simulation finished; stopping the graph'

# the nodes the launcher knows, in start order (subscribers before the simulator)
# (module, class) strings, not imports: a package that is not installed is skipped
KNOWN = {
    'kf': (graph.KF_NODE, 'balancin_kf.node', 'KalmanFilterNode'),
    'imu': (graph.IMU_NODE, 'balancin_imu.node', 'ImuNode'),
    'sim': (graph.SIM_NODE, 'balancin_sim.node', 'SimulatorNode'),
}


def _installed(module: str) -> bool:
    try:
        return importlib.util.find_spec(module) is not None
    except ModuleNotFoundError:
        return False


def kind_outputs(kind: str) -> tuple:
    """The topics a filter of ``kind`` publishes (imu/accel_bias only if it estimates it)."""
    skip = () if KINDS[kind].accel_bias else (graph.ACCEL_BIAS,)
    return tuple(t.name for t in graph.FILTER_OUTPUTS if t not in skip)


RECORDER = (graph.RECORDER_NODE, 'balancin_bringup.recorder', 'RecorderNode')


def _wanted(a: argparse.Namespace) -> list[str]:
    """The node kinds of ``--nodes`` (auto: every installed one); SystemExit if unusable."""
    if a.nodes == 'auto':
        wanted = [k for k, (_, mod, _) in KNOWN.items() if _installed(mod)]
    else:
        wanted = [n.strip() for n in a.nodes.split(',') if n.strip()]
        unknown = [n for n in wanted if n not in KNOWN]
        if unknown:
            raise SystemExit(f'balancin_launch: unknown node(s) {unknown}; valid: sim, imu, kf')
        missing = [n for n in wanted if not _installed(KNOWN[n][1])]
        if missing:
            raise SystemExit(
                f'balancin_launch: node(s) {missing} are not installed (colcon build?)'
            )
    if 'sim' not in wanted:
        raise SystemExit('balancin_launch: the graph needs the simulator (sim)')
    return wanted


def _rate(a: argparse.Namespace, name: str = 'rate') -> dict:
    """{name: --rate} when given, else nothing (the node's default)."""
    return {} if a.rate is None else {name: float(a.rate)}


def _chain_specs(a, wanted, chain_ns, profile, root, rec) -> tuple[list, list]:
    """(NodeSpecs, absolute topics they publish) of one IMU + filters chain."""
    ns = root + _ns(chain_ns)
    specs, recorded = [], []
    n_filters = len(a.filters) if 'kf' in wanted else 0
    for f, name, prefix in graph.filter_places(a.filters) if n_filters else ():
        outputs = kind_outputs(f)
        remaps = {t: prefix + t for t in outputs} if prefix else {}
        params = dict(profile=profile, filter_type=f, lockstep=a.lockstep, report_ready=True,
                      wait_for_readers=format_readers((t, rec) for t in outputs), **_rate(a))  # fmt: skip
        specs.append(NodeSpec(name, *KNOWN['kf'][1:], params, remaps, ns))
        recorded += [_absolute(ns, prefix + t) for t in outputs]
    specs += estimator_specs(a, ns)
    recorded += [_absolute(ns, t) for t, _ in a.estimators]
    if 'imu' in wanted:
        truth_imu = (root or '') + '/' + graph.GROUND_TRUTH_IMU.name
        remaps = {graph.GROUND_TRUTH_IMU.name: truth_imu} if chain_ns else {}
        outputs = [(graph.IMU_RAW.name, n_filters + len(a.estimators) + rec),
                   (graph.GYRO_BIAS_TRUE.name, rec), (graph.ACCEL_BIAS_TRUE.name, rec)]  # fmt: skip
        params = dict(profile=profile, seed=a.seed, lockstep=a.lockstep, report_ready=True,
                      wait_for_readers=format_readers(outputs), **_rate(a))  # fmt: skip
        specs.append(NodeSpec(*KNOWN['imu'], params, remaps, ns))
        recorded += [_absolute(ns, t) for t, _ in outputs]
    return specs, recorded


def _recorder_args(a: argparse.Namespace, root: str, recorded: list[str]) -> list[str]:
    """The recorder's command line: its bag, chains, the topics it waits for, lockstep."""
    extra = ['--output', a.record]
    chain_ns = [(root + _ns(ns)).strip('/') for ns, _ in a.chains if ns]
    if chain_ns:
        extra += ['--chains', *chain_ns]
    extra += ['--ready-topics', *recorded]
    estimators = estimator_topics(a)
    if estimators:
        extra += ['--estimators', *estimators]
    if a.lockstep:  # reliable readers: a best-effort transport drops under load
        extra += ['--lockstep', '--reliability', 'reliable']
        if estimators:  # their proxies keep them in step; they may skip a sample
            extra += ['--lockstep-ignore', *estimators]
    elif a.record_reliability:
        extra += ['--reliability', a.record_reliability]
    return extra


def build_graph(a: argparse.Namespace) -> list[NodeSpec]:
    """The node list for these options, in start order (subscribers first)."""
    wanted, root = _wanted(a), _ns(a.namespace)
    rec = 1 if a.record else 0  # the recorder reads every topic
    specs, recorded = [], []  # recorded: absolute names of every published topic
    for chain_ns, profile in a.chains:
        chain, topics = _chain_specs(a, wanted, chain_ns, profile, root, rec)
        specs, recorded = specs + chain, recorded + topics
    n_imus = sum(1 for s in specs if s.cls == KNOWN['imu'][2])
    sim_outputs = [(graph.GROUND_TRUTH_IMU.name, n_imus + rec), (graph.GROUND_TRUTH.name, rec),
                   (graph.REFERENCE.name, rec), (graph.CLOCK.name, rec)]  # fmt: skip
    recorded += [_absolute(root, t) for t, _ in sim_outputs] + [graph.DIAGNOSTICS.name]
    if a.record:
        specs.append(
            NodeSpec(*RECORDER, namespace=root, extra_args=_recorder_args(a, root, recorded))
        )
    if a.foxglove is not None:  # the graph's topics; the clock waits for it, lockstep does not
        outside = set(estimator_topics(a))
        topics = ','.join(t for t in recorded if t not in outside)
        params = {'port': a.foxglove, 'topics': topics, 'report_ready': True}
        mod, name = foxglove_bridge.__name__, foxglove_bridge.NODE_NAME
        specs.append(NodeSpec(name, mod, 'FoxgloveBridge', params, namespace=root))
    viewers = [specs[-1].label] if a.foxglove is not None else []
    # the clock starts when every other node matched all its peers (readiness)
    ready = ','.join(s.label for s in specs if s.command is None)
    params = dict(seed=a.seed, duration=float(a.duration), wait_for_readers=format_readers(sim_outputs),
                  wait_for_nodes=ready, lockstep=a.lockstep, lockstep_skip=','.join(viewers),
                  **_rate(a, 'output_rate'))  # fmt: skip
    if ready:  # every node reports ready once matched both ways: no extra delay is needed
        params['start_delay'] = 0.0
    if a.real_time_factor is not None:
        params['real_time_factor'] = float(a.real_time_factor)
    specs.append(NodeSpec(*KNOWN['sim'], params, namespace=root))
    return specs


def estimator_topics(a: argparse.Namespace) -> list[str]:
    """The absolute output topic of every ``--estimator`` in every chain."""
    root = _ns(a.namespace)
    return [_absolute(root + _ns(ns), t) for ns, _ in a.chains for t, _ in a.estimators]


def estimator_specs(a: argparse.Namespace, ns: str) -> list[NodeSpec]:
    """The nodes of each ``--estimator`` in chain namespace ``ns``: the outside program
    (if it has a COMMAND) and its proxy, which reports ready and lockstep counts on its
    behalf (balancin_bringup.estimator_proxy)."""
    specs = []
    for topic, cmd in a.estimators:
        if cmd:
            specs.append(NodeSpec(f'estimator:{topic}', '', '', namespace=ns, command=cmd))
        params = dict(topic=topic, rate=float(a.rate or DEFAULT_RATE), lockstep=a.lockstep,
                      report_ready=True)  # fmt: skip
        name = estimator_proxy.node_name(topic)
        specs.append(NodeSpec(name, estimator_proxy.__name__, 'EstimatorProxy', params, {}, ns))
    return specs


def compose(specs: list[NodeSpec]) -> list[list[NodeSpec]]:
    """The graph's nodes grouped into processes for ``--compose``.

    The simulator and every IMU node share one process (the sensor side: the
    IMU node consumes the simulator's samples one by one, so they never needed
    two cores); every other node keeps its own.  The filters are not grouped:
    three filters on one Python thread need more than one core at 1 kHz
    (measured: 85 % of a core and 43 632 of 60 000 samples behind).  A group
    starts where its last node would have started, so the simulator's process
    still starts last."""
    sensor = {KNOWN['sim'][1], KNOWN['imu'][1]}
    groups, last = {}, {}  # key -> its nodes, and the start position of its last node
    for i, s in enumerate(specs):
        key = 'sensor' if s.module in sensor else i
        groups.setdefault(key, []).append(s)
        last[key] = i
    return [groups[k] for k in sorted(groups, key=last.get)]


def _absolute(ns: str, topic: str) -> str:
    """The absolute name of ``topic`` published in namespace ``ns`` ('' = root)."""
    return topic if topic.startswith('/') else f'{ns}/{topic}'


def _set_pdeathsig():
    """In the child: get SIGKILL when the launcher dies, whatever the reason."""
    try:
        ctypes.CDLL('libc.so.6', use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
    except OSError:
        pass


class Child:
    """One process of the graph (one node, or a container of several) with its output
    pumped through a name prefix.  ``spec`` is its simulator if it has one, else its
    first node; ``drain`` [wall s] is what a container gives its other nodes after
    the simulator finished; ``fork``: fork the launcher (balancin_bringup.forked) instead
    of starting a new interpreter."""

    def __init__(self, specs, params_file, env, out: ProgressLine, drain=0.0, fork=False):
        self.specs = specs
        sim = [s for s in specs if s.module == KNOWN['sim'][1]]
        self.spec = (sim or specs)[0]
        self.label = '+'.join(s.label for s in specs)
        self.out = out
        self.tail: deque[str] = deque(maxlen=3)  # its last lines, for a failure summary
        self.held: list[str] | None = None  # lines kept back while the graph stops (hold)
        if len(specs) == 1:
            cmd = self.spec.argv(params_file)
        else:
            members = [s.member() for s in specs]
            cmd = [sys.executable, '-u', '-m', 'balancin_bringup.container']
            cmd += command(members, params_file, drain)
        module = forked.module_command(cmd) if fork else None
        if module is not None:
            self.proc = forked.ForkedNode(*module, env, self.spec.name, _set_pdeathsig)
        else:
            self.proc = self._popen(cmd, env)
        self.pump = threading.Thread(target=self._pump, daemon=True)
        self.pump.start()

    @staticmethod
    def _popen(cmd, env) -> subprocess.Popen:
        return subprocess.Popen(
            cmd,
            env=env,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL,
            start_new_session=True,
            preexec_fn=_set_pdeathsig,
        )

    def _pump(self):
        prefix = f'[{self.label}] '
        for raw in iter(self.proc.stdout.readline, b''):
            line = raw.decode(errors='replace')
            if line.strip():
                self.tail.append(line.rstrip())
            if self.held is not None:
                self.held.append(prefix + line)
            else:
                self.out.write_line(prefix + line)

    def hold(self) -> None:
        """Keep this child's further output back (see :meth:`release`)."""
        self.held = []

    def release(self) -> int:
        """After it exited: print the held lines, unless SIGINT ended it (its interrupted
        start-up is noise beside another node's failure); the number of lines dropped."""
        self.pump.join(timeout=1.0)
        held, self.held = self.held or [], None
        if self.proc.returncode in (-signal.SIGINT, EXIT_INTERRUPTED):
            return len(held)
        for line in held:
            self.out.write_line(line)
        return 0

    def signal(self, sig):
        if self.proc.poll() is None:
            try:
                self.proc.send_signal(sig)
            except ProcessLookupError:
                pass


class Launcher:
    """Runs the children and decides the exit code."""

    def __init__(
        self,
        processes,
        params_file,
        stop_timeout,
        log=None,
        drain=0.0,
        progress: ProgressLine | None = None,
        duration: float = 0.0,
        rate: float = DEFAULT_RATE,
        respawn: int = 0,
    ):
        # processes: the nodes of each child process (one each unless --compose)
        self.processes, self.params_file = processes, params_file
        self.stop_timeout = stop_timeout
        self._cut_short: set[str] = set()  # children whose teardown hit its limit (logged)
        self.drain = drain
        self.out = progress or ProgressLine(sys.stdout, enabled=False)
        self.log = log or (lambda text: self.out.write_line(text + '\n'))
        self.duration, self.rate = duration, rate
        self.respawn, self.restarts = respawn, {}
        self.stop_requested = False
        self.fork = True  # until the launcher has an rclpy context (the progress line's)

    def request_stop(self, signum=None, frame=None):
        """The SIGINT/SIGTERM handler.  A plain flag: a handler that set a
        threading.Event could deadlock, because it runs in the main thread,
        which may hold that Event's (non-reentrant) lock inside wait()."""
        self.stop_requested = True

    def _stop_within(self, seconds: float) -> bool:
        """Sleep up to ``seconds`` [s], in 50 ms steps; True once a stop is requested."""
        end = time.monotonic() + seconds
        while not self.stop_requested:
            left = end - time.monotonic()
            if left <= 0.0:
                return False
            time.sleep(min(0.05, left))
        return True

    def run(self, wall_limit=None) -> int:
        env = dict(os.environ)
        dds.apply_defaults(env)
        forked.preload(s.module for g in self.processes for s in g if s.command is None)
        children = [Child(g, self.params_file, env, self.out, self.drain, self.fork)
                    for g in self.processes]  # fmt: skip
        sim = next(c for c in children if c.spec.module == KNOWN['sim'][1])
        watcher = ClockWatcher(self.rate, sim.spec.namespace) if self.out.enabled else None
        self.fork = self.fork and watcher is None
        code, t0, failed = 0, time.monotonic(), None
        try:
            while not self._stop_within(0.05):
                if watcher is not None:
                    self.out.status(watcher.text(self.duration))
                if sim.proc.poll() is not None:
                    code = sim.proc.returncode
                    if self._stopped_cleanly(sim, code):
                        code = 0
                        self.log(f'[balancin_launch] {SIM_FINISHED}')
                        # let the chains and the recorder work off their queues
                        # (a container with the simulator has drained already)
                        self._stop_within(self.drain if len(sim.specs) == 1 else 0.0)
                    else:
                        self.log(f'[balancin_launch] {sim.label} exited with code {code}')
                        failed = sim
                    break
                dead = [c for c in children if c.proc.poll() is not None]
                for c in [c for c in dead if self._may_respawn(c, sim)]:
                    children[children.index(c)] = self._respawn(c, env)
                    dead.remove(c)
                if dead:
                    failed = dead[0]
                    code = failed.proc.returncode or 1
                    self.log(
                        f'[balancin_launch] {failed.label} died unexpectedly '
                        f'(exit code {failed.proc.returncode}); stopping the graph'
                    )
                    break
                if wall_limit is not None and time.monotonic() - t0 > wall_limit:
                    self.log(f'[balancin_launch] wall-time limit {wall_limit:.0f} s exceeded')
                    code = 1
                    break
        finally:
            if watcher is not None:
                self.out.finish()
            for c in children if failed is not None else ():
                if c is not failed:
                    c.hold()
            code = self.stop(children, code)
            if watcher is not None:  # after the children: its teardown must not delay theirs
                watcher.close()
            if failed is not None:  # its words last, below the others' stopping
                self._summarise(children, failed)
        return 1 if code < 0 else code

    def _summarise(self, children, failed) -> None:
        """After a node failed: the others' held output (dropped if SIGINT ended them),
        then the failed node's last lines, so that its reason is the last thing printed."""
        dropped = {c.label: c.release() for c in children if c is not failed}
        dropped = {k: n for k, n in dropped.items() if n}
        if dropped:
            self.log(
                '[balancin_launch] not shown: the interrupted start-up output of '
                + ', '.join(f'{k} ({n} lines)' for k, n in dropped.items())
            )
        failed.pump.join(timeout=1.0)
        self.log(
            f'[balancin_launch] {failed.label} failed (exit code '
            f'{failed.proc.returncode}): ' + ' | '.join(failed.tail)
        )

    @staticmethod
    def _wait(children, seconds: float) -> None:
        """Until every child has exited, or ``seconds`` pass."""
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline and any(c.proc.poll() is None for c in children):
            time.sleep(0.02)

    def _may_respawn(self, child, sim) -> bool:
        """A dead node other than the simulator (the clock) with restarts left."""
        return child is not sim and self.restarts.get(child.label, 0) < self.respawn

    def _respawn(self, child, env):
        label = child.label
        self.restarts[label] = self.restarts.get(label, 0) + 1
        self.log(
            f'[balancin_launch] {label} died (exit code {child.proc.returncode}); respawning '
            f'({self.restarts[label]} of {self.respawn})'
        )
        child.pump.join(timeout=1.0)
        return Child(child.specs, self.params_file, env, self.out, self.drain, self.fork)

    def stop(self, children, code) -> int:
        """SIGINT, wait, SIGTERM, wait, SIGKILL; fold children's codes into ``code``.

        Producers stop first and the recorder last, so that the final /diagnostics
        of every node (its published counts) reaches the bag.
        """
        producers = [c for c in children if c.spec.cls != RECORDER[2]]
        for c in producers:
            c.signal(signal.SIGINT)
        self._wait(producers, self.stop_timeout / 2)
        # a node's stop ends within process_exit.STOP_BOUND of its SIGINT (its own deadlines):
        # the recorder, signalled last, gets that long before SIGTERM
        for sig, wait in (
            (signal.SIGINT, max(self.stop_timeout / 2, process_exit.STOP_BOUND + 0.3)),
            (signal.SIGTERM, 2.0),
            (signal.SIGKILL, 2.0),
        ):
            alive = [c for c in children if c.proc.poll() is None]
            if not alive:
                break
            if sig != signal.SIGINT:
                self.log(
                    f'[balancin_launch] escalating to {sig.name}: '
                    + ', '.join(c.label for c in alive)
                )
            for c in alive:
                c.signal(sig)
            self._wait(alive, wait)
        for c in children:
            c.proc.wait()
            c.pump.join(timeout=2.0)
            rc = c.proc.returncode
            if code == 0 and rc not in (-signal.SIGINT, 130) and not self._stopped_cleanly(c, rc):
                self.log(f'[balancin_launch] {c.label} exited with code {rc} while stopping')
                code = rc if rc > 0 else 1
        return code

    def _stopped_cleanly(self, child, rc: int) -> bool:
        """0, or ``process_exit.ENDED_BY_DEADLINE``: the child had stopped cleanly (final
        report sent, outputs closed) and its DDS teardown hit the limit (logged)."""
        if rc == process_exit.ENDED_BY_DEADLINE and child.label not in self._cut_short:
            self._cut_short.add(child.label)
            self.log(
                f'[balancin_launch] {child.label}: its DDS teardown did not end within '
                f'{process_exit.TEARDOWN_LIMIT:g} s, so it ended itself after a clean stop '
                '(its stack is above; a Fast DDS deadlock, docs/dds-delivery.md#stopping-within-5-s)'
            )
        return rc in (0, process_exit.ENDED_BY_DEADLINE)


def run_single_process(specs, params_file, drain: float = 0.0) -> NoReturn:
    """All nodes in this process, one EventsExecutor, then the process ends;
    ``drain`` [s] as for processes."""
    for s in specs:
        if s.extra_args:
            raise SystemExit(f'balancin_launch: {s.label} cannot run in --single-process mode')
    run_nodes([s.member() for s in specs], params_file, drain)


def main(argv=None) -> NoReturn:
    """Console script ``balancin_launch``."""
    a = parse_args(argv)
    specs = build_graph(a)
    processes = compose(specs) if a.compose else [[s] for s in specs]
    print(
        '[balancin_launch] nodes: '
        + ', '.join('+'.join(s.label for s in g) for g in processes)
        + (' (single process)' if a.single_process else ''),
        flush=True,
    )
    if a.single_process:
        run_single_process(specs, a.params, a.drain)
    progress, rate = ProgressLine(sys.stdout), a.rate or DEFAULT_RATE
    launcher = Launcher(processes, a.params, a.stop_timeout, drain=a.drain, progress=progress,
                        duration=a.duration, rate=rate, respawn=a.respawn)  # fmt: skip
    signal.signal(signal.SIGINT, launcher.request_stop)
    signal.signal(signal.SIGTERM, launcher.request_stop)
    code = launcher.run()
    if a.record:
        write_run_description(a)
    process_exit.exit_now(code)  # every child is gone and run.json written


def recorder_losses(data: dict) -> dict[str, int]:
    """topic -> messages the recorder lost before taking them (``lost.<topic>`` of its last
    /diagnostics, the only node that reports them: gaps in the writer's sequence numbers,
    whatever the cause)."""
    return report.final_counts(data.get(graph.DIAGNOSTICS.name, []), 'lost')


def write_run_description(a: argparse.Namespace) -> None:
    """``run.json`` beside the bag's files: which profile each chain ran (the report reads
    it) and, per topic, what its publisher sent (final /diagnostics) against the bag."""
    path = os.path.join(a.record, 'run.json')
    if not os.path.isdir(a.record) or os.path.exists(path):
        return
    root = _ns(a.namespace)
    chains = {(root + _ns(ns)) + '/': profile for ns, profile in a.chains}
    try:
        # only /diagnostics is decoded: the check counts the other topics' messages, which
        # the bag's index holds (a range of that length stands for the list)
        rd, data = bagio.read_typed(a.record, [graph.DIAGNOSTICS.name])
        data = {name: range(t.count) for name, t in rd.topics.items()} | data
        delivery = report.delivery_check(rd, data)
        # where the recorder's shortfall went: lost before its take (sequence gaps)
        lost = recorder_losses(data)
        for topic, row in delivery['sent'].items():
            if topic in lost:
                row['lost_before_take'] = lost[topic]
        delivery['recorder_lost'] = lost
    except bagio.BagError as exc:
        delivery = {'error': str(exc)}
    run = dict(chains=chains, profile=a.profile, seed=a.seed, duration=a.duration,
               filters=a.filters, estimators=estimator_topics(a), lockstep=a.lockstep,
               delivery=delivery)  # fmt: skip
    with open(path, 'w') as f:
        json.dump(run, f, indent=2)


if __name__ == '__main__':
    main()
