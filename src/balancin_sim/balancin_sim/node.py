"""ROS 2 node of the seesaw simulator: parameters, timer and publishers only.

Publishes under relative names (``-r __ns:=/x`` namespaces them), stamped with the
simulation time (docs/interfaces.md): ``balancin/ground_truth`` (JointState
``seesaw_joint``: theta [rad], omega [rad/s], effort = rotor torque [N m]),
``balancin/ground_truth/imu`` (Imu, frame ``imu_link``: a perfect IMU at
``imu_offset`` along the bar, covariances zero), ``balancin/reference`` (JointState,
position = setpoint) and ``/clock`` when ``publish_clock`` is true, at most
``clock_rate`` times per simulated second (and with the last output).

Timing: a wall timer ticks once per output sample (every ``1 / (output_rate x
real_time_factor)`` s, at least ``MIN_TICK``), so each sample leaves on its own stamp;
a tick publishes every sample due by then (several only if the process was late).
Publishing never blocks: a subscriber that cannot keep up loses the oldest samples
beyond the QoS depth; the simulation never waits for subscribers (but in
``lockstep``).  When the CPU cannot reach ``real_time_factor`` the simulation runs as
fast as it can, every sample still published in order.
"""

from __future__ import annotations

import math
import time
from typing import NoReturn

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.clock import Clock as RosClock
from rclpy.clock import ClockType
from rclpy.duration import Duration
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import Imu, JointState

from balancin_common import graph
from balancin_common.lockstep import LockstepGate
from balancin_common.params import ParameterError, ParameterTable, Spec
from balancin_common.readiness import ReadyWaiter, format_readers, parse_readers, wanted_outputs
from balancin_common.runtime import CLOCK_QOS, EXIT_OK, SENSOR_QOS, GraphNode, run_node
from balancin_common.serialized import STAMP, CdrTemplate, fields_of
from balancin_common.stamps import split_seconds
from balancin_sim import reference as refmod
from balancin_sim.config import PID_KEYS, cross_check, pid_gains, reference_profile, seesaw_params
from balancin_sim.controller import ANTI_WINDUP_MODES, PidGains
from balancin_sim.seesaw import SeesawParams
from balancin_sim.simulation import Simulation

JOINT = graph.JOINT
MIN_TICK = 0.001  # s: shortest paced timer period (each sample alone up to 1 kHz wall)
FREE_TICK = 0.002  # s: the timer period when unpaced (real_time_factor 0)
MAX_BURST = 500  # samples per tick at most, so parameter and stop requests stay served
_PID = PidGains()  # the core's tuned defaults (docs/model.md)
END_ACK_TIMEOUT = 2.0  # wall s the simulator waits at the end for its readers' acks, in all
_PLANT = SeesawParams()

_RO = dict(read_only=True)
_POS_RO = dict(low=0.0, low_open=True, read_only=True)  # > 0, fixed once the node runs
_ANGLE = (-math.pi, math.pi)  # rad

# one line a parameter: Spec(name, default, description, unit, low, high, ...)
# fmt: off
SPECS = [
    # physics: fixed once the node runs
    Spec('inertia', _PLANT.inertia, 'moment of inertia J about the pivot', 'kg m^2', **_POS_RO),
    Spec('arm_length', _PLANT.arm_length, 'pivot to rotor distance l', 'm', **_POS_RO),
    Spec('motor_time_constant', _PLANT.motor_time_constant, 'first-order rotor thrust lag (0 = instant)', 's', 0.0, **_RO),
    Spec('thrust_min', _PLANT.thrust_min, 'lowest thrust per rotor', 'N', 0.0, **_RO),
    Spec('thrust_max', _PLANT.thrust_max, 'highest thrust per rotor (> thrust_min)', 'N', **_POS_RO),
    Spec('damping', _PLANT.damping, 'viscous pivot friction b', 'N m s/rad', 0.0, **_RO),
    Spec('pendulum_mgd', 0.0, 'm g d of the centre-of-mass offset (> 0 below the pivot)', 'N m', **_RO),
    Spec('disturbance_std', 0.0, 'white disturbance torque per physics step, std', 'N m', 0.0, **_RO),
    Spec('physics_rate', _PLANT.physics_rate, 'fixed integration rate', 'Hz', high=1e6, **_POS_RO),
    Spec('gravity', _PLANT.g, 'gravitational acceleration', 'm/s^2', 0.0, 100.0, **_RO),
    Spec('seed', 0, 'seed of every random draw of the simulator', '', 0, 2**31 - 1, **_RO),
    Spec('theta0', 0.0, 'initial angle', 'rad', *_ANGLE, **_RO),
    # outputs
    Spec('output_rate', 100.0, 'publication rate (must divide physics_rate)', 'Hz', high=1e6, **_POS_RO),
    Spec('imu_offset', 0.0, 'IMU mount distance from the pivot along +y (the bar)', 'm', -10.0, 10.0, **_RO),
    Spec('frame_id', graph.IMU_FRAME, 'frame of the perfect IMU', **_RO),
    Spec('publish_clock', True, 'publish /clock with the simulation time', **_RO),
    Spec('clock_rate', 100.0, 'most /clock messages per simulated second: with every k-th output, '
         'k = ceil(output_rate / clock_rate), and with the last one', 'Hz', high=1e6, **_POS_RO),
    Spec('real_time_factor', 1.0, 'simulated seconds per wall second (0 = as fast as the CPU allows: no wall-clock pacing)',
         '', 0.0, 1e6),
    Spec('duration', 0.0, 'simulated seconds to run, then exit 0 (0 = until stopped)', 's', 0.0, **_RO),
    Spec('wait_for_subscribers', 0, 'start the clock once the ground-truth topics have this many readers', '', 0, 1000, **_RO),
    Spec('wait_for_readers', '', 'matched readers each output needs before the clock starts, "topic:count,..."', **_RO),
    Spec('wait_for_nodes', '', f'comma list of node names that must report on {graph.READY.name} before the clock starts', **_RO),
    Spec('lockstep', False, 'publish sample k only once every node in wait_for_nodes took sample k - lockstep_window', **_RO),
    Spec('lockstep_skip', '', 'comma list of nodes in wait_for_nodes that lockstep does not wait for (viewers)', **_RO),
    Spec('lockstep_window', 200, 'samples the simulator may run ahead of its slowest consumer', '', 1, 999, **_RO),
    Spec('lockstep_timeout', 5.0, 'wall seconds a consumer short of the count may stall, then lockstep drops it', 's', **_POS_RO),
    Spec('start_timeout', 10.0, 'wall seconds to wait for those subscribers, readers and nodes', 's', 0.0, **_RO),
    Spec('start_delay', 0.5, 'wall seconds more once they are there (the graph matches meanwhile)', 's', 0.0, 60.0, **_RO),
    # controller: live tunable
    Spec('kp', _PID.kp, 'PID proportional gain', 'N m/rad', 0.0),
    Spec('ki', _PID.ki, 'PID integral gain', 'N m/(rad s)', 0.0),
    Spec('kd', _PID.kd, 'PID derivative gain (on the measurement)', 'N m s/rad', 0.0),
    Spec('derivative_filter', _PID.derivative_filter, 'derivative low-pass time constant', 's', 0.0),
    Spec('anti_windup', _PID.anti_windup, 'integrator anti-windup scheme', choices=ANTI_WINDUP_MODES),
    Spec('base_thrust', -1.0, 'thrust per rotor at zero command (-1 = mid range)', 'N', -1.0),
    # reference profile: live
    Spec('reference.profile', 'square', 'setpoint profile', choices=tuple(refmod.PROFILES)),
    Spec('reference.amplitude', math.radians(10.0), 'square/sine/chirp amplitude', 'rad', *_ANGLE),
    Spec('reference.offset', 0.0, 'square/sine/chirp offset', 'rad', *_ANGLE),
    Spec('reference.period', 8.0, 'square wave period', 's', 0.0, low_open=True),
    Spec('reference.frequency', 0.2, 'sine frequency', 'Hz', 0.0),
    Spec('reference.value', 0.0, 'hold setpoint', 'rad', *_ANGLE),
    Spec('reference.t0', 1.0, 'step time', 's', 0.0),
    Spec('reference.before', 0.0, 'step: setpoint before t0', 'rad', *_ANGLE),
    Spec('reference.after', math.radians(10.0), 'step: setpoint after t0', 'rad', *_ANGLE),
    Spec('reference.f0', 0.1, 'chirp start frequency', 'Hz', 0.0),
    Spec('reference.f1', 2.0, 'chirp end frequency', 'Hz', 0.0),
    Spec('reference.sweep_duration', 20.0, 'chirp sweep duration', 's', 0.0, low_open=True),
    Spec('reference.chirp_after', 'repeat', 'chirp after the sweep', choices=('repeat', 'hold')),
    Spec('reference.times', [0.0], 'sequence: switch times (increasing)', 's', 0.0, kind='float_list'),
    Spec('reference.values', [0.0], 'sequence: setpoints', 'rad', *_ANGLE, kind='float_list'),
]
# fmt: on


class SimulatorNode(GraphNode):
    """Seesaw ground-truth publisher (see the module docstring)."""

    def __init__(self, **kwargs):
        super().__init__(graph.SIM_NODE, **kwargs)
        self.params = ParameterTable(self, SPECS, cross_check, self._on_change)
        v = self.params.values
        outputs = {k: v[k] for k in ('imu_offset', 'output_rate', 'theta0')}
        self.sim = Simulation(seesaw_params(v), pid_gains(v), reference_profile(v), **outputs)
        pub = lambda kind, topic, qos=SENSOR_QOS: self.create_publisher(kind, topic.name, qos)
        self.pub_truth = pub(JointState, graph.GROUND_TRUTH)
        self.pub_imu = pub(Imu, graph.GROUND_TRUTH_IMU)
        self.pub_ref = pub(JointState, graph.REFERENCE)
        self.pub_clock = pub(Clock, graph.CLOCK, CLOCK_QOS) if v['publish_clock'] else None
        #: every writer of the sample stream (the three outputs and /clock when published)
        self._writers = [
            p for p in (self.pub_truth, self.pub_imu, self.pub_ref, self.pub_clock) if p
        ]
        self._cdr = message_templates(v['frame_id'])
        self._clock_every = max(1, math.ceil(v['output_rate'] / v['clock_rate'] - 1e-9))
        self.clock_sent = self.published = 0
        self._n_end = math.inf if v['duration'] <= 0 else round(v['duration'] * v['output_rate'])
        self._wall0, self._sim0 = None, 0.0
        self._created = time.monotonic()
        self._start_conditions(v)
        self._tick = self._tick_period(v)
        self.timer = self.create_timer(self._tick, self.guarded(self._on_tick))
        self.pub_diag = pub(DiagnosticArray, graph.DIAGNOSTICS, 10)
        # wall (steady) clock: reports keep coming whatever the simulated time does
        wall = RosClock(clock_type=ClockType.STEADY_TIME)
        self.diag_timer = self.create_timer(1.0, self.guarded(self.publish_diagnostics), clock=wall)
        self.get_logger().info(
            f'seesaw: J={v["inertia"]:g} kg m^2, output {v["output_rate"]:g} Hz, '
            f'physics {v["physics_rate"]:g} Hz, real_time_factor {v["real_time_factor"]:g}, '
            f'reference {v["reference.profile"]}, duration '
            f'{"unbounded" if v["duration"] <= 0 else str(v["duration"]) + " s"}'
        )

    def _start_conditions(self, v: dict) -> None:
        """What the clock waits for (subscribers, matched readers, ready nodes) and the
        lockstep gate."""
        try:
            wanted = parse_readers(v['wait_for_readers'])
            if self.pub_clock is None:  # publish_clock false: nobody can wait for /clock
                clock = self.resolve_topic_name(graph.CLOCK.name)
                wanted = [(t, n) for t, n in wanted if self.resolve_topic_name(t) != clock]
            self._wanted = wanted_outputs(self, self._writers, format_readers(wanted))
        except ValueError as exc:
            raise ParameterError(str(exc)) from None
        nodes = [n.strip() for n in v['wait_for_nodes'].split(',') if n.strip()]
        self._waiter = ReadyWaiter(self, nodes)
        self.gate = None
        if v['lockstep']:
            on_ack = self.guarded(self._on_ack)
            window, timeout = v['lockstep_window'], v['lockstep_timeout']
            skip = {n.strip() for n in v['lockstep_skip'].split(',')}
            consumers = [n for n in nodes if n not in skip]
            self.gate = LockstepGate(self, consumers, window, timeout, on_ack=on_ack)
        gated = v['wait_for_subscribers'] > 0 or self._wanted or nodes
        self._start_at = None if gated else self._created

    # -- parameters ---------------------------------------------------------
    def _on_change(self, names: set) -> None:
        v = self.params.values
        if names & set(PID_KEYS):
            self.sim.set_gains(pid_gains(v))
        if any(n.startswith('reference.') for n in names):
            self.sim.set_reference(reference_profile(v))
        if 'real_time_factor' in names:
            # re-anchor so the new factor applies from now on, still a tick per sample
            self._wall0, self._sim0 = None, self.published / v['output_rate']
            self._tick = self._tick_period(v)
            self.timer.timer_period_ns = round(self._tick * 1e9)

    # -- timing -------------------------------------------------------------
    @staticmethod
    def _tick_period(v: dict) -> float:
        """Wall period of the timer [s]: one output sample, at least MIN_TICK."""
        rtf = v['real_time_factor']  # 0: as fast as possible
        return FREE_TICK if rtf == 0.0 else max(1.0 / (v['output_rate'] * rtf), MIN_TICK)

    def _due(self) -> float:
        """Number of output samples that should have been published by now."""
        rtf = self.params['real_time_factor']
        now = time.monotonic()
        if self._wall0 is None:  # the clock starts now
            self._wall0 = now - self._tick
        if rtf == 0.0:
            return math.inf
        return (self._sim0 + rtf * (now - self._wall0)) * self.params['output_rate']

    @property
    def wall_origin(self) -> float | None:
        """Monotonic wall time [s] of simulated time 0 at the current pacing (None
        before the start)."""
        return self._wall0

    def _on_ack(self) -> None:
        """Lockstep: a consumer moved on; publish what the window now allows."""
        if self._wall0 is not None:
            self._on_tick()

    def missing(self) -> list[str]:
        """What the start still waits for, in words (empty = start)."""
        want, out = self.params['wait_for_subscribers'], []
        # matched DDS readers (not the graph cache, which runs ahead of matching)
        n = max(self.pub_imu.get_subscription_count(), self.pub_truth.get_subscription_count())
        if n < want:
            out.append(f'{want} subscribers on {self.pub_imu.topic_name} (have {n})')
        for p, k in self._wanted:
            if (have := p.get_subscription_count()) < k:
                out.append(f'{p.topic_name}: {have} of {k} readers')
        out += [f'{name} to report ready' for name in self._waiter.missing()]
        return out

    def _ready(self) -> bool:
        """True once the wanted subscribers are there (or the wait timed out)."""
        now = time.monotonic()
        if self._start_at is None:
            v = self.params.values
            missing = self.missing()
            if not missing:
                self._start_at = now + v['start_delay']
            elif now - self._created > v['start_timeout']:
                self.get_logger().warning(
                    f'after {v["start_timeout"]:g} s still waiting for {"; ".join(missing)}: '
                    'starting anyway (the first samples may be lost)'
                )
                self._start_at = now
        return self._start_at is not None and now >= self._start_at

    def _on_tick(self) -> None:
        if self._wall0 is None:
            if not self._ready():
                return
            if self.gate is not None:
                self.gate.start()
        due = min(self._due(), self._n_end, self.published + MAX_BURST)
        if self.gate is not None:
            due = min(due, self.gate.allowed(self.published))
        while self.published < due:
            self._publish(self.sim.advance_to_next_output())
            self.published += 1
        if self.published >= self._n_end and not self.done.done():
            if self.gate is not None and self.gate.slowest(self.published) < self._n_end:
                return  # lockstep: exit once every consumer took the last sample or was dropped
            self.get_logger().info(f'duration reached: {self.published} samples published')
            self.timer.cancel()
            self._wait_for_acks()
            self.publish_diagnostics()  # the final count, for recorders and the report
            self.finish(EXIT_OK)

    def _wait_for_acks(self) -> None:
        """Wait until every reliable reader acknowledged the last samples, at most
        END_ACK_TIMEOUT wall seconds in all (one deadline shared by the writers).

        The last samples may still be in flight or under repair: a writer that exits
        now takes them with it."""
        end = time.monotonic() + END_ACK_TIMEOUT
        left = lambda: Duration(seconds=max(0.0, end - time.monotonic()))
        late = [p.topic_name for p in self._writers if not p.wait_for_all_acked(left())]
        if late:
            self.get_logger().warning(
                f'{", ".join(late)}: not every reliable reader acknowledged the last '
                f'samples within {END_ACK_TIMEOUT:g} s'
            )

    # -- diagnostics ---------------------------------------------------------
    def publish_diagnostics(self) -> None:
        """Samples published so far (each one message on every output topic), the pacing."""
        v = self.params.values
        n, rtf = self.published, v['real_time_factor']
        started = self._wall0 is not None
        st = DiagnosticStatus(name=f'{self.get_name()}: simulator', hardware_id='seesaw')
        st.level = DiagnosticStatus.OK
        st.message = f'{n} samples published' if started else 'waiting for subscribers'
        pairs = [('published', n), ('sim_time_s', f'{n / v["output_rate"]:.6f}')]
        pairs += [('output_rate_hz', v['output_rate']), ('real_time_factor', rtf)]
        if started and rtf > 0.0:
            # CLOCK_MONOTONIC [s] at which simulation time 0 falls under the current
            # pacing: sample t is due at this + t / rtf (latency probes compare with it)
            pairs.append(('wall_origin_monotonic_s', f'{self._wall0 - self._sim0 / rtf:.9f}'))
        pairs += [
            (f'published.{p.topic_name}', n) for p in (self.pub_truth, self.pub_imu, self.pub_ref)
        ]
        if self.pub_clock is not None:
            pairs.append((f'published.{self.pub_clock.topic_name}', self.clock_sent))
        if self.gate is not None:  # consumers left behind (lockstep.py)
            pairs.append(('lockstep_dropped', ','.join(self.gate.dropped)))
        st.values = [KeyValue(key=k, value=str(x)) for k, x in pairs]
        arr = DiagnosticArray(status=[st])
        arr.header.stamp = self.get_clock().now().to_msg()
        self.send_diagnostics(arr)

    # -- messages -----------------------------------------------------------
    def _publish(self, s) -> None:
        sec, nsec = split_seconds(s.t)
        truth, imu, ref, clock = self._cdr
        # the perfect IMU's covariances stay all zero: every field known exactly
        n = self.published  # this output's index
        if self.pub_clock is not None and (n % self._clock_every == 0 or n + 1 >= self._n_end):
            self.pub_clock.publish(clock.pack(sec, nsec))
            self.clock_sent += 1
        self.pub_truth.publish(truth.pack(sec, nsec, s.theta, s.omega, s.effort))
        q, w, f = s.imu_quaternion, s.imu_gyro, s.imu_specific_force
        self.pub_imu.publish(imu.pack(sec, nsec, *map(float, q), *map(float, w), *map(float, f)))
        self.pub_ref.publish(ref.pack(sec, nsec, s.reference))


def message_templates(frame_id: str) -> tuple:
    """CdrTemplates (serialized.py) of the truth JointState, the perfect IMU,
    the reference JointState and /clock: only stamps and numbers change."""
    truth = JointState(name=[JOINT], position=[0.0], velocity=[0.0], effort=[0.0])
    imu = Imu()
    imu.header.frame_id = frame_id
    imu_fields = fields_of('orientation', ('x', 'y', 'z', 'w')) + fields_of('angular_velocity')
    return (
        CdrTemplate(truth, STAMP + ('position', 'velocity', 'effort')),
        CdrTemplate(imu, STAMP + imu_fields + fields_of('linear_acceleration')),
        CdrTemplate(JointState(name=[JOINT], position=[0.0]), STAMP + ('position',)),
        CdrTemplate(Clock(), ('clock.sec', 'clock.nanosec')),
    )


def main(args=None) -> NoReturn:
    """Console script ``balancin_sim_node``."""
    run_node(SimulatorNode, args)


if __name__ == '__main__':
    main()
