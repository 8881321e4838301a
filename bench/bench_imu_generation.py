"""Throughput of the balancin_imu error model (no assertions: speed lives here).

Batch: 1 h at 1 kHz on 6 axes (3.6 M samples per axis), 3DM-GX1 profile with
every term on (RRW and misalignment added).  Streaming: ImuErrorModel.step()
samples per second.  The NaveGo Octave reference (gyro_gen + acc_gen for the
same record) takes about 180 s; the ratio is printed.

Run: PYTHONPATH=src/balancin_imu python bench/bench_imu_generation.py
"""

import math
import time

import numpy as np

from balancin_imu.catalog import load_profile
from balancin_imu.error_model import ImuErrorModel

NAVEGO_SECONDS = 180.0


def main():
    p = load_profile(
        '3dm_gx1',
        {
            'gyro.random_walk': 1e-5,
            'accel.random_walk': 1e-4,
            'gyro.misalignment': 1e-3,
            'accel.misalignment': 1e-3,
            'gyro.scale_factor': 1e-3,
            'accel.scale_factor': 1e-3,
        },
    )
    rate, hours = 1000.0, 1.0
    n = int(rate * hours * 3600)
    w = np.zeros((n, 3))
    f = np.tile([0.0, 0.0, 9.80665], (n, 1))
    best = math.inf
    for _ in range(2):
        m = ImuErrorModel(p, 1.0 / rate, seed=1)
        t0 = time.perf_counter()
        m.generate(w, f)
        best = min(best, time.perf_counter() - t0)
    print(
        f'batch  : {n} samples x 6 axes (1 h at 1 kHz) in {best:.2f} s '
        f'= {n / best / 1e6:.2f} M six-axis samples/s ({6 * n / best / 1e6:.1f} M axis-samples/s)'
    )
    print(
        f'         NaveGo Octave reference ~{NAVEGO_SECONDS:.0f} s -> {NAVEGO_SECONDS / best:.0f}x faster'
    )

    m = ImuErrorModel(p, 1.0 / rate, seed=1)
    k = 50_000
    wi = np.zeros(3)
    fi = np.array([0.0, 0.0, 9.80665])
    t0 = time.perf_counter()
    for _ in range(k):
        m.step(wi, fi)
    dt = time.perf_counter() - t0
    print(
        f'stream : step() {k / dt:,.0f} samples/s ({1e6 * dt / k:.1f} us/sample, '
        f'{k / dt / rate:.0f}x real time at 1 kHz)'
    )


if __name__ == '__main__':
    main()
