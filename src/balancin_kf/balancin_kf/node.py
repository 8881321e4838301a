"""ROS 2 node of the tilt filter: parameters, one subscription, four publishers.

Thin wiring around :class:`balancin_kf.estimator.TiltEstimator`, which does all
filtering, sample checks and resets.  Topics, fields and parameters:
docs/kalman-filter.md ("Tilt filter node") and docs/interfaces.md.  Names are
relative (``-r __ns:=/x``; the launcher runs a kind beside the main filter as
node ``balancin_<kind>`` with outputs under ``<kind>/``), but ``/diagnostics``.

Subscribes ``imu/data_raw`` (sensor_msgs/Imu, read in place from the bytes; bytes
that do not deserialise count as ``malformed``).  Publishes, with the *input*
stamp: ``imu/data`` (orientation theta_hat about x, orientation_covariance
diag(P_thth, 1e6, 1e6), rate x minus b_hat with P_bb added to its variance, the
rest passed through), ``balancin/estimate`` (JointState: theta_hat, omega_hat),
``imu/gyro_bias`` (x = b_hat), ``imu/accel_bias`` (y, z, only a kind with
Kind.accel_bias) and ``/diagnostics`` at 1 Hz (wall).  Bad input is counted by
reason and never gives a non-finite output; input samples missing from the
stamps count as ``input_missing``: the node's InputMonitor (balancin_common/stamps.py)
is the estimator's time line; the figures come from diagnostics.py.
"""

from __future__ import annotations

import math
from typing import NoReturn

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import Vector3Stamped
from rclpy.clock import Clock, ClockType
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import Imu, JointState

from balancin_common import graph
from balancin_common.constants import STANDARD_GRAVITY
from balancin_common.lockstep import ACK_SPEC, LockstepAcker
from balancin_common.params import ParameterError, ParameterTable, Spec
from balancin_common.readiness import READY_SPECS, ReadyReporter, wanted_outputs
from balancin_common.runtime import INPUT_QOS, SENSOR_QOS, GraphNode, run_node
from balancin_common.serialized import STAMP, CdrReader, CdrTemplate, TemplateCache, fields_of
from balancin_common.stamps import InputMonitor, to_ns
from balancin_imu.catalog import as_axes, profile_names
from balancin_kf.config import UNSET, build_estimator, cross_check
from balancin_kf.diagnostics import FilterReport
from balancin_kf.estimator import SATURATION_FRACTION, Rejection
from balancin_kf.kinds import KINDS

JOINT = graph.JOINT
#: orientation variance of the axes the filter does not estimate (pitch, yaw) [rad^2]
UNOBSERVED_VARIANCE = 1.0e6
#: input samples refused by the node itself, before the estimator
NODE_REASONS = ('malformed', 'nonfinite')
DIAG_PERIOD = 1.0  # s, steady clock
STALE_CHECK = 0.1  # s, steady clock

_RATE = fields_of('angular_velocity') + ('angular_velocity_covariance',)
_ACCEL = fields_of('linear_acceleration') + ('linear_acceleration_covariance',)
#: what the node reads of each imu/data_raw message, in this order: the raw bytes
#: are taken and only these numbers unpacked (serialized.CdrReader), cheaper than
#: rclpy building the Python message (docs/performance.md)
INPUT_FIELDS = STAMP + _RATE + _ACCEL
#: every numeric field of sensor_msgs/Imu, in serialised order
IMU_NUMBERS = (
    STAMP + fields_of('orientation', 'xyzw') + ('orientation_covariance',) + _RATE + _ACCEL
)

_PROFILES = tuple(profile_names())

#: an optional override: -1 = not set (take the profile's or the estimator's value)
_OVERRIDE = dict(low=0.0, sentinel=UNSET)
_POSITIVE = dict(low=0.0, low_open=True)
_KIND_DOC = 'filter kind: ' + '; '.join(f'{k.name} = {k.summary}' for k in KINDS.values())

# one line a parameter: Spec(name, default, description, unit, low, high, ...)
# fmt: off
SPECS = [
    Spec('filter_type', 'bias_kalman', _KIND_DOC, choices=tuple(KINDS), read_only=True),
    Spec('imu_output', 'mean', 'input sample convention: interval mean (integrating IMU, the simulator) or instantaneous',
         choices=('mean', 'instantaneous')),
    Spec('imu_offset', 0.0, 'IMU distance from the pivot along the bar; the lever-arm terms are removed', 'm', -100.0, 100.0),
    Spec('profile', '3dm_gx1', 'IMU catalog profile giving the default noise (balancin_imu.catalog)',
         choices=_PROFILES, read_only=True),
    Spec('rate', 100.0, 'nominal IMU rate the per-sample defaults are computed for', 'Hz', high=1e6, **_POSITIVE),
    Spec('sigma_v', UNSET, 'gyro white-noise density override (-1 = from profile)', 'rad/s/sqrt(Hz)', **_OVERRIDE),
    Spec('sigma_u', UNSET, 'gyro bias random-walk density override (-1 = from profile)', 'rad/s^2/sqrt(Hz)', **_OVERRIDE),
    Spec('sigma_a', UNSET, 'per-sample accelerometer noise std override on y, z (-1 = from profile)', 'm/s^2',
         low_open=True, **_OVERRIDE),
    Spec('measurement', 'atan2', 'accelerometer tilt measurement', choices=('atan2', 'asin')),
    Spec('q_form', 'exact', 'Kalman process-noise discretisation', choices=('exact', 'first_order')),
    Spec('max_gap', 0.25, 'largest stamp step accepted before the gap policy', 's', high=1e6, **_POSITIVE),
    Spec('gap_policy', 'predict', 'after a gap > max_gap: predict across it or re-initialise', choices=('predict', 'reset')),
    Spec('bias0', 0.0, 'initial gyro bias (complementary: the fixed bias removed)', 'rad/s', -10.0, 10.0),
    Spec('P0_theta', UNSET, 'initial tilt STD (-1 = std of the first accelerometer tilt)', 'rad', low_open=True, **_OVERRIDE),
    Spec('P0_bias', UNSET, 'initial gyro-bias STD (-1 = the profile turn-on spread, else 1 deg/s)', 'rad/s',
         low_open=True, **_OVERRIDE),
    Spec('gravity', STANDARD_GRAVITY, 'gravity magnitude (asin, complementary level std)', 'm/s^2', high=100.0, **_POSITIVE),
    Spec('stale_after', 0.5, 'wall seconds without input after which /diagnostics reports stale input at once '
         '(checked every 0.1 s; cleared when input returns)', 's', high=60.0, **_POSITIVE),
    # each kind's own options, "<kind>.<option>" (kinds.py)
    *(Spec(f'{k.name}.{o.name}', o.default, o.description, o.unit, o.low, o.high)
      for k in KINDS.values() for o in k.options),
    *READY_SPECS,
    ACK_SPEC,
]
# fmt: on


def quaternion_x(theta: float) -> tuple[float, float, float, float]:
    """(x, y, z, w) of a rotation by theta [rad] about x."""
    h = 0.5 * theta
    return math.sin(h), 0.0, 0.0, math.cos(h)


def output_templates(frame_id: str) -> tuple:
    """CdrTemplates of /imu/data (every number patched) and of the bias
    Vector3Stamped topics, both stamped in ``frame_id``."""
    imu, vec = Imu(), Vector3Stamped()
    imu.header.frame_id = vec.header.frame_id = frame_id
    return CdrTemplate(imu, IMU_NUMBERS), CdrTemplate(vec, STAMP + fields_of('vector'))


class KalmanFilterNode(GraphNode):
    """Tilt filter node (see the module docstring)."""

    def __init__(self, name: str = graph.KF_NODE, **kwargs):
        super().__init__(name, **kwargs)
        self.params = ParameterTable(self, SPECS, cross_check, self._on_change)
        v = self.params.values
        # the input: time line (the estimator's), missing samples, rejects, staleness
        self.monitor = InputMonitor(v['max_gap'], reasons=NODE_REASONS)
        self._build()
        self.saturated_gyro = self.published = 0
        self.report = FilterReport(self.est.spec.nis_dof, self.counts())
        self._advertise()
        # every sample missing from the input's stamps is counted (input_missing); no
        # MESSAGE_LOST event handler: rmw_fastrtps 8.4 deadlocks on it (runtime.INPUT_QOS)
        self._reader = CdrReader(Imu, INPUT_FIELDS)
        self.sub = self.create_subscription(
            Imu, graph.IMU_RAW.name, self.guarded(self.take), INPUT_QOS, raw=True
        )
        # /clock going backwards (a looping bag, a restarted simulator) confirms a time
        # jump at once; a stray input stamp alone does not (estimator.py)
        self._last_clock_ns = None
        clock_qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT)
        on_clock = self.guarded(self._on_clock)
        self.clock_sub = self.create_subscription(ClockMsg, graph.CLOCK.name, on_clock, clock_qos)
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        timer = lambda period, fn: self.create_timer(period, self.guarded(fn), clock=steady)
        self.diag_timer = timer(DIAG_PERIOD, self.publish_diagnostics)
        self.stale_timer = timer(STALE_CHECK, self._check_stale)
        try:
            outputs = wanted_outputs(self, self.outputs, v['wait_for_readers'])
        except ValueError as exc:
            raise ParameterError(str(exc)) from None
        self.ready = ReadyReporter(self, [self.sub], outputs) if v['report_ready'] else None
        self.acker = LockstepAcker(self) if v['lockstep'] else None
        self.get_logger().info(
            f'{v["filter_type"]} filter, profile {v["profile"]}: sigma_v={self.noise.sigma_v:.3g} '
            f'rad/s/sqrt(Hz), sigma_u={self.noise.sigma_u:.3g} rad/s^2/sqrt(Hz), '
            f'sigma_a={self.noise.sigma_a:.3g} m/s^2 at {v["rate"]:g} Hz'
        )

    def _advertise(self) -> None:
        """The output publishers and their CDR templates."""
        pub = lambda kind, topic: self.create_publisher(kind, topic.name, SENSOR_QOS)
        self.pub_imu, self.pub_est = pub(Imu, graph.IMU_FILTERED), pub(JointState, graph.ESTIMATE)
        self.pub_bias = pub(Vector3Stamped, graph.GYRO_BIAS)
        self.outputs = [self.pub_imu, self.pub_est, self.pub_bias]
        # imu/accel_bias is advertised only by a kind that estimates the biases
        self.pub_abias = pub(Vector3Stamped, graph.ACCEL_BIAS) if self.est.spec.accel_bias else None
        self.outputs += [self.pub_abias] if self.pub_abias is not None else []
        self._cdr = TemplateCache(output_templates)  # frame_id -> (Imu, Vector3Stamped)
        self._est_cdr = CdrTemplate(
            JointState(name=[JOINT], position=[0.0], velocity=[0.0]),
            STAMP + ('position', 'velocity'),
        )
        self.pub_diag = self.create_publisher(DiagnosticArray, graph.DIAGNOSTICS.name, 10)

    # -- configuration ------------------------------------------------------
    def _build(self) -> None:
        old = getattr(self, 'est', None)
        self.monitor.set_rate(self.params['rate'])  # input samples missing at 1/rate
        self.est, self.noise, profile = build_estimator(self.params.values, self.monitor)
        if old is not None:  # counters survive a reconfiguration
            self.est.counters.update(old.counters)
        self.gyro_range = float(as_axes(profile.gyro.range)[0]) * SATURATION_FRACTION
        arange = as_axes(profile.accel.range)
        self.accel_range_y = float(arange[1]) * SATURATION_FRACTION
        self.accel_range_z = float(arange[2]) * SATURATION_FRACTION
        # angular-rate variance of one sample when the input gives none [rad^2/s^2]
        self.model_rate_var = self.noise.sigma_v**2 * self.params['rate']

    def _on_change(self, names: set) -> None:
        # Every accepted change rebuilds the estimator: the filter restarts on
        # the next sample (initialised from its accelerometer tilt).
        self._build()
        self.get_logger().info(f'parameters {sorted(names)} changed: filter restarted')

    # -- data path ----------------------------------------------------------
    def take(self, data: bytes) -> None:
        """One serialised input sample, accepted or not; lockstep hears that it was taken."""
        missing = self.monitor.missing
        self._on_imu(data)
        self.warn_missing(self.monitor, missing, graph.IMU_RAW.name)
        if self.acker is not None:
            self.acker.taken(self.monitor.received)

    def _on_clock(self, msg: ClockMsg) -> None:
        t_ns = to_ns(msg.clock)
        last, self._last_clock_ns = self._last_clock_ns, t_ns
        if last is not None and t_ns < last:
            self.est.clock_reset()
            back = (last - t_ns) * 1e-9
            self.get_logger().info(f'{graph.CLOCK.name} went back {back:.3f} s: filter restarted')

    def _check_stale(self) -> None:
        """Report the moment input stops (after stale_after wall s) or comes back."""
        m, topic = self.monitor, graph.IMU_RAW.name
        if not m.update_stale(self.params['stale_after']):
            return
        if m.stale:
            self.warn_throttled('stale', f'no {topic} for {m.age():.2f} s: input stale', 0.0)
        else:
            self.get_logger().info(f'{topic} back: input no longer stale')
        self.publish_diagnostics()

    def _on_imu(self, data: bytes) -> None:
        self.monitor.receive()
        try:
            frame, v = self._reader.read(data)
        except RuntimeError as exc:  # rclpy's RMWError: not a sensor_msgs/Imu
            self.monitor.reject('malformed')
            self.warn_throttled('malformed', f'malformed {graph.IMU_RAW.name} message: {exc}')
            return
        # INPUT_FIELDS: stamp, rate x y z, its covariance (9), accel x y z, its covariance (9)
        sec, nsec, gx, wy, wz = v[:5]
        rate_cov, accel = v[5:14], v[14:26]  # accel: x, y, z and the covariance
        ax, fy, fz = accel[:3]
        t = sec + 1e-9 * nsec
        # Fields the filter does not use still reach the output: refuse them too
        # (rate y, z, the covariances and accel x; the estimator checks its own three).
        isf = math.isfinite
        if not (isf(wy) and isf(wz) and isf(ax) and all(map(isf, rate_cov + accel[3:]))):
            self.monitor.reject('nonfinite', t)
            return self._warn('nonfinite', 'non-finite value in an IMU message: dropped', t)
        if abs(gx) >= self.gyro_range:
            # clipped rate: the prediction uses it (lower bound of the truth); the
            # accelerometer updates pull the tilt back once it is in range again
            self.saturated_gyro += 1
            self._warn('saturated_gyro', f'gyro x saturated ({gx:.4g} rad/s)', t)
        sat = abs(fy) >= self.accel_range_y or abs(fz) >= self.accel_range_z
        r = self.est.process(t, gx, fy, fz, sat)
        if isinstance(r, Rejection):
            return self._warn(r.reason, f'IMU sample rejected ({r.reason}) {r.detail}', t)
        if r.event == 'reset':
            self._warn('reset', 'filter reset (time jump backwards or gap)', t)
        elif sat:
            self._warn('saturated', 'accelerometer saturated: update skipped', t)
        self.report.add(r)
        self._publish(frame, (sec, nsec), (wy, wz), rate_cov, accel, r)

    def _warn(self, key: str, text: str, t: float) -> None:
        self.warn_throttled(key, f'{text} (t={t:.6f} s)')

    def _publish(self, frame: str, stamp, rate_yz, rate_cov, accel, r) -> None:
        """/imu/data, the estimate and the bias topics, as CDR bytes patched from
        templates of the input's frame_id (serialized.py).  From the input: its
        stamp (sec, nanosec), angular rate y and z, rate covariance (9), and
        linear acceleration with its covariance (3 + 9), passed through."""
        P = r.P
        sec, nsec = stamp
        imu, vec = self._cdr.get(frame)
        wc = list(rate_cov)
        base = wc[0] if any(wc) else self.model_rate_var
        wc[0] = base + float(P[1, 1])
        u = UNOBSERVED_VARIANCE
        oc = (float(P[0, 0]), 0.0, 0.0, 0.0, u, 0.0, 0.0, 0.0, u)
        self.pub_imu.publish(
            imu.pack(
                sec, nsec, *quaternion_x(r.theta), *oc, r.omega, *rate_yz, *wc, *accel,
            )
        )  # fmt: skip
        self.pub_est.publish(self._est_cdr.pack(sec, nsec, r.theta, r.omega))
        self.pub_bias.publish(vec.pack(sec, nsec, r.bias, 0.0, 0.0))
        if r.accel_bias is not None:
            self.pub_abias.publish(vec.pack(sec, nsec, 0.0, *r.accel_bias))
        self.published += 1

    # -- diagnostics --------------------------------------------------------
    def counts(self) -> dict:
        """Every counter by reason: the estimator's plus the node's own."""
        c, own = dict(self.est.counters), self.monitor.rejected
        c['nonfinite'] += own['nonfinite']
        c.update(malformed=own['malformed'], saturated_gyro=self.saturated_gyro)
        return c

    def diagnostic_status(self) -> DiagnosticStatus:
        """Status of the window since the previous report; starts a new window."""
        m, v, topic = self.monitor, self.params.values, graph.IMU_RAW.name
        rate, missing = m.close_window()
        problems, figures = self.report.close(self.counts())
        problems += [f'{missing} input samples missing (stamp gaps at 1/rate)'] if missing else []
        problems += [f'stale input: no {topic} for {m.age():.2f} s (wall)'] if m.stale else []
        st = DiagnosticStatus(name=f'{self.get_name()}: tilt filter', hardware_id=v['profile'])
        st.level = DiagnosticStatus.WARN if problems else DiagnosticStatus.OK
        waiting = self.report.last is None and not problems
        st.message = f'waiting for {topic}' if waiting else '; '.join(problems) or 'ok'
        kv = [
            ('filter_type', v['filter_type']),
            ('profile', v['profile']),
            ('input_rate_hz', f'{rate:.6g}'),
            ('received', str(m.received)),
            (f'received.{self.sub.topic_name}', str(m.received)),
            ('input_age_s', f'{m.age():.3f}'),
            ('stale', str(m.stale).lower()),
            ('published', str(self.published)),
            ('input_missing', str(m.missing)),
            *((f'published.{p.topic_name}', str(self.published)) for p in self.outputs),
            *figures,
        ]
        st.values = [KeyValue(key=k, value=val) for k, val in kv]
        return st

    def publish_diagnostics(self) -> None:
        arr = DiagnosticArray()
        arr.header.stamp = self.get_clock().now().to_msg()
        arr.status = [self.diagnostic_status()]
        self.send_diagnostics(arr)


def main(args=None) -> NoReturn:
    """Console script ``balancin_kf_node`` (also ``python -m balancin_kf.node``)."""
    run_node(KalmanFilterNode, args)


if __name__ == '__main__':
    main()
