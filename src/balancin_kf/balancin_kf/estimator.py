"""TiltEstimator: sample validation + tilt measurement + KF/CF, no ROS types.

One call per IMU sample: ``process(stamp_s, gyro_x, f_y, f_z, saturated)``
returns a ``Result`` (state to publish) or a ``Rejection`` (nothing to
publish, state unchanged).  Counters by reason are in ``counters``.

Order of checks for a sample at stamp t_k (previous accepted stamp t_{k-1}):

1. any input NaN/Inf                  -> Rejection "nonfinite"
2. not initialised                    -> initialise from the accelerometer
                                         tilt (Result event "init"); a
                                         saturated first sample -> Rejection
                                         "saturated" (no tilt to start from)
3. dt = t_k - t_{k-1} == 0            -> Rejection "duplicate_stamp"
4. dt < 0 or dt > max_gap, the first  -> Rejection "stamp_jump": one stray
   sample of such a jump                 stamp (0, 1e5 s, a glitch) must not
                                         throw the filter state away, so the
                                         jump is held as *pending* and the
                                         state kept
5. the next sample lies within max_gap of the pending one (the jump is
   confirmed by consecutive samples) -> dt < 0: count "time_backwards",
   reset and re-initialise on it (event "reset"); dt > max_gap: count "gap",
   gap_policy "reset" re-initialises, "predict" predicts over the whole gap
   (P grows with dt).  A sample back on the old time line instead clears the
   pending jump (it was an isolated outlier).  ``clock_reset()`` (a /clock that
   went backwards, a bag that loops) confirms a jump at once.
6. predict(u = gyro_x of *this* sample, dt)
7. saturated (accelerometer)          -> count "saturated", skip the update
   LOW_NORM tilt (free fall)          -> count "low_norm", skip the update
   else update (asin CLIPPED is counted as "clipped" and still used, with
   its inflated R)

Rate hold convention: the gyro sample stamped t_k is taken as the mean rate
over (t_{k-1}, t_k] -- what an integrating / low-pass-filtered MEMS output
gives -- so it drives the prediction *into* t_k ("current sample").  The
bias-corrected rate output is omega = gyro_x(t_k) - b_hat.

Accelerometer convention (``imu_output``): "mean" (default, the simulator's
and integrating IMUs' output) -- the specific force is the mean over the same
interval, so its tilt is the tilt at the midpoint; the tilt filters use
z = theta_M + omega_hat dt / 2 (tilt.midpoint_to_stamp) and the bias-aware
EKF evaluates h at the midpoint (bias_kalman.py).  "instantaneous": no shift.

Kinds: "kalman" = the course filter x = [theta, b] (with ``consider`` on,
default, the accelerometer bias is a Schmidt consider state, consider.py:
P includes the error it cannot remove); "bias_kalman" = the EKF with the
accelerometer biases in the state (bias_kalman.py, P 4x4, ``accel_bias``
in the Result, NIS with 2 dof); "complementary" (with ``consider`` on,
default, its P includes the b tau and accelerometer-bias offsets it never
removes, complementary.BiasOffsets).

``imu_offset`` r != 0: the lever-arm terms r omega^2, r alpha are removed
with the bias-corrected gyro and their noise added to R (leverarm.py).

When no update happened (``updated`` False) innovation, S and NIS are 0.0.
Outputs are never NaN: if the filter state ever became non-finite or P lost
definiteness, the estimator resets and returns Rejection "numerical".
"""

from __future__ import annotations

import math
from typing import NamedTuple, Optional, Union

import numpy as np

from balancin_common.stampline import BACK, DUPLICATE, HELD, STEP, StampLine

from .bias_kalman import BiasAwareTiltFilter, initial_covariance
from .complementary import BiasOffsets, ComplementaryFilter
from .consider import ConsiderTiltFilter
from .kalman import TiltKalmanFilter
from .leverarm import remove_lever_arm
from .noise import STANDARD_GRAVITY, AccelBiasModel, FilterNoise
from .tilt import TiltFlag, measure_tilt, midpoint_to_stamp, sensitivity, tilt_with_variances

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

DEFAULT_BIAS_SIGMA0 = math.radians(1.0)  # rad/s, prior bias std if P0 is None

KINDS = ('kalman', 'bias_kalman', 'complementary')
#: the saturation rule of every caller (node, offline pipeline, report replay): a
#: reading at or above this fraction of the sensor's full scale counts as saturated
SATURATION_FRACTION = 1.0 - 1e-9


def _has_bias(noise: FilterNoise) -> bool:
    return noise.accel_bias is not None and not noise.accel_bias.is_zero()


class Result(NamedTuple):
    """Estimate after one accepted sample (immutable; a NamedTuple because it is
    built once per sample and a frozen dataclass costs ~2 us more to build).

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
        kind: str = 'kalman',
        noise: Optional[FilterNoise] = None,
        measurement: str = 'atan2',
        max_gap: float = 0.25,
        gap_policy: str = 'predict',
        P0=None,
        bias0: float = 0.0,
        g: float = STANDARD_GRAVITY,
        q_form: str = 'exact',
        tau: Optional[float] = None,
        consider: bool = True,
        imu_output: str = 'mean',
        imu_offset: float = 0.0,
    ):
        """Args:
        kind: "kalman", "bias_kalman" or "complementary".
        noise: FilterNoise (required).  For the CF, noise.dt (or tau) sets tau.
        measurement: "atan2" or "asin" (tilt.py).
        max_gap: largest accepted stamp step [s] before the gap policy.
        gap_policy: "predict" or "reset".
        P0: initial 2x2 covariance; None -> diag(R of the first tilt,
            (1 deg/s)^2).
        bias0: initial (CF: fixed) gyro bias [rad/s].
        g: gravity [m/s^2] for asin and the CF's level tilt std.
        q_form: KF process noise form ("exact" | "first_order").
        tau: CF time constant [s]; None -> crossover_tau at noise.dt.
        consider: kalman: consider the accelerometer bias of
            noise.accel_bias (no effect when it is None or zero);
            complementary: publish P with the gyro and accelerometer biases
            it never removes (complementary.BiasOffsets); no effect on the
            other kinds and on any estimate.
        imu_output: "mean" or "instantaneous" sample convention.
        imu_offset: IMU distance from the pivot along the bar [m].
        """
        if noise is None:
            raise ValueError('noise (FilterNoise) is required')
        if kind not in KINDS:
            raise ValueError(f'kind must be one of {KINDS}, got {kind!r}')
        if imu_output not in ('mean', 'instantaneous'):
            raise ValueError(f"imu_output must be 'mean' or 'instantaneous', got {imu_output!r}")
        if not math.isfinite(imu_offset):
            raise ValueError(f'imu_offset must be finite, got {imu_offset!r}')
        if measurement not in ('atan2', 'asin'):
            raise ValueError(f"measurement must be 'atan2' or 'asin', got {measurement!r}")
        if gap_policy not in ('predict', 'reset'):
            raise ValueError(f"gap_policy must be 'predict' or 'reset', got {gap_policy!r}")
        if not (max_gap > 0.0):
            raise ValueError(f'max_gap must be > 0, got {max_gap!r}')
        self.kind, self.noise, self.measurement = kind, noise, measurement
        self.max_gap, self.gap_policy, self.g = float(max_gap), gap_policy, float(g)
        self.P0 = None if P0 is None else np.array(P0, dtype=float).reshape(2, 2)
        self.bias0 = float(bias0)
        self.midpoint = imu_output == 'mean'
        self.imu_offset = float(imu_offset)
        self.consider = bool(consider) and kind == 'kalman' and _has_bias(noise)
        self._cf_consider = bool(consider) and kind == 'complementary'
        self.filter = self._make_filter(kind, noise, q_form, tau)
        self._prev_rate = 0.0
        self.counters = {reason: 0 for reason in REASONS}
        self.counters.update(accepted=0, updates=0, resets=0)
        # the input's time line and its jump rule (steps 3-5 of the module docstring)
        self._line = StampLine(self.max_gap)

    @property
    def _last_stamp(self) -> Optional[float]:
        """Stamp [s] of the last accepted sample (None before the first)."""
        return self._line.last

    @_last_stamp.setter
    def _last_stamp(self, stamp_s: Optional[float]) -> None:
        self._line.last = stamp_s

    def _make_filter(self, kind, noise, q_form, tau):
        if kind == 'kalman' and self.consider:
            return ConsiderTiltFilter(
                noise.sigma_v, noise.sigma_u, noise.accel_bias, q_form=q_form, g=self.g
            )
        if kind == 'kalman':
            return TiltKalmanFilter(noise.sigma_v, noise.sigma_u, q_form=q_form)
        if kind == 'bias_kalman':
            model = noise.accel_bias if noise.accel_bias is not None else AccelBiasModel()
            sb, tau = noise.gyro_gm
            gm = (sb, tau, noise.gyro_bias_walk) if math.isfinite(tau) and sb > 0.0 else None
            return BiasAwareTiltFilter(
                noise.sigma_v,
                noise.sigma_u,
                model,
                q_form=q_form,
                g=self.g,
                midpoint=self.midpoint,
                gyro_gm=gm,
            )
        if tau is None and noise.dt is None:
            raise ValueError('complementary filter needs tau or noise.dt')
        dt = noise.dt if noise.dt is not None else 0.01
        return ComplementaryFilter.from_noise(
            noise.sigma_v,
            noise.sigma_u,
            noise.sigma_theta_level(self.g),
            dt,
            tau,
            offsets=self._cf_offsets(noise) if self._cf_consider else None,
        )

    def _cf_offsets(self, noise):
        """The CF's considered biases: the catalog's, unless P0 sets the gyro's."""
        ab = noise.accel_bias if noise.accel_bias is not None else AccelBiasModel()
        return BiasOffsets(
            gyro_var=None if self.P0 is not None else noise.gyro_bias_var,
            gyro_walk=noise.gyro_bias_walk,
            accel_var=(ab.prior_var(0), ab.prior_var(1)),
            accel_walk=(ab.walk_rate(0), ab.walk_rate(1)),
            measurement=self.measurement,
            g=self.g,
        )

    # ----------------------------------------------------------------- public
    def reset(self) -> None:
        """Forget the state (counters are kept)."""
        self.filter.reset()
        self._line.reset()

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
            return self._dispatch(stamp_s, gyro_x, f_y, f_z, saturated)
        except (ValueError, np.linalg.LinAlgError) as exc:
            # Finite but absurd data (|f| ~ 1e308 underflows R to 0, ...):
            # the filter refuses it; start over rather than publish garbage.
            self.reset()
            return self._reject(stamp_s, 'numerical', str(exc))

    # ---------------------------------------------------------------- helpers
    def _dispatch(self, stamp_s, gyro_x, f_y, f_z, saturated):
        if not self.filter.initialized:
            return self._initialise(stamp_s, gyro_x, f_y, f_z, saturated, 'init')
        dt = stamp_s - self._last_stamp
        verdict = self._line.check(stamp_s)
        if verdict == STEP:
            return self._step(stamp_s, dt, gyro_x, f_y, f_z, saturated)
        if verdict == DUPLICATE:
            return self._reject(stamp_s, 'duplicate_stamp')
        if verdict == HELD:
            return self._reject(
                stamp_s, 'stamp_jump', f'{dt:+.6g} s from the last sample; held until confirmed'
            )
        if verdict == BACK:  # two consecutive samples on the new time line: a real jump
            self.counters['time_backwards'] += 1
            return self._restart(stamp_s, gyro_x, f_y, f_z, saturated)
        self.counters['gap'] += 1
        if self.gap_policy == 'reset':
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
        bias_var = float(self.filter.P[1, 1]) if self.kind != 'complementary' else 0.0
        return remove_lever_arm(
            f_y, f_z, rate, rate_prev, dt, self.imu_offset, n.sigma_a, rate_var, bias_var
        )

    def _sensitivity(self, theta):
        """h_c = d theta_M / d b_a at the tilt estimate (not at the noisy force:
        a jittering H_p would feed noise into the gyro-bias gain)."""
        g = self.g
        return sensitivity(self.measurement, g * math.sin(theta), g * math.cos(theta), g)

    def _tilt(self, f_y, f_z, var_y=None, var_z=None):
        if var_y is None or var_y == var_z:
            sigma = self.noise.sigma_a if var_y is None else math.sqrt(var_y)
            return measure_tilt(self.measurement, f_y, f_z, sigma, self.g)
        return tilt_with_variances(self.measurement, f_y, f_z, var_y, var_z, self.g)

    def _restart(self, stamp_s, gyro_x, f_y, f_z, saturated):
        self.counters['resets'] += 1
        self.reset()
        return self._initialise(stamp_s, gyro_x, f_y, f_z, saturated, 'reset')

    def _initialise(self, stamp_s, gyro_x, f_y, f_z, saturated, event):
        if saturated:
            return self._reject(stamp_s, 'saturated', 'cannot initialise from a saturated sample')
        rate0 = gyro_x - self.bias0
        fy, fz, vy, vz = self._force(f_y, f_z, rate0, rate0, None)
        meas = self._tilt(fy, fz)
        if meas.flags & TiltFlag.LOW_NORM:
            return self._reject(stamp_s, 'low_norm', 'cannot initialise in free fall')
        if meas.flags & TiltFlag.CLIPPED:
            self.counters['clipped'] += 1
        theta0 = meas.theta  # no midpoint shift: dt unknown, rate dt/2 << sqrt(R)
        P0 = self.P0 if self.P0 is not None else np.diag([meas.R, DEFAULT_BIAS_SIGMA0**2])
        hc0 = self._sensitivity(meas.theta)
        if self.kind == 'bias_kalman':
            P = initial_covariance(P0[0, 0], P0[1, 1], self.filter.bias_model, hc0)
            P[0, 1] = P[1, 0] = P0[0, 1]
            self.filter.initialize(theta0, self.bias0, P)
        elif self.consider:
            self.filter.initialize(theta0, self.bias0, P0, hc0)
        else:
            self.filter.initialize(theta0, self.bias0, P0)
        self._prev_rate = rate0
        self._last_stamp = stamp_s
        self.counters['accepted'] += 1
        return self._result(stamp_s, gyro_x, 0.0, 0.0, False, event, meas.flags)

    def _step(self, stamp_s, dt, gyro_x, f_y, f_z, saturated):
        f = self.filter
        f.predict(gyro_x, dt)
        self._last_stamp = stamp_s
        self.counters['accepted'] += 1
        rate = f.rate_estimate(gyro_x)
        prev, self._prev_rate = self._prev_rate, rate
        if saturated:
            self.counters['saturated'] += 1
            return self._result(stamp_s, gyro_x, 0.0, 0.0, False, 'predict')
        if self.imu_offset != 0.0:
            fy, fz, vy, vz = self._force(f_y, f_z, rate, prev, dt)
        else:
            fy, fz, vy, vz = f_y, f_z, None, None
        if vy is None:  # the common case, one call less
            meas = measure_tilt(self.measurement, fy, fz, self.noise.sigma_a, self.g)
        else:
            meas = self._tilt(fy, fz, vy, vz)
        if meas.flags:  # fast path: flags == OK (0)
            if meas.flags & TiltFlag.LOW_NORM:
                self.counters['low_norm'] += 1
                return self._result(stamp_s, gyro_x, 0.0, 0.0, False, 'predict', meas.flags)
            if meas.flags & TiltFlag.CLIPPED:
                self.counters['clipped'] += 1
        if self.kind == 'bias_kalman':
            if vy is None:
                vy = vz = self.noise.sigma_a * self.noise.sigma_a
            nu, S = f.update(fy, fz, vy, vz)
        else:
            z = midpoint_to_stamp(meas.theta, rate, dt) if self.midpoint else meas.theta
            if self.consider:
                nu, S = f.update(z, meas.R, self._sensitivity(f.theta))
            else:
                nu, S = f.update(z, meas.R)
        self.counters['updates'] += 1
        return self._result(stamp_s, gyro_x, nu, S, True, 'update', meas.flags)

    def _result(self, stamp_s, gyro_x, nu, S, updated, event, flags=TiltFlag.OK):
        f = self.filter
        theta, bias, P = f.theta, f.bias, f.P
        omega = f.rate_estimate(gyro_x)
        accel_bias, dof = None, 1
        if self.kind == 'bias_kalman':
            ab = f.accel_bias
            accel_bias, dof = (float(ab[0]), float(ab[1])), 2
            if updated:
                nis = f.nis
                check = nis + float(nu[0] + nu[1] + S[0, 0] + S[1, 1] + ab[0] + ab[1])
            else:
                nis, check = 0.0, float(ab[0] + ab[1])
        else:
            nis = nu * nu / S if updated else 0.0  # Python floats: overflow -> inf, no warning
            check = nu + S + nis
        # Finite-but-absurd inputs (1e308 rad/s) can overflow: never publish it.
        # One sum tests all values: inf/NaN propagate through it, and a
        # sum of finite terms only overflows if they are ~1e307 (absurd too).
        if not math.isfinite(theta + bias + omega + check + P[0, 0] + P[0, 1] + P[1, 1]):
            self.reset()
            return self._reject(stamp_s, 'numerical', 'non-finite filter output')
        # positional: a NamedTuple built from keywords costs ~0.3 us more per sample
        return Result(
            stamp_s, theta, omega, bias, P, nu, S, nis, updated, event, flags, accel_bias, dof
        )

    def _reject(self, stamp_s, reason, detail=''):
        self.counters[reason] += 1
        return Rejection(stamp=stamp_s, reason=reason, detail=detail)
