"""TiltEstimator: sample checks and the time line around one filter kind, no ROS types.

``process(stamp_s, gyro_x, f_y, f_z, saturated)`` returns a ``Result`` (state to
publish) or a ``Rejection`` (state unchanged), counted by reason in ``counters``.
The rules (docs/kalman-filter.md, "Estimator conventions"), for a sample at t_k:

1. a non-finite input -> "nonfinite"
2. not initialised -> start from the accelerometer tilt (event "init"; a
   saturated or free-fall first sample is refused)
3. dt = t_k - t_{k-1} == 0 -> "duplicate_stamp"
4. dt < 0 or dt > max_gap, first sample of the jump -> "stamp_jump", held as
   pending with the state kept (one stray stamp must not reset the filter)
5. the next sample within max_gap of the pending one confirms it: dt < 0 ->
   "time_backwards" and a reset (event "reset"); dt > max_gap -> "gap", then
   gap_policy "reset" or "predict" over the whole gap.  A sample back on the old
   line clears the pending jump; ``clock_reset()`` confirms a jump at once.
   The time line is an InputMonitor (balancin_common/stamps.py): a caller's monitor
   (the node's) also counts the input samples missing from the stamps.
6. predict(u = gyro_x of this sample, dt): the gyro sample is the mean rate over
   (t_{k-1}, t_k]; omega = gyro_x(t_k) - b_hat
7. "saturated" or "low_norm" skip the update; asin "clipped" is counted and used

imu_output "mean": the force is the interval mean, its tilt the midpoint's
(TiltSensor.at_stamp, bias_kalman.py).  imu_offset r != 0: the lever-arm terms
are removed with the bias-corrected gyro (leverarm.py).  Without an update the
innovation, S and NIS are 0.0; a non-finite filter output resets the filter
and gives Rejection "numerical", never a NaN.
"""

from __future__ import annotations

import math
from typing import NamedTuple, Optional, Union

import numpy as np

from balancin_common.stamps import BACK, DUPLICATE, HELD, STEP, InputMonitor

from .kinds import kind as registered
from .leverarm import remove_lever_arm
from .noise import STANDARD_GRAVITY, FilterNoise
from .protocol import FilterSetup
from .tilt import FLAGS, TiltFlag, TiltSensor

REASONS = (
    'nonfinite',
    'duplicate_stamp',
    'time_backwards',
    'gap',
    'stamp_jump',
    'saturated',
    'low_norm',
    'clipped',
    'numerical',
)

DEFAULT_BIAS_SIGMA0 = math.radians(1.0)  # rad/s, prior bias std of a sensor without one


def bias_prior_std(noise: FilterNoise) -> float:
    """Prior gyro-bias std [rad/s]: the sensor's turn-on spread sqrt(B^2 + sigma_b^2)
    (noise.gyro_bias_var), or DEFAULT_BIAS_SIGMA0 when the profile gives none.  A
    prior wider than the true spread keeps a slow loop (Mahony's bias pole) overstating
    P for tens of seconds."""
    var = noise.gyro_bias_var
    return math.sqrt(var) if var is not None and var > 0.0 else DEFAULT_BIAS_SIGMA0


#: the saturation rule of every caller (node, offline pipeline, report replay): a
#: reading at or above this fraction of the sensor's full scale counts as saturated
SATURATION_FRACTION = 1.0 - 1e-9


class Result(NamedTuple):
    """Estimate after one accepted sample (immutable; a NamedTuple, the cheapest
    record to build once per sample).

    stamp [s], theta [rad], omega = bias-corrected rate [rad/s], bias [rad/s],
    P 2x2 [[rad^2, rad^2/s], [rad^2/s, rad^2/s^2]], innovation [rad],
    S [rad^2], nis [-], updated (measurement used), event ("init", "reset",
    "update", "predict"), flags (TiltFlag of the measurement),
    accel_bias (b_ay, b_az) [m/s^2] or None (bias_kalman only), nis_dof
    (degrees of freedom of nis: 1, or 2 for bias_kalman whose innovation is
    (f_y, f_z) [m/s^2] and S 2x2 [m^2/s^4]).
    """

    stamp: float
    theta: float
    omega: float
    bias: float
    P: np.ndarray
    innovation: float
    S: float
    nis: float
    updated: bool
    event: str
    flags: TiltFlag = TiltFlag.OK
    accel_bias: Optional[tuple] = None
    nis_dof: int = 1


class Rejection(NamedTuple):
    """Sample not used: stamp [s] (may be NaN), reason in REASONS, detail text."""

    stamp: float
    reason: str
    detail: str = ''


class TiltEstimator:
    """Seesaw tilt estimator wrapping one filter kind (module docstring)."""

    def __init__(
        self,
        kind: str = 'bias_kalman',
        noise: Optional[FilterNoise] = None,
        measurement: str = 'atan2',
        max_gap: float = 0.25,
        gap_policy: str = 'predict',
        P0=None,
        bias0: float = 0.0,
        g: float = STANDARD_GRAVITY,
        q_form: str = 'exact',
        imu_output: str = 'mean',
        imu_offset: float = 0.0,
        options: Optional[dict] = None,
        monitor: Optional[InputMonitor] = None,
    ):
        """Args:
        kind: a name of the filter registry (kinds.KINDS).
        noise: FilterNoise (required).
        measurement: "atan2" or "asin" (tilt.py).
        max_gap: largest accepted stamp step [s] before the gap policy.
        gap_policy: "predict" or "reset".
        P0: initial 2x2 covariance of (theta, gyro bias); None -> diag(R of the
            first tilt, bias_prior_std(noise)^2).
        bias0: initial (complementary: fixed) gyro bias [rad/s].
        g: gravity [m/s^2] for the tilt measurement.
        q_form: Kalman process noise form ("exact" | "first_order").
        imu_output: "mean" or "instantaneous" sample convention.
        imu_offset: IMU distance from the pivot along the bar [m].
        options: the kind's own options (kinds.Option names -> values).
        monitor: the input's InputMonitor, its line set to max_gap and restarted, its
            counts kept (a node's, across rebuilds); None: a new one.
        """
        if noise is None:
            raise ValueError('noise (FilterNoise) is required')
        self.spec = registered(kind)
        if imu_output not in ('mean', 'instantaneous'):
            raise ValueError(f"imu_output must be 'mean' or 'instantaneous', got {imu_output!r}")
        if not math.isfinite(imu_offset):
            raise ValueError(f'imu_offset must be finite, got {imu_offset!r}')
        if gap_policy not in ('predict', 'reset'):
            raise ValueError(f"gap_policy must be 'predict' or 'reset', got {gap_policy!r}")
        if not (max_gap > 0.0):
            raise ValueError(f'max_gap must be > 0, got {max_gap!r}')
        self.kind, self.noise = kind, noise
        self._bias_var0 = bias_prior_std(noise) ** 2
        self.sensor = TiltSensor(measurement, noise.sigma_a, float(g), imu_output == 'mean')
        self.max_gap, self.gap_policy = float(max_gap), gap_policy
        self.P0 = None if P0 is None else np.array(P0, dtype=float).reshape(2, 2)
        self.bias0 = float(bias0)
        self.imu_offset = float(imu_offset)
        setup = FilterSetup(noise, self.sensor, q_form, dict(options or {}))
        self.filter = self.spec.make(setup)
        # the filter's one-call step (protocol, optional); the lever-arm removal
        # needs the predicted rate before the tilt, so it takes the three calls
        self._fused = getattr(self.filter, 'step', None) if self.imu_offset == 0.0 else None
        self._prev_rate = 0.0
        self.counters = {reason: 0 for reason in REASONS}
        self.counters.update(accepted=0, updates=0, resets=0)
        # the input's time line and its jump rule (steps 3-5 of the module docstring)
        self.line = InputMonitor(self.max_gap) if monitor is None else monitor
        self.line.set_window(self.max_gap)
        self.line.reset()

    @property
    def measurement(self) -> str:
        """The tilt measurement, "atan2" or "asin"."""
        return self.sensor.measurement

    @property
    def g(self) -> float:
        """Gravity [m/s^2] of the tilt measurement."""
        return self.sensor.g

    @property
    def midpoint(self) -> bool:
        """The samples are interval means (imu_output "mean")."""
        return self.sensor.midpoint

    @property
    def last_stamp(self) -> Optional[float]:
        """Stamp [s] of the last accepted sample (None before the first)."""
        return self.line.last

    @last_stamp.setter
    def last_stamp(self, stamp_s: Optional[float]) -> None:
        self.line.last = stamp_s  # the batch path (batch.py): no missing-sample count

    # ----------------------------------------------------------------- public
    def reset(self) -> None:
        """Forget the state (counters are kept)."""
        self.filter.reset()
        self.line.reset()

    def process(
        self, stamp_s: float, gyro_x: float, f_y: float, f_z: float, saturated: bool = False
    ) -> Union[Result, Rejection]:
        """One IMU sample: stamp [s], gyro_x [rad/s], f_y, f_z [m/s^2].

        ``saturated``: the caller's accelerometer-saturation flag.
        """
        stamp_s, gyro_x, f_y, f_z = float(stamp_s), float(gyro_x), float(f_y), float(f_z)
        isfinite = math.isfinite
        if not (isfinite(stamp_s) and isfinite(gyro_x) and isfinite(f_y) and isfinite(f_z)):
            return self._reject(stamp_s, 'nonfinite')
        try:
            if not self.filter.initialized:
                return self._initialise(stamp_s, gyro_x, f_y, f_z, saturated, 'init')
            dt = stamp_s - self.line.last
            verdict = self.line.check(stamp_s)
            if verdict == STEP:
                return self._step(stamp_s, dt, gyro_x, f_y, f_z, saturated)
            return self._jump(verdict, stamp_s, dt, gyro_x, f_y, f_z, saturated)
        except (ValueError, np.linalg.LinAlgError) as exc:
            # Finite but absurd data (|f| ~ 1e308 underflows R to 0, ...):
            # the filter refuses it; start over rather than publish garbage.
            self.reset()
            return self._reject(stamp_s, 'numerical', str(exc))

    # ---------------------------------------------------------------- helpers
    def _jump(self, verdict, stamp_s, dt, gyro_x, f_y, f_z, saturated):
        """Steps 3-5 of the module docstring: any verdict of the time line but STEP."""
        if verdict == DUPLICATE or verdict == HELD:  # counted as 'duplicate_stamp', 'stamp_jump'
            held = f'{dt:+.6g} s from the last sample; held until confirmed'
            return self._reject(stamp_s, verdict, held if verdict == HELD else '')
        self.counters[verdict] += 1  # 'time_backwards' or 'gap': confirmed by a second sample
        if verdict == BACK or self.gap_policy == 'reset':
            return self._restart(stamp_s, gyro_x, f_y, f_z, saturated)
        return self._step(stamp_s, dt, gyro_x, f_y, f_z, saturated)

    def clock_reset(self) -> None:
        """The time base itself went backwards (/clock, a looping bag): start over."""
        self.counters['time_backwards'] += 1
        self.reset()

    def _force(self, f_y, f_z, rate, rate_prev, dt):
        """Specific force with the lever arm removed and its variances (leverarm.py)."""
        n = self.noise
        if self.imu_offset == 0.0 or dt is None:
            v = n.sigma_a * n.sigma_a
            return f_y, f_z, v, v
        rate_var = n.sigma_v * n.sigma_v / dt
        bias_var = float(self.filter.P[1, 1]) if self.filter.estimates_bias else 0.0
        return remove_lever_arm(
            f_y, f_z, rate, rate_prev, dt, self.imu_offset, n.sigma_a, rate_var, bias_var
        )

    def _restart(self, stamp_s, gyro_x, f_y, f_z, saturated):
        self.counters['resets'] += 1
        self.reset()
        return self._initialise(stamp_s, gyro_x, f_y, f_z, saturated, 'reset')

    def _initialise(self, stamp_s, gyro_x, f_y, f_z, saturated, event):
        if saturated:
            return self._reject(stamp_s, 'saturated', 'cannot initialise from a saturated sample')
        rate0 = gyro_x - self.bias0
        fy, fz, _, _ = self._force(f_y, f_z, rate0, rate0, None)
        meas = self.sensor.measure(fy, fz)
        if meas.flags & TiltFlag.LOW_NORM:
            return self._reject(stamp_s, 'low_norm', 'cannot initialise in free fall')
        if meas.flags & TiltFlag.CLIPPED:
            self.counters['clipped'] += 1
        # no midpoint shift: dt unknown, rate dt/2 << sqrt(R)
        P0 = self.P0 if self.P0 is not None else np.diag([meas.R, self._bias_var0])
        self.filter.start(meas, self.bias0, P0)
        self._prev_rate = rate0
        self.line.accept(stamp_s)
        self.counters['accepted'] += 1
        return self._result(stamp_s, gyro_x, 0.0, 0.0, 0.0, False, event, meas.flags)

    def _step(self, stamp_s, dt, gyro_x, f_y, f_z, saturated):
        if self._fused is not None and not saturated:  # the common case, one call
            return self._fused_step(stamp_s, dt, gyro_x, f_y, f_z)
        f = self.filter
        f.predict(gyro_x, dt)
        self.line.accept(stamp_s)
        self.counters['accepted'] += 1
        rate = f.rate_estimate(gyro_x)
        prev, self._prev_rate = self._prev_rate, rate
        if saturated:
            self.counters['saturated'] += 1
            return self._result(stamp_s, gyro_x, 0.0, 0.0, 0.0, False, 'predict')
        if self.imu_offset != 0.0:
            fy, fz, vy, vz = self._force(f_y, f_z, rate, prev, dt)
        else:
            fy, fz, vy, vz = f_y, f_z, None, None
        meas = self.sensor.measure(fy, fz, vy, vz)
        if meas.flags:  # fast path: flags == OK (0)
            if meas.flags & TiltFlag.LOW_NORM:
                self.counters['low_norm'] += 1
                return self._result(stamp_s, gyro_x, 0.0, 0.0, 0.0, False, 'predict', meas.flags)
            if meas.flags & TiltFlag.CLIPPED:
                self.counters['clipped'] += 1
        nu, S, nis = f.correct(meas, fy, fz, vy, vz, rate, dt)
        self.counters['updates'] += 1
        return self._result(stamp_s, gyro_x, nu, S, nis, True, 'update', meas.flags)

    def _fused_step(self, stamp_s, dt, gyro_x, f_y, f_z):
        """``_step`` with predict, tilt and correct in the filter's one call (the
        same steps, counted in the same order)."""
        flags, err, nu, S, nis, theta, bias, P, ab = self._fused(gyro_x, dt, f_y, f_z)
        self.line.accept(stamp_s)
        counters = self.counters
        counters['accepted'] += 1
        updated, event = True, 'update'
        if flags:
            if flags & TiltFlag.LOW_NORM:
                counters['low_norm'] += 1
                nu = S = nis = 0.0
                updated, event = False, 'predict'
            elif flags & TiltFlag.CLIPPED:
                counters['clipped'] += 1
        if updated:
            if err is not None:
                raise err
            counters['updates'] += 1
        return self._publish(stamp_s, gyro_x, theta, bias, P, ab, nu, S, nis, updated, event,
                             FLAGS[flags])  # fmt: skip

    def _result(self, stamp_s, gyro_x, nu, S, nis, updated, event, flags=TiltFlag.OK):
        f = self.filter
        return self._publish(stamp_s, gyro_x, f.theta, f.bias, f.P, f.accel_bias, nu, S, nis,
                             updated, event, flags)  # fmt: skip

    def _publish(self, stamp_s, gyro_x, theta, bias, P, ab, nu, S, nis, updated, event, flags):
        """The Result of the filter state (theta, bias, P, accel_bias or None)."""
        omega = gyro_x - bias  # protocol: rate_estimate(u) = u - b_hat
        check = nis if ab is None else nis + ab[0] + ab[1]
        # Finite-but-absurd inputs (1e308 rad/s) can overflow: never publish it.
        # One sum tests all values: inf/NaN propagate through it (an infinite S
        # shows in P), and a sum of finite terms only overflows if they are
        # ~1e307 (absurd too).  P.item(1) is P[0, 1], item(-1) P[-1, -1].
        p01 = P.item(1) if P.size > 1 else 0.0
        if not math.isfinite(theta + bias + omega + check + P.item(0) + p01 + P.item(-1)):
            self.reset()
            return self._reject(stamp_s, 'numerical', 'non-finite filter output')
        # positional: cheaper than keywords, once per sample
        return Result(stamp_s, theta, omega, bias, P, nu, S, nis, updated, event, flags, ab,
                      self.spec.nis_dof)  # fmt: skip

    def _reject(self, stamp_s, reason, detail=''):
        self.counters[reason] += 1
        self.line.refuse(stamp_s)  # received, not missing (stamps.py)
        return Rejection(stamp=stamp_s, reason=reason, detail=detail)
