"""Simulation.run in one call, in chunks, and output by output (the ROS node's
advance_to_next_output) gives the same bits: one compiled loop, whatever the chunking."""

import math

import numpy as np
import pytest

from balancin_sim import reference
from balancin_sim.controller import PidGains
from balancin_sim.seesaw import SeesawParams
from balancin_sim.simulation import SAMPLE_FIELDS, Simulation

CASES = {
    'default': dict(),
    'disturbed_offset_100Hz': dict(
        params=SeesawParams(disturbance_std=0.02, disturbance_seed=3, pendulum_mgd=-0.05),
        imu_offset=0.1,
        output_rate=100.0,
    ),
    'saturating_sine': dict(
        params=SeesawParams(thrust_max=1.0, motor_time_constant=0.0),
        controller_gains=PidGains(kp=40.0, anti_windup='conditional'),
        reference=reference.sine(math.radians(30.0), 0.7),
        output_rate=250.0,
    ),
    'step_no_windup': dict(
        controller_gains=PidGains(anti_windup='none', derivative_filter=0.0),
        reference=reference.step(0.5, 0.0, 0.3),
        theta0=0.05,
        omega0=-0.1,
    ),
    'instantaneous_lambda_reference': dict(
        reference=lambda t: 0.1 if t < 1.0 else -0.05,
        imu_output='instantaneous',
        imu_offset=0.2,
    ),
}


@pytest.mark.parametrize('case', sorted(CASES))
def test_one_run_chunks_and_outputs_give_the_same_bits(case):
    whole, chunked, outputs = (Simulation(**CASES[case]) for _ in range(3))
    ref = whole.run(3.0)
    assert set(ref) == set(SAMPLE_FIELDS) and ref['t'][-1] == 3.0
    parts = [chunked.run(1.2)] + [chunked.run(d, include_initial=False) for d in (0.8, 1.0)]
    rows = [outputs.sample()] + [outputs.advance_to_next_output() for _ in range(len(ref['t']) - 1)]
    for name in SAMPLE_FIELDS:
        assert np.array_equal(np.concatenate([q[name] for q in parts]), ref[name]), name
        assert np.array_equal(np.array([getattr(r, name) for r in rows]), ref[name]), name
    # the state carries on: the next sample and a run of some fields agree
    assert whole.sample() == chunked.sample() == outputs.sample()
    a = whole.run(0.5, include_initial=False, fields=('theta', 'imu_gyro'))
    b = outputs.run(0.5, include_initial=False, fields=('theta', 'imu_gyro'))
    assert set(a) == {'theta', 'imu_gyro'}
    assert all(np.array_equal(a[k], b[k]) for k in a)
    assert whole.plant.step_count == outputs.plant.step_count
    with pytest.raises(ValueError, match='unknown fields'):
        whole.run(1.0, fields=('theta', 'nope'))
