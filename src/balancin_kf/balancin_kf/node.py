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
stamps count as ``input_missing`` (stampgap.py).
"""

from __future__ import annotations

import dataclasses
import math
import time
from typing import NoReturn

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import Vector3Stamped
from rclpy.clock import Clock, ClockType
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock as ClockMsg

# at import, not inside the 1 Hz diagnostics callback: a first ``import
# scipy.stats`` there takes seconds and would stall the subscription
from scipy.stats import chi2
from sensor_msgs.msg import Imu, JointState

from balancin_common import graph
from balancin_common.constants import STANDARD_GRAVITY
from balancin_common.lockstep import ACK_SPEC, LockstepAcker
from balancin_common.params import ParameterError, ParameterTable, Spec
from balancin_common.readiness import READY_SPECS, ReadyReporter, wanted_outputs
from balancin_common.runtime import INPUT_QOS, SENSOR_QOS, GraphNode, run_node
from balancin_common.serialized import STAMP, CdrReader, CdrTemplate, TemplateCache, fields_of
from balancin_common.stampgap import StampGaps
from balancin_common.stamps import NS_PER_S, to_ns
from balancin_imu.catalog import as_axes, load_profile, profile_names
from balancin_kf.estimator import (
    REASONS,
    SATURATION_FRACTION,
    Rejection,
    TiltEstimator,
    bias_prior_std,
)
from balancin_kf.kinds import KINDS
from balancin_kf.noise import FilterNoise, filter_noise

JOINT = graph.JOINT
#: "use the profile / the estimator's default" for the optional overrides
UNSET = -1.0
#: orientation variance of the axes the filter does not estimate (pitch, yaw) [rad^2]
UNOBSERVED_VARIANCE = 1.0e6
#: probability mass outside the NIS acceptance band (two-sided)
NIS_ALPHA = 1e-3
DIAG_PERIOD = 1.0  # s, steady clock
STALE_CHECK = 0.1  # s, steady clock

#: what the node reads of each imu/data_raw message, in this order: the raw bytes
#: are taken and only these numbers unpacked (serialized.CdrReader), cheaper than
#: rclpy building the Python message (docs/performance.md)
INPUT_FIELDS = (
    STAMP
    + fields_of('angular_velocity')
    + ('angular_velocity_covariance',)
    + fields_of('linear_acceleration')
    + ('linear_acceleration_covariance',)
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


def kind_options(v: dict, kind: str) -> dict:
    """The options of filter ``kind`` from the parameter values, by option name."""
    return {o.name: v[f'{kind}.{o.name}'] for o in KINDS[kind].options}


def build_estimator(v: dict) -> tuple[TiltEstimator, FilterNoise, object]:
    """(estimator, noise, profile) from validated parameter values (raises ValueError)."""
    profile = load_profile(v['profile'])
    # an overridden sigma_a also sets the equivalent walk of the gyro bias (noise.py)
    base = filter_noise(
        profile, 1.0 / v['rate'], sigma_a=None if v['sigma_a'] == UNSET else v['sigma_a']
    )
    noise = dataclasses.replace(
        base,
        sigma_v=base.sigma_v if v['sigma_v'] == UNSET else v['sigma_v'],
        sigma_u=base.sigma_u if v['sigma_u'] == UNSET else v['sigma_u'],
    )
    if v['sigma_u'] != UNSET:  # the user's walk replaces the catalog's Gauss-Markov model
        noise = dataclasses.replace(noise, gyro_gm=(0.0, math.inf))
    if not noise.sigma_a > 0.0:
        raise ValueError(
            f'sigma_a must be > 0 (profile {v["profile"]!r} gives {noise.sigma_a!r}): '
            'a noiseless accelerometer makes R = 0'
        )
    P0 = None
    if v['P0_theta'] != UNSET or v['P0_bias'] != UNSET:
        s_th = noise.sigma_theta_level(v['gravity']) if v['P0_theta'] == UNSET else v['P0_theta']
        s_b = bias_prior_std(noise) if v['P0_bias'] == UNSET else v['P0_bias']
        P0 = [[s_th * s_th, 0.0], [0.0, s_b * s_b]]
    est = TiltEstimator(
        kind=v['filter_type'],
        noise=noise,
        measurement=v['measurement'],
        max_gap=v['max_gap'],
        gap_policy=v['gap_policy'],
        P0=P0,
        bias0=v['bias0'],
        g=v['gravity'],
        q_form=v['q_form'],
        imu_output=v['imu_output'],
        imu_offset=v['imu_offset'],
        options=kind_options(v, v['filter_type']),
    )
    return est, noise, profile


def cross_check(v: dict) -> str | None:
    """Combinations the single ranges cannot express."""
    try:
        build_estimator(v)
    except ValueError as exc:
        return f'invalid filter configuration: {exc}'
    return None


def nis_band(n: int, alpha: float = NIS_ALPHA, dof: int = 1) -> tuple[float, float]:
    """Two-sided (1 - alpha) band of the mean of n chi2(dof) NIS values (expected dof)."""
    m = n * dof
    return (float(chi2.ppf(alpha / 2.0, m)) / n, float(chi2.ppf(1.0 - alpha / 2.0, m)) / n)


def quaternion_x(theta: float) -> tuple[float, float, float, float]:
    """(x, y, z, w) of a rotation by theta [rad] about x."""
    h = 0.5 * theta
    return math.sin(h), 0.0, 0.0, math.cos(h)


#: every numeric field of sensor_msgs/Imu, in serialised order
IMU_NUMBERS = (
    STAMP
    + fields_of('orientation', ('x', 'y', 'z', 'w'))
    + ('orientation_covariance',)
    + fields_of('angular_velocity')
    + ('angular_velocity_covariance',)
    + fields_of('linear_acceleration')
    + ('linear_acceleration_covariance',)
)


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
        self._build()
        self.node_counts = {'nonfinite': 0, 'saturated_gyro': 0, 'malformed': 0}
        self.received = 0
        self.published = 0
        self._win = self._window_start()
        self.last_result = None
        self._advertise()
        # every sample missing from the input's stamps is counted (self.gaps, input_missing);
        # no MESSAGE_LOST event handler: rmw_fastrtps 8.4 deadlocks on it (runtime.INPUT_QOS)
        self._reader = CdrReader(Imu, INPUT_FIELDS)
        self.sub = self.create_subscription(
            Imu, graph.IMU_RAW.name, self.guarded(self.take), INPUT_QOS, raw=True
        )
        # /clock going backwards (a looping bag, a restarted simulator) confirms a time
        # jump at once; a stray input stamp alone does not (estimator.py)
        self._last_clock_ns = None
        self.clock_sub = self.create_subscription(
            ClockMsg,
            graph.CLOCK.name,
            self.guarded(self._on_clock),
            QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT),
        )
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.diag_timer = self.create_timer(
            DIAG_PERIOD, self.guarded(self.publish_diagnostics), clock=steady
        )
        self._last_input: float | None = None  # monotonic s of the last input sample
        self.stale = False
        self.stale_timer = self.create_timer(
            STALE_CHECK, self.guarded(self._check_stale), clock=steady
        )
        v = self.params.values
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
        self.pub_imu = self.create_publisher(Imu, graph.IMU_FILTERED.name, SENSOR_QOS)
        self.pub_est = self.create_publisher(JointState, graph.ESTIMATE.name, SENSOR_QOS)
        self.pub_bias = self.create_publisher(Vector3Stamped, graph.GYRO_BIAS.name, SENSOR_QOS)
        self.outputs = [self.pub_imu, self.pub_est, self.pub_bias]
        # imu/accel_bias is advertised only by a kind that estimates the biases
        self.pub_abias = None
        if KINDS[self.params['filter_type']].accel_bias:
            self.pub_abias = self.create_publisher(
                Vector3Stamped, graph.ACCEL_BIAS.name, SENSOR_QOS
            )
            self.outputs.append(self.pub_abias)
        self._cdr = TemplateCache(output_templates)  # frame_id -> (Imu, Vector3Stamped)
        self._est_cdr = CdrTemplate(
            JointState(name=[JOINT], position=[0.0], velocity=[0.0]),
            STAMP + ('position', 'velocity'),
        )
        self.pub_diag = self.create_publisher(
            DiagnosticArray, graph.DIAGNOSTICS.name, QoSProfile(depth=10)
        )

    # -- configuration ------------------------------------------------------
    def _build(self) -> None:
        old = getattr(self, 'est', None)
        self.est, self.noise, profile = build_estimator(self.params.values)
        if old is not None:  # counters survive a reconfiguration
            self.est.counters.update(old.counters)
        self.gyro_range = float(as_axes(profile.gyro.range)[0]) * SATURATION_FRACTION
        arange = as_axes(profile.accel.range)
        self.accel_range_y = float(arange[1]) * SATURATION_FRACTION
        self.accel_range_z = float(arange[2]) * SATURATION_FRACTION
        # angular-rate variance of one sample when the input gives none [rad^2/s^2]
        self.model_rate_var = self.noise.sigma_v**2 * self.params['rate']
        # input samples missing from the stream at 1/rate; the count survives a rebuild
        if getattr(self, 'gaps', None) is None:
            self.gaps = StampGaps(self.params['rate'])
            self._held_ns = None  # stamp of a sample held as a possible jump [ns]
        else:
            self.gaps.set_rate(self.params['rate'])
        self._on_line_ns = self.est.max_gap * NS_PER_S  # the estimator's time line [ns]

    def _on_change(self, names: set) -> None:
        # Every accepted change rebuilds the estimator: the filter restarts on
        # the next sample (initialised from its accelerometer tilt).
        self._build()
        self.get_logger().info(f'parameters {sorted(names)} changed: filter restarted')

    # -- data path ----------------------------------------------------------
    def take(self, data: bytes) -> None:
        """One serialised input sample, accepted or not; lockstep hears that it was taken."""
        self._on_imu(data)
        if self.acker is not None:
            self.acker.taken(self.received)

    def _on_clock(self, msg: ClockMsg) -> None:
        t_ns = to_ns(msg.clock)
        last, self._last_clock_ns = self._last_clock_ns, t_ns
        if last is not None and t_ns < last:
            self.est.clock_reset()
            self.get_logger().info(
                f'{graph.CLOCK.name} went back {(last - t_ns) * 1e-9:.3f} s: filter restarted'
            )

    def _input_age(self) -> float:
        """Wall seconds since the last input sample (inf before the first)."""
        return math.inf if self._last_input is None else time.monotonic() - self._last_input

    def _check_stale(self) -> None:
        """Report the moment input stops (after stale_after wall s) or comes back."""
        stale = self._last_input is not None and self._input_age() > self.params['stale_after']
        if stale != self.stale:
            self.stale = stale
            if stale:
                self.warn_throttled(
                    'stale',
                    f'no {graph.IMU_RAW.name} for {self._input_age():.2f} s: input stale',
                    0.0,
                )
            else:
                self.get_logger().info(f'{graph.IMU_RAW.name} back: input no longer stale')
            self.publish_diagnostics()

    def _on_imu(self, data: bytes) -> None:
        self._last_input = time.monotonic()
        self.received += 1
        self._win['received'] += 1
        try:
            frame, v = self._reader.read(data)
        except RuntimeError as exc:  # rclpy's RMWError: not a sensor_msgs/Imu
            self.node_counts['malformed'] += 1
            self.warn_throttled('malformed', f'malformed {graph.IMU_RAW.name} message: {exc}')
            return
        # INPUT_FIELDS: stamp, rate x y z, its covariance (9), accel x y z, its covariance (9)
        sec, nsec, gx, wy, wz = v[:5]
        rate_cov, accel = v[5:14], v[14:26]  # accel: x, y, z and the covariance
        ax, fy, fz = accel[:3]
        t = sec + 1e-9 * nsec
        t_ns = sec * NS_PER_S + nsec
        # Fields the filter does not use still reach the output: refuse them too
        # (rate y, z, the covariances and accel x; the estimator checks its own three).
        isf = math.isfinite
        if not (isf(wy) and isf(wz) and isf(ax) and all(map(isf, rate_cov + accel[3:]))):
            self.node_counts['nonfinite'] += 1
            self.warn_throttled(
                'nonfinite', f'non-finite value in an IMU message at t={t:.6f} s: dropped'
            )
            self._count_rejected(t_ns)
            return
        if abs(gx) >= self.gyro_range:
            # clipped rate: the prediction uses it (lower bound of the truth); the
            # accelerometer updates pull the tilt back once it is in range again
            self.node_counts['saturated_gyro'] += 1
            self.warn_throttled(
                'saturated_gyro', f'gyro x saturated ({gx:.4g} rad/s) at t={t:.6f} s'
            )
        sat = abs(fy) >= self.accel_range_y or abs(fz) >= self.accel_range_z
        r = self.est.process(t, gx, fy, fz, sat)
        self._count_stamp(t_ns, r)
        if isinstance(r, Rejection):
            self.warn_throttled(
                r.reason,
                f'IMU sample rejected ({r.reason}) at t={t:.6f} s'
                + (f': {r.detail}' if r.detail else ''),
            )
            return
        if r.event == 'reset':
            self.warn_throttled(
                'reset', f'filter reset at t={t:.6f} s (time jump backwards or gap)'
            )
        elif sat:
            self.warn_throttled(
                'saturated', f'accelerometer saturated at t={t:.6f} s: update skipped'
            )
        if r.updated:
            self._win['nis_sum'] += r.nis
            self._win['nis_n'] += 1
        self.last_result = r
        self._publish(frame, (sec, nsec), (wy, wz), rate_cov, accel, r)

    def _count_stamp(self, t_ns: int, r) -> None:
        """Feed the missing-sample count, in step with the estimator's outlier rule: a
        stamp held as a possible jump (``stamp_jump``) is fed only once the next sample
        confirms it, so an isolated stray stamp opens no hole; another rejected sample
        only when its stamp lies on the time line (stampgap.py)."""
        if isinstance(r, Rejection):
            if r.reason == 'stamp_jump':
                self._held_ns = t_ns
            else:
                self._count_rejected(t_ns)
            return
        held, self._held_ns = self._held_ns, None
        if held is not None and 0 < t_ns - held <= self._on_line_ns:
            self._count_missing(held)  # the jump was real: the held sample is on the stream
        self._count_missing(t_ns)

    def _count_rejected(self, t_ns: int) -> None:
        """A sample received and rejected is not missing (GraphNode.count_rejected)."""
        self.count_rejected(self.gaps, t_ns, self._on_line_ns, graph.IMU_RAW.name)

    def _count_missing(self, t_ns: int) -> None:
        """Input samples missing before this one (stamp gap at 1/rate, stampgap.py)."""
        self.count_missing(self.gaps, t_ns, graph.IMU_RAW.name)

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
        c = dict(self.est.counters)
        c['nonfinite'] += self.node_counts['nonfinite']
        c['saturated_gyro'] = self.node_counts['saturated_gyro']
        c['malformed'] = self.node_counts['malformed']
        return c

    def _window_start(self) -> dict:
        return {
            't0': time.monotonic(),
            'received': 0,
            'missing': self.gaps.missing,
            'nis_sum': 0.0,
            'nis_n': 0,
            'counts': self.counts(),
        }

    def _problems(self, win: dict, counts: dict, nis: str | None) -> list:
        """What went wrong in the window ``win``: the NIS outside its band (``nis``, the
        text, or None), rejected or flagged inputs, missing input, stale input."""
        problems = [nis] if nis else []
        delta = {k: counts[k] - win['counts'].get(k, 0) for k in counts}
        bad = {k: d for k, d in delta.items() if d and k not in ('accepted', 'updates')}
        if bad:
            problems.append(
                'inputs rejected/flagged: ' + ', '.join(f'{k} {d}' for k, d in sorted(bad.items()))
            )
        missing = self.gaps.missing - win['missing']
        if missing:
            problems.append(f'{missing} input samples missing (stamp gaps at 1/rate)')
        if self.stale:
            problems.append(
                f'stale input: no {graph.IMU_RAW.name} for {self._input_age():.2f} s (wall)'
            )
        return problems

    def diagnostic_status(self) -> DiagnosticStatus:
        """Status of the window since the previous report; starts a new window."""
        win, now = self._win, time.monotonic()
        self._win = self._window_start()
        counts = self._win['counts']
        elapsed = max(now - win['t0'], 1e-9)
        v = self.params.values
        n = win['nis_n']
        mean_nis = win['nis_sum'] / n if n else float('nan')
        dof = KINDS[v['filter_type']].nis_dof
        lo, hi = nis_band(n, dof=dof) if n else (0.0, math.inf)
        nis = None
        if n and not (lo <= mean_nis <= hi):
            nis = f'mean NIS {mean_nis:.3g} outside [{lo:.3g}, {hi:.3g}]'
        problems = self._problems(win, counts, nis)
        r = self.last_result
        if r is not None:
            s_th, s_b = math.sqrt(max(r.P[0, 0], 0.0)), math.sqrt(max(r.P[1, 1], 0.0))
        else:
            s_th = s_b = float('nan')
        st = DiagnosticStatus()
        st.name = f'{self.get_name()}: tilt filter'
        st.hardware_id = v['profile']
        st.level = DiagnosticStatus.WARN if problems else DiagnosticStatus.OK
        if r is None and not problems:
            st.message = f'waiting for {graph.IMU_RAW.name}'
        else:
            st.message = '; '.join(problems) if problems else 'ok'
        kv = [
            ('filter_type', v['filter_type']),
            ('profile', v['profile']),
            ('input_rate_hz', f'{win["received"] / elapsed:.6g}'),
            ('received', str(self.received)),
            (f'received.{self.sub.topic_name}', str(self.received)),
            ('input_age_s', f'{self._input_age():.3f}'),
            ('stale', str(self.stale).lower()),
            ('published', str(self.published)),
            ('input_missing', str(self.gaps.missing)),
            *((f'published.{p.topic_name}', str(self.published)) for p in self.outputs),
            ('mean_nis', 'nan' if not n else f'{mean_nis:.6g}'),
            ('nis_expected', str(dof)),
            ('nis_band', f'{lo:.6g} {hi:.6g}'),
            ('nis_samples', str(n)),
            ('sigma_theta_rad', f'{s_th:.6g}'),
            ('sigma_b_rad_s', f'{s_b:.6g}'),
            ('theta_rad', 'nan' if r is None else f'{r.theta:.6g}'),
            ('bias_rad_s', 'nan' if r is None else f'{r.bias:.6g}'),
        ]
        for k in REASONS + ('saturated_gyro', 'malformed', 'resets', 'accepted', 'updates'):
            kv.append((f'count.{k}', str(counts[k])))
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
