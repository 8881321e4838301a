"""PID angle controller producing differential rotor thrust.

Control law (runs every physics step, h = 1 / physics_rate)::

    e  = theta_ref - theta                                   [rad]
    P  = kp e
    D  = -kd * d(theta)/dt, low-pass filtered with time constant Tf
         (derivative on the measurement: a reference step gives no kick)
         discretised as D_k = (Tf D_{k-1} - kd (theta_k - theta_{k-1}))
                              / (Tf + h)        (backward Euler; Tf = 0 is
                                                 a plain backward difference)
    v  = P + I + D,     u = clip(v, -u_max, u_max)           [N m]
    T1 = T0 + u / (2 l),   T2 = T0 - u / (2 l)               [N]

so that the rotor torque l (T1 - T2) equals u.  The torque limit follows
from the thrust limits: ``u_max = 2 l min(thrust_max - T0, T0 - thrust_min)``.

Anti-windup of the integral state I [N m] (forward Euler, used next step):

* ``'back_calculation'`` (default): I += h (ki e + (u - v) / Tt), with
  tracking time Tt (default sqrt(Ti Td) = sqrt(kd / ki), or Ti = kp/ki when
  kd = 0);
* ``'conditional'``: I += h ki e only if u is not saturated or e drives u
  back out of saturation;
* ``'none'``: I += h ki e always (for comparison).

I is stored in torque units, so changing ki live is bumpless.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from balancin_common.validate import check_range

from .seesaw import SeesawParams

ANTI_WINDUP_MODES = ('back_calculation', 'conditional', 'none')


@dataclass(frozen=True)
class PidGains:
    """PID gains and thrust mixing settings.

    Attributes:
        kp: proportional gain [N m / rad], >= 0.
        ki: integral gain [N m / (rad s)], >= 0.
        kd: derivative gain [N m s / rad], >= 0.
        derivative_filter: Tf, derivative low-pass time constant [s], >= 0.
        anti_windup: one of ANTI_WINDUP_MODES.
        tracking_time: Tt for back-calculation [s], > 0, or None for the
            default sqrt(kd / ki) (kp / ki if kd = 0).
        base_thrust: T0 per rotor [N] or None for the midpoint of
            [thrust_min, thrust_max] (half of thrust_max when thrust_min = 0).
    """

    kp: float = 14.0
    ki: float = 4.0
    kd: float = 2.0
    derivative_filter: float = 0.005
    anti_windup: str = 'back_calculation'
    tracking_time: float | None = None
    base_thrust: float | None = None

    def __post_init__(self):
        self.validate()

    def validate(self) -> None:
        """Raise ValueError naming the first invalid field."""
        for name in ('kp', 'ki', 'kd', 'derivative_filter'):
            check_range(name, getattr(self, name), 0.0)
        if self.anti_windup not in ANTI_WINDUP_MODES:
            raise ValueError(
                f'anti_windup must be in {ANTI_WINDUP_MODES}, got {self.anti_windup!r}'
            )
        if self.tracking_time is not None:
            check_range('tracking_time', self.tracking_time, 0.0, math.inf, low_open=True)
        if self.base_thrust is not None:
            check_range('base_thrust', self.base_thrust, 0.0)

    def effective_tracking_time(self) -> float:
        """Tracking time Tt [s] used by back-calculation."""
        if self.tracking_time is not None:
            return float(self.tracking_time)
        if self.ki == 0:
            return math.inf
        if self.kd > 0:
            return math.sqrt(self.kd / self.ki)
        return self.kp / self.ki if self.kp > 0 else 1.0


class PidController:
    """PID on the true angle, output as per-rotor thrust commands [N]."""

    def __init__(self, gains: PidGains | None = None, params: SeesawParams | None = None):
        self.params = params if params is not None else SeesawParams()
        self._h = self.params.dt
        self.set_gains(gains if gains is not None else PidGains())
        self.reset()

    def set_gains(self, gains: PidGains) -> None:
        """Replace the gains live; integral and filter states are kept."""
        gains.validate()
        p = self.params
        t0 = gains.base_thrust
        if t0 is None:
            t0 = 0.5 * (p.thrust_min + p.thrust_max)
        check_range('base_thrust', t0, p.thrust_min, p.thrust_max)
        self.gains = gains
        self.base_thrust = float(t0)
        self.u_max = 2 * p.arm_length * min(p.thrust_max - t0, t0 - p.thrust_min)
        self._tt = gains.effective_tracking_time()

    def reset(self) -> None:
        """Clear the integral, derivative and previous-measurement states."""
        self.integral = 0.0
        self.derivative = 0.0
        self.proportional = 0.0
        self.u = 0.0
        self.u_unsaturated = 0.0
        self._prev_theta = None

    def _update_derivative(self, theta: float) -> float:
        """Filtered derivative term on the measurement [N m]."""
        g = self.gains
        if self._prev_theta is None:
            self._prev_theta = theta
        d_theta = theta - self._prev_theta
        self._prev_theta = theta
        tf = g.derivative_filter
        self.derivative = (tf * self.derivative - g.kd * d_theta) / (tf + self._h)
        return self.derivative

    def _update_integral(self, error: float, v: float, u: float) -> None:
        """Advance the integral state with the selected anti-windup."""
        g = self.gains
        inc = g.ki * error
        if g.anti_windup == 'back_calculation' and math.isfinite(self._tt):
            inc += (u - v) / self._tt
        elif g.anti_windup == 'conditional' and u != v:
            if error * v > 0:  # error pushes further into saturation
                inc = 0.0
        self.integral += self._h * inc

    def update(self, theta: float, theta_ref: float) -> tuple[float, float]:
        """One control step: angle and reference [rad] -> (T1, T2) [N]."""
        error = theta_ref - theta
        self.proportional = self.gains.kp * error
        d = self._update_derivative(theta)
        v = self.proportional + self.integral + d
        u = min(max(v, -self.u_max), self.u_max)
        self._update_integral(error, v, u)
        self.u_unsaturated, self.u = v, u
        return self.thrusts(u)

    def thrusts(self, u: float) -> tuple[float, float]:
        """Mix torque u [N m] into clipped thrusts (T1, T2) [N]."""
        p = self.params
        dt = u / (2 * p.arm_length)
        t1 = min(max(self.base_thrust + dt, p.thrust_min), p.thrust_max)
        t2 = min(max(self.base_thrust - dt, p.thrust_min), p.thrust_max)
        return t1, t2
