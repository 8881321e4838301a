"""Closed-loop seesaw simulation: plant + PID + reference + perfect IMU.

Each physics step (``params.physics_rate``) the controller reads the true angle
and the reference, commands thrusts, and the plant advances one step; every
``decimation = physics_rate / output_rate`` steps a frozen ``Sample`` is produced.
Time is exact: ``t = step_count / physics_rate``.

One implementation: ``closed_loop`` (numba-compiled when importable) runs
controller.pid_update, seesaw.seesaw_step and the perfect IMU of each output
(kinematics.reading / interval_mean), for one output (``advance_to_next_output``,
the ROS node) or a whole ``run``.  The references and the disturbance torques are
drawn on arrays first (``standard_normal(n)`` gives the same numbers as n scalar
draws), so any chunking of a run gives the same bits.

``imu_output``: ``"mean"`` (default) makes the IMU sample stamped t_k the mean over
(t_{k-1}, t_k] (delta-angle / T, delta-velocity / T, as integrating MEMS IMUs and
the filters of balancin_kf define it; kinematics, "Output convention");
``"instantaneous"`` is the value at t_k, whose gyro differs from the interval mean
by about alpha T / 2 during a step.  Ground truth (theta, omega, alpha, quaternion)
is always the instant t_k; a sample taken before any output interval falls back
to the instantaneous reading.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np

from balancin_common.jit import jit
from balancin_common.validate import check_range

from .controller import PidController, PidGains, pid_update
from .kinematics import interval_mean, reading
from .reference import default_reference, evaluate
from .seesaw import Seesaw, SeesawParams, seesaw_step


@dataclass(frozen=True)
class Sample:
    """State at one output instant (SI units, REP-103 frames): t [s]; theta [rad];
    omega [rad/s]; alpha [rad/s^2] (mean over the last physics step); effort [N m]
    = rotor torque l (T1 - T2) of the last step; reference [rad] at t; thrust1,
    thrust2 [N]; imu_quaternion (x, y, z, w) at t; imu_gyro (3,) [rad/s] and
    imu_specific_force (3,) [m/s^2] in the body frame at the IMU mount point (means
    over (t - T, t] by default, ``imu_output``)."""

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


@jit
def closed_loop(x, xc, s, sc, ref, dist, dec, io, out):
    """Physics steps k = 0 .. len(dist) - 1 with reference ref[k] [rad] and disturbance
    torque dist[k] [N m]; every ``dec`` steps write output j, out[:, j] = the Sample
    fields theta, omega, alpha, effort, thrust1, thrust2, then q_x, q_w, gyro_x, f_y,
    f_z of the perfect IMU: kinematics.interval_mean if io[3] (with io[2] = T) else
    kinematics.reading, at r = io[0] with g = io[1]; the quaternion (0 otherwise) of
    every output if io[4], else only of the last.  x, s: the Seesaw and PidController
    ``state`` arrays, updated in place; xc, sc: their ``coefficients``.
    """
    r, g, T, mean, every_q = io[0], io[1], io[2], io[3] != 0.0, io[4] != 0.0
    theta, omega, alpha, tau, thr1, thr2, tau_d = x[0], x[1], x[2], x[3], x[4], x[5], x[6]
    integ, deriv, prop, v, u = s[0], s[1], s[2], s[3], s[4]
    prev = s[5] if s[6] != 0.0 else theta
    last_j = dist.shape[0] // dec - 1
    j = 0
    th0 = om0 = a_sin = a_cos = a_w2 = 0.0
    for k in range(dist.shape[0]):
        if k % dec == 0:  # an output interval starts: its first end point, half weight
            th0, om0 = theta, omega
            a_sin = 0.5 * math.sin(theta)
            a_cos = 0.5 * math.cos(theta)
            a_w2 = 0.5 * omega * omega
        integ, deriv, prop, v, u, c1, c2 = pid_update(theta, ref[k], integ, deriv, prev, sc)
        prev = theta
        tau_d = dist[k]
        theta, omega, alpha, tau, thr1, thr2 = seesaw_step(
            theta, omega, thr1, thr2, c1, c2, tau_d, xc
        )
        if (k + 1) % dec:
            a_sin += math.sin(theta)
            a_cos += math.cos(theta)
            a_w2 += omega * omega
            continue
        qx = qw = gx = fy = fz = 0.0
        if not mean or every_q or j == last_j:
            qx, qw, gx, fy, fz = reading(theta, omega, alpha, r, g)
        if mean:
            a_sin += 0.5 * math.sin(theta)
            a_cos += 0.5 * math.cos(theta)
            a_w2 += 0.5 * omega * omega
            gx, fy, fz = interval_mean(
                th0, om0, theta, omega, a_sin / dec, a_cos / dec, a_w2 / dec, T, r, g
            )
        out[0, j], out[1, j], out[2, j], out[3, j] = theta, omega, alpha, tau
        out[4, j], out[5, j], out[6, j], out[7, j] = thr1, thr2, qx, qw
        out[8, j], out[9, j], out[10, j] = gx, fy, fz
        j += 1
    x[0], x[1], x[2], x[3], x[4], x[5], x[6] = theta, omega, alpha, tau, thr1, thr2, tau_d
    s[0], s[1], s[2], s[3], s[4] = integ, deriv, prop, v, u
    if dist.shape[0]:
        s[5], s[6] = prev, 1.0


#: the first rows of closed_loop's ``out``: Sample fields
_OUT = ('theta', 'omega', 'alpha', 'effort', 'thrust1', 'thrust2')


class Simulation:
    """Seesaw closed loop with decimated output: plant ``params`` (fixed), PID
    ``controller_gains`` (``set_gains``), ``reference`` theta_ref(t) [rad] of the time
    since it was set (default: square +-10 deg, 8 s), ``imu_offset`` r [m] along body +y,
    ``output_rate`` [Hz] = physics_rate / n, initial ``theta0`` [rad], ``omega0``
    [rad/s], ``imu_output`` "mean" or "instantaneous" (module docstring)."""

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
        self._last = None  # (step_count, closed_loop's out column) of the last output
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
        # closed_loop's io: IMU offset, g, output interval, mean?, every quaternion?
        mean = self.imu_output == 'mean'
        io = [self.imu_offset, self.params.g, self.decimation / self.params.physics_rate, mean]
        self._io = {q: np.array(io + [q], dtype=float) for q in (False, True)}
        self._loop(0, self.decimation, np.empty((11, 0)))  # compile or load the kernel now

    @property
    def t(self) -> float:
        """Current simulated time [s] (exact)."""
        return self.plant.t

    def reference_at(self, step_count: int) -> float:
        """Reference [rad] at the given physics step index."""
        tau = (step_count - self._ref_start) / self.params.physics_rate
        return float(self._reference(tau))

    def set_reference(self, reference, restart: bool = True) -> None:
        """Replace the reference profile live; its time origin is now with ``restart``
        (a chirp starts sweeping, a step's t0 counts from now), else t = 0."""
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

    def _loop(self, steps: int, dec: int, out: np.ndarray, every_q: bool = True) -> np.ndarray:
        """``steps`` physics steps of closed_loop writing ``out``; returns the
        reference at steps k0 .. k0 + steps (k0 the first)."""
        pl, c, p = self.plant, self.controller, self.params
        k0 = pl.step_count
        tau = (np.arange(k0, k0 + steps + 1) - self._ref_start) / p.physics_rate
        ref = evaluate(self._reference, tau)
        io = self._io[every_q]
        dist = pl.disturbances(steps)
        closed_loop(pl.state, pl.coefficients, c.state, c.coefficients, ref, dist, dec, io, out)
        pl.step_count += steps
        return ref

    def step(self) -> None:
        """One physics step: control update then plant step."""
        self._loop(1, 1, np.empty((11, 1)))

    def _row(self) -> list:
        """closed_loop's ``out`` column of the current state: the last output's when
        that is the current state (its interval-mean IMU), else the instant's."""
        last, s = self._last, self.plant
        if last is not None and last[0] == s.step_count:
            return last[1]
        imu = reading(s.theta, s.omega, s.alpha, self.imu_offset, self.params.g)
        return [*s.state[:6].tolist(), *imu]

    def _sample(self, row: list, reference: float) -> Sample:
        th, om, al, effort, t1, t2, qx, qw, gx, fy, fz = row
        return Sample(
            self.plant.t, th, om, al, effort, reference, t1, t2,
            (qx, 0.0, 0.0, qw), (gx, 0.0, 0.0), (0.0, fy, fz),
        )  # fmt: skip

    def sample(self) -> Sample:
        """Sample of the current state without advancing."""
        return self._sample(self._row(), self.reference_at(self.plant.step_count))

    def advance_to_next_output(self) -> Sample:
        """Run ``decimation`` physics steps and return the new Sample."""
        out = np.empty((11, 1))
        ref = self._loop(self.decimation, self.decimation, out)
        self._last = (self.plant.step_count, out[:, 0].tolist())
        return self._sample(self._last[1], float(ref[-1]))

    def run(self, duration: float, include_initial: bool = True, fields=SAMPLE_FIELDS) -> dict:
        """Run ``round(duration * output_rate)`` outputs (after the current state when
        ``include_initial``); {Sample field in ``fields``: array}, scalars (N,), the IMU
        vectors (N, 4) / (N, 3).  Fewer ``fields`` skip their work."""
        check_range('duration', duration, 0.0)
        unknown = set(fields) - set(SAMPLE_FIELDS)
        if unknown:
            raise ValueError(f'unknown fields {sorted(unknown)}; valid: {SAMPLE_FIELDS}')
        p, dec = self.params, self.decimation
        n = int(round(duration * self.output_rate))
        k0, off = self.plant.step_count, int(include_initial)
        out = np.empty((11, n + off))
        if include_initial:
            out[:, 0] = self._row()
        ref = self._loop(n * dec, dec, out[:, off:], 'imu_quaternion' in fields)
        if n:
            self._last = (self.plant.step_count, out[:, -1].tolist())
        idx = dec * np.arange(1 - off, n + 1)  # output step offsets from k0
        res = dict(zip(_OUT, out), t=(k0 + idx) / p.physics_rate, reference=ref[idx])
        zero = np.zeros(n + off)
        if 'imu_quaternion' in fields:
            res['imu_quaternion'] = np.stack([out[6], zero, zero, out[7]], axis=-1)
        res['imu_gyro'] = np.stack([out[8], zero, zero], axis=-1)
        res['imu_specific_force'] = np.stack([zero, out[9], out[10]], axis=-1)
        return {name: res[name] for name in fields}
