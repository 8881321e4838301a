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
    """effort = l (T1 - T2); IMU fields from the kinematics module."""
    params = SeesawParams()
    sim = Simulation(params, imu_offset=0.2, output_rate=100.0)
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
