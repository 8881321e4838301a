"""Batch closed-loop simulation: ``Simulation.run`` over whole arrays.

The closed loop (PID on the true angle -> clipped thrusts -> motor lag ->
Strang-split seesaw step, see controller.py and seesaw.py) is nonlinear
(sin theta, three clips), so it cannot be vectorised; it is a short scalar
recursion instead, ``_loop``, a line-by-line mirror of
``PidController.update`` + ``Seesaw.step``, compiled with numba when it is
importable (BALANCIN_NO_JIT=1 forces plain Python).  Everything that is not
in the loop is done on arrays first:

* the reference theta_ref(k / physics_rate) for every physics step
  (vectorised for Hold / Step / Square, ``np.vectorize`` of the profile
  otherwise, which is the same scalar code);
* the disturbance torques: ``Generator.standard_normal(n)`` gives the same
  numbers as n scalar calls;
* the IMU reading of the decimated outputs (``kinematics.imu_reading`` on
  arrays, as ``Simulation.sample`` calls it on scalars).

``run_batch(sim, duration)`` returns the same dict as ``sim.run(duration)``
(tested equal) and leaves ``sim`` in the same state.
"""

from __future__ import annotations

import math

import numpy as np

from balancin_common.jit import jit
from balancin_common.validate import check_range

from .kinematics import ImuReading, imu_reading
from .reference import Hold, Square, Step
from .simulation import SAMPLE_FIELDS, Simulation

_AW = {'back_calculation': 0, 'conditional': 1, 'none': 2}


def reference_array(profile, tau: np.ndarray) -> np.ndarray:
    """theta_ref(tau) [rad] for an array of profile times [s]."""
    if isinstance(profile, Hold):
        return np.full(tau.shape, float(profile.value_rad))
    if isinstance(profile, Step):
        return np.where(tau < profile.t0, profile.before, profile.after)
    if isinstance(profile, Square):
        phase = np.mod(tau, profile.period)
        sign = np.where(phase < 0.5 * profile.period, 1.0, -1.0)
        return profile.offset + sign * profile.amplitude
    return np.vectorize(profile.value, otypes=[float])(tau)


@jit
def _loop(
    st,
    ref,
    dist,
    dec,
    kp,
    ki,
    kd,
    tf,
    aw,
    tt,
    u_max,
    t0,
    arm,
    tmin,
    tmax,
    lag,
    inertia,
    kick,
    e,
    phi1,
    phi2,
    h,
    o_th,
    o_om,
    o_al,
    o_tau,
    o_t1,
    o_t2,
    o_th0,
    o_om0,
    o_sin,
    o_cos,
    o_w2,
):
    """Physics steps k = 0..len(ref)-1; every ``dec`` steps write one output.

    Besides the state at each output, the interval (t_{k-1}, t_k] gives its
    start (o_th0, o_om0) and the trapezoid means over its sub-steps of sin(theta),
    cos(theta) and omega^2 (kinematics.interval_mean_reading's terms).

    st = [theta, omega, alpha, thrust1, thrust2, tau, integral, derivative,
    prev_theta, has_prev, proportional, u, u_unsat, tau_d] is updated in place.
    """
    theta, omega, alpha = st[0], st[1], st[2]
    thr1, thr2, tau = st[3], st[4], st[5]
    integ, deriv, prev, has_prev = st[6], st[7], st[8], st[9]
    prop, u, v, tau_d = st[10], st[11], st[12], st[13]
    j = 0
    a_sin = a_cos = a_w2 = 0.0
    for k in range(ref.shape[0]):
        if k % dec == 0:  # an output interval starts: its first end point, half weight
            o_th0[j] = theta
            o_om0[j] = omega
            a_sin = 0.5 * math.sin(theta)
            a_cos = 0.5 * math.cos(theta)
            a_w2 = 0.5 * omega * omega
        # ---- PidController.update(theta, ref[k])
        error = ref[k] - theta
        prop = kp * error
        if has_prev == 0.0:
            prev = theta
            has_prev = 1.0
        d_theta = theta - prev
        prev = theta
        deriv = (tf * deriv - kd * d_theta) / (tf + h)
        v = prop + integ + deriv
        u = min(max(v, -u_max), u_max)
        inc = ki * error
        if aw == 0 and math.isfinite(tt):
            inc += (u - v) / tt
        elif aw == 1 and u != v:
            if error * v > 0:
                inc = 0.0
        integ += h * inc
        dtt = u / (2 * arm)
        c1 = min(max(t0 + dtt, tmin), tmax)
        c2 = min(max(t0 - dtt, tmin), tmax)
        # ---- Seesaw.step(c1, c2)
        c1 = min(max(c1, tmin), tmax)
        c2 = min(max(c2, tmin), tmax)
        thr1 += lag * (c1 - thr1)
        thr2 += lag * (c2 - thr2)
        tau = arm * (thr1 - thr2)
        tau_d = dist[k]
        acc = (tau + tau_d) / inertia
        omega_old = omega
        w = omega_old - kick * math.sin(theta)
        theta += phi1 * w + phi2 * acc
        w = e * w + phi1 * acc
        omega = w - kick * math.sin(theta)
        alpha = (omega - omega_old) / h
        last = (k + 1) % dec == 0
        wgt = 0.5 if last else 1.0
        a_sin += wgt * math.sin(theta)
        a_cos += wgt * math.cos(theta)
        a_w2 += wgt * omega * omega
        if last:
            o_sin[j] = a_sin / dec
            o_cos[j] = a_cos / dec
            o_w2[j] = a_w2 / dec
            o_th[j] = theta
            o_om[j] = omega
            o_al[j] = alpha
            o_tau[j] = tau
            o_t1[j] = thr1
            o_t2[j] = thr2
            j += 1
    st[0], st[1], st[2] = theta, omega, alpha
    st[3], st[4], st[5] = thr1, thr2, tau
    st[6], st[7], st[8], st[9] = integ, deriv, prev, has_prev
    st[10], st[11], st[12], st[13] = prop, u, v, tau_d


def _state(sim: Simulation) -> np.ndarray:
    p, c = sim.plant, sim.controller
    has_prev = c._prev_theta is not None
    return np.array(
        [
            p.theta,
            p.omega,
            p.alpha,
            p.thrust1,
            p.thrust2,
            p.tau,
            c.integral,
            c.derivative,
            c._prev_theta if has_prev else 0.0,
            1.0 if has_prev else 0.0,
            c.proportional,
            c.u,
            c.u_unsaturated,
            p.tau_disturbance,
        ]
    )


def _restore(sim: Simulation, st: np.ndarray, steps: int) -> None:
    p, c = sim.plant, sim.controller
    p.theta, p.omega, p.alpha = float(st[0]), float(st[1]), float(st[2])
    p.thrust1, p.thrust2, p.tau = float(st[3]), float(st[4]), float(st[5])
    p.tau_disturbance = float(st[13])
    p.step_count += steps
    c.integral, c.derivative = float(st[6]), float(st[7])
    c._prev_theta = float(st[8]) if st[9] else None
    c.proportional, c.u, c.u_unsaturated = float(st[10]), float(st[11]), float(st[12])


def run_batch(
    sim: Simulation, duration: float, include_initial: bool = True, fields=SAMPLE_FIELDS
) -> dict:
    """Same result as ``sim.run(duration, include_initial)``, same final state.

    ``fields``: the Sample fields wanted (all by default); asking for fewer
    skips their computation (the quaternion's sin/cos, for one).
    """
    check_range('duration', duration, 0.0)
    unknown = set(fields) - set(SAMPLE_FIELDS)
    if unknown:
        raise ValueError(f'unknown fields {sorted(unknown)}; valid: {SAMPLE_FIELDS}')
    n = int(round(duration * sim.output_rate))
    dec = sim.decimation
    steps = n * dec
    p, c, pl = sim.params, sim.controller, sim.plant
    k0 = pl.step_count
    m = n + 1 if include_initial else n
    off = m - n
    tau = (np.arange(k0, k0 + steps + 1) - sim._ref_start) / p.physics_rate
    ref_all = reference_array(sim._reference, tau)
    if p.disturbance_std > 0:
        dist = p.disturbance_std * pl._rng.standard_normal(steps)
    else:
        dist = np.zeros(steps)
    res = {
        name: np.empty(m) for name in ('theta', 'omega', 'alpha', 'effort', 'thrust1', 'thrust2')
    }
    if include_initial:
        for name, v in (
            ('theta', pl.theta),
            ('omega', pl.omega),
            ('alpha', pl.alpha),
            ('effort', pl.tau),
            ('thrust1', pl.thrust1),
            ('thrust2', pl.thrust2),
        ):
            res[name][0] = v
    acc = {name: np.empty(n) for name in ('th0', 'om0', 'sin', 'cos', 'w2')}
    first = sim.sample() if include_initial else None  # the streaming row 0, as is
    st = _state(sim)
    g = c.gains
    _loop(
        st,
        ref_all[:steps],
        dist,
        dec,
        g.kp,
        g.ki,
        g.kd,
        g.derivative_filter,
        _AW[g.anti_windup],
        c._tt,
        c.u_max,
        c.base_thrust,
        p.arm_length,
        p.thrust_min,
        p.thrust_max,
        pl._lag,
        p.inertia,
        0.5 * pl._h * p.pendulum_mgd / p.inertia,
        pl._e,
        pl._phi1,
        pl._phi2,
        pl._h,
        *(res[name][off:] for name in ('theta', 'omega', 'alpha', 'effort', 'thrust1', 'thrust2')),
        *(acc[name] for name in ('th0', 'om0', 'sin', 'cos', 'w2')),
    )
    _restore(sim, st, steps)
    idx = dec * np.arange(1 - off, n + 1)  # output step offsets from k0
    res['t'] = (k0 + idx) / p.physics_rate
    res['reference'] = ref_all[idx]
    th, om, al = res['theta'], res['omega'], res['alpha']
    r, T = sim.imu_offset, dec / p.physics_rate
    if 'imu_quaternion' in fields:
        res['imu_quaternion'] = imu_reading(th, om, al, r, p.g).orientation
    w = np.zeros((m, 3))
    f = np.zeros((m, 3))
    if sim.imu_output == 'instantaneous':  # kinematics.imu_reading, same expressions
        w[:, 0] = om
        f[:, 1] = p.g * np.sin(th) - r * om * om
        f[:, 2] = p.g * np.cos(th) + r * al
    else:  # kinematics.interval_mean_reading over each interval's sub-steps
        w[off:, 0] = (th[off:] - acc['th0']) / T
        f[off:, 1] = p.g * acc['sin'] - r * acc['w2']
        f[off:, 2] = p.g * acc['cos'] + r * (om[off:] - acc['om0']) / T
        if n:  # what sim.sample() returns from now on: the last interval's mean
            q = res.get('imu_quaternion')
            quat = q[-1] if q is not None else imu_reading(th[-1], om[-1], al[-1], r, p.g)[0]
            sim._mean_imu = (pl.step_count, ImuReading(np.array(quat), w[-1].copy(), f[-1].copy()))
    if first is not None:
        w[0] = first.imu_gyro
        f[0] = first.imu_specific_force
    res['imu_gyro'], res['imu_specific_force'] = w, f
    return {name: res[name] for name in fields}
