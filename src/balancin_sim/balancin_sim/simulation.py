"""Closed-loop seesaw simulation: plant + PID + reference + perfect IMU.

This is the only module the ROS node needs.  Each physics step (rate
``params.physics_rate``) the controller reads the true angle and the
reference at the current time, commands thrusts, and the plant advances one
step.  Every ``decimation = physics_rate / output_rate`` steps a frozen
``Sample`` is produced.  Time is exact: ``t = step_count / physics_rate``.

IMU output convention (``imu_output``):

* ``"mean"`` (default): the perfect IMU sample stamped t_k is the mean over
  the output interval (t_{k-1}, t_k] -- delta-angle / T and delta-velocity
  / T, as integrating MEMS IMUs define their output -- computed from the
  ``decimation`` physics sub-steps (kinematics.interval_mean_reading).
  This is the convention the filters of balancin_kf integrate.
* ``"instantaneous"``: the value at t_k (kinematics.imu_reading).  During a
  step (large alpha) its gyro differs from the interval mean by about
  alpha T / 2, i.e. the integrated angle by alpha T^2 / 2 per sample.

Ground truth (theta, omega, alpha, quaternion) is always the instant t_k.
A sample taken before any output interval (the initial sample, or after
external ``step()`` calls) falls back to the instantaneous reading.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np

from balancin_common.validate import check_range

from .controller import PidController, PidGains
from .kinematics import imu_reading, interval_mean_reading
from .reference import default_reference
from .seesaw import Seesaw, SeesawParams


@dataclass(frozen=True)
class Sample:
    """State at one output instant (SI units, REP-103 frames).

    t [s]; theta [rad]; omega [rad/s]; alpha [rad/s^2] (mean over the last
    physics step); effort [N m] = rotor torque l (T1 - T2) of the last
    step (excludes damping, gravity and disturbance); reference [rad] at t;
    thrust1, thrust2 [N] actual thrusts; imu_quaternion (x, y, z, w) at t;
    imu_gyro (3,) [rad/s] body frame; imu_specific_force (3,) [m/s^2] body
    frame, at the IMU mount point -- both the mean over (t - T, t] by
    default (``imu_output``, module docstring).
    """

    t: float
    theta: float
    omega: float
    alpha: float
    effort: float
    reference: float
    thrust1: float
    thrust2: float
    imu_quaternion: tuple
    imu_gyro: tuple
    imu_specific_force: tuple


SAMPLE_FIELDS = tuple(f.name for f in fields(Sample))

IMU_OUTPUTS = ('mean', 'instantaneous')


def decimation_for(physics_rate: float, output_rate: float) -> int:
    """Integer number of physics steps per output, or ValueError."""
    try:
        ratio = physics_rate / float(output_rate)
    except (TypeError, ValueError, ZeroDivisionError):
        ratio = math.nan
    n = round(ratio) if math.isfinite(ratio) and ratio > 0 else 0
    if n < 1 or abs(ratio - n) > 1e-9 * ratio:
        examples = ', '.join(f'{physics_rate / k:g}' for k in (1, 2, 4, 5, 10, 20, 50, 100))
        raise ValueError(
            f'output_rate must be physics_rate/n for an integer n >= 1 '
            f'(physics_rate = {physics_rate:g} Hz: e.g. {examples}), '
            f'got {output_rate!r}'
        )
    return int(n)


class Simulation:
    """Seesaw closed loop with decimated output.

    Args:
        params: plant parameters (fixed for the life of the object).
        controller_gains: PID gains (changeable with ``set_gains``).
        reference: callable theta_ref(t) [rad] of the time since it was set
            (default: square wave +-10 deg, period 8 s).
        imu_offset: IMU mount distance r along body +y from the pivot [m].
        output_rate: sample rate [Hz]; must be physics_rate / n.
        theta0, omega0: initial state [rad], [rad/s].
        imu_output: "mean" (interval mean, default) or "instantaneous"
            (module docstring).
    """

    def __init__(
        self,
        params: SeesawParams | None = None,
        controller_gains: PidGains | None = None,
        reference=None,
        imu_offset: float = 0.0,
        output_rate: float = 100.0,
        theta0: float = 0.0,
        omega0: float = 0.0,
        imu_output: str = 'mean',
    ):
        if imu_output not in IMU_OUTPUTS:
            raise ValueError(f'imu_output must be one of {IMU_OUTPUTS}, got {imu_output!r}')
        self.imu_output = imu_output
        self._mean_imu = None  # (step_count, ImuReading) of the last interval
        self.params = params if params is not None else SeesawParams()
        self.decimation = decimation_for(self.params.physics_rate, output_rate)
        self.output_rate = self.params.physics_rate / self.decimation
        check_range('imu_offset', imu_offset)
        self.imu_offset = float(imu_offset)
        self.plant = Seesaw(self.params, theta0, omega0)
        self.controller = PidController(controller_gains, self.params)
        self._reference = default_reference()
        self._ref_start = 0
        if reference is not None:
            self.set_reference(reference)

    @property
    def t(self) -> float:
        """Current simulated time [s] (exact)."""
        return self.plant.t

    def reference_at(self, step_count: int) -> float:
        """Reference [rad] at the given physics step index."""
        tau = (step_count - self._ref_start) / self.params.physics_rate
        return float(self._reference(tau))

    def set_reference(self, reference, restart: bool = True) -> None:
        """Replace the reference profile live.

        With ``restart`` the profile's time origin is now (a chirp starts
        sweeping, a step's t0 counts from now); otherwise it is t = 0.
        """
        if not callable(reference):
            raise ValueError(f'reference must be a callable theta_ref(t), got {reference!r}')
        self._reference = reference
        self._ref_start = self.plant.step_count if restart else 0

    def set_gains(self, gains: PidGains) -> None:
        """Replace the PID gains live (integral state kept)."""
        self.controller.set_gains(gains)

    def set_disturbance_std(self, std: float) -> None:
        """Change the disturbance torque standard deviation [N m] live."""
        self.plant.set_disturbance_std(std)
        self.params = self.plant.params

    def step(self) -> None:
        """One physics step: control update then plant step."""
        k = self.plant.step_count
        t1, t2 = self.controller.update(self.plant.theta, self.reference_at(k))
        self.plant.step(t1, t2)

    def sample(self) -> Sample:
        """Sample of the current state without advancing."""
        s = self.plant
        mean = self._mean_imu
        if mean is not None and mean[0] == s.step_count:
            q, w, f = mean[1]
        else:
            q, w, f = imu_reading(s.theta, s.omega, s.alpha, self.imu_offset, self.params.g)
        return Sample(
            t=s.t,
            theta=s.theta,
            omega=s.omega,
            alpha=s.alpha,
            effort=s.tau,
            reference=self.reference_at(s.step_count),
            thrust1=s.thrust1,
            thrust2=s.thrust2,
            imu_quaternion=tuple(float(x) for x in q),
            imu_gyro=tuple(float(x) for x in w),
            imu_specific_force=tuple(float(x) for x in f),
        )

    def advance_to_next_output(self) -> Sample:
        """Run ``decimation`` physics steps and return the new Sample."""
        if self.imu_output == 'instantaneous':
            for _ in range(self.decimation):
                self.step()
            return self.sample()
        p = self.plant
        th, om = [p.theta], [p.omega]
        for _ in range(self.decimation):
            self.step()
            th.append(p.theta)
            om.append(p.omega)
        self._mean_imu = (
            p.step_count,
            interval_mean_reading(th, om, self.params.dt, self.imu_offset, self.params.g),
        )
        return self.sample()

    def run(self, duration: float, include_initial: bool = True) -> dict:
        """Run for ``duration`` [s] and return a dict of numpy arrays.

        ``round(duration * output_rate)`` outputs are produced (the current
        state first when ``include_initial``).  Keys are the Sample field
        names; scalars give shape (N,), the IMU vectors (N, 4) / (N, 3).
        """
        check_range('duration', duration, 0.0)
        n = int(round(duration * self.output_rate))
        samples = [self.sample()] if include_initial else []
        samples += [self.advance_to_next_output() for _ in range(n)]
        return _stack(samples)


_VECTOR_FIELDS = {'imu_quaternion': 4, 'imu_gyro': 3, 'imu_specific_force': 3}


def _stack(samples) -> dict:
    """Dict of arrays from a list of Samples (vectors as (N, k))."""
    out = {}
    for name in SAMPLE_FIELDS:
        arr = np.array([getattr(s, name) for s in samples], dtype=float)
        if name in _VECTOR_FIELDS:
            arr = arr.reshape(len(samples), _VECTOR_FIELDS[name])
        out[name] = arr
    return out
