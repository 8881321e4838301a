"""Per-sample cost of the bias-aware EKF: streaming predict+update vs ``bias_span``
(prints figures, asserts nothing).

    flock /tmp/balancin-cpu.lock ./env.sh python bench/bench_bias_kalman_batch.py [n_kernel]

Filters: the one TiltEstimator(kind='bias_kalman') builds for the 3DM-GX1
profile at 1 kHz (7 states: every bias has a Gauss-Markov part) and the same
with gauss_markov=False (4 states).  The kernel runs n_kernel samples (default
3.6 M = 1 h at 1 kHz) into fresh output arrays (page faults included, what a
plain call costs) and into pre-allocated ones (``out=``, what a chunked caller
writing into its own result arrays pays); the streaming path runs 20 000.
Best of 3 wall-clock runs each.
"""

import copy
import math
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _report import emit  # noqa: E402

from balancin_imu.catalog import load_profile
from balancin_kf.bias_kalman import BiasAwareTiltFilter, initial_covariance
from balancin_kf.bias_kalman_batch import bias_span
from balancin_kf.estimator import TiltEstimator
from balancin_kf.noise import filter_noise

DT = 1e-3
G = 9.80665
N_STREAM = 20_000


def inputs(n, sigma_a, seed=0):
    """Seeded tilt profile: gyro rate [rad/s], specific force (fy, fz) [m/s^2]."""
    rng = np.random.default_rng(seed)
    t = np.arange(1, n + 1) * DT
    w = 2 * np.pi * 0.3
    th = 0.2 * np.sin(w * t)
    u = 0.2 * w * np.cos(w * t) + 0.01 + rng.normal(0.0, 3e-3, n)
    fy = G * np.sin(th) + 0.05 + rng.normal(0.0, sigma_a, n)
    fz = G * np.cos(th) - 0.03 + rng.normal(0.0, sigma_a, n)
    return u, fy, fz


def filters():
    noise = filter_noise(load_profile('3dm_gx1'), DT)
    f7 = TiltEstimator(kind='bias_kalman', noise=noise).filter
    f4 = BiasAwareTiltFilter(
        noise.sigma_v, noise.sigma_u, f7.bias_model, gyro_gm=None, gauss_markov=False
    )
    for f in (f7, f4):
        P0 = initial_covariance(noise.sigma_a**2 / G**2, 1e-4, f.bias_model, (1.0 / G, 0.0))
        f.initialize(0.0, 0.0, P0)
    return noise, {'n=7 (3DM-GX1)': f7, 'n=4 (no GM states)': f4}


def best_of(fn, n, repeats=3):
    """Minimum over repeats of the per-sample wall time [us]."""
    best = math.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, (time.perf_counter() - t0) / n * 1e6)
    return best


def bench(f, var, u, fy, fz, n_kernel):
    dt = np.full(n_kernel, DT)

    def stream():
        g = copy.deepcopy(f)
        for k in range(N_STREAM):
            g.predict(u[k], DT)
            g.update(fy[k], fz[k], var, var)

    out = dict(
        theta=np.zeros(n_kernel),
        bias=np.zeros(n_kernel),
        accel_bias=np.zeros((n_kernel, 2)),
        P=np.zeros((n_kernel, 4, 4)),
        nis=np.zeros(n_kernel),
    )
    bias_span(copy.deepcopy(f), u[:10], fy[:10], fz[:10], dt[:10], var, var)  # compile / load
    fresh = best_of(lambda: bias_span(copy.deepcopy(f), u, fy, fz, dt, var, var), n_kernel)
    pre = best_of(lambda: bias_span(copy.deepcopy(f), u, fy, fz, dt, var, var, out=out), n_kernel)
    return best_of(stream, N_STREAM), fresh, pre


def main():
    n_kernel = int(sys.argv[1]) if len(sys.argv) > 1 else 3_600_000
    noise, fs = filters()
    var = noise.sigma_a**2
    u, fy, fz = inputs(n_kernel, noise.sigma_a)
    print(
        f'streaming {N_STREAM} samples, kernel {n_kernel} samples, best of 3; '
        f'BALANCIN_NO_JIT={os.environ.get("BALANCIN_NO_JIT", "")!r}, loadavg {os.getloadavg()}'
    )
    fig = {}
    for name, f in fs.items():
        s, fresh, pre = bench(f, var, u, fy, fz, n_kernel)
        key = name.split()[0]
        fig[key] = dict(stream_us=s, kernel_us=fresh, kernel_out_us=pre)
        print(
            f'{name:20s}: streaming {s:7.2f} us/sample, bias_span {fresh:6.3f} us/sample '
            f'({fresh * n_kernel * 1e-6:5.2f} s), with out= {pre:6.3f} us/sample '
            f'({pre * n_kernel * 1e-6:5.2f} s), speed-up x{s / fresh:.0f}'
        )
    a = fig['n=7']
    emit(
        'bias_kalman_batch',
        fig,
        f'bias-aware EKF (n=7) streaming {a["stream_us"]:.1f} us, bias_span '
        f'{a["kernel_us"]:.3f} us ({a["kernel_out_us"]:.3f} us with out=) per sample',
    )


if __name__ == '__main__':
    main()
