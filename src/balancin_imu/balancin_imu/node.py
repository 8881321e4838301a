"""ROS 2 node of the IMU error model: parameters, one subscription, publishers.

Subscribes ``balancin/ground_truth/imu`` (sensor_msgs/Imu, the simulator's perfect
IMU; only the stamp, ``angular_velocity`` and ``linear_acceleration`` are read).
Publishes under relative names (docs/interfaces.md), one message per accepted truth
sample, stamped truth stamp + ``latency``:

* ``imu/data_raw`` (sensor_msgs/Imu, REP-145): frame ``frame_id``, orientation all
  zero with ``orientation_covariance[0] = -1``, rate and specific force from
  :class:`~balancin_imu.error_model.ImuErrorModel`, diagonal covariances
  ``white_sigma()**2`` (the per-sample white noise only);
* ``imu/gyro_bias_true`` / ``imu/accel_bias_true`` (geometry_msgs/Vector3Stamped):
  the model's true additive bias of that sample, sent while someone listens;
* ``/diagnostics`` at 1 Hz (wall), status ``balancin_imu: error model``: published,
  rejected by reason, saturation counts.

Bad input (non-finite numbers, a duplicate stamp, an unconfirmed stamp jump) is
counted, warned about (throttled) and dropped: the model does not advance on it, so
the output is the one the same seed gives on the good samples alone.  The model's dt
is the nominal ``1 / rate``; accepted stamp steps more than 1 % away from it count
as ``stamp_interval_mismatch``, truth samples missing from the stamps as
``input_missing`` (the InputMonitor of balancin_common/stamps.py).

Every parameter is read-only.  Profile fields are overridden with
``<sensor>.<field>`` parameters in SI (``gyro.noise_density``, ``accel.bits``, ...):
NaN (the default) = keep the profile's value; a number = all three axes; a list of
3 = x, y, z.
"""

from __future__ import annotations

import dataclasses
import math
from typing import NoReturn

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import Vector3Stamped
from rclpy.clock import Clock, ClockType
from sensor_msgs.msg import Imu

from balancin_common import graph
from balancin_common.lockstep import ACK_SPEC, LockstepAcker
from balancin_common.params import ParameterError, ParameterTable, Spec
from balancin_common.readiness import READY_SPECS, ReadyReporter, wanted_outputs
from balancin_common.runtime import INPUT_QOS, SENSOR_QOS, GraphNode, run_node
from balancin_common.serialized import STAMP, CdrReader, CdrTemplate, fields_of
from balancin_common.stamps import (
    BACK,
    DUPLICATE,
    GAP,
    HELD,
    NS_PER_S,
    STEP,
    InputMonitor,
    split_ns,
)
from balancin_imu import catalog
from balancin_imu.error_model import STATIC_BIAS_MODES, ErrorOptions, ImuErrorModel

NODE_NAME = graph.IMU_NODE
TRUTH_TOPIC = graph.GROUND_TRUTH_IMU.name
DIAG_NAME = 'balancin_imu: error model'
#: the error terms, each switched by ``enable.<term>``: the switches of ErrorOptions
TERMS = tuple(f.name for f in dataclasses.fields(ErrorOptions) if f.default is True)
#: dropped samples by reason (HELD counts as 'stamp_jump', DUPLICATE as 'duplicate_stamp')
REJECT_REASONS = ('malformed', 'nonfinite', HELD, DUPLICATE, 'nonfinite_output')
AXES = ('x', 'y', 'z')
#: the largest stamp step between consecutive truth samples [s]: a sample after a held
#: jump confirms it when this close; a rejected sample counts as received, not missing,
#: when stamped at most this far after the latest one (stamps.py)
ON_LINE_WINDOW = 0.25
#: the largest hole [s] taken as the stream's own (a reader stalled that long, a
#: sample history overflowed); a stamp further ahead, or any stamp back, is held
#: until the next sample confirms the jump (stamps.py)
MAX_HOLE = 10.0
#: what is read of a truth sample and written of an output: stamp, rate, specific force
_SAMPLE_FIELDS = STAMP + fields_of('angular_velocity') + fields_of('linear_acceleration')

_RO = dict(read_only=True)
#: the profile overrides, one per catalog field: (meaning, gyro unit, accel unit, valid)
_FIELD_TEXT = {
    'noise_density': ('white-noise density', 'rad/s/sqrt(Hz)', 'm/s^2/sqrt(Hz)', '>= 0'),
    'static_bias': ('turn-on bias magnitude', 'rad/s', 'm/s^2', '>= 0'),
    'bias_instability': ('Gauss-Markov bias sigma', 'rad/s', 'm/s^2', '>= 0'),
    'corr_time': ('Gauss-Markov correlation time (.inf = random walk)', 's', 's', '> 0'),
    'random_walk': ('rate random walk K', 'rad/s^2/sqrt(Hz)', 'm/s^3/sqrt(Hz)', '>= 0'),
    'scale_factor': ('scale-factor error (fraction)', '1', '1', '> -1'),
    'nonlinearity': ('nonlinearity, fraction of full scale', '1', '1', '>= 0'),
    'misalignment': ('rms off-diagonal misalignment angle', 'rad', 'rad', '>= 0'),
    'range': ('full scale +-range (.inf = none)', 'rad/s', 'm/s^2', '> 0'),
    'bits': ('A/D word length', 'bit', 'bit', '0 (off) or 2..64'),
}
OVERRIDES = tuple(f'{s}.{f}' for s in catalog.SENSORS for f in catalog.FIELDS)


def _override(key: str) -> Spec:
    """The profile override ``<sensor>.<field>``: NaN = the profile's value, a number =
    all three axes, a list of 3 = x, y, z (checked by catalog.load_profile)."""
    sensor, _, field = key.partition('.')
    text, gyro_unit, accel_unit, valid = _FIELD_TEXT[field]
    unit = gyro_unit if sensor == 'gyro' else accel_unit
    desc = f'{sensor} {text} ({valid}) overriding the profile'
    return Spec(key, math.nan, desc, unit, kind='axes', **_RO)


# fmt: off
SPECS = [
    Spec('profile', '3dm_gx1', 'sensor catalog profile (balancin_imu/sensors.yaml)',
         choices=tuple(catalog.profile_names()), **_RO),
    Spec('seed', 0, 'seed of every random draw of the error model', '', 0, 2**31 - 1, **_RO),
    Spec('rate', 100.0, 'sensor sample rate; the model uses dt = 1/rate', 'Hz', 0.0, 1e6, low_open=True, **_RO),
    Spec('latency', 0.0, 'added to the truth stamp of every output', 's', 0.0, 10.0, **_RO),
    Spec('frame_id', graph.IMU_FRAME, 'header.frame_id of the outputs', **_RO),
    Spec('static_bias_mode', 'random_sign', 'how the turn-on bias is drawn', choices=STATIC_BIAS_MODES, **_RO),
    *READY_SPECS,
    ACK_SPEC,
    *(Spec(f'enable.{t}', True, f'apply the {t.replace("_", " ")} error term', **_RO) for t in TERMS),
    *(_override(key) for key in OVERRIDES),
]
# fmt: on


def _catalog_error(exc: ValueError) -> ParameterError:
    """catalog.validate's message ('gyro.bits must be ...') as a ParameterError."""
    msg = str(exc)
    for key in OVERRIDES:
        if msg.startswith(key + ' '):
            return ParameterError(f"parameter '{key}' {msg[len(key) + 1 :]}")
    return ParameterError(f'invalid IMU error parameters: {msg}')


def _finite(*xs: float) -> bool:
    """True when every number is finite (one sum first: the common case)."""
    return math.isfinite(sum(xs)) or all(map(math.isfinite, xs))


def build_model(values: dict, overrides: dict) -> ImuErrorModel:
    """The error model from validated parameter values and set overrides (ParameterError)."""
    try:
        profile = catalog.load_profile(values['profile'], overrides)
    except ValueError as exc:
        raise _catalog_error(exc) from None
    options = ErrorOptions(
        static_bias_mode=values['static_bias_mode'], **{t: values[f'enable.{t}'] for t in TERMS}
    )
    return ImuErrorModel(profile, 1.0 / values['rate'], seed=values['seed'], options=options)


class ImuNode(GraphNode):
    """Perfect IMU in, realistic IMU out (see the module docstring)."""

    def __init__(self, **kwargs):
        super().__init__(NODE_NAME, **kwargs)
        try:
            self._setup()
        except ParameterError:
            self.destroy_node()  # a refused node leaves nothing behind in the graph
            raise

    def _setup(self) -> None:
        self.params = ParameterTable(self, SPECS)
        v = self.params.values
        unset = lambda x: isinstance(x, float) and math.isnan(x)
        self.overrides = {k: v[k] for k in OVERRIDES if not unset(v[k])}  # the ones set
        self.model = build_model(v, self.overrides)
        self._latency_ns = int(round(v['latency'] * 1e9))
        # the truth's time line [ns], every sample missing from its stamps (whatever lost
        # it: no MESSAGE_LOST event handler, rmw_fastrtps 8.4 deadlocks on it, runtime.py)
        # and the samples rejected by reason
        window = (int(ON_LINE_WINDOW * NS_PER_S), int(MAX_HOLE * NS_PER_S))
        self.monitor = InputMonitor(*window, v['rate'], NS_PER_S, REJECT_REASONS)
        self.rejected = self.monitor.rejected
        self.jumps = {BACK: 0, GAP: 0}  # confirmed jumps: 'time_backwards', 'gap'
        self.published = self.stamp_mismatches = 0
        self._templates(v['frame_id'])
        pub = lambda kind, topic: self.create_publisher(kind, topic.name, SENSOR_QOS)
        self.pub_imu = pub(Imu, graph.IMU_RAW)
        self.pub_gbias = pub(Vector3Stamped, graph.GYRO_BIAS_TRUE)
        self.pub_abias = pub(Vector3Stamped, graph.ACCEL_BIAS_TRUE)
        self.pub_diag = self.create_publisher(DiagnosticArray, graph.DIAGNOSTICS.name, 10)
        outputs = (self.pub_imu, self.pub_gbias, self.pub_abias)
        self.sent = {p.topic_name: 0 for p in outputs}  # per output topic (resolved name)
        # taken as bytes, only the stamp, rate and specific force unpacked (serialized.py)
        self._reader = CdrReader(Imu, _SAMPLE_FIELDS)
        self.sub = self.create_subscription(
            Imu, TRUTH_TOPIC, self.guarded(self.take), INPUT_QOS, raw=True
        )
        try:
            outputs = wanted_outputs(self, outputs, v['wait_for_readers'])
        except ValueError as exc:
            raise ParameterError(str(exc)) from None
        self.ready = ReadyReporter(self, [self.sub], outputs) if v['report_ready'] else None
        self.acker = LockstepAcker(self) if v['lockstep'] else None
        # wall (steady) clock: diagnostics keep coming under use_sim_time too
        wall = Clock(clock_type=ClockType.STEADY_TIME)
        self.diag_timer = self.create_timer(1.0, self.guarded(self.publish_diagnostics), clock=wall)
        over = ', '.join(f'{k}={val}' for k, val in self.overrides.items()) or 'none'
        self.get_logger().info(
            f'IMU error model: profile {v["profile"]}, seed {v["seed"]}, rate {v["rate"]:g} Hz, '
            f'latency {v["latency"]:g} s, overrides: {over}; terms off: '
            f'{", ".join(t for t in TERMS if not v[f"enable.{t}"]) or "none"}'
        )

    def _templates(self, frame_id: str) -> None:
        """The output messages with their constant fields, and their bytes with the stamp
        and the numbers patched per sample (serialized.py)."""
        imu, vec = Imu(), Vector3Stamped()
        imu.header.frame_id = vec.header.frame_id = frame_id
        imu.orientation.w, imu.orientation_covariance[0] = 0.0, -1.0  # no orientation
        sg, sa = self.model.white_sigma()
        imu.angular_velocity_covariance[::4] = [float(x) ** 2 for x in sg]
        imu.linear_acceleration_covariance[::4] = [float(x) ** 2 for x in sa]
        self._imu_cdr = CdrTemplate(imu, _SAMPLE_FIELDS)
        self._bias_cdr = CdrTemplate(vec, STAMP + fields_of('vector'))

    # -- input ----------------------------------------------------------------
    @property
    def received(self) -> int:
        """Truth samples received, taken or not."""
        return self.monitor.received

    def take(self, data: bytes) -> None:
        """One serialised ground-truth sample, accepted or not; lockstep hears that it
        was taken."""
        missing = self.monitor.missing
        self.monitor.receive()
        self._on_truth(data)
        self.warn_missing(self.monitor, missing, TRUTH_TOPIC)
        if self.acker is not None:
            self.acker.taken(self.received)

    def _reject(self, reason: str, detail: str, t_ns=None) -> None:
        """Count a dropped sample (stamped ``t_ns``: received, stamps.py) and warn."""
        self.monitor.reject(reason, t_ns)
        n = self.rejected[reason]
        self.warn_throttled(
            reason, f'dropped ground-truth IMU sample ({reason}): {detail}; {n} so far'
        )

    def _on_truth(self, data: bytes) -> None:
        try:
            sec, nsec, wx, wy, wz, fx, fy, fz = self._reader.read(data)[1]
        except RuntimeError as exc:  # rclpy's RMWError: not a sensor_msgs/Imu
            return self._reject('malformed', str(exc))
        t_ns = sec * NS_PER_S + nsec
        if not _finite(wx, wy, wz, fx, fy, fz):
            text = f'stamp {t_ns * 1e-9:.9f} s has NaN/Inf rate or specific force'
            return self._reject('nonfinite', text, t_ns)
        if not self._on_line(t_ns):
            return
        gm, fm = self.model.step((wx, wy, wz), (fx, fy, fz))
        g0, g1, g2 = gm.tolist()
        a0, a1, a2 = fm.tolist()
        if not _finite(g0, g1, g2, a0, a1, a2):
            # only with saturation off and absurd inputs (x^2 overflow); never publish it
            return self._reject(
                'nonfinite_output', f'model output not finite at {t_ns * 1e-9:.9f} s'
            )
        sec, nsec = split_ns(t_ns + self._latency_ns)
        self.pub_imu.publish(self._imu_cdr.pack(sec, nsec, g0, g1, g2, a0, a1, a2))
        # the truth-bias topics are sent only when someone listens; a subscriber
        # matched later gets them from then on
        biases = (self.pub_gbias, self.model.gyro_bias), (self.pub_abias, self.model.accel_bias)
        for pub, b in biases:
            if pub.get_subscription_count():
                pub.publish(self._bias_cdr.pack(sec, nsec, *b().tolist()))
                self.sent[pub.topic_name] += 1
        self.published += 1
        self.sent[self.pub_imu.topic_name] += 1

    def _on_line(self, t_ns: int) -> bool:
        """Apply the time-line rule (stamps.py); True when the sample is taken.

        A duplicate is rejected; a jump (backwards, or more than MAX_HOLE ahead) is held
        and rejected as ``stamp_jump`` until the next sample confirms it, so one stray
        stamp leaves the time line alone.  The model keeps dt = 1/rate whatever the
        stamps say."""
        m = self.monitor
        verdict = m.check(t_ns)
        dt, at = (t_ns - (m.last or 0)) * 1e-9, f'{t_ns * 1e-9:.9f} s'
        if verdict in (DUPLICATE, HELD):  # rejected as 'duplicate_stamp', 'stamp_jump'
            held = f'is {dt:+.6f} s from the last; held until the next sample confirms it'
            self._reject(verdict, f'stamp {at} ' + (held if verdict == HELD else 'repeated'))
            return False
        if verdict in (BACK, GAP):  # counted as 'time_backwards', 'gap'
            self.jumps[verdict] += 1
            text = f'ground-truth time line jumped {dt:+.6f} s (confirmed at {at}); following it'
            self.warn_throttled(verdict, text, 0.0)
        elif verdict == STEP and abs(t_ns - m.last - m.period) > 0.01 * m.period:
            self.stamp_mismatches += 1
            self.warn_throttled(
                'stamp_interval',
                f'stamp interval {dt:.6f} s differs from 1/rate = {m.period * 1e-9:.6f} s by more '
                f'than 1 %; the model keeps dt = 1/rate ({self.stamp_mismatches} such intervals)',
            )
        m.accept(t_ns)
        return True

    # -- diagnostics ----------------------------------------------------------
    def counters(self) -> dict:
        """published, rejected.<reason>, stamp_interval_mismatch, saturated.<sensor>.<axis>."""
        c = {'received': self.received, 'published': self.published}
        c[f'received.{self.sub.topic_name}'] = self.received
        c.update({f'published.{t}': n for t, n in self.sent.items()})
        c.update({f'rejected.{r}': n for r, n in self.rejected.items()})
        c['stamp_interval_mismatch'] = self.stamp_mismatches
        c.update(self.jumps)
        c['input_missing'] = self.monitor.missing
        for sensor, counts in zip(catalog.SENSORS, self.model.saturation_counts()):
            for ax, n in zip(AXES, counts):
                c[f'saturated.{sensor}.{ax}'] = int(n)
        return c

    def publish_diagnostics(self) -> None:
        """One DiagnosticArray: OK, or WARN when samples were dropped or saturated."""
        c = self.counters()
        dropped = sum(self.rejected.values())
        saturated = sum(n for k, n in c.items() if k.startswith('saturated.'))
        st = DiagnosticStatus(name=DIAG_NAME, hardware_id=self.params['profile'])
        missing = self.monitor.missing
        problems = [f'{dropped} input samples dropped'] if dropped else []
        problems += [f'{missing} input samples missing (stamp gaps)'] if missing else []
        problems += [f'{saturated} saturated axis-samples'] if saturated else []
        st.level = DiagnosticStatus.WARN if problems else DiagnosticStatus.OK
        st.message = '; '.join(problems) or f'{self.published} samples published'
        c.update(profile=self.params['profile'], seed=self.params['seed'])
        st.values = [KeyValue(key=k, value=str(n)) for k, n in c.items()]
        arr = DiagnosticArray(status=[st])
        arr.header.stamp = self.get_clock().now().to_msg()
        self.send_diagnostics(arr)


def main(args=None) -> NoReturn:
    """Console script ``balancin_imu_node``."""
    run_node(ImuNode, args)


if __name__ == '__main__':
    main()
