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

import numpy as np

from balancin_common.jit import jit
from balancin_common.validate import check_range

from .seesaw import SeesawParams, StateSlot

ANTI_WINDUP_MODES = ('back_calculation', 'conditional', 'none')


@dataclass(frozen=True)
class PidGains:
    """PID gains and thrust mixing settings."""

    kp: float = 14.0  # [N m / rad], >= 0
    ki: float = 4.0  # [N m / (rad s)], >= 0
    kd: float = 2.0  # [N m s / rad], >= 0
    derivative_filter: float = 0.005  # Tf [s], >= 0
    anti_windup: str = 'back_calculation'  # one of ANTI_WINDUP_MODES
    #: Tt of back-calculation [s], > 0; None: sqrt(kd / ki) (kp / ki if kd = 0)
    tracking_time: float | None = None
    #: T0 per rotor [N]; None: the midpoint of [thrust_min, thrust_max]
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


@jit
def thrust_mix(u, c):
    """Torque u [N m] mixed into clipped thrusts (T1, T2) [N]; ``c`` is
    PidController.coefficients."""
    dt = u / (2 * c[8])
    return min(max(c[7] + dt, c[9]), c[10]), min(max(c[7] - dt, c[9]), c[10])


@jit
def pid_update(theta, theta_ref, integral, derivative, prev_theta, c):
    """One control step (module docstring) on the angle, reference and previous angle
    [rad], from the integral and derivative states [N m]; ``c`` is
    PidController.coefficients.  Returns the new (integral, derivative,
    proportional, u_unsaturated, u, T1, T2)."""
    kp, ki, kd, tf, aw, tt, u_max, h = c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[11]
    error = theta_ref - theta
    proportional = kp * error
    derivative = (tf * derivative - kd * (theta - prev_theta)) / (tf + h)
    v = proportional + integral + derivative
    u = min(max(v, -u_max), u_max)
    inc = ki * error
    if aw == 0 and math.isfinite(tt):  # back-calculation
        inc += (u - v) / tt
    elif aw == 1 and u != v:  # conditional: no integration further into saturation
        if error * v > 0:
            inc = 0.0
    t1, t2 = thrust_mix(u, c)
    return integral + h * inc, derivative, proportional, v, u, t1, t2


class PidController:
    """PID on the true angle, output as per-rotor thrust commands [N].

    ``state`` (the layout of simulation.closed_loop): integral, derivative,
    proportional, u_unsaturated, u [N m], the previous angle and whether there is one.
    ``coefficients``: kp, ki, kd, Tf, anti-windup mode (its index in
    ANTI_WINDUP_MODES), Tt, u_max, T0, arm length, thrust limits, h.
    """

    integral, derivative, proportional = StateSlot(0), StateSlot(1), StateSlot(2)
    u_unsaturated, u = StateSlot(3), StateSlot(4)

    def __init__(self, gains: PidGains | None = None, params: SeesawParams | None = None):
        self.params = params if params is not None else SeesawParams()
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
        g = gains
        self.coefficients = np.array(
            [g.kp, g.ki, g.kd, g.derivative_filter, ANTI_WINDUP_MODES.index(g.anti_windup),
             g.effective_tracking_time(), self.u_max, self.base_thrust, p.arm_length,
             p.thrust_min, p.thrust_max, p.dt],
            dtype=float,
        )  # fmt: skip

    def reset(self) -> None:
        """Clear the integral, derivative and previous-measurement states."""
        self.state = np.zeros(7)

    def update(self, theta: float, theta_ref: float) -> tuple[float, float]:
        """One control step: angle and reference [rad] -> (T1, T2) [N]."""
        s, theta = self.state, float(theta)
        prev = s[5] if s[6] else theta
        *s[:5], t1, t2 = pid_update(theta, float(theta_ref), s[0], s[1], prev, self.coefficients)
        s[5], s[6] = theta, 1.0
        return t1, t2

    def thrusts(self, u: float) -> tuple[float, float]:
        """Mix torque u [N m] into clipped thrusts (T1, T2) [N]."""
        return thrust_mix(float(u), self.coefficients)
