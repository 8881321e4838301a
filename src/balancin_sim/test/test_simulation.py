"""Simulation wrapper: rates, samples, run(), determinism, live changes."""

import dataclasses
import math

import numpy as np
import pytest

from balancin_sim.controller import PidGains
from balancin_sim.kinematics import imu_reading
from balancin_sim.reference import hold, step
from balancin_sim.seesaw import SeesawParams
from balancin_sim.simulation import SAMPLE_FIELDS, Sample, Simulation


def test_sample_fields_and_exact_time():
    """Samples are frozen, every 1/output_rate s, t = k / physics_rate."""
    sim = Simulation(output_rate=250.0)
    assert sim.decimation == 4
    for k in range(1, 251):
        s = sim.advance_to_next_output()
        assert s.t == (4 * k) / 1000.0
    assert s.t == 1.0
    with pytest.raises(dataclasses.FrozenInstanceError):
        s.theta = 1.0
    assert len(s.imu_quaternion) == 4 and len(s.imu_gyro) == 3
    assert len(s.imu_specific_force) == 3


def test_sample_is_consistent_with_plant_and_imu():
    """effort = l (T1 - T2); instantaneous IMU fields from the kinematics module."""
    params = SeesawParams()
    sim = Simulation(params, imu_offset=0.2, output_rate=100.0, imu_output='instantaneous')
    for _ in range(37):
        s = sim.advance_to_next_output()
    assert s.effort == pytest.approx(params.arm_length * (s.thrust1 - s.thrust2), rel=1e-12)
    q, w, f = imu_reading(s.theta, s.omega, s.alpha, 0.2, params.g)
    assert np.array_equal(s.imu_quaternion, q)
    assert np.array_equal(s.imu_gyro, w)
    assert np.array_equal(s.imu_specific_force, f)
    assert s.reference == pytest.approx(math.radians(10.0))


@pytest.mark.parametrize('rate', [300.0, 0.0, -10.0, 2000.0, 333.0, 'x'])
def test_output_rate_must_divide_physics_rate(rate):
    """Non-integer decimations are refused, naming output_rate."""
    with pytest.raises(ValueError, match='^output_rate must be'):
        Simulation(output_rate=rate)


def test_run_returns_arrays():
    """run(d) gives round(d * rate) + 1 rows including the initial state."""
    out = Simulation(output_rate=50.0).run(2.0)
    assert set(out) == set(SAMPLE_FIELDS)
    assert out['t'].shape == (101,) and out['t'][0] == 0.0
    assert out['t'][-1] == 2.0
    assert out['imu_quaternion'].shape == (101, 4)
    assert out['imu_specific_force'].shape == (101, 3)


def test_tracks_default_square_reference():
    """Default closed loop follows +-10 deg: error < 0.2 deg at 3.5 s
    and 7.5 s (each 3.5 s after a transition; settling is ~0.7 s)."""
    out = Simulation(output_rate=100.0).run(8.0)
    for t_check in (3.5, 7.5):
        i = int(round(t_check * 100))
        assert abs(out['theta'][i] - out['reference'][i]) < math.radians(0.2)


def _run(seed, std=0.02):
    """Theta of a disturbed closed-loop run."""
    params = SeesawParams(disturbance_std=std, disturbance_seed=seed)
    return Simulation(params, output_rate=100.0).run(1.0)


def test_determinism():
    """Same seed -> identical arrays; different seed -> different."""
    a, b, c = _run(11), _run(11), _run(12)
    for name in SAMPLE_FIELDS:
        assert np.array_equal(a[name], b[name]), name
    assert not np.array_equal(a['theta'], c['theta'])


def test_live_reference_restarts_time_origin():
    """A profile set at t = 1 s is evaluated from its own t = 0."""
    sim = Simulation(reference=hold(0.0), output_rate=100.0)
    sim.run(1.0, include_initial=False)
    sim.set_reference(step(t0=0.5, before=0.0, after=0.1))
    assert sim.sample().reference == 0.0
    for _ in range(50):
        s = sim.advance_to_next_output()
    assert s.t == 1.5 and s.reference == 0.1
    sim.set_reference(step(t0=0.5, before=0.0, after=0.2), restart=False)
    assert sim.sample().reference == 0.2


def test_live_gains_and_disturbance():
    """set_gains / set_disturbance_std take effect; bad values refused."""
    sim = Simulation(output_rate=100.0)
    sim.set_gains(PidGains(kp=5.0))
    assert sim.controller.gains.kp == 5.0
    sim.set_disturbance_std(0.01)
    assert sim.plant.params.disturbance_std == 0.01
    with pytest.raises(ValueError, match='^disturbance_std'):
        sim.set_disturbance_std(-1.0)
    with pytest.raises(ValueError, match='^kp'):
        sim.set_gains(PidGains(kp=-1.0))
    with pytest.raises(ValueError, match='^reference'):
        sim.set_reference(0.1)


def test_sample_type():
    """advance_to_next_output returns a Sample."""
    assert isinstance(Simulation().advance_to_next_output(), Sample)


def _substeps(sim):
    """Advance one output interval by hand, returning the sub-step states."""
    th, om = [sim.plant.theta], [sim.plant.omega]
    for _ in range(sim.decimation):
        sim.step()
        th.append(sim.plant.theta)
        om.append(sim.plant.omega)
    return np.array(th), np.array(om)


def test_mean_output_is_the_interval_mean():
    """Default output: delta-angle / T, and the sub-step mean specific force.

    A twin simulation advanced step by step supplies the reference; the
    ground truth (theta, omega, quaternion) stays the instant t_k.
    """
    r = 0.2
    sim = Simulation(imu_offset=r, output_rate=100.0)
    twin = Simulation(imu_offset=r, output_rate=100.0)
    assert sim.imu_output == 'mean'
    for _ in range(50):  # t = 0.5 s: inside the first step response
        th0 = twin.plant.theta
        th, om = _substeps(twin)
        s = sim.advance_to_next_output()
    T = 0.01
    assert s.theta == twin.plant.theta and s.t == twin.t
    assert s.imu_gyro[0] == pytest.approx((th[-1] - th0) / T, rel=1e-12)
    # independent trapezoid of the instantaneous readings at the sub-steps
    inst = np.array([imu_reading(a, w, 0.0, r).specific_force for a, w in zip(th, om)])
    trap_y = (0.5 * (inst[0, 1] + inst[-1, 1]) + inst[1:-1, 1].sum()) / 10
    assert s.imu_specific_force[1] == pytest.approx(trap_y, rel=1e-12)
    g = SeesawParams().g
    mean_cos = (0.5 * (np.cos(th[0]) + np.cos(th[-1])) + np.cos(th[1:-1]).sum()) / 10
    assert s.imu_specific_force[2] == pytest.approx(
        g * mean_cos + r * (om[-1] - om[0]) / T, rel=1e-12
    )
    q = imu_reading(s.theta, 0.0, 0.0).orientation
    assert np.array_equal(s.imu_quaternion, q)


def test_mean_and_instantaneous_differ_by_half_alpha_T():
    """During a step the instantaneous rate leads the mean by ~ alpha T / 2."""
    a = Simulation(output_rate=100.0)
    b = Simulation(output_rate=100.0, imu_output='instantaneous')
    ra, rb = a.run(1.0), b.run(1.0)
    assert np.array_equal(ra['theta'], rb['theta'])  # same physics
    d = rb['imu_gyro'][1:, 0] - ra['imu_gyro'][1:, 0]
    # alpha varies within a sample (motor lag), so compare loosely but
    # require the second-order term to be the dominant difference
    pred = 0.5 * 0.01 * rb['alpha'][1:]
    big = np.abs(pred) > 0.01
    assert big.sum() > 10
    assert np.allclose(d[big], pred[big], rtol=0.3, atol=2e-3)
    with pytest.raises(ValueError, match='imu_output'):
        Simulation(imu_output='average')


def test_interval_mean_exact_for_uniform_rotation():
    """Constant rate w (no torque: zero gains, no damping, balanced bar): gyro = w,
    and <sin> of a uniform sweep analytic to the trapezoid's O(h^2)."""
    w = 2.0
    params = SeesawParams(damping=0.0, g=1.0)
    gains = PidGains(kp=0.0, ki=0.0, kd=0.0)
    sim = Simulation(params, gains, omega0=w, theta0=0.3, output_rate=100.0)
    s = sim.advance_to_next_output()
    assert s.omega == w and s.imu_gyro[0] == pytest.approx(w, rel=1e-12)
    exact = (math.cos(0.3) - math.cos(s.theta)) / (w * 0.01)
    assert s.imu_specific_force[1] == pytest.approx(exact, rel=1e-5)
    assert s.imu_specific_force[2] == pytest.approx(
        (math.sin(s.theta) - math.sin(0.3)) / (w * 0.01), rel=1e-5
    )
