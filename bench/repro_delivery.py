"""Reproducer of the delivery stalls (issue 9 item 1): does every message arrive?

Runs the whole graph through ``balancin_launch`` (every node its own process)
at a rate R [Hz] for D simulated seconds at real_time_factor 1, while k CPU
hogs (``python -c 'while True: pass'``, started and stopped here) compete for
the CPU, and listens with reliable KEEP_LAST subscribers (``--depth``, default
5000, the graph's own readers' ``runtime.INPUT_QOS``; 1000 until 2026-12-21) in
other processes (one per topic, or one for all: ``--one-listener``).
The listeners take raw CDR bytes and read the header stamp in place
(``bagio.cdr_stamp_ns``): building each Imu as a Python object cost twice the
CPU (bench/bench_publish_take.py), and an instrument that eats a third of a
core on a 2-core machine changes what it measures.
Each listener reports, per topic:

* ``received`` vs ``expected`` = R * D (samples 1..N, stamps k / R [s]),
  ``unique`` stamps, ``missing`` = expected - unique;
* ``first_stamp`` / ``last_stamp`` [s, simulation time];
* the ``gaps``: the largest stamp steps [s] (a step of 1/R is no gap);
* ``stopped``: the stream ended more than 1 s of simulated time before D
  (``tail_missing_s`` = D - last_stamp) *and* went silent more than 1 s
  before the graph was told to stop (``silent_before_stop_s``: the
  simulator's end plus ``--drain``, seen in the launcher's log, minus the
  wall time of the last receipt), i.e. delivery stopped for good;
* ``behind_at_stop``: the tail is missing, but the stream flowed until the
  graph was stopped: its publisher (a filter seconds behind its input under
  overload) was stopped with a backlog, which its final counts show;
* ``wall_silence_s``: wall time from its last message to the end of listening;
* ``max_wall_gap_s``: the longest wall time between two consecutive receipts
  (a reliable reader holding samples back while it waits for a repair);
* ``message_lost_events`` (``--message-lost-events`` only, else None): DDS
  SAMPLE_LOST counted by the listener (samples the writer removed from its
  history before this reader had them).  Off by default: with rmw_fastrtps 8.4
  a MESSAGE_LOST handler can deadlock the listener at its first SAMPLE_LOST
  under load (docs/dds-delivery.md, "A deadlock on SAMPLE_LOST"), which this
  option reproduces: the listener then writes no report;
* ``max_lag_s`` (real time only): the most the listener's take lagged behind the
  sample's due time (receipt - the simulator's wall origin - stamp; the
  simulator's own lateness included, as the /balancin/reference listener shows),
  and ``lag_over_depth`` when that exceeds ``--depth`` / R: the listener's own
  KEEP_LAST history may then have dropped its oldest samples, which no DDS
  status reports.

Per configuration also: ``udp_socket_drops``, datagrams the kernel dropped
because a socket's receive buffer was full (``drops`` column of
``/proc/net/udp``, sampled every 0.25 s, sockets on the domain's ports only),
split by the process that holds each socket in ``udp_drops_by_owner`` (node or
listener label, from ``/proc/<pid>/fd``; since 2026-12-21),
and ``udp_rcvbuf_errors_machine`` (machine-wide RcvbufErrors delta), and
``udp_sndbuf_errors_machine`` (SndbufErrors: sends the kernel refused), and the
CPU of every process over the simulated interval (``cpu_percent``, % of one
core, from ``/proc/<pid>/stat`` as bench/graph_sweep.py measures it), summed as
``graph_cpu_percent`` (the launched nodes) and ``listener_cpu_percent``; and the
hypervisor's steal time over the same interval (``steal_cpu_s``, and
``steal_worst_interval_pct`` of all CPUs over the worst 0.5 s sample).

A listener that wrote no report (still busy after its 10 s grace at the stop, or
crashed) has its topics in ``listener_reports_missing``, and the summary line says so.

The listener of ``/imu/data_raw`` also reads ``/diagnostics``: the last
``received``/``published`` counts of both filter nodes and ``published`` of
the IMU node, so a loss on ``/imu/data`` can be split into inputs the filter
never took (kf received < data_raw published) and outputs that never arrived
(kf published > listener received).

With ``--record`` the launcher also runs the recorder (``--record DIR``) and
the configuration gets a ``bag`` entry: from ``run.json``, every topic's
``sent`` against ``recorded``, the ``shortfall`` and ``recorder_lost``; from
the bag itself, per topic that carries one message per sample, the stamps
(bag time = header stamp) missing from 1/R .. D.  ``--lockstep`` runs the
graph in lockstep (``--lockstep``; the listeners here are outside it).

Variants (each a comma list; every combination is one configuration):

* ``--rates``  output rate of the simulator / IMU [Hz];
* ``--hogs``   number of CPU hogs;
* ``--transport`` Fast DDS profile: ``shipped`` (src/balancin_common/config),
  ``shm+udp`` (the profile shipped before: SHM + UDP transports, data on UDP),
  ``udp`` (UDPv4 127.0.0.1 only), ``shm`` (shared memory only, discovery too),
  ``shm_data`` / ``shm_hb`` (SHM data path, UDP discovery; + 100 ms heartbeat),
  ``udp_bigbuf`` / ``udp_hb`` / ``udp_bigbuf_hb`` (4 MiB socket buffers and/or
  100 ms writer heartbeat), ``udp_tuned`` (UDP only, both); the XML files are
  in ``bench/fastdds/`` (all loopback only); ``default``: no profile,
  ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` (what a user without ours gets);
* ``--executor`` executor of the graph nodes (``BALANCIN_EXECUTOR``: ``events``
  = rclpy's EventsExecutor, ``single`` = SingleThreadedExecutor);
* ``--sub-executor`` executor of the listeners (same names).

Output: one JSON document (``--out FILE``, default stdout) with every
configuration, and one summary line per configuration on stderr, e.g.::

  rate=1000 hogs=2 tr=shm+udp ex=events sub=events | /imu/data 9980/10000 last 9.99 s
  gap 0.012 s STOP? no | ...

Run it under the CPU lock, inside the environment, with a domain of your own::

  ROS_DOMAIN_ID=201 flock /tmp/balancin-cpu.lock ./env.sh \\
      python bench/repro_delivery.py --rates 1000 --hogs 0,2 --duration 20

Runtime: about D + 10 s wall per configuration.  Every child (hogs, graph,
listeners) is stopped before the script exits, also on Ctrl-C.
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from balancin_bringup import bagio
from balancin_bringup.launcher import SIM_FINISHED
from balancin_bringup.recorder import DEFAULT_RELIABILITY
from balancin_common import graph
from balancin_common.runtime import INPUT_QOS
from balancin_common.testing import kill_group, socket_inodes

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from _graph import (  # noqa: E402
    ORIGIN_KEY,
    CpuSampler,
    sim_status,
    start_hogs,
    stop_hogs,
    udp_counter,
)

PROFILES = {
    'shipped': HERE.parent / 'src' / 'balancin_common' / 'config' / 'fastdds_localhost.xml',
    'shm+udp': HERE / 'fastdds' / 'shm_udp_original.xml',
    'udp': HERE / 'fastdds' / 'udp_only.xml',
    'shm': HERE / 'fastdds' / 'shm_only.xml',
    'udp_bigbuf': HERE / 'fastdds' / 'udp_bigbuf.xml',
    'udp_hb': HERE / 'fastdds' / 'udp_hb.xml',
    'udp_bigbuf_hb': HERE / 'fastdds' / 'udp_bigbuf_hb.xml',
    'shm_data': HERE / 'fastdds' / 'shm_data.xml',
    'shm_hb': HERE / 'fastdds' / 'shm_hb.xml',
    'udp_tuned': HERE / 'fastdds' / 'udp_tuned.xml',
    'default': None,  # no profile: ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST (rmw's SHM + UDP)
}
# /balancin/reference, not /balancin/ground_truth(/imu), as the simulator's
# control stream: the simulator starts once those two have a reader, and a
# listener there would let it start before the IMU node subscribed.
#: wall time per simulated second a --lockstep run may take before it is killed
LOCKSTEP_SLOWDOWN = 10
DEFAULT_TOPICS = ('/imu/data_raw', '/imu/data', '/complementary/imu/data', '/balancin/reference')
TYPES = {
    '/balancin/ground_truth': 'JointState',
    '/balancin/reference': 'JointState',
    '/balancin/estimate': 'JointState',
    '/complementary/balancin/estimate': 'JointState',
}


# --------------------------------------------------------------------------
# listener process
# --------------------------------------------------------------------------
def make_executor(kind: str):
    """rclpy executor by name: ``events`` (EventsExecutor) or ``single``."""
    if kind == 'events':
        from rclpy.experimental import EventsExecutor

        return EventsExecutor()
    from rclpy.executors import SingleThreadedExecutor

    return SingleThreadedExecutor()


def listen(topics, out_path, executor_kind, diagnostics, depth, message_lost=False):
    """Subscribe ``topics`` reliably; on SIGINT/SIGTERM write the stamps summary to ``out_path``."""
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.event_handler import SubscriptionEventCallbacks
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
    from rclpy.signals import SignalHandlerOptions
    from sensor_msgs.msg import Imu, JointState

    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node('repro_listener_%d' % os.getpid())
    qos = QoSProfile(
        reliability=ReliabilityPolicy.RELIABLE,
        history=HistoryPolicy.KEEP_LAST,
        depth=depth,
        durability=DurabilityPolicy.VOLATILE,
    )
    stamps = {t: [] for t in topics}
    receipts = {t: [] for t in topics}  # CLOCK_MONOTONIC [s] of each take, beside its stamp
    last_wall = {t: None for t in topics}
    wall_gap = {t: 0.0 for t in topics}
    diag = {}

    def on_msg(topic):
        lst, rec = stamps[topic], receipts[topic]

        def cb(data: bytes):  # raw CDR: the stamp read in place (bagio.cdr_stamp_ns)
            ns = bagio.cdr_stamp_ns(data)
            now = time.monotonic()
            if ns is not None:
                lst.append(ns)
                rec.append(now)
            if last_wall[topic] is not None and now - last_wall[topic] > wall_gap[topic]:
                wall_gap[topic] = now - last_wall[topic]
            last_wall[topic] = now

        return cb

    lost = {t: (0 if message_lost else None) for t in topics}

    def on_lost(topic):
        def cb(status):  # DDS SAMPLE_LOST: samples the writer will never send
            lost[topic] += status.total_count_change

        return cb

    subs = [
        node.create_subscription(
            JointState if TYPES.get(t) == 'JointState' else Imu,
            t,
            on_msg(t),
            qos,
            event_callbacks=(
                SubscriptionEventCallbacks(message_lost=on_lost(t)) if message_lost else None
            ),
            raw=True,
        )
        for t in topics
    ]

    def on_diag(msg):
        for st in msg.status:
            diag[st.name] = {kv.key: kv.value for kv in st.values}

    if diagnostics:
        subs.append(
            node.create_subscription(
                DiagnosticArray, '/diagnostics', on_diag, QoSProfile(depth=100)
            )
        )
    stop = {'flag': False}
    from rclpy.task import Future

    never = Future()

    def handler(signum, frame):
        stop['flag'] = True

    signal.signal(signal.SIGINT, handler)
    signal.signal(signal.SIGTERM, handler)
    ex = make_executor(executor_kind)
    ex.add_node(node)
    Path(out_path + '.ready').write_text('1')
    while not stop['flag']:  # bounded waits so the signal flag is seen
        ex.spin_until_future_complete(never, timeout_sec=0.1)
    t_end = time.monotonic()
    out = {
        'topics': {
            t: {
                'stamps_ns': stamps[t],
                'receipts_mono': receipts[t],
                'message_lost': lost[t],
                'max_wall_gap_s': wall_gap[t],
                'wall_silence_s': (None if last_wall[t] is None else t_end - last_wall[t]),
                'last_receipt_mono': last_wall[t],  # CLOCK_MONOTONIC: one per machine
            }
            for t in topics
        },
        'diagnostics': diag,
    }
    Path(out_path).write_text(json.dumps(out))
    # a clean teardown: destroying the participant removes its /dev/shm files
    ex.shutdown()
    node.destroy_node()
    rclpy.try_shutdown()


# --------------------------------------------------------------------------
# analysis
# --------------------------------------------------------------------------
def analyse(stamps_ns, rate, duration, n_gaps=3):
    """Per-topic figures from the received stamps [ns] (see the module docstring)."""
    expected = int(round(rate * duration))
    period = 1.0 / rate
    s = sorted(set(stamps_ns))
    res = {
        'received': len(stamps_ns),
        'unique': len(s),
        'expected': expected,
        'missing': expected - len(s),
    }
    if not s:
        res.update(
            first_stamp=None, last_stamp=None, gaps=[], stopped=True, tail_missing_s=duration
        )
        return res
    t = [x * 1e-9 for x in s]
    steps = sorted(((b - a, a) for a, b in zip(t, t[1:]) if b - a > 1.5 * period), reverse=True)
    res.update(
        first_stamp=t[0],
        last_stamp=t[-1],
        gaps=[{'at': round(a, 6), 'gap_s': round(g, 6)} for g, a in steps[:n_gaps]],
        n_gaps=len(steps),
        tail_missing_s=round(duration - t[-1], 6),
    )
    res['stopped'] = res['tail_missing_s'] > 1.0
    return res


def lag(stamps_ns, receipts, origin, depth, rate) -> dict:
    """How far behind real time the listener took its messages: lag = receipt -
    (``origin`` + stamp) [s], ``origin`` the simulator's CLOCK_MONOTONIC of simulation
    time 0 (its /diagnostics ``wall_origin_monotonic_s``).  The lag includes the
    simulator's own lateness (what the /balancin/reference listener shows), so it
    bounds the listener's backlog from above.  A KEEP_LAST reader with more than
    ``depth`` samples queued drops its oldest without any DDS status:
    ``lag_over_depth`` (lag > depth / rate) says the listener may have done so."""
    if origin is None or not receipts:
        return {}
    lags = [r - origin - ns * 1e-9 for ns, r in zip(stamps_ns, receipts)]
    worst = max(range(len(lags)), key=lags.__getitem__)
    return {
        'max_lag_s': round(lags[worst], 3),
        'max_lag_at_s': round(stamps_ns[worst] * 1e-9, 3),
        'lag_over_depth': lags[worst] > depth / rate,
    }


def classify_tail(res: dict, last_receipt: float | None, stop_begins: float | None) -> None:
    """Split a missing tail (``res['stopped']`` from :func:`analyse`) into delivery that
    stopped for good and a publisher stopped while behind: ``stop_begins`` is the
    monotonic time [s] the graph's nodes got SIGINT (None: not seen, the tail counts
    as stopped)."""
    silent = None
    if last_receipt is not None and stop_begins is not None:
        silent = round(stop_begins - last_receipt, 3)
    res['silent_before_stop_s'] = silent
    tail = res['stopped']
    res['stopped'] = tail and (silent is None or silent > 1.0)
    res['behind_at_stop'] = tail and not res['stopped']


# --------------------------------------------------------------------------
# UDP socket drops of the domain (receive buffer full: the kernel dropped a datagram)
# --------------------------------------------------------------------------
def domain_ports(domain: int) -> range:
    """UDP ports of a DDS domain (RTPS well-known ports: 7400 + 250 d + offsets < 250)."""
    base = 7400 + 250 * domain
    return range(base, base + 250)


def udp_socket_drops(ports) -> dict:
    """{(local address:port, inode): drops} from /proc/net/udp for the given ports."""
    out = {}
    for f in ('/proc/net/udp', '/proc/net/udp6'):
        try:
            lines = Path(f).read_text().splitlines()[1:]
        except OSError:
            continue
        for ln in lines:
            c = ln.split()
            addr, port = c[1].rsplit(':', 1)
            port = int(port, 16)
            if port in ports:
                out[(f'{addr}:{port}', c[9])] = int(c[-1])
    return out


def name_owners(owners: dict, inodes: set, labels: dict) -> None:
    """Add to ``owners`` (inode -> label) the sockets in ``inodes`` that a process of
    ``labels`` (pid -> label: the graph's nodes and the listeners) holds open.  The run
    loop passes only sockets that have dropped a datagram, so /proc is read only then."""
    pending = inodes - owners.keys()
    for pid, label in list(labels.items()) if pending else ():
        for inode in socket_inodes(pid) & pending:
            owners[inode] = label


def drops_by_owner(drops: dict, owners: dict) -> dict:
    """{owner label: datagrams dropped} over the sockets that dropped any; a socket no
    process of the run was seen holding is counted as ``unknown``."""
    out = {}
    for (_, inode), n in drops.items():
        if n:
            who = owners.get(inode, 'unknown')
            out[who] = out.get(who, 0) + n
    return dict(sorted(out.items(), key=lambda kv: -kv[1]))


# --------------------------------------------------------------------------
# one configuration
# --------------------------------------------------------------------------
def run_config(cfg, args, workdir):
    """Hogs, listeners, graph; returns the result dict of one configuration."""
    env = dict(os.environ)
    if PROFILES[cfg['transport']] is None:
        env.pop('FASTRTPS_DEFAULT_PROFILES_FILE', None)
        env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    else:
        env['FASTRTPS_DEFAULT_PROFILES_FILE'] = str(PROFILES[cfg['transport']])
        env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'SYSTEM_DEFAULT'
    env['BALANCIN_EXECUTOR'] = cfg['executor']
    env.pop('BALANCIN_DDS_PROFILE', None)
    tag = '%(rate)g_%(hogs)d_%(transport)s_%(executor)s_%(sub)s' % cfg
    bag = workdir / f'{tag}_bag' if args.record else None
    # lockstep runs as fast as the slowest consumer: 60 s at 1 kHz with 2 hogs took
    # 4 min on a slow afternoon, so it gets more wall time than real time does
    wall_limit = args.wall_limit or args.duration * (LOCKSTEP_SLOWDOWN if args.lockstep else 3) + 60
    hogs = start_hogs(cfg['hogs'], wall_limit)
    listeners = []
    try:
        groups = [list(args.topics)] if args.one_listener else [[t] for t in args.topics]
        for i, g in enumerate(groups):
            out = str(workdir / f'{tag}_listener{i}.json')
            cmd = [
                sys.executable,
                __file__,
                '--listen',
                out,
                '--sub-executor',
                cfg['sub'],
                '--depth',
                str(args.depth),
                '--topics',
                *g,
            ]
            cmd += ['--diagnostics'] if i == 0 else []
            cmd += ['--message-lost-events'] if args.message_lost_events else []
            listeners.append((subprocess.Popen(cmd, env=env, start_new_session=True), out))
        deadline = time.monotonic() + 20
        while time.monotonic() < deadline and not all(
            os.path.exists(o + '.ready') for _, o in listeners
        ):
            time.sleep(0.05)
        time.sleep(1.0)  # discovery of the listeners by the graph
        log_path = workdir / f'{tag}_launch.log'
        cmd = [
            'balancin_launch',
            '--rate',
            str(cfg['rate']),
            '--duration',
            str(args.duration),
            '--real-time-factor',
            '1',
            '--drain',
            str(args.drain),
        ]
        cmd += ['--record', str(bag)] if bag else []
        cmd += ['--lockstep'] if args.lockstep else []
        cmd += ['--compose'] if args.compose else []
        cmd += ['--record-reliability', args.record_reliability] if bag else []
        t0 = time.monotonic()
        ports = domain_ports(int(os.environ['ROS_DOMAIN_ID']))
        drops, owners = {}, {}
        rcv0, snd0 = udp_counter('RcvbufErrors'), udp_counter('SndbufErrors')
        with open(log_path, 'w') as log:
            launch = subprocess.Popen(
                cmd, env=env, stdout=log, stderr=subprocess.STDOUT, start_new_session=True
            )
            cpu = CpuSampler(
                launch.pid, extra={p.pid: f'listener{i}' for i, (p, _) in enumerate(listeners)}
            )
            cpu.start()
            rc, sim_end, seen = None, None, 0
            while rc is None:
                for k, v in udp_socket_drops(ports).items():
                    drops[k] = max(v, drops.get(k, 0))
                name_owners(owners, {i for (_, i), n in drops.items() if n}, cpu.labels)
                if sim_end is None:  # the log's new bytes only (and a line's worth before)
                    with open(log_path, 'rb') as f:
                        f.seek(max(0, seen - len(SIM_FINISHED)))
                        chunk = f.read()
                        seen = f.tell()
                    if SIM_FINISHED.encode() in chunk:
                        sim_end = time.monotonic()  # within the 0.25 s poll
                try:
                    rc = launch.wait(timeout=0.25)
                except subprocess.TimeoutExpired:
                    if time.monotonic() - t0 > wall_limit:
                        kill_group(launch)
                        rc = 'timeout'
        rcv1, snd1 = udp_counter('RcvbufErrors'), udp_counter('SndbufErrors')
        wall = time.monotonic() - t0
        cpu.halt.set()
        cpu.join()
        time.sleep(1.0)
    finally:
        stop_hogs(hogs)
        for p, _ in listeners:
            kill_group(p, signal.SIGINT, 10)
    result = dict(
        cfg,
        launcher_rc=rc,
        wall_s=round(wall, 2),
        topics={},
        diagnostics={},
        loadavg_1min_end=round(os.getloadavg()[0], 2),
        udp_socket_drops=sum(drops.values()),
        udp_sockets={f'{a} inode {i}': n for (a, i), n in drops.items()},
        udp_drops_by_owner=drops_by_owner(drops, owners),
        udp_rcvbuf_errors_machine=rcv1 - rcv0,
        udp_sndbuf_errors_machine=snd1 - snd0,
    )
    text = log_path.read_text(errors='replace')
    result['launcher_log_tail'] = text.splitlines()[-6:]
    result['imu_interval_warnings'] = text.count('differs from 1/rate')
    datas = [json.loads(Path(o).read_text()) for _, o in listeners if os.path.exists(o)]
    # a listener that wrote no report (killed after its grace, or crashed) is named,
    # so its topics never look like an empty result
    result['listener_reports_missing'] = [
        t for g, (_, o) in zip(groups, listeners) if not os.path.exists(o) for t in g
    ]
    for data in datas:
        result['diagnostics'].update(data['diagnostics'])
    origin = sim_status(result['diagnostics']).get(ORIGIN_KEY)
    origin = None if args.lockstep or origin is None else float(origin)
    for data in datas:
        for t, d in data['topics'].items():
            r = analyse(d['stamps_ns'], cfg['rate'], args.duration)
            r.update(
                lag(d['stamps_ns'], d.get('receipts_mono', []), origin, args.depth, cfg['rate'])
            )
            r['message_lost_events'] = d.get('message_lost')
            r['max_wall_gap_s'] = round(d.get('max_wall_gap_s', 0.0), 3)
            r['wall_silence_s'] = (
                None if d['wall_silence_s'] is None else round(d['wall_silence_s'], 2)
            )
            stop_begins = None if sim_end is None else sim_end + args.drain
            classify_tail(r, d.get('last_receipt_mono'), stop_begins)
            result['topics'][t] = r
    result['counts'] = node_counts(result['diagnostics'])
    result.update(cpu_figures(cpu, sim_end, t0 if args.lockstep else None, args.duration))
    if bag is not None:
        result['bag'] = bag_summary(bag, cfg['rate'], args.duration)
    return result


def cpu_figures(cpu, sim_end, t_begin, duration) -> dict:
    """CPU [% of one core] of every process over the simulated interval: from
    ``t_begin`` (lockstep: the launch) or ``sim_end - duration`` (real time, where
    the simulated interval is that long) to the simulator's end line."""
    if sim_end is None:
        return {'cpu_percent': {}}
    t0 = sim_end - duration if t_begin is None else t_begin
    pct = cpu.percent(t0, sim_end)
    listeners = {k: v for k, v in pct.items() if k.startswith('listener')}
    graph_nodes = {k: v for k, v in pct.items() if k not in listeners and k != 'launcher'}
    return {
        'cpu_percent': pct,
        'graph_cpu_percent': round(sum(graph_nodes.values()), 1),
        'listener_cpu_percent': round(sum(listeners.values()), 1),
        **cpu.stolen(t0, sim_end),
    }


def bag_summary(bag: Path, rate: float, duration: float) -> dict:
    """What the recorder got: run.json's delivery table, and the stamps missing in the bag
    of every graph topic that carries one message per sample (graph.per_sample; stamps
    k / rate, k = 1 .. N) and was published."""
    if not (bag / 'run.json').exists():
        return {'error': 'no run.json (the launcher did not finish)'}
    delivery = json.loads((bag / 'run.json').read_text())['delivery']
    sent = {t: d['sent'] for t, d in delivery['sent'].items()}
    n = int(round(rate * duration))
    per_sample = [t for t, c in sent.items() if c and graph.per_sample(t)]
    stamps = {t: set() for t in per_sample}
    with bagio.open_bag(bag) as rd:
        for topic, _, t_ns, _ in rd.messages(per_sample):
            stamps[topic].add(round(t_ns * rate * 1e-9))
    want = set(range(1, n + 1))
    return dict(
        sent=sum(sent.values()),
        recorded=sum(d['recorded'] for d in delivery['sent'].values()),
        shortfall=delivery['shortfall'],
        recorder_lost=sum(delivery.get('recorder_lost', {}).values()),
        not_final=delivery.get('not_final'),  # nodes whose final counts missed the bag
        per_sample_topics=len(per_sample),
        stamps_missing={t: len(want - s) for t, s in stamps.items() if want - s},
    )


def node_counts(diag):
    """received/published and input_missing of the filters and the IMU node, from
    /diagnostics."""
    out = {}
    for name, kv in diag.items():
        keys = ('received', 'published', 'input_missing', 'stamp_interval_mismatch')
        out[name] = {k: int(kv[k]) for k in keys if k in kv}
    return out


def summary(r):
    """One line per configuration."""
    head = 'rate=%(rate)g hogs=%(hogs)d tr=%(transport)s ex=%(executor)s sub=%(sub)s' % r
    head += f' record({r.get("record_reliability")})' * bool(r.get('record'))
    head += ' lockstep' * bool(r.get('lockstep'))
    parts = []
    for t, d in r['topics'].items():
        gap = d['gaps'][0]['gap_s'] if d.get('gaps') else 0.0
        last = d['last_stamp'] if d['last_stamp'] is not None else float('nan')
        parts.append(
            f'{t} {d["unique"]}/{d["expected"]} first {d["first_stamp"] or 0:.2f}s '
            f'last {last:.2f}s maxgap {gap:.3f}s lost_ev {d.get("message_lost_events")} '
            f'wallgap {d.get("max_wall_gap_s")}s'
            + (' STOPPED' if d['stopped'] else '')
            + (' behind at the stop' if d.get('behind_at_stop') else '')
            + (f' maxlag {d["max_lag_s"]}s' if 'max_lag_s' in d else '')
            + (' (over its depth)' if d.get('lag_over_depth') else '')
        )
    cnt = '; '.join(
        f'{n.split(":")[0]} ' + ' '.join(f'{k}={v}' for k, v in c.items())
        for n, c in sorted(r['counts'].items())
    )
    line = (
        f'{head} | ' + ' | '.join(parts) + f' || {cnt} || rc={r["launcher_rc"]}'
        f' load={r["loadavg_1min_end"]} udp_drops={r["udp_socket_drops"]}'
        f' {r.get("udp_drops_by_owner") or ""}'
        f' (machine {r["udp_rcvbuf_errors_machine"]}, send {r.get("udp_sndbuf_errors_machine")})'
        f' cpu graph {r.get("graph_cpu_percent")} % listeners {r.get("listener_cpu_percent")} %'
        f' steal {r.get("steal_cpu_s")} s (worst {r.get("steal_worst_interval_pct")} %)'
    )
    if r.get('listener_reports_missing'):
        line += f' || NO LISTENER REPORT for {", ".join(r["listener_reports_missing"])}'
    if 'bag' in r:
        b = r['bag']
        line += (
            f' || bag {b.get("recorded")}/{b.get("sent")} shortfall {b.get("shortfall")}'
            f' recorder_lost {b.get("recorder_lost")} not_final {b.get("not_final")}'
            f' stamps missing {b.get("stamps_missing")}'
            f' ({b.get("per_sample_topics")} per-sample topics) {b.get("error", "")}'
        )
    return line


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    p.add_argument('--rates', default='1000,100')
    p.add_argument('--hogs', default='0,2')
    p.add_argument('--transport', default='shipped', help='comma list of ' + ', '.join(PROFILES))
    p.add_argument('--executor', default='events', help='graph nodes: events,single')
    p.add_argument('--sub-executor', default='events', help='listeners: events,single')
    p.add_argument('--duration', type=float, default=20.0, help='simulated seconds per run')
    p.add_argument('--drain', type=float, default=3.0, help='launcher --drain [s]')
    p.add_argument('--topics', nargs='+', default=list(DEFAULT_TOPICS))
    p.add_argument(
        '--depth',
        type=int,
        default=INPUT_QOS.depth,
        help=f"KEEP_LAST depth of the listeners (default {INPUT_QOS.depth}, the graph readers')",
    )
    p.add_argument(
        '--one-listener',
        action='store_true',
        help='one listener process for every topic (default: one per topic)',
    )
    p.add_argument(
        '--message-lost-events',
        action='store_true',
        help='count SAMPLE_LOST in the listeners (MESSAGE_LOST handlers; with rmw_fastrtps 8.4 '
        'they can deadlock a listener under load: docs/dds-delivery.md)',
    )
    p.add_argument('--record', action='store_true', help='launcher --record (a bag per run)')
    p.add_argument('--lockstep', action='store_true', help='launcher --lockstep')
    p.add_argument(
        '--compose', action='store_true', help='launcher --compose (component containers)'
    )
    p.add_argument(
        '--wall-limit',
        type=float,
        default=None,
        metavar='S',
        help='wall seconds before a configuration is killed (default: 3 D + 60 in real time, '
        f'{LOCKSTEP_SLOWDOWN} D + 60 in lockstep)',
    )
    p.add_argument(
        '--record-reliability',
        choices=('reliable', 'best_effort'),
        default=DEFAULT_RELIABILITY,
        help=f"launcher --record-reliability (default: the recorder's, {DEFAULT_RELIABILITY})",
    )
    p.add_argument('--out', help='JSON output file (default: stdout)')
    p.add_argument('--listen', help=argparse.SUPPRESS)
    p.add_argument('--diagnostics', action='store_true', help=argparse.SUPPRESS)
    a = p.parse_args(argv)
    if a.listen:
        listen(a.topics, a.listen, a.sub_executor, a.diagnostics, a.depth, a.message_lost_events)
        return 0
    if 'ROS_DOMAIN_ID' not in os.environ:
        p.error('export ROS_DOMAIN_ID (a domain of your own) first')
    if not os.environ['ROS_DOMAIN_ID'].isdigit() or int(os.environ['ROS_DOMAIN_ID']) > 232:
        # Fast DDS's default port mapping: above 232 the ports overflow, every node fails
        p.error(f'ROS_DOMAIN_ID must be in 0..232 (got {os.environ["ROS_DOMAIN_ID"]!r})')
    results = []
    configs = itertools.product(
        [float(x) for x in a.rates.split(',')],
        [int(x) for x in a.hogs.split(',')],
        a.transport.split(','),
        a.executor.split(','),
        a.sub_executor.split(','),
    )
    with tempfile.TemporaryDirectory(prefix='repro_delivery_') as tmp:
        for rate, hogs, tr, ex, sub in configs:
            cfg = {
                'rate': rate,
                'hogs': hogs,
                'transport': tr,
                'executor': ex,
                'sub': sub,
                'listener_depth': a.depth,
                'duration': a.duration,
                'domain': os.environ['ROS_DOMAIN_ID'],
                'record': a.record,
                'record_reliability': a.record_reliability if a.record else None,
                'lockstep': a.lockstep,
            }
            r = run_config(cfg, a, Path(tmp))
            results.append(r)
            print(summary(r), file=sys.stderr, flush=True)
    doc = json.dumps({'results': results}, indent=1)
    if a.out:
        Path(a.out).write_text(doc)
    else:
        print(doc)
    return 0


if __name__ == '__main__':
    sys.exit(main())
