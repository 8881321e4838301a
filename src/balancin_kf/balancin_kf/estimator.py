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
4. dt < 0                             -> count "time_backwards", reset, and
                                         re-initialise on this sample
                                         (Result event "reset")
5. dt > max_gap                       -> count "gap"; gap_policy "reset":
                                         re-initialise (event "reset");
                                         "predict": predict over the whole gap
                                         (P grows with dt) and go on
6. predict(u = gyro_x of *this* sample, dt)
7. saturated (accelerometer)          -> count "saturated", skip the update
   LOW_NORM tilt (free fall)          -> count "low_norm", skip the update
   else update (asin CLIPPED is counted as "clipped" and still used, with
   its inflated R)

Rate hold convention: the gyro sample stamped t_k is taken as the mean rate
over (t_{k-1}, t_k] -- what an integrating / low-pass-filtered MEMS output
gives -- so it drives the prediction *into* t_k ("current sample").  The
bias-corrected rate output is omega = gyro_x(t_k) - b_hat.

When no update happened (``updated`` False) innovation, S and NIS are 0.0.
Outputs are never NaN: if the filter state ever became non-finite or P lost
definiteness, the estimator resets and returns Rejection "numerical".
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Optional, Union

import numpy as np

from .complementary import ComplementaryFilter
from .kalman import TiltKalmanFilter
from .noise import STANDARD_GRAVITY, FilterNoise
from .tilt import TiltFlag, measure_tilt

REASONS = (
    'nonfinite',
    'duplicate_stamp',
    'time_backwards',
    'gap',
    'saturated',
    'low_norm',
    'clipped',
    'numerical',
)

DEFAULT_BIAS_SIGMA0 = math.radians(1.0)  # rad/s, prior bias std if P0 is None


@dataclass(frozen=True)
class Result:
    """Estimate after one accepted sample.

    stamp [s], theta [rad], omega = bias-corrected rate [rad/s], bias [rad/s],
    P 2x2 [[rad^2, rad^2/s], [rad^2/s, rad^2/s^2]], innovation [rad],
    S [rad^2], nis [-], updated (measurement used), event ("init", "reset",
    "update", "predict"), flags (TiltFlag of the measurement).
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


@dataclass(frozen=True)
class Rejection:
    """Sample not used: stamp [s] (may be NaN), reason in REASONS, detail text."""

    stamp: float
    reason: str
    detail: str = ''


class TiltEstimator:
    """Seesaw tilt estimator wrapping TiltKalmanFilter or ComplementaryFilter."""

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
    ):
        """Args:
        kind: "kalman" or "complementary".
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
        """
        if noise is None:
            raise ValueError('noise (FilterNoise) is required')
        if kind not in ('kalman', 'complementary'):
            raise ValueError(f"kind must be 'kalman' or 'complementary', got {kind!r}")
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
        self.filter = self._make_filter(kind, noise, q_form, tau)
        self.counters = {reason: 0 for reason in REASONS}
        self.counters.update(accepted=0, updates=0, resets=0)
        self._last_stamp: Optional[float] = None

    def _make_filter(self, kind, noise, q_form, tau):
        if kind == 'kalman':
            return TiltKalmanFilter(noise.sigma_v, noise.sigma_u, q_form=q_form)
        if tau is None and noise.dt is None:
            raise ValueError('complementary filter needs tau or noise.dt')
        dt = noise.dt if noise.dt is not None else 0.01
        return ComplementaryFilter.from_noise(
            noise.sigma_v, noise.sigma_u, noise.sigma_theta_level(self.g), dt, tau
        )

    # ----------------------------------------------------------------- public
    def reset(self) -> None:
        """Forget the state (counters are kept)."""
        self.filter.reset()
        self._last_stamp = None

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
        if dt == 0.0:
            return self._reject(stamp_s, 'duplicate_stamp')
        if dt < 0.0:
            self.counters['time_backwards'] += 1
            return self._restart(stamp_s, gyro_x, f_y, f_z, saturated)
        if dt > self.max_gap:
            self.counters['gap'] += 1
            if self.gap_policy == 'reset':
                return self._restart(stamp_s, gyro_x, f_y, f_z, saturated)
        return self._step(stamp_s, dt, gyro_x, f_y, f_z, saturated)

    def _tilt(self, f_y, f_z):
        return measure_tilt(self.measurement, f_y, f_z, self.noise.sigma_a, self.g)

    def _restart(self, stamp_s, gyro_x, f_y, f_z, saturated):
        self.counters['resets'] += 1
        self.reset()
        return self._initialise(stamp_s, gyro_x, f_y, f_z, saturated, 'reset')

    def _initialise(self, stamp_s, gyro_x, f_y, f_z, saturated, event):
        if saturated:
            return self._reject(stamp_s, 'saturated', 'cannot initialise from a saturated sample')
        meas = self._tilt(f_y, f_z)
        if meas.flags & TiltFlag.LOW_NORM:
            return self._reject(stamp_s, 'low_norm', 'cannot initialise in free fall')
        if meas.flags & TiltFlag.CLIPPED:
            self.counters['clipped'] += 1
        P0 = self.P0 if self.P0 is not None else np.diag([meas.R, DEFAULT_BIAS_SIGMA0**2])
        self.filter.initialize(meas.theta, self.bias0, P0)
        self._last_stamp = stamp_s
        self.counters['accepted'] += 1
        return self._result(stamp_s, gyro_x, 0.0, 0.0, False, event, meas.flags)

    def _step(self, stamp_s, dt, gyro_x, f_y, f_z, saturated):
        self.filter.predict(gyro_x, dt)
        self._last_stamp = stamp_s
        self.counters['accepted'] += 1
        if saturated:
            self.counters['saturated'] += 1
            return self._result(stamp_s, gyro_x, 0.0, 0.0, False, 'predict')
        meas = self._tilt(f_y, f_z)
        if meas.flags:  # fast path: flags == OK (0)
            if meas.flags & TiltFlag.LOW_NORM:
                self.counters['low_norm'] += 1
                return self._result(stamp_s, gyro_x, 0.0, 0.0, False, 'predict', meas.flags)
            if meas.flags & TiltFlag.CLIPPED:
                self.counters['clipped'] += 1
        nu, S = self.filter.update(meas.theta, meas.R)
        self.counters['updates'] += 1
        return self._result(stamp_s, gyro_x, nu, S, True, 'update', meas.flags)

    def _result(self, stamp_s, gyro_x, nu, S, updated, event, flags=TiltFlag.OK):
        f = self.filter
        theta, bias, P = f.theta, f.bias, f.P
        omega = f.rate_estimate(gyro_x)
        nis = nu * nu / S if updated else 0.0  # Python floats: overflow -> inf, no warning
        # Finite-but-absurd inputs (1e308 rad/s) can overflow: never publish it.
        # One sum tests all nine values: inf/NaN propagate through it, and a
        # sum of finite terms only overflows if they are ~1e307 (absurd too).
        if not math.isfinite(theta + bias + omega + nu + S + nis + P[0, 0] + P[0, 1] + P[1, 1]):
            self.reset()
            return self._reject(stamp_s, 'numerical', 'non-finite filter output')
        return Result(
            stamp=stamp_s,
            theta=theta,
            omega=omega,
            bias=bias,
            P=P,
            innovation=nu,
            S=S,
            nis=nis,
            updated=updated,
            event=event,
            flags=flags,
        )

    def _reject(self, stamp_s, reason, detail=''):
        self.counters[reason] += 1
        return Rejection(stamp=stamp_s, reason=reason, detail=detail)
