"""Accelerometer-bias sigma of the bias-aware EKF over time (prints, asserts nothing).

Demo scenario (square wave +-10 deg, period 8 s), 3DM-GX1 profile, one seed.
Every tilt change shrinks the sigma of the bias component that the change
makes observable (docs/estimation.md); between changes it stays put.

    PYTHONPATH=src/balancin_sim:src/balancin_imu:src/balancin_kf \\
      .venv/bin/python bench/observability_table.py --seed 0
"""

from __future__ import annotations

import argparse
import math

import numpy as np

from balancin_imu.catalog import load_profile
from balancin_imu.error_model import ImuErrorModel
from balancin_kf.estimator import TiltEstimator
from balancin_kf.noise import filter_noise
from balancin_sim.simulation import Simulation

MG = 9.80665e-3  # m/s^2 per mg


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--seed', type=int, default=0)
    ap.add_argument('--duration', type=float, default=120.0)
    ap.add_argument('--every', type=float, default=2.0, help='print period [s]')
    ap.add_argument('--profile', default='3dm_gx1')
    a = ap.parse_args(argv)
    prof = load_profile(a.profile)
    truth = Simulation(output_rate=100.0).run(a.duration)
    gyro, force, _, ab = ImuErrorModel(prof, 0.01, seed=a.seed).generate_with_bias(
        truth['imu_gyro'], truth['imu_specific_force']
    )
    est = TiltEstimator(kind='bias_kalman', noise=filter_noise(prof, 0.01))
    step = int(round(a.every * 100))
    print(
        f'profile {a.profile} seed {a.seed}: bias-aware EKF, sigmas and errors (truth - estimate '
        f'reversed: estimate - truth); u = (cos th, -sin th) at the current tilt'
    )
    print(
        f'{"t s":>6} {"theta deg":>9} {"sig_by mg":>9} {"sig_bz mg":>9} {"sig_u mg":>8} '
        f'{"err_by mg":>9} {"err_bz mg":>9} {"sig_th deg":>10} {"err_th deg":>10}'
    )
    for k, t in enumerate(truth['t']):
        r = est.process(t, gyro[k, 0], force[k, 1], force[k, 2])
        if k % step == step - 1 or k == 0:
            th = r.theta
            u = np.array([math.cos(th), -math.sin(th)])
            Pb = r.P[2:, 2:]
            e = np.array(r.accel_bias) - ab[k, 1:]
            print(
                f'{t:6.1f} {math.degrees(truth["theta"][k]):9.2f} {math.sqrt(Pb[0, 0]) / MG:9.3f} '
                f'{math.sqrt(Pb[1, 1]) / MG:9.3f} {math.sqrt(u @ Pb @ u) / MG:8.3f} '
                f'{e[0] / MG:9.3f} {e[1] / MG:9.3f} {math.degrees(math.sqrt(r.P[0, 0])):10.4f} '
                f'{math.degrees(r.theta - truth["theta"][k]):10.4f}'
            )


if __name__ == '__main__':
    main()
