"""Tests of the seesaw integrator, motor lag and parameter validation."""

import math

import numpy as np
import pytest

from balancin_sim.seesaw import Seesaw, SeesawParams


def _free(**kw):
    """Parameters with instant motors and no damping unless overridden."""
    base = dict(motor_time_constant=0.0, damping=0.0, pendulum_mgd=0.0)
    base.update(kw)
    return SeesawParams(**base)


def test_double_integrator_is_exact():
    """Constant rotor torque from rest: theta = tau t^2 / (2 J).

    The update theta += omega h + a h^2/2 is exact, so only round-off
    accumulates: ~N * eps = 2000 * 1.1e-16 ~ 2e-13 < 1e-12.
    """
    p = _free()
    s = Seesaw(p)
    tau = p.arm_length * (1.0 - 0.0)
    for _ in range(2000):
        s.step(1.0, 0.0)
        expected = tau * s.t**2 / (2 * p.inertia)
        assert s.theta == pytest.approx(expected, rel=1e-12, abs=0)
    assert s.omega == pytest.approx(tau * s.t / p.inertia, rel=1e-12)
    assert s.alpha == pytest.approx(tau / p.inertia, rel=1e-12)
    assert s.tau == pytest.approx(tau, rel=1e-15)
    assert s.t == 2.0


def test_damped_linear_case_matches_closed_form():
    """J th'' = u - b th' from (theta0, omega0): closed form, to 1e-11.

    The linear flow is exact; tolerance covers round-off over 3000 steps.
    """
    p = _free(damping=0.05)
    th0, w0 = 0.1, -0.4
    s = Seesaw(p, theta0=th0, omega0=w0)
    u = p.arm_length * (2.0 - 0.5)
    k = p.damping / p.inertia
    w_inf = u / p.damping
    for _ in range(3000):
        s.step(2.0, 0.5)
    t = s.t
    decay = math.exp(-k * t)
    w = w_inf + (w0 - w_inf) * decay
    th = th0 + w_inf * t + (w0 - w_inf) * (1 - decay) / k
    assert s.omega == pytest.approx(w, rel=1e-11)
    assert s.theta == pytest.approx(th, rel=1e-11)


def test_damped_free_decay_small_kh_series_branch():
    """Light damping (k h < 1e-2 uses the series) still matches to 1e-11."""
    p = _free(damping=1e-4)
    s = Seesaw(p, omega0=1.0)
    for _ in range(5000):
        s.step(0.0, 0.0)
    k = p.damping / p.inertia
    assert s.omega == pytest.approx(math.exp(-k * s.t), rel=1e-11)
    assert s.theta == pytest.approx((1 - math.exp(-k * s.t)) / k, rel=1e-11)


def _energy_drift(theta0, mgd, periods):
    """Max relative energy error and error in the first/last 10 % of run."""
    p = _free(pendulum_mgd=mgd)
    s = Seesaw(p, theta0=theta0)
    e0 = s.energy()
    n = int(periods * 2 * math.pi * math.sqrt(p.inertia / mgd) * p.physics_rate)
    err = np.empty(n)
    for i in range(n):
        s.step(0.0, 0.0)
        err[i] = abs(s.energy() - e0) / e0
    tenth = n // 10
    return err.max(), err[:tenth].max(), err[-tenth:].max()


@pytest.mark.parametrize('theta0', [0.3, 2.5])
def test_undamped_pendulum_energy_is_bounded(theta0):
    """Velocity Verlet: bounded O(h^2) energy error, no secular growth.

    For the linearised pendulum with w0 = sqrt(mgd/J) = 10 rad/s and
    h = 1 ms the relative energy oscillation of the scheme is
    (h w0)^2 / 4 = 2.5e-5; large amplitudes oscillate more slowly, so the
    same bound holds.  We allow 4e-5 over 1000 periods and require the
    last 10 % of the run to be no worse than the first 10 % (+10 %).
    """
    worst, first, last = _energy_drift(theta0, mgd=10.0, periods=1000)
    assert worst < 4e-5
    assert last <= 1.1 * first


def test_small_angle_period():
    """Period 2 pi sqrt(J/mgd) from zero crossings, to 1e-4 relative.

    Amplitude 0.01 rad lengthens the period by theta0^2/16 ~ 6e-6; the
    scheme's phase error is (h w0)^2/24 ~ 4e-6; interpolated crossings are
    accurate to ~1e-7 s over 20 periods.
    """
    mgd = 2.0
    p = _free(pendulum_mgd=mgd)
    s = Seesaw(p, theta0=0.01)
    crossings = []
    prev_t, prev_th = 0.0, s.theta
    while len(crossings) < 41:
        s.step(0.0, 0.0)
        if prev_th > 0 >= s.theta or prev_th < 0 <= s.theta:
            frac = prev_th / (prev_th - s.theta)
            crossings.append(prev_t + frac * (s.t - prev_t))
        prev_t, prev_th = s.t, s.theta
    period = (crossings[-1] - crossings[0]) / 20
    expected = 2 * math.pi * math.sqrt(p.inertia / mgd)
    assert period == pytest.approx(expected, rel=1e-4)


def test_motor_lag_is_exact_first_order_at_steps():
    """T(k h) = T_cmd (1 - exp(-k h / tau)) exactly (1e-14 round-off)."""
    p = SeesawParams(motor_time_constant=0.02)
    s = Seesaw(p)
    for _ in range(200):
        s.step(3.0, 1.0)
        decay = math.exp(-s.t / p.motor_time_constant)
        assert s.thrust1 == pytest.approx(3.0 * (1 - decay), rel=1e-13)
        assert s.thrust2 == pytest.approx(1.0 * (1 - decay), rel=1e-13)


def test_thrust_commands_are_clipped():
    """Commands outside [thrust_min, thrust_max] saturate at the limits."""
    p = SeesawParams(motor_time_constant=0.0, thrust_min=0.5, thrust_max=4.0)
    s = Seesaw(p)
    s.step(10.0, -3.0)
    assert (s.thrust1, s.thrust2) == (4.0, 0.5)
    with pytest.raises(ValueError, match='T1_cmd'):
        s.step(float('nan'), 1.0)


def test_time_is_step_count_over_rate():
    """t is exact: 1000 steps of 1/1000 s give exactly 1.0 s."""
    s = Seesaw(SeesawParams(physics_rate=1000.0))
    for _ in range(1000):
        s.step(0.0, 0.0)
    assert s.step_count == 1000
    assert s.t == 1.0


def _trajectory(seed, std=0.01, n=500):
    """Theta history of an uncommanded seesaw under disturbance."""
    s = Seesaw(SeesawParams(disturbance_std=std, disturbance_seed=seed))
    out = np.empty(n)
    for i in range(n):
        s.step(1.0, 1.0)
        out[i] = s.theta
    return out


def test_determinism_and_seed_dependence():
    """Same seed -> identical; different seed -> different trajectories."""
    a, b = _trajectory(7), _trajectory(7)
    assert np.array_equal(a, b)
    assert not np.array_equal(a, _trajectory(8))
    assert np.all(_trajectory(1, std=0.0) == 0.0)


def test_reset_repeats_the_run():
    """reset() re-seeds the disturbance so the run repeats bit for bit."""
    s = Seesaw(SeesawParams(disturbance_std=0.02, disturbance_seed=3))
    first = []
    for _ in range(100):
        s.step(2.0, 1.0)
        first.append(s.theta)
    s.reset()
    again = []
    for _ in range(100):
        s.step(2.0, 1.0)
        again.append(s.theta)
    assert first == again


@pytest.mark.parametrize(
    'kwargs, name',
    [
        (dict(inertia=-0.1), 'inertia'),
        (dict(inertia=0.0), 'inertia'),
        (dict(arm_length=0.0), 'arm_length'),
        (dict(physics_rate=0.0), 'physics_rate'),
        (dict(thrust_max=0.0), 'thrust_max'),
        (dict(thrust_min=2.0, thrust_max=2.0), 'thrust_max'),
        (dict(thrust_min=-1.0), 'thrust_min'),
        (dict(motor_time_constant=-0.01), 'motor_time_constant'),
        (dict(damping=-1.0), 'damping'),
        (dict(disturbance_std=-1.0), 'disturbance_std'),
        (dict(pendulum_mgd=float('nan')), 'pendulum_mgd'),
        (dict(disturbance_seed=-2), 'disturbance_seed'),
    ],
)
def test_params_validation_names_the_parameter(kwargs, name):
    """Invalid values raise ValueError '<name> must be in <range>'."""
    with pytest.raises(ValueError, match=f'^{name} must be in'):
        SeesawParams(**kwargs)


def test_pendulum_mgd_accepts_any_sign():
    """Stable (> 0), balanced (0) and inverted (< 0) offsets are valid."""
    for mgd in (-0.5, 0.0, 0.5):
        assert SeesawParams(pendulum_mgd=mgd).pendulum_mgd == mgd
