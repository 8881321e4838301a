"""The posterior Cramer-Rao bound (PCRB) of the tilt on a known trajectory: the best
mean-square tilt error any filter can reach with the catalog's full error model
(docs/estimation.md sec. 4).  The bias-aware filter's model is that model (random:
white noise, quantisation as white noise of LSB^2 / 12, the Gauss-Markov and
random-walk biases; unknown constants with a Gaussian prior of the catalog spread: the
turn-on biases; known: scale factor and nonlinearity), so the PCRB is its Riccati
recursion with H at the true tilt (BiasAwareTiltFilter.bound), started as the
estimator starts.  Not in it: misalignment and saturation (zero and unreached on the
demo scenario).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from balancin_imu.catalog import load_profile
from balancin_imu.error_model import ImuErrorModel
from balancin_kf.estimator import bias_prior_std
from balancin_kf.kinds import KINDS
from balancin_kf.noise import FilterNoise
from balancin_kf.protocol import FilterSetup
from balancin_kf.tilt import TiltSensor
from balancin_sim.seesaw import SeesawParams
from balancin_sim.simulation import Simulation

from .pipeline import Scenario, filter_noise_for


def tilt_bound(profile, noise: FilterNoise, dt: float, theta_m, f0) -> np.ndarray:
    """PCRB of the tilt [rad^2] at samples 1..N of a trajectory: profile, the catalog
    SensorProfile of the data; noise, its FilterNoise at the period dt [s]; theta_m [rad],
    the true tilt at each sample interval's midpoint (docs/estimation.md sec. 3); f0
    (f_y, f_z) [m/s^2], the specific force of sample 0, whose tilt starts the filter."""
    lsb_g, lsb_a = ImuErrorModel(profile, dt).lsb()
    q_g, q_a = lsb_g[0] ** 2 / 12.0, max(lsb_a[1], lsb_a[2]) ** 2 / 12.0
    noise = dataclasses.replace(
        noise,
        sigma_v=math.sqrt(noise.sigma_v**2 + q_g * dt),
        sigma_a=math.sqrt(noise.sigma_a**2 + q_a),
    )
    sensor = TiltSensor(sigma_a=noise.sigma_a)
    filt = KINDS['bias_kalman'].make(FilterSetup(noise=noise, sensor=sensor))
    meas = sensor.measure(*f0)
    filt.start(meas, 0.0, np.diag([meas.R, bias_prior_std(noise) ** 2]))
    return filt.bound(theta_m, dt, noise.sigma_a**2)


def scenario_bound(sc: Scenario) -> float:
    """RMS of the tilt PCRB [rad] over t >= sc.cut on the trajectory of ``sc`` (the
    pipeline's simulator run; the IMU at the pivot, imu_offset not modelled)."""
    profile = load_profile(sc.profile, sc.overrides or None)
    params = SeesawParams(disturbance_std=sc.disturbance_std, disturbance_seed=sc.seed)
    sim = Simulation(params=params, output_rate=sc.rate)
    s = sim.run(sc.duration, fields=('t', 'theta', 'imu_gyro', 'imu_specific_force'))
    dt = 1.0 / sc.rate
    theta_m = s['theta'][1:] - 0.5 * dt * s['imu_gyro'][1:, 0]
    P = tilt_bound(
        profile, filter_noise_for(sc, profile), dt, theta_m, s['imu_specific_force'][0, 1:]
    )
    return math.sqrt(float(np.mean(P[s['t'][1:] >= sc.cut])))
