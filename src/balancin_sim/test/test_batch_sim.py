"""run_batch (batch.py) equals Simulation.run sample for sample."""

import math

import numpy as np
import pytest

from balancin_sim import reference
from balancin_sim.batch import run_batch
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
}


@pytest.mark.parametrize('case', sorted(CASES))
def test_batch_equals_streaming(case):
    a, b = Simulation(**CASES[case]), Simulation(**CASES[case])
    duration = 9.0
    ref = a.run(duration)
    got = run_batch(b, duration)
    assert set(got) == set(SAMPLE_FIELDS)
    for name in SAMPLE_FIELDS:
        assert got[name].shape == ref[name].shape, name
        np.testing.assert_allclose(got[name], ref[name], rtol=1e-12, atol=1e-12, err_msg=name)
    # the state carries on: a second chunk, streamed after the batch, still agrees
    more_ref, more_got = a.run(1.0, include_initial=False), b.run(1.0, include_initial=False)
    for name in SAMPLE_FIELDS:
        np.testing.assert_allclose(more_got[name], more_ref[name], rtol=1e-12, atol=1e-12)
    assert a.plant.step_count == b.plant.step_count
