"""Tilt error near the reference steps, old vs new sample convention (prints, asserts nothing).

3DM-GX1 without accelerometer bias, demo scenario 120 s, seeds 0-4, cut 20 s,
each seed's mean error removed.  "instantaneous": old simulator output with
a filter that does not align; "mean": interval-mean output (the fix).

    PYTHONPATH=src/balancin_sim:src/balancin_imu:src/balancin_kf \\
      .venv/bin/python bench/maneuver_spikes.py
"""

import math

import numpy as np

from balancin_imu.catalog import load_profile
from balancin_imu.error_model import ImuErrorModel
from balancin_kf.estimator import TiltEstimator
from balancin_kf.noise import filter_noise
from balancin_sim.simulation import Simulation


def main():
    prof = load_profile('3dm_gx1', {'accel.static_bias': 0.0, 'accel.bias_instability': 0.0})
    noise = filter_noise(prof, 0.01)
    for out in ('instantaneous', 'mean'):
        tr = Simulation(imu_output=out).run(120)
        t = tr['t']
        ph = np.mod(t, 4.0)
        near = (ph < 0.6) & (t > 20)
        far = (ph >= 0.6) & (t > 20)
        for kind in ('kalman', 'bias_kalman', 'complementary'):
            en, ef, mx = [], [], []
            for seed in range(5):
                g, f = ImuErrorModel(prof, 0.01, seed=seed).generate(
                    tr['imu_gyro'], tr['imu_specific_force']
                )
                est = TiltEstimator(kind=kind, noise=noise, imu_output=out)
                th = np.array(
                    [est.process(tt, g[k, 0], f[k, 1], f[k, 2]).theta for k, tt in enumerate(t)]
                )
                e = th - tr['theta']
                e -= e[t > 20].mean()
                en.append(e[near])
                ef.append(e[far])
                mx.append(np.abs(e[t > 20]).max())
            rn = math.degrees(math.sqrt(np.mean(np.concatenate(en) ** 2)))
            rf = math.degrees(math.sqrt(np.mean(np.concatenate(ef) ** 2)))
            print(
                f'{out:>13} {kind:>13}: RMS 0-0.6 s after steps {rn:.4f} deg, '
                f'elsewhere {rf:.4f} deg, max |e| {math.degrees(max(mx)):.3f} deg'
            )


if __name__ == '__main__':
    main()
