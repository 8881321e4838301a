"""One-degree-of-freedom seesaw ("balancin") rigid-body dynamics (docs/model.md).

Frames (REP-103): the bar pivots at its centre about body x, lies along body y,
body z up when level; ``theta`` [rad] is the right-handed rotation about x (positive
lifts the +y end).  Rotor 1 at +y (arm ``l``), rotor 2 at -y, thrusts along body +z::

    J theta'' = l (T1 - T2) - b theta' - mgd sin(theta) + tau_d
    T_i'      = (T_i,cmd - T_i) / tau_m           (first-order motor lag)

Fixed step ``h = 1 / physics_rate``:

1. motor lag, exact for a held command: ``T_i <- T_i + (1 - exp(-h / tau_m))
   (clip(T_i,cmd) - T_i)`` (``tau_m = 0``: the clipped command), then held;
2. ``tau_d`` drawn once per step from N(0, disturbance_std^2) and held;
3. Strang splitting with ``u = l (T1 - T2) + tau_d``, ``k = b / J``, ``e = exp(-k h)``,
   ``phi1 = (1 - e) / k``, ``phi2 = (h - phi1) / k`` (``h``, ``h^2 / 2`` as k -> 0)::

       omega <- omega - (h/2) (mgd/J) sin(theta)          half kick
       theta <- theta + phi1 omega + (phi2 / J) u         exact linear flow
       omega <- e omega + (phi1 / J) u
       omega <- omega - (h/2) (mgd/J) sin(theta)          half kick

   exact for ``mgd = 0``; velocity Verlet (symplectic) for ``b = 0`` without rotors.

``alpha`` is the mean angular acceleration of the last step, ``(omega_new -
omega_old) / h``, which the IMU lever-arm term uses.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from balancin_common.constants import STANDARD_GRAVITY
from balancin_common.jit import jit
from balancin_common.validate import check_range


@dataclass(frozen=True)
class SeesawParams:
    """Physical and numerical parameters of the seesaw (SI units)."""

    inertia: float = 0.1  # J about the pivot [kg m^2], > 0
    arm_length: float = 0.25  # l, pivot to rotor [m], > 0
    motor_time_constant: float = 0.02  # tau_m, thrust lag [s], >= 0 (0: instantaneous)
    thrust_min: float = 0.0  # per rotor [N], >= 0
    thrust_max: float = 5.0  # per rotor [N], > thrust_min
    damping: float = 0.01  # b, viscous pivot friction [N m s/rad], >= 0
    #: m g d of the centre-of-mass offset [N m]: > 0 below the pivot (stable pendulum),
    #: < 0 above it (inverted), 0 balanced
    pendulum_mgd: float = 0.0
    #: std of the white disturbance torque drawn each physics step [N m], >= 0 (a
    #: per-step sample: its effect scales with the physics rate)
    disturbance_std: float = 0.0
    disturbance_seed: int | None = 0  # int >= 0, or None: not reproducible
    physics_rate: float = 1000.0  # integration rate [Hz], > 0
    g: float = STANDARD_GRAVITY  # gravitational acceleration [m/s^2], >= 0 (the IMU's)

    def __post_init__(self):
        self.validate()

    @property
    def dt(self) -> float:
        """Physics step [s]."""
        return 1.0 / self.physics_rate

    def validate(self) -> None:
        """Raise ValueError naming the first parameter out of its range."""
        inf = math.inf
        check_range('inertia', self.inertia, 0.0, inf, low_open=True)
        check_range('arm_length', self.arm_length, 0.0, inf, low_open=True)
        check_range('motor_time_constant', self.motor_time_constant, 0.0)
        check_range('thrust_min', self.thrust_min, 0.0)
        check_range('thrust_max', self.thrust_max, self.thrust_min, inf, low_open=True)
        check_range('damping', self.damping, 0.0)
        check_range('pendulum_mgd', self.pendulum_mgd)
        check_range('disturbance_std', self.disturbance_std, 0.0)
        check_range('physics_rate', self.physics_rate, 0.0, inf, low_open=True)
        check_range('g', self.g, 0.0)
        seed = self.disturbance_seed
        if seed is not None and (
            isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0
        ):
            raise ValueError(f'disturbance_seed must be in [0, inf) integers or None, got {seed!r}')


def linear_flow_coefficients(damping: float, inertia: float, h: float):
    """``(e, phi1, phi2)`` of the exact flow of J th'' = u - b th': ``e = exp(-k h)``,
    ``phi1 = (1 - e)/k`` [s], ``phi2 = (h - phi1)/k`` [s^2], ``k = b/J`` [1/s]; a series
    for small ``k h`` avoids cancellation (truncation below 1e-16 relative)."""
    k = damping / inertia
    x = k * h
    if x < 1e-2:
        # Taylor series in x; the first omitted term is below x^7/8! < 3e-19.
        phi1 = h * (1 - x / 2 + x**2 / 6 - x**3 / 24 + x**4 / 120 - x**5 / 720 + x**6 / 5040)
        phi2 = (
            h * h * (0.5 - x / 6 + x**2 / 24 - x**3 / 120 + x**4 / 720 - x**5 / 5040 + x**6 / 40320)
        )
        return math.exp(-x), phi1, phi2
    e = math.exp(-x)
    phi1 = -math.expm1(-x) / k
    phi2 = (h - phi1) / k
    return e, phi1, phi2


class StateSlot:
    """Attribute ``name`` of an object whose state is the float array ``obj.state``:
    reads element ``index`` as a float, writes it in place."""

    def __init__(self, index: int):
        self.index = index

    def __get__(self, obj, owner=None):
        return self if obj is None else float(obj.state[self.index])

    def __set__(self, obj, value):
        obj.state[self.index] = value


@jit
def seesaw_step(theta, omega, thrust1, thrust2, t1_cmd, t2_cmd, tau_d, c):
    """One physics step (module docstring) from the state and the thrust commands [N]
    with the disturbance torque tau_d [N m] held over it; ``c`` is Seesaw.coefficients.
    Returns the new (theta, omega, alpha, tau, thrust1, thrust2)."""
    arm, tmin, tmax, lag, inertia, kick, e, phi1, phi2, h = (
        c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7], c[8], c[9],
    )  # fmt: skip
    thrust1 += lag * (min(max(t1_cmd, tmin), tmax) - thrust1)
    thrust2 += lag * (min(max(t2_cmd, tmin), tmax) - thrust2)
    tau = arm * (thrust1 - thrust2)
    acc = (tau + tau_d) / inertia
    w = omega - kick * math.sin(theta)
    theta_new = theta + (phi1 * w + phi2 * acc)
    w = e * w + phi1 * acc
    omega_new = w - kick * math.sin(theta_new)
    return theta_new, omega_new, (omega_new - omega) / h, tau, thrust1, thrust2


class Seesaw:
    """Fixed-step, deterministic simulator of the seesaw.

    ``state`` (the layout of ``seesaw_step`` and simulation.closed_loop): theta [rad],
    omega [rad/s], alpha [rad/s^2] (mean over the last step), tau [N m] (rotor torque
    l (T1 - T2) of the last step), thrust1, thrust2 [N] (after the motor lag),
    tau_disturbance [N m]; ``step_count``, t = step_count / physics_rate.
    ``coefficients``: arm length, thrust limits, motor-lag factor 1 - exp(-h / tau_m),
    inertia, half kick h mgd / (2 J), e, phi1, phi2 and h.
    """

    theta, omega, alpha = StateSlot(0), StateSlot(1), StateSlot(2)
    tau, thrust1, thrust2, tau_disturbance = StateSlot(3), StateSlot(4), StateSlot(5), StateSlot(6)

    def __init__(
        self, params: SeesawParams | None = None, theta0: float = 0.0, omega0: float = 0.0
    ):
        self.params = params if params is not None else SeesawParams()
        self.params.validate()
        p = self.params
        h = p.dt
        lag = -math.expm1(-h / p.motor_time_constant) if p.motor_time_constant > 0 else 1.0
        kick = 0.5 * h * p.pendulum_mgd / p.inertia
        e, phi1, phi2 = linear_flow_coefficients(p.damping, p.inertia, h)
        self.coefficients = np.array(
            [p.arm_length, p.thrust_min, p.thrust_max, lag, p.inertia, kick, e, phi1, phi2, h]
        )
        self.reset(theta0, omega0)

    def reset(self, theta0: float = 0.0, omega0: float = 0.0) -> None:
        """Restart at t = 0 with angle [rad] and rate [rad/s], thrusts at ``thrust_min``
        and the disturbance generator re-seeded: a reset simulation repeats exactly."""
        check_range('theta0', theta0)
        check_range('omega0', omega0)
        tmin = self.params.thrust_min
        self.state = np.array([theta0, omega0, 0.0, 0.0, tmin, tmin, 0.0], dtype=float)
        self.step_count = 0
        self._rng = np.random.default_rng(self.params.disturbance_seed)

    @property
    def t(self) -> float:
        """Simulated time [s], exact multiple of the physics step."""
        return self.step_count / self.params.physics_rate

    def set_disturbance_std(self, std: float) -> None:
        """Change the disturbance torque standard deviation [N m] live."""
        self.params = replace(self.params, disturbance_std=float(std))

    def disturbances(self, n: int) -> np.ndarray:
        """The disturbance torques [N m] of the next ``n`` steps (drawn from the generator)."""
        std = self.params.disturbance_std
        return std * self._rng.standard_normal(n) if std > 0 else np.zeros(n)

    def step(self, t1_cmd: float, t2_cmd: float) -> None:
        """Advance one physics step with thrust commands T1, T2 [N]."""
        for name, v in (('T1_cmd', t1_cmd), ('T2_cmd', t2_cmd)):
            if not math.isfinite(v):
                raise ValueError(f'{name} must be finite, got {v!r}')
        x = self.state
        x[6] = self.disturbances(1)[0]
        x[:6] = seesaw_step(
            x[0], x[1], x[4], x[5], float(t1_cmd), float(t2_cmd), x[6], self.coefficients
        )
        self.step_count += 1

    def energy(self) -> float:
        """Mechanical energy 1/2 J omega^2 + mgd (1 - cos theta) [J]."""
        p = self.params
        return 0.5 * p.inertia * self.omega**2 + p.pendulum_mgd * (1.0 - math.cos(self.theta))
