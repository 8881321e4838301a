"""Shared machinery of the whole-graph benchmarks (graph_sweep.py, realtime_factor.py).

One run = ``balancin_launch`` (every node its own process, or ``--single-process``)
plus a *probe*: a listener in another process (this module run as a script,
rclpy EventsExecutor) that subscribes to ``/imu/data`` (reliable, keep-last
5000, like the graph's own readers) and ``/diagnostics``.  Per message it keeps
the header stamp and ``time.monotonic_ns()`` at receipt; of ``/diagnostics`` the
last report of every node (its final published/received counts).

Latency: the simulator's diagnostics carry ``wall_origin_monotonic_s``, the
CLOCK_MONOTONIC time at which simulation time 0 falls under its pacing (sample
t is due at origin + t / rtf).  CLOCK_MONOTONIC is one clock for every process
of the machine, so  latency = receipt - (origin + stamp / rtf)  is the time from
the instant the truth sample belongs to until a subscriber in another process
holds the filtered message (simulator tick, IMU node, filter node, two DDS hops).

Losses, per topic: the launcher's ``run.json`` ``delivery`` table when the run
records a bag (publisher's final count against the bag and against each graph
reader's received count), else the same table from the probe's
``/diagnostics``; plus the probe's own ``/imu/data`` count and stamp gaps.

CPU per node: utime + stime (``/proc/<pid>/stat``) of each child of the
launcher, sampled every 0.5 s and interpolated at the start and end of the
simulated interval, as % of one core.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np

from balancin_common.testing import child_pids, kill_group

HERE = Path(__file__).resolve().parent
CLK_TCK = os.sysconf('SC_CLK_TCK')
SAMPLE_PERIOD = 0.5  # s between CPU samples
ORIGIN_KEY = 'wall_origin_monotonic_s'


# --------------------------------------------------------------------------
# the probe (a listener process)
# --------------------------------------------------------------------------
def listen(out_path: str) -> None:
    """Probe process: record /imu/data stamps + receipt times and the last /diagnostics."""
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.experimental import EventsExecutor
    from rclpy.qos import QoSProfile
    from rclpy.signals import SignalHandlerOptions
    from rclpy.task import Future
    from sensor_msgs.msg import Imu

    from balancin_common import graph
    from balancin_common.runtime import INPUT_QOS

    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node('bench_probe_%d' % os.getpid())
    stamps, recv = [], []
    mono = time.monotonic_ns
    first = Path(out_path + '.first')

    def on_imu(msg):
        recv.append(mono())
        s = msg.header.stamp
        stamps.append(s.sec * 1_000_000_000 + s.nanosec)
        if len(stamps) == 1:
            first.write_text('1')

    diag = {}

    def on_diag(msg):
        for st in msg.status:
            diag[st.name] = {kv.key: kv.value for kv in st.values}

    node.create_subscription(Imu, '/' + graph.IMU_FILTERED.name, on_imu, INPUT_QOS)
    node.create_subscription(
        DiagnosticArray, graph.DIAGNOSTICS.name, on_diag, QoSProfile(depth=100)
    )
    stop = {'flag': False}
    signal.signal(signal.SIGINT, lambda *_: stop.update(flag=True))
    signal.signal(signal.SIGTERM, lambda *_: stop.update(flag=True))
    ex = EventsExecutor()
    ex.add_node(node)
    never = Future()
    Path(out_path + '.ready').write_text('1')
    while not stop['flag']:
        ex.spin_until_future_complete(never, timeout_sec=0.1)
    Path(out_path).write_text(json.dumps({'stamps_ns': stamps, 'recv_ns': recv, 'diag': diag}))
    ex.shutdown()
    node.destroy_node()
    rclpy.try_shutdown()


# --------------------------------------------------------------------------
# /proc: the launcher's children and their CPU time
# --------------------------------------------------------------------------
def _stat(pid: int):
    """(ppid, utime + stime [ticks]) of a process (/proc/<pid>/stat), or None if it is gone."""
    try:
        text = Path(f'/proc/{pid}/stat').read_text()
    except OSError:
        return None
    f = text[text.rindex(')') + 2 :].split()  # fields from 3 (state) on
    return int(f[1]), int(f[11]) + int(f[12])


def process_argv(pid: int) -> list[str] | None:
    """The command line of a process (/proc/<pid>/cmdline), or None if it is gone."""
    try:
        return Path(f'/proc/{pid}/cmdline').read_bytes().decode(errors='replace').split('\0')
    except OSError:
        return None


def process_comm(pid: int) -> str | None:
    """The name of a process (/proc/<pid>/comm: a forked node's own), or None if gone."""
    try:
        return Path(f'/proc/{pid}/comm').read_text().strip()
    except OSError:
        return None


def node_label(argv: list[str]) -> str:
    """The ROS node name in a child's command line (``__node:=`` remap; a container's
    joined by ``+``), else its module."""
    names = [a.split('=', 1)[1] for a in argv if a.startswith('__node:=')]
    if names:
        return '+'.join(names)
    if '-m' in argv:
        return argv[argv.index('-m') + 1]
    return os.path.basename(argv[0])


def steal_ticks() -> int:
    """Steal time of all CPUs so far [clock ticks] (/proc/stat, the 8th value of ``cpu``)."""
    with open('/proc/stat') as f:
        return int(f.readline().split()[8])


class CpuSampler(threading.Thread):
    """Every SAMPLE_PERIOD s: CPU ticks of every child of ``root`` (and ``root`` itself)."""

    def __init__(self, root: int, extra=None):
        super().__init__(daemon=True)
        self.root, self.extra = root, list(extra or {})
        self.samples = []  # (monotonic s, {pid: ticks})
        self.steal = []  # (monotonic s, ticks the hypervisor took from all CPUs)
        self.labels = dict(extra or {})  # pid -> name
        self.halt = threading.Event()
        # a child seen between fork and exec still shows the launcher's command line:
        # it is labelled once it shows its own (seen: a filter counted as "python")
        self._root_argv, self._root_comm = process_argv(root), process_comm(root)

    def run(self):
        while not self.halt.is_set():
            t = time.monotonic()
            ticks = {}
            for pid in child_pids(self.root) + [self.root] + self.extra:
                st = _stat(pid)
                if st:
                    ticks[pid] = st[1]
                    if pid == self.root:
                        self.labels.setdefault(pid, 'launcher')
                    elif pid not in self.labels:
                        self._label(pid)
            self.samples.append((t, ticks))
            self.steal.append((t, steal_ticks()))
            self.halt.wait(SAMPLE_PERIOD)

    def _label(self, pid: int) -> None:
        """Name a child once it shows its own command line (it has exec'd) or, forked
        from the launcher (balancin_bringup.forked), its own /proc/<pid>/comm."""
        argv = process_argv(pid)
        if argv is None:
            self.labels[pid] = f'pid{pid}'
        elif argv != self._root_argv:
            self.labels[pid] = node_label(argv)
        elif (comm := process_comm(pid)) and comm != self._root_comm:
            self.labels[pid] = comm

    def stolen(self, t0: float, t1: float) -> dict:
        """CPU time the hypervisor ran something else while this VM wanted to run, over
        [t0, t1]: in all [s of one CPU], and the worst sampling interval [% of all CPUs]."""
        ts = [(t, k) for t, k in self.steal if t0 <= t <= t1]
        if len(ts) < 2:
            return {}
        worst = max(
            (k1 - k0) / CLK_TCK / ((t1_ - t0_) * os.cpu_count())
            for (t0_, k0), (t1_, k1) in zip(ts, ts[1:])
        )
        return {
            'steal_cpu_s': round((ts[-1][1] - ts[0][1]) / CLK_TCK, 2),
            'steal_worst_interval_pct': round(100.0 * worst, 1),
        }

    def pid_of(self, label: str):
        return next((p for p, n in self.labels.items() if n == label), None)

    def percent(self, t0: float, t1: float) -> dict:
        """{node: % of one core over [t0, t1] (monotonic s)}, ticks interpolated."""
        out = {}
        for pid, label in self.labels.items():
            ts = [(t, tk[pid]) for t, tk in self.samples if pid in tk]
            if len(ts) < 2 or t1 <= t0:
                continue
            t, k = np.array(ts, float).T
            a, b = np.interp([t0, t1], t, k)
            key = label if label not in out else f'{label}#{pid}'
            out[key] = round(100.0 * (b - a) / CLK_TCK / (t1 - t0), 1)
        return out


# --------------------------------------------------------------------------
# one run
# --------------------------------------------------------------------------
def py_spy() -> str | None:
    """The py-spy executable: $PY_SPY, PATH, or next to this Python (the venv
    ``make bench`` installs bench/requirements.txt into)."""
    here = str(Path(sys.executable).parent / 'py-spy')
    for c in (os.environ.get('PY_SPY'), shutil.which('py-spy'), here):
        if c and os.path.exists(c):
            return c
    return None


def run_graph(launch_args, duration, rtf, workdir, record=True, profile=None, wall_limit=None):
    """One ``balancin_launch`` run with the probe; returns the raw figures (see analyse)."""
    workdir = Path(workdir)
    workdir.mkdir(parents=True, exist_ok=True)
    probe_out = str(workdir / 'probe.json')
    env = dict(os.environ)
    probe = subprocess.Popen(
        [sys.executable, __file__, '--listen', probe_out], env=env, start_new_session=True
    )
    deadline = time.monotonic() + 30
    while not os.path.exists(probe_out + '.ready') and time.monotonic() < deadline:
        time.sleep(0.05)
    time.sleep(1.0)  # discovery of the probe
    bag = workdir / 'bag'
    cmd = ['balancin_launch', *launch_args, '--duration', str(duration)]
    cmd += ['--real-time-factor', str(rtf)]
    if record:
        cmd += ['--record', str(bag)]
    log = open(workdir / 'launch.log', 'w')
    t_start = time.monotonic()
    launch = subprocess.Popen(
        cmd, env=env, stdout=log, stderr=subprocess.STDOUT, start_new_session=True
    )
    cpu = CpuSampler(launch.pid, extra={probe.pid: 'probe'})
    cpu.start()
    spy = None
    limit = wall_limit or (duration / rtf if rtf > 0 else duration) * 4 + 90
    try:
        while launch.poll() is None:
            if time.monotonic() - t_start > limit:
                kill_group(launch)
                break
            if profile and spy is None and os.path.exists(probe_out + '.first'):
                spy = _start_py_spy(cpu, profile, workdir)
            time.sleep(0.1)
    finally:
        cpu.halt.set()
        cpu.join()
        kill_group(launch)
        log.close()
        time.sleep(0.5)
        kill_group(probe)
        if spy is not None:
            kill_group(spy[0], signal.SIGINT, 20)
    rc = launch.returncode
    wall = time.monotonic() - t_start
    data = json.loads(Path(probe_out).read_text()) if os.path.exists(probe_out) else {}
    run = {}
    if record and (bag / 'run.json').exists():
        run = json.loads((bag / 'run.json').read_text())
    res = dict(
        cmd=' '.join(cmd),
        rc=rc,
        wall_s=round(wall, 2),
        load_end=[round(x, 2) for x in os.getloadavg()],
        probe=data,
        run=run,
        cpu=cpu,
    )
    if spy is not None:
        res['profile'] = dict(node=profile[0], seconds=profile[1], raw=str(spy[1]))
    return res


def _start_py_spy(cpu, profile, workdir):
    """py-spy record (nonblocking, raw stacks) of the node named profile[0] for profile[1] s."""
    exe, pid = py_spy(), cpu.pid_of(profile[0])
    if exe is None or pid is None:
        return (subprocess.Popen(['true']), None)
    raw = workdir / f'pyspy_{profile[0]}.txt'
    cmd = [exe, 'record', '--pid', str(pid), '--duration', str(int(profile[1]))]
    cmd += ['--rate', '100', '--format', 'raw', '-o', str(raw)]
    # native frames (C/C++ below rclpy) need the process paused at each sample
    cmd.append('--native' if len(profile) > 2 and profile[2] else '--nonblocking')
    return (
        subprocess.Popen(
            cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True
        ),
        raw,
    )


# --------------------------------------------------------------------------
# analysis
# --------------------------------------------------------------------------
def _as_diagnostics(last: dict):
    """The probe's {status: {key: value}} as report.final_counts expects its messages."""
    st = [
        SimpleNamespace(name=n, values=[SimpleNamespace(key=k, value=v) for k, v in kv.items()])
        for n, kv in last.items()
    ]
    return [(0, SimpleNamespace(status=st))]


def delivery_from_probe(last: dict) -> dict:
    """Per graph reader: its publisher's final count against what it received (diagnostics)."""
    from balancin_bringup import report

    diags = _as_diagnostics(last)
    sent = report.final_counts(diags)
    readers = {}
    for label, (topic, got) in sorted(report.reader_counts(diags).items()):
        if topic in sent:
            readers[label] = {'sent': sent[topic], 'received': got, 'lost': sent[topic] - got}
    return {'sent': {t: {'sent': n} for t, n in sent.items()}, 'readers': readers}


def sim_status(last: dict) -> dict:
    return next((kv for n, kv in last.items() if n.endswith(': simulator')), {})


def latency(probe: dict, rtf: float):
    """Receipt - (origin + stamp / rtf) [s] of every /imu/data message, or None."""
    origin = sim_status(probe.get('diag', {})).get(ORIGIN_KEY)
    if origin is None or rtf <= 0 or not probe.get('stamps_ns'):
        return None
    stamps = np.asarray(probe['stamps_ns'], np.int64)
    recv = np.asarray(probe['recv_ns'], np.int64)
    return (recv - float(origin) * 1e9 - stamps / rtf) * 1e-9


def stamp_losses(stamps_ns, rate, n_expected):
    """(unique stamps, missing, largest gap [s], missing after the last received: the tail)
    of a received stream whose sample k (1..n_expected) is stamped k / rate."""
    s = np.unique(np.asarray(stamps_ns, np.int64))
    if len(s) == 0:
        return 0, n_expected, float('nan'), n_expected
    gap = float(np.max(np.diff(s))) * 1e-9 if len(s) > 1 else 0.0
    tail = n_expected - int(round(s[-1] * 1e-9 * rate))
    return len(s), n_expected - len(s), gap, max(tail, 0)


def achieved_ratio(probe: dict) -> float:
    """Simulated seconds per wall second of the /imu/data stream at the probe."""
    st, rc = probe.get('stamps_ns') or [], probe.get('recv_ns') or []
    if len(st) < 2 or rc[-1] == rc[0]:
        return float('nan')
    return (max(st) - min(st)) / (rc[-1] - rc[0])


def summarise(res: dict, rate: float, duration: float, rtf: float) -> dict:
    """The figures of one run: losses per topic and reader, latency, CPU per node."""
    probe, run = res['probe'], res['run']
    n = int(round(rate * duration))
    last = probe.get('diag', {})
    if run.get('delivery') and 'sent' in run['delivery']:
        dl = run['delivery']
        bag_lost = {t: d['lost'] for t, d in dl['sent'].items() if d['sent'] > 0}
        readers = dl['readers']
        source = 'run.json delivery'
    else:
        dl = delivery_from_probe(last)
        bag_lost = None
        readers = dl['readers']
        source = 'probe /diagnostics'
    uniq, missing, gap, tail = stamp_losses(probe.get('stamps_ns', []), rate, n)
    sim = sim_status(last)
    out = dict(
        rate_hz=rate,
        duration_s=duration,
        rtf=rtf,
        rc=res['rc'],
        wall_s=res['wall_s'],
        load_end=res['load_end'],
        sim_published=int(sim.get('published', 0)),
        expected=n,
        delivery_source=source,
        readers_lost={k: v['lost'] for k, v in readers.items()},
        bag_lost=bag_lost,
        probe_imu_data=dict(
            received=len(probe.get('stamps_ns', [])),
            unique=uniq,
            missing=missing,
            max_stamp_gap_s=gap,
            missing_tail=tail,
        ),
        achieved_ratio=achieved_ratio(probe),
    )
    out['graph_lost'] = sum(out['readers_lost'].values()) + max(missing, 0)
    out['graph_zero_loss'] = out['graph_lost'] == 0 and out['sim_published'] == n and bool(readers)
    if bag_lost is not None:
        out['bag_lost_total'] = sum(bag_lost.values())
        out['zero_loss'] = out['graph_zero_loss'] and out['bag_lost_total'] == 0
    else:
        out['zero_loss'] = out['graph_zero_loss']
    lat = latency(probe, rtf)
    if lat is not None and len(lat):
        out['latency_ms'] = dict(
            p50=round(float(np.percentile(lat, 50)) * 1e3, 3),
            p99=round(float(np.percentile(lat, 99)) * 1e3, 3),
            max=round(float(np.max(lat)) * 1e3, 3),
            min=round(float(np.min(lat)) * 1e3, 3),
        )
    origin = sim.get(ORIGIN_KEY)
    if origin is not None and rtf > 0:
        t0 = float(origin)
        out['cpu_pct'] = res['cpu'].percent(t0, t0 + duration / rtf)
    if 'profile' in res:
        out['profile'] = res['profile']
    return out


def profile_top(raw_path, n=12) -> dict:
    """Self and inclusive shares of a py-spy raw (collapsed stacks) file."""
    from collections import Counter

    own, incl, total = Counter(), Counter(), 0
    try:
        lines = Path(raw_path).read_text().splitlines()
    except (OSError, TypeError):
        return {}
    for ln in lines:
        stack, _, k = ln.rpartition(' ')
        if not k.isdigit():
            continue
        k = int(k)
        total += k
        frames = [_short(f) for f in stack.split(';')]
        own[frames[-1]] += k
        for f in set(frames):
            incl[f] += k
    if not total:
        return {}
    return dict(
        samples=total,
        self=[(f, round(v / total, 3)) for f, v in own.most_common(n)],
        inclusive=[(f, round(v / total, 3)) for f, v in incl.most_common(n + 12)],
    )


def _short(frame: str) -> str:
    """``fn (pkg/module.py:line)`` without the line: one entry per function."""
    head, _, where = frame.partition(' (')
    return f'{head} ({where.rsplit(":", 1)[0]})' if where else head


_LOCKS = []


def domain_env() -> None:
    """Keep ROS on this machine; use $ROS_DOMAIN_ID or take a free private one."""
    if 'ROS_DOMAIN_ID' not in os.environ:
        from balancin_common.testing import DomainLock

        _LOCKS.append(DomainLock())  # held until this process exits
        os.environ['ROS_DOMAIN_ID'] = str(_LOCKS[-1].domain_id)
    from balancin_common import dds

    dds.apply_defaults()


def tempdir(prefix: str) -> str:
    return tempfile.mkdtemp(prefix=prefix)


if __name__ == '__main__' and len(sys.argv) == 3 and sys.argv[1] == '--listen':
    listen(sys.argv[2])
