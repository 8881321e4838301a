"""balancin_launch as a user runs it: real processes, real DDS, signals, exit codes."""

import json
import os
import signal
import subprocess
import sys
import time

import pytest
from sensor_msgs.msg import JointState

from balancin_bringup.launcher import build_graph, compose, parse_args
from balancin_common import graph
from balancin_common.testing import Collector, child_pids, process_alive, spin_until


def _counts_and_first_stamps(reader):
    """{topic: messages} and {topic: log time [ns] of its first message} of an open
    rosbags Reader."""
    first = {}
    for c, t, _ in reader.messages():
        first.setdefault(c.topic, t)
    return {c.topic: c.msgcount for c in reader.connections}, first


def _launch(*args):
    return subprocess.Popen(
        [sys.executable, '-m', 'balancin_bringup.launcher', *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        env=dict(os.environ),
    )


def _wait_children(proc, n, timeout=15.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        kids = child_pids(proc.pid)
        if len(kids) >= n:
            return kids
        time.sleep(0.05)
    raise AssertionError(f'launcher started {len(child_pids(proc.pid))} of {n} children')


def test_other_process_receives_ground_truth_and_sigint_stops_everything(ros, executor):
    probe = ros.create_node('launch_probe')
    got = Collector(probe, JointState, '/balancin/ground_truth')
    executor.add_node(probe)
    proc = _launch('--nodes', 'sim', '--real-time-factor', '1')
    try:
        kids = _wait_children(proc, 1)
        assert spin_until(executor, lambda: len(got) >= 50, 20.0), 'no ground truth received'
        proc.send_signal(signal.SIGINT)
        t0 = time.monotonic()
        out, _ = proc.communicate(timeout=10)
        assert time.monotonic() - t0 < 5.0
        assert proc.returncode == 0, out
        assert not [k for k in kids if process_alive(k)], 'a child outlived the launcher'
        assert '[/balancin_sim]' in out  # child output prefixed with its node name
    finally:
        if proc.poll() is None:
            proc.kill()
        executor.remove_node(probe)
        probe.destroy_node()


def test_duration_params_file_and_namespace(ros, executor, tmp_path):
    # the params file makes the simulator wait for our subscriber: then every message arrives
    params = tmp_path / 'p.yaml'
    params.write_text(
        '/**/balancin_sim:\n  ros__parameters:\n    wait_for_subscribers: 1\n    start_delay: 1.0\n'
    )
    probe = ros.create_node('launch_probe2')
    got = Collector(probe, JointState, '/demo/balancin/ground_truth')
    executor.add_node(probe)
    proc = _launch(
        '--nodes',
        'sim',
        '--duration',
        '2',
        '--real-time-factor',
        '20',
        '--rate',
        '50',
        '--namespace',
        'demo',
        '--params',
        str(params),
    )
    try:
        assert spin_until(executor, lambda: proc.poll() is not None, 30.0)
        spin_until(executor, lambda: len(got) >= 100, 2.0)
        out = proc.stdout.read()
        assert proc.returncode == 0, out
        assert len(got) == 100  # 2 s at --rate 50
        assert 'simulation finished' in out
    finally:
        if proc.poll() is None:
            proc.kill()
        executor.remove_node(probe)
        probe.destroy_node()


def _signal_running_graph(kill):
    """Start a simulator graph, call ``kill(proc, kids)`` after 1 s; return (rc, out, kids)."""
    proc = _launch('--nodes', 'sim')
    try:
        kids = _wait_children(proc, 1)
        time.sleep(1.0)
        kill(proc, kids)
        out, _ = proc.communicate(timeout=15)
        return proc.returncode, out, kids
    finally:
        if proc.poll() is None:
            proc.kill()


def test_child_dying_makes_the_launcher_fail_and_leave_nothing():
    rc, out, kids = _signal_running_graph(lambda proc, kids: os.kill(kids[0], signal.SIGKILL))
    assert rc != 0
    assert 'exited with code' in out or 'died unexpectedly' in out
    assert not [k for k in kids if process_alive(k)]


def test_sigterm_is_forwarded_too():
    rc, out, kids = _signal_running_graph(lambda proc, kids: proc.send_signal(signal.SIGTERM))
    assert rc == 0, out
    assert not [k for k in kids if process_alive(k)]


def test_bad_parameter_fails_with_its_name(tmp_path):
    params = tmp_path / 'bad.yaml'
    params.write_text('balancin_sim:\n  ros__parameters:\n    inertia: -1.0\n')
    proc = _launch('--nodes', 'sim', '--params', str(params))
    out, _ = proc.communicate(timeout=30)
    assert proc.returncode != 0
    assert "'inertia' must be (0, inf)" in out


@pytest.mark.parametrize(
    'args,needle',
    [
        (['--duration', '-1'], '--duration must be >= 0'),
        (['--rate', '0'], '--rate must be > 0'),
        (['--nodes', 'sim,warp'], "unknown node(s) ['warp']"),
        (['--chain', 'nocolon'], '--chain must be NS:PROFILE'),
        (['--profile', 'nosuch'], "unknown IMU profile 'nosuch'; valid: 3dm_gx1"),
        (['--chain', 'a:nosuch'], "unknown IMU profile 'nosuch'"),
        (['--rate', '300'], '--rate must divide the physics rate 1000 Hz'),
    ],
)
def test_bad_options(args, needle):
    proc = _launch(*args)
    out, _ = proc.communicate(timeout=30)
    assert proc.returncode != 0 and needle in out


def test_a_node_refusing_its_parameter_is_the_last_word(tmp_path):
    """The other nodes, interrupted while they start, print no tracebacks; the failed
    node's reason closes the output."""
    params = tmp_path / 'params.yaml'
    params.write_text('/**:\n  ros__parameters: {}\n')  # --params: the node checks --rate
    proc = _launch('--params', str(params), '--rate', '300', '--duration', '3')
    out, _ = proc.communicate(timeout=120)
    assert proc.returncode == 2, out
    lines = out.strip().splitlines()
    assert 'Traceback' not in out and 'KeyboardInterrupt' not in out, out
    assert "failed (exit code 2): [ERROR] invalid parameter: parameter 'output_rate'" in lines[-1]
    assert len(lines) <= 8, out


def test_single_process_runs_and_stops_on_duration():
    proc = _launch(
        '--nodes', 'sim', '--single-process', '--duration', '1', '--real-time-factor', '50'
    )
    out, _ = proc.communicate(timeout=30)
    assert proc.returncode == 0, out
    assert 'duration reached: 100 samples published' in out


def test_two_chains_with_recording(tmp_path):
    """One simulator feeding two IMU + Kalman chains, recorded by --record: the bag holds
    both chains' topics, and the two sensors differ.

    Six processes share two cores here and the recorder's readers are best-effort, so
    under that load a few samples can be dropped (seen: up to 5 %); the exact no-loss
    claims are tested on the recorder alone (test_recorder.py) and by the demo run.
    """
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import Stores, get_typestore

    bag = tmp_path / 'bag'
    proc = _launch(
        '--chain',
        'gx1:3dm_gx1',
        '--chain',
        'adis:adis16488',
        '--filters',
        'kalman',
        '--duration',
        '3',
        '--real-time-factor',
        '2',
        '--record',
        str(bag),
    )
    out, _ = proc.communicate(timeout=120)
    assert proc.returncode == 0, out
    typestore = get_typestore(Stores.ROS2_JAZZY)
    gyro = {}
    with Reader(bag) as reader:
        counts, first = _counts_and_first_stamps(reader)
        for ns in ('gx1', 'adis'):
            for topic in ('imu/data_raw', 'imu/data', 'balancin/estimate'):
                assert 270 <= counts.get(f'/{ns}/{topic}', 0) <= 300, (ns, topic, counts)
            conns = [c for c in reader.connections if c.topic == f'/{ns}/imu/data_raw']
            gyro[ns] = [
                typestore.deserialize_cdr(raw, c.msgtype).angular_velocity.x
                for c, _, raw in reader.messages(connections=conns)
            ]
        assert 270 <= counts.get('/balancin/ground_truth', 0) <= 300
        # nothing lost at start-up: the clock starts only when every reader matched
        # every writer (readiness), so each data topic begins with the first sample
        data_topics = [t for t in counts if t not in ('/diagnostics',)]
        assert len(data_topics) >= 14, counts
        assert {t: first[t] for t in data_topics} == {t: 10_000_000 for t in data_topics}
    # same truth, different error models: the gyro readings differ
    assert gyro['gx1'] != gyro['adis']
    # the report attributes each chain to its own profile (from the launcher's run.json)
    from balancin_bringup.report import write_report

    metrics = write_report(bag, tmp_path / 'report', settle=1.0)
    assert {p: c['profile'] for p, c in metrics['chains'].items()} == {
        '/gx1/': '3dm_gx1',
        '/adis/': 'adis16488',
    }
    assert (tmp_path / 'report' / 'chains.png').is_file()


@pytest.mark.parametrize('single', [False, True])
def test_real_time_factor_zero_is_accepted_by_launcher_and_node(single):
    """--help offers 0 = as fast as possible: the launcher passes it, the node accepts it."""
    extra = ['--single-process'] if single else []
    proc = _launch('--nodes', 'sim', '--duration', '20', '--real-time-factor', '0', *extra)
    out, _ = proc.communicate(timeout=120)
    assert proc.returncode == 0, out
    assert 'duration reached: 2000 samples published' in out
    assert 'real_time_factor 0' in out
    assert '\x1b' not in out and '\r' not in out, 'progress drawn on a pipe'


def test_progress_line_on_a_terminal():
    """On a terminal the launcher keeps one status line updated in place."""
    import pty

    leader, follower = pty.openpty()
    proc = subprocess.Popen(
        [
            sys.executable,
            '-m',
            'balancin_bringup.launcher',
            '--nodes',
            'sim',
            '--duration',
            '6',
            '--real-time-factor',
            '2',
        ],
        stdout=follower,
        stderr=follower,
        env=dict(os.environ),
    )
    os.close(follower)
    chunks = []
    while True:
        try:
            data = os.read(leader, 4096)
        except OSError:  # EIO: the child side closed
            break
        if not data:
            break
        chunks.append(data)
    os.close(leader)
    assert proc.wait(timeout=60) == 0
    out = b''.join(chunks).decode(errors='replace')
    assert '\r\x1b[K' in out and 'x real time' in out and 'samples' in out, out[-2000:]
    assert 'duration reached: 600 samples published' in out


def _shm_in_use():
    """/dev/shm files some live process has mapped."""
    used = set()
    for d in os.listdir('/proc'):
        if d.isdigit():
            try:
                with open(f'/proc/{d}/maps') as f:
                    used.update(line.split()[-1] for line in f if '/dev/shm/' in line)
            except OSError:
                pass
    return used


@pytest.mark.parametrize(
    'sig,layout',
    [(signal.SIGINT, ()), (signal.SIGTERM, ()), (signal.SIGINT, ('--compose',))],
    ids=['sigint', 'sigterm', 'sigint-compose'],
)
def test_stop_signal_leaves_no_process_open_bag_or_shared_memory(
    ros, executor, tmp_path, sig, layout
):
    """The whole graph with the recorder: gone within 5 s, bag closed, no SHM file left;
    six processes, or five with --compose (the simulator and the IMU node share one)."""
    from rosgraph_msgs.msg import Clock

    before = set(os.listdir('/dev/shm'))
    bag = tmp_path / 'bag'
    probe = ros.create_node('stop_probe')
    clock = Collector(probe, Clock, '/clock')
    executor.add_node(probe)
    proc = _launch('--real-time-factor', '1', '--record', str(bag), *layout)
    try:
        n = 5 if layout else 6
        kids = _wait_children(proc, n)
        assert len(kids) == n, kids
        # running: every node is up (the clock starts only once all are ready)
        assert spin_until(executor, lambda: len(clock) >= 100, 60.0), 'the clock never started'
        executor.remove_node(probe)
        probe.destroy_node()
        proc.send_signal(sig)
        t0 = time.monotonic()
        out, _ = proc.communicate(timeout=20)
        assert time.monotonic() - t0 < 5.0, out[-3000:]
        assert proc.returncode == 0, out[-3000:]
        assert not [k for k in kids if process_alive(k)], 'a child outlived the launcher'
    finally:
        if proc.poll() is None:
            proc.kill()
    assert (bag / 'metadata.yaml').is_file(), 'the bag was not closed'
    time.sleep(0.5)
    in_use = _shm_in_use()
    left = sorted(
        f
        for f in set(os.listdir('/dev/shm')) - before
        if f.startswith('fastrtps') and f'/dev/shm/{f}' not in in_use
    )
    assert not left, f'Fast DDS shared memory left behind: {left}'


def test_single_process_drains_every_reader_before_it_stops(ros, executor):
    """--single-process: when the simulator reaches its duration, the other nodes
    keep being spun for --drain, so every reader's final received count equals
    what its publisher says it sent (before, the last sample of every run was
    lost: the executor stopped with it still queued)."""
    from diagnostic_msgs.msg import DiagnosticArray

    from balancin_bringup.report import final_counts, reader_counts
    from balancin_common import graph

    probe = ros.create_node('single_probe')
    diag = Collector(probe, DiagnosticArray, graph.DIAGNOSTICS.name)
    executor.add_node(probe)
    proc = _launch(
        '--single-process',
        '--filters',
        'kalman,complementary',
        '--duration',
        '4',
        '--real-time-factor',
        '5',
    )
    try:
        assert spin_until(executor, lambda: proc.poll() is not None, 90.0), 'launcher hung'
        spin_until(executor, lambda: False, 1.0)  # the last reports in flight
    finally:
        if proc.poll() is None:
            proc.kill()
        out = proc.communicate()[0]
    assert proc.returncode == 0, out
    msgs = [(0, m) for m in diag.msgs]
    sent, readers = final_counts(msgs), reader_counts(msgs)
    assert sent.get(graph.IMU_RAW.name, sent.get('/' + graph.IMU_RAW.name)) == 400, sent
    assert len(readers) >= 3, readers  # the IMU node and both filters
    for reader, (topic, got) in readers.items():
        assert got == sent[topic], (reader, got, sent[topic])


# --compose: the simulator and the IMU nodes in one process, the same graph


def _names(groups):
    return [[s.label for s in g] for g in groups]


def test_the_foxglove_bridge_is_waited_for_but_holds_no_lockstep_and_serves_graph_topics():
    specs = {s.name: s for s in build_graph(parse_args(['--foxglove', '--lockstep',
                                                        '--estimator', 'ext/tilt']))}  # fmt: skip
    bridge, sim = specs['balancin_foxglove'], specs[graph.SIM_NODE]
    assert bridge.label in sim.params['wait_for_nodes'].split(',')
    assert sim.params['lockstep_skip'] == bridge.label
    topics = bridge.params['topics'].split(',')
    assert '/ext/tilt' not in topics and '/imu/data_raw' in topics  # the bridge serves graph topics
    plain = {s.name: s for s in build_graph(parse_args(['--lockstep']))}
    assert plain[graph.SIM_NODE].params['lockstep_skip'] == ''


def test_default_graph_puts_the_imu_node_beside_the_simulator(tmp_path):
    specs = build_graph(parse_args(['--record', str(tmp_path / 'bag')]))
    groups = compose(specs)
    assert _names(groups) == [
        ['/balancin_kf'],
        ['/balancin_consider'],
        ['/balancin_complementary'],
        ['/balancin_recorder'],
        ['/balancin_imu', '/balancin_sim'],
    ]
    # every node exactly once, and the simulator's process starts last
    assert sorted(s.label for g in groups for s in g) == sorted(s.label for s in specs)
    assert groups[-1][-1].name == graph.SIM_NODE


def test_every_chain_imu_joins_the_simulator_and_each_filter_keeps_its_process():
    args = ['--chain', 'gx1:3dm_gx1', '--chain', 'adis:adis16488', '--filters', 'kalman']
    groups = compose(build_graph(parse_args(args)))
    assert _names(groups) == [
        ['/gx1/balancin_kf'],
        ['/adis/balancin_kf'],
        ['/gx1/balancin_imu', '/adis/balancin_imu', '/balancin_sim'],
    ]


def test_compose_and_single_process_exclude_each_other():
    proc = _launch('--compose', '--single-process')
    out, _ = proc.communicate(timeout=30)
    assert proc.returncode == 2
    assert '--compose and --single-process exclude each other' in out


def test_a_bad_parameter_in_a_container_names_it(tmp_path):
    params = tmp_path / 'bad.yaml'
    params.write_text('/**/balancin_imu:\n  ros__parameters:\n    rate: -5.0\n')
    proc = _launch('--compose', '--nodes', 'sim,imu', '--params', str(params))
    out, _ = proc.communicate(timeout=60)
    assert proc.returncode != 0
    assert "invalid parameter: parameter 'rate' must be" in out, out[-2000:]


def test_composed_lockstep_run_records_everything_in_five_processes(tmp_path):
    """The sensor container, three filters and the recorder: five children, and a bag
    in which every topic has every sample from the first one on, as without --compose."""
    from rosbags.rosbag2 import Reader

    bag = tmp_path / 'bag'
    rate, duration = 200, 3
    proc = _launch(
        '--compose', '--lockstep', '--record', str(bag), '--rate', str(rate),
        '--duration', str(duration), '--real-time-factor', '0',
    )  # fmt: skip
    most, deadline = 0, time.monotonic() + 180
    while proc.poll() is None and time.monotonic() < deadline:
        most = max(most, len(child_pids(proc.pid)))
        time.sleep(0.05)
    out, _ = proc.communicate(timeout=180)
    assert proc.returncode == 0, out[-3000:]
    assert most == 5, f'{most} child processes'
    n = rate * duration
    with Reader(bag) as reader:
        counts, first = _counts_and_first_stamps(reader)
    per_sample = [t for t in counts if graph.per_sample(t)]
    assert len(per_sample) == 16, counts
    assert {t: counts[t] for t in per_sample} == {t: n for t in per_sample}
    assert {t: first[t] for t in per_sample} == {t: 1_000_000_000 // rate for t in per_sample}
    delivery = json.loads((bag / 'run.json').read_text())['delivery']
    assert delivery['shortfall'] == {} and delivery['not_final'] == []
    readers = delivery['readers']
    assert len(readers) == 4, readers  # the IMU node and the three filters
    assert all(r['received'] == r['sent'] == n for r in readers.values()), readers
