"""Per-sample cost of the tilt filter (prints figures, asserts nothing).

PYTHONPATH=src/balancin_kf:src/balancin_imu python bench/bench_kf_update.py
"""

import math
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _report import emit  # noqa: E402

from balancin_kf.estimator import TiltEstimator
from balancin_kf.kalman import TiltKalmanFilter
from balancin_kf.noise import FilterNoise

DT = 0.01
N = 200_000
NOISE = FilterNoise(sigma_v=1.02e-3, sigma_u=4.9e-5, sigma_a=0.0667, dt=DT)


def inputs(n, seed=0):
    rng = np.random.default_rng(seed)
    th = 0.2 * np.sin(np.arange(n) * DT)
    gyro = (rng.normal(0, 0.01, n) + 0.01).tolist()
    fy = (9.80665 * np.sin(th) + rng.normal(0, 0.0667, n)).tolist()
    fz = (9.80665 * np.cos(th) + rng.normal(0, 0.0667, n)).tolist()
    return gyro, fy, fz, th.tolist()


def best_of(fn, repeats=5):
    """Minimum over repeats of the mean per-call time [us]."""
    best = math.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, (time.perf_counter() - t0) / N * 1e6)
    return best


def bench_kf(gyro, z):
    kf = TiltKalmanFilter(NOISE.sigma_v, NOISE.sigma_u)
    R = (NOISE.sigma_a / 9.80665) ** 2

    def run():
        kf.initialize(0.0, 0.0, np.diag([1e-4, 1e-4]))
        for k in range(N):
            kf.predict(gyro[k], DT)
            kf.update(z[k], R)

    return best_of(run)


def bench_estimator(kind, gyro, fy, fz):
    def run():
        est = TiltEstimator(kind=kind, noise=NOISE)
        for k in range(N):
            est.process(k * DT, gyro[k], fy[k], fz[k])

    return best_of(run)


def main():
    gyro, fy, fz, th = inputs(N)
    print(f'samples per run: {N}, best of 5 runs')
    fig = dict(
        kf=bench_kf(gyro, th),
        est_kalman=bench_estimator('kalman', gyro, fy, fz),
        est_cf=bench_estimator('complementary', gyro, fy, fz),
    )
    print(f'TiltKalmanFilter predict+update : {fig["kf"]:6.2f} us/sample')
    print(f'TiltEstimator.process (kalman)  : {fig["est_kalman"]:6.2f} us/sample')
    print(f'TiltEstimator.process (CF)      : {fig["est_cf"]:6.2f} us/sample')
    emit(
        'kf_update',
        fig,
        f'KF {fig["kf"]:.2f} us, TiltEstimator.process kalman '
        f'{fig["est_kalman"]:.2f} us, CF {fig["est_cf"]:.2f} us per sample',
    )


if __name__ == '__main__':
    main()
