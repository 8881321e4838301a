"""SimulatorNode spun in-process over real DDS: topics, stamps, rate, perfect IMU, parameters."""

import math
import time

import pytest
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import Imu, JointState

from balancin_common.params import ParameterError
from balancin_common.runtime import CLOCK_QOS
from balancin_common.testing import Collector, spin_until, stamp_s
from balancin_sim.node import FREE_TICK, MIN_TICK, SimulatorNode

G = 9.80665


def _sim(**overrides):
    return SimulatorNode(parameter_overrides=[Parameter(k, value=v) for k, v in overrides.items()])


def _run(executor, ros, duration, **overrides):
    """Spin a simulator for ``duration`` simulated seconds; return the collectors."""
    sim = _sim(duration=float(duration), **overrides)
    probe = ros.create_node('probe')
    got = {
        'truth': Collector(probe, JointState, 'balancin/ground_truth'),
        'imu': Collector(probe, Imu, 'balancin/ground_truth/imu'),
        'ref': Collector(probe, JointState, 'balancin/reference'),
        'clock': Collector(probe, Clock, '/clock', CLOCK_QOS),
        'diag': Collector(probe, DiagnosticArray, '/diagnostics'),
    }
    executor.add_node(probe)
    # wait for discovery (same process: fast) before the simulator starts publishing
    spin_until(executor, lambda: probe.count_publishers('balancin/ground_truth') > 0, 5.0)
    executor.add_node(sim)
    n = round(duration * sim.params['output_rate'])
    assert spin_until(
        executor,
        lambda: (
            sim.done.done()
            and len(got['imu']) >= n
            and len(got['truth']) >= n
            and len(got['ref']) >= n
        ),
        60.0,
    )
    spin_until(executor, lambda: False, 0.2)  # drain
    executor.remove_node(sim)
    executor.remove_node(probe)
    sim.destroy_node()
    probe.destroy_node()
    return sim, got


def test_topics_types_names_frames_and_stamps(ros, executor):
    sim, got = _run(executor, ros, 5.0, real_time_factor=100.0)
    n = 500
    assert len(got['truth']) == len(got['imu']) == len(got['ref']) == n
    assert sim.done.result() == 0
    for m in got['truth'].msgs[:5] + got['ref'].msgs[:5]:
        assert list(m.name) == ['seesaw_joint']
    assert all(m.header.frame_id == 'imu_link' for m in got['imu'].msgs)
    for key in ('truth', 'imu', 'ref'):
        t = [stamp_s(m) for m in got[key].msgs]
        assert all(b > a for a, b in zip(t, t[1:])), key
        # simulation-time stamps: exactly k / output_rate (integer ns arithmetic)
        assert all(abs(ti - (k + 1) / 100.0) < 1e-9 for k, ti in enumerate(t)), key
    clocks = [c.clock.sec + 1e-9 * c.clock.nanosec for c in got['clock'].msgs]
    assert clocks and clocks[-1] == pytest.approx(5.0, abs=1e-9)


@pytest.mark.parametrize('output_rate,clock_rate,every', [(1000.0, 100.0, 10), (500.0, 300.0, 2)])
def test_clock_at_most_clock_rate_and_with_the_last_output(
    ros, executor, output_rate, clock_rate, every
):
    sim, got = _run(
        executor, ros, 0.5, real_time_factor=20.0, output_rate=output_rate, clock_rate=clock_rate
    )
    n = round(0.5 * output_rate)
    assert len(got['imu']) == n
    clocks = [
        round((c.clock.sec + 1e-9 * c.clock.nanosec) * output_rate) for c in got['clock'].msgs
    ]
    want = sorted({k + 1 for k in range(0, n, every)} | {n})  # output k is stamped (k + 1) / rate
    assert clocks == want
    final = {}
    for arr in got['diag'].msgs:
        for st in arr.status:
            final.update({kv.key: kv.value for kv in st.values})
    assert int(final['published./clock']) == len(want) == sim.clock_sent
    assert int(final['published./balancin/ground_truth/imu']) == n


def test_real_time_factor_one_never_runs_ahead_of_wall_time(ros, executor):
    """real_time_factor 1 paces simulated time by the wall clock: 5 s of it cannot arrive
    in less than 5 s (minus one 10 ms tick).  A loaded machine may make it slower, which
    is a speed figure for bench/, not a correctness claim."""
    sim, got = _run(executor, ros, 5.0, real_time_factor=1.0)
    assert len(got['truth']) == 500
    # measured at the publisher (from its wall-clock origin): load can only delay
    assert time.monotonic() - sim.wall_origin >= 5.0 - 0.02


def test_wall_origin_in_diagnostics_matches_the_pacing(ros, executor):
    """``wall_origin_monotonic_s`` (for latency probes in other processes): sample t is due
    at origin + t / rtf and leaves at most one output period before that, so no receipt
    may precede origin + t / rtf - 1 / (rate rtf); load can only delay receipts.  The
    origin itself lies after the node was created (same CLOCK_MONOTONIC)."""
    rtf, rate = 2.0, 100.0
    before = time.monotonic()
    sim, got = _run(executor, ros, 2.0, real_time_factor=rtf)
    values = [
        {kv.key: kv.value for kv in st.values}
        for arr in got['diag'].msgs
        for st in arr.status
        if st.name.endswith(': simulator')
    ]
    origins = {v['wall_origin_monotonic_s'] for v in values if 'wall_origin_monotonic_s' in v}
    assert len(origins) == 1  # one pacing anchor for the whole run
    origin = float(origins.pop())
    assert before <= origin <= got['truth'].recv[0]
    for msg, recv in zip(got['truth'].msgs, got['truth'].recv):
        assert recv >= origin + stamp_s(msg) / rtf - 1.0 / (rate * rtf) - 1e-6


def test_perfect_imu_consistent_with_joint_state(ros, executor):
    """The IMU sample at t_k is the mean over (t_{k-1}, t_k] (simulation.py):
    gyro = delta-angle / T exactly; specific force = interval mean, which the
    end-point average of the instantaneous values gives to O(T^2)."""
    r, T = 0.3, 0.01
    sim, got = _run(
        executor,
        ros,
        3.0,
        real_time_factor=100.0,
        imu_offset=r,
        **{'reference.profile': 'sine', 'reference.frequency': 0.5},
    )
    truth, imus = got['truth'].msgs, got['imu'].msgs
    prev = truth[:-1]
    for js0, js, imu in zip(prev, truth[1:], imus[1:]):
        th0, w0 = js0.position[0], js0.velocity[0]
        th, w = js.position[0], js.velocity[0]
        f = imu.linear_acceleration
        assert imu.angular_velocity.x == pytest.approx((th - th0) / T, abs=1e-9)
        assert f.x == 0.0
        # centripetal term along the bar, gravity components
        mean_y = 0.5 * ((G * math.sin(th0) - r * w0 * w0) + (G * math.sin(th) - r * w * w))
        assert abs(f.y - mean_y) < 1e-3
        # tangential term: the interval-mean alpha is (w_k - w_{k-1}) / T
        mean_z = 0.5 * G * (math.cos(th0) + math.cos(th)) + r * (w - w0) / T
        assert abs(f.z - mean_z) < 1e-3
        q = imu.orientation
        assert q.x == pytest.approx(math.sin(th / 2), abs=1e-12)
        assert q.w == pytest.approx(math.cos(th / 2), abs=1e-12)
        assert q.y == q.z == 0.0
    # the rotors actually move the bar: the sine reference is tracked
    assert max(abs(m.position[0]) for m in truth) > math.radians(5)


def test_same_seed_same_ground_truth(ros, executor):
    runs = [
        _run(executor, ros, 1.0, real_time_factor=100.0, disturbance_std=0.05, seed=s)[1]
        for s in (7, 7, 8)
    ]
    pos = [[m.position[0] for m in g['truth'].msgs] for g in runs]
    assert pos[0] == pos[1]
    assert pos[0] != pos[2]


@pytest.mark.parametrize(
    'name,value,needle',
    [
        ('inertia', -0.1, "'inertia' must be (0, inf)"),
        ('output_rate', 0.0, "'output_rate' must be (0, 1e+06]"),
        ('reference.profile', 'nope', "'reference.profile' must be one of hold, step"),
        ('real_time_factor', -2.0, "'real_time_factor' must be [0, 1e+06]"),
        ('output_rate', 300.0, "'output_rate' must divide physics_rate"),
        ('thrust_max', 0.0, 'thrust_max'),
    ],
)
def test_bad_parameters_refused_at_startup(ros, name, value, needle):
    with pytest.raises(ParameterError) as exc:
        _sim(**{name: value})
    assert needle in str(exc.value)


@pytest.mark.parametrize(
    'rate,rtf,period',
    [(1000.0, 1.0, 1e-3), (100.0, 1.0, 1e-2), (100.0, 4.0, 2.5e-3), (100.0, 100.0, MIN_TICK),
     (100.0, 0.0, FREE_TICK)],
)  # fmt: skip
def test_the_timer_ticks_once_per_sample_down_to_min_tick(ros, rate, rtf, period):
    """Each sample leaves on its own tick, 1 / (rate rtf) wall s apart, down to MIN_TICK
    (unpaced: FREE_TICK); a new real_time_factor keeps one tick per sample."""
    node = _sim(output_rate=rate, real_time_factor=rtf)
    assert node.timer.timer_period_ns == round(period * 1e9)
    if 0.0 < rtf < 10.0:
        assert node.set_parameters([Parameter('real_time_factor', value=rtf / 2)])[0].successful
        assert node.timer.timer_period_ns == round(2 * period * 1e9)
    node.destroy_node()


def test_real_time_factor_zero_runs_unpaced(ros, executor):
    """0 = as fast as the CPU allows: 30 simulated s arrive in far less than 30 wall s."""
    sim, got = _run(executor, ros, 30.0, real_time_factor=0.0)
    recv = got['truth'].recv
    assert len(recv) == 3000
    # paced at 1x this would span 30 s; unpaced it is CPU-bound (a few s even under load)
    assert recv[-1] - recv[0] < 15.0


def test_integer_accepted_for_double_parameter(ros):
    node = _sim(output_rate=200, real_time_factor=2)
    assert node.params['output_rate'] == 200.0 and isinstance(node.params['output_rate'], float)
    node.destroy_node()


def test_runtime_set_parameters_over_the_service(ros, executor):
    from rclpy.parameter_client import AsyncParameterClient

    sim = _sim(real_time_factor=1.0)
    client_node = ros.create_node('param_client')
    executor.add_node(sim)
    executor.add_node(client_node)
    client = AsyncParameterClient(client_node, 'balancin_sim')
    assert spin_until(executor, lambda: client.services_are_ready(), 10.0)

    def call(params):
        fut = client.set_parameters(params)
        assert spin_until(executor, fut.done, 10.0)
        return fut.result().results

    # refused by the descriptor range (rclpy's words) or by our check (ours):
    # either way the reason names the parameter and its range
    for value in (-1.0, -1, 2e6):
        bad = call([Parameter('real_time_factor', value=value)])
        assert not bad[0].successful, value
        assert 'real_time_factor' in bad[0].reason and (
            '[0, 1e+06]' in bad[0].reason
            or ('Min: 0.0' in bad[0].reason and 'Max: 1000000.0' in bad[0].reason)
        ), bad[0].reason
    assert sim.params['real_time_factor'] == 1.0
    ro = call([Parameter('inertia', value=0.2)])
    assert not ro[0].successful and 'read-only' in ro[0].reason
    ok = call([Parameter('kp', value=10.0), Parameter('reference.profile', value='hold')])
    assert all(r.successful for r in ok)
    assert sim.sim.controller.gains.kp == 10.0
    unknown = call([Parameter('reference.profile', value='zigzag')])
    assert not unknown[0].successful and 'zigzag' in unknown[0].reason
    assert sim.params['reference.profile'] == 'hold'  # refused change lost nothing
    for n in (sim, client_node):
        executor.remove_node(n)
        n.destroy_node()


def test_guarded_callback_failure_ends_the_node(ros, executor):
    sim = _sim(real_time_factor=100.0)

    def boom():
        raise RuntimeError('injected failure')

    sim.sim.advance_to_next_output = boom
    executor.add_node(sim)
    t0 = time.monotonic()
    assert spin_until(executor, sim.done.done, 5.0)
    assert sim.done.result() == 1 and time.monotonic() - t0 < 5.0
    executor.remove_node(sim)
    sim.destroy_node()


def test_shipped_params_file_matches_the_declared_defaults(ros):
    """config/sim.yaml documents the defaults: it must not drift from the Spec table."""
    import pathlib

    import yaml

    from balancin_sim.node import SPECS

    path = pathlib.Path(__file__).resolve().parents[1] / 'config' / 'sim.yaml'
    doc = yaml.safe_load(path.read_text())['/**/balancin_sim']['ros__parameters']

    def lookup(name):
        node = doc
        for part in name.split('.'):
            node = node[part]
        return node

    for spec in SPECS:
        assert lookup(spec.name) == spec.default, spec.name
