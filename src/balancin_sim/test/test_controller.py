"""PID controller: default step response, anti-windup, no derivative kick."""

import math

import numpy as np
import pytest

from balancin_sim.controller import PidController, PidGains
from balancin_sim.seesaw import Seesaw, SeesawParams


def step_response(gains, params=None, amplitude_deg=10.0, duration=5.0):
    """Closed-loop response to a reference step from rest.

    Returns (t [s], theta [rad], u [N m], integral [N m]) arrays.
    """
    params = params or SeesawParams()
    plant = Seesaw(params)
    pid = PidController(gains, params)
    ref = math.radians(amplitude_deg)
    n = int(round(duration * params.physics_rate))
    theta, u, integ = np.empty(n), np.empty(n), np.empty(n)
    for i in range(n):
        plant.step(*pid.update(plant.theta, ref))
        theta[i], u[i], integ[i] = plant.theta, pid.u, pid.integral
    t = np.arange(1, n + 1) / params.physics_rate
    return t, theta, u, integ


def settling_and_overshoot(t, theta, ref, band=0.02):
    """2 % settling time [s] and fractional overshoot of a step to ref."""
    outside = np.nonzero(np.abs(theta - ref) > band * abs(ref))[0]
    ts = t[outside[-1]] if outside.size else 0.0
    return ts, (theta.max() - ref) / ref


def test_default_gains_meet_documented_step_figures():
    """10-deg step, default params/gains: settling < 1.5 s, overshoot < 5 %.

    Measured 0.37 s and 1.7 % (docs/model.md); the bounds are the
    documented guarantees, deterministic so no statistical margin needed.
    """
    t, theta, _, _ = step_response(PidGains())
    ts, os = settling_and_overshoot(t, theta, math.radians(10.0))
    assert ts < 1.5
    assert os < 0.05
    assert theta[-1] == pytest.approx(math.radians(10.0), rel=0.02)


def test_default_gains_on_demo_square_transition():
    """A 20-deg step (square-wave transition) also settles within 1.5 s."""
    t, theta, _, _ = step_response(PidGains(), amplitude_deg=20.0)
    ts, os = settling_and_overshoot(t, theta, math.radians(20.0))
    assert ts < 1.5 and os < 0.05


def test_integral_removes_offset_of_unbalanced_bar():
    """With a c.o.m. offset (mgd = -0.3 N m) the error still goes to 0.

    P alone would leave 0.3 sin(10 deg)/14 ~ 0.2 deg; after 8 s the
    integral has removed it to < 0.5 % of the step.
    """
    params = SeesawParams(pendulum_mgd=-0.3)
    _, theta, _, _ = step_response(PidGains(), params, duration=8.0)
    assert theta[-1] == pytest.approx(math.radians(10.0), rel=0.005)


def test_anti_windup_limits_overshoot_when_saturated():
    """45-deg step saturates u for ~0.4 s; without anti-windup the
    integral winds up and overshoot exceeds 10 %, with back-calculation or
    conditional integration it stays far lower (measured 16 % vs -1 % /
    8 %)."""
    ref = math.radians(45.0)
    results = {}
    for mode in ('none', 'back_calculation', 'conditional'):
        t, theta, u, integ = step_response(PidGains(anti_windup=mode), amplitude_deg=45.0)
        assert np.any(np.abs(u) >= PidController().u_max - 1e-12)
        results[mode] = (settling_and_overshoot(t, theta, ref)[1], np.max(np.abs(integ)))
    assert results['none'][0] > 0.10
    assert results['back_calculation'][0] < results['none'][0] / 3
    assert results['conditional'][0] < results['none'][0] / 1.5
    assert results['conditional'][1] < results['none'][1]


def test_no_derivative_kick_on_reference_step():
    """Derivative on measurement: a reference jump leaves D at 0 and the
    output jumps by exactly kp * delta_ref (integral unchanged that step)."""
    pid = PidController(PidGains(derivative_filter=0.0, ki=0.0))
    for _ in range(10):
        pid.update(0.0, 0.0)
    pid.update(0.0, 0.05)
    assert pid.derivative == 0.0
    assert pid.u == pytest.approx(14.0 * 0.05)


def test_derivative_filter_smooths_measurement_step():
    """A measurement jump d gives -kd d / (Tf + h) on the first step."""
    params = SeesawParams()
    gains = PidGains(kp=0.0, ki=0.0, kd=1.0, derivative_filter=0.009)
    pid = PidController(gains, params)
    pid.update(0.0, 0.0)
    pid.update(0.01, 0.0)
    assert pid.derivative == pytest.approx(-1.0 * 0.01 / (0.009 + 0.001))


def test_mixing_and_torque_limit_from_thrust_limits():
    """T0 defaults to the thrust midpoint; u_max = 2 l min(Tmax-T0, T0-Tmin)."""
    params = SeesawParams(thrust_min=1.0, thrust_max=5.0)
    pid = PidController(PidGains(), params)
    assert pid.base_thrust == 3.0
    assert pid.u_max == pytest.approx(2 * 0.25 * 2.0)
    t1, t2 = pid.thrusts(0.5)
    assert (t1, t2) == pytest.approx((3.0 + 1.0, 3.0 - 1.0))
    assert params.arm_length * (t1 - t2) == pytest.approx(0.5)
    off = PidController(PidGains(base_thrust=4.0), params)
    assert off.u_max == pytest.approx(2 * 0.25 * 1.0)
    t1, t2 = off.update(-1.0, 1.0)  # huge error: saturated
    assert (t1, t2) == pytest.approx((5.0, 3.0))


@pytest.mark.parametrize(
    'kwargs, name',
    [
        (dict(kp=-1.0), 'kp'),
        (dict(ki=-0.1), 'ki'),
        (dict(kd=-2.0), 'kd'),
        (dict(derivative_filter=-0.01), 'derivative_filter'),
        (dict(tracking_time=0.0), 'tracking_time'),
        (dict(anti_windup='clamp'), 'anti_windup'),
    ],
)
def test_gain_validation(kwargs, name):
    """Negative gains or bad options raise ValueError naming the field."""
    with pytest.raises(ValueError, match=f'^{name} must be in'):
        PidGains(**kwargs)


def test_base_thrust_outside_limits_rejected():
    """Base thrust must lie within [thrust_min, thrust_max]."""
    with pytest.raises(ValueError, match='^base_thrust must be in'):
        PidController(PidGains(base_thrust=6.0), SeesawParams())


def test_set_gains_keeps_integral():
    """Changing gains live keeps the integral state (bumpless in ki)."""
    pid = PidController()
    for _ in range(100):
        pid.update(0.0, 0.01)
    before = pid.integral
    pid.set_gains(PidGains(ki=8.0))
    assert pid.integral == before and pid.gains.ki == 8.0
