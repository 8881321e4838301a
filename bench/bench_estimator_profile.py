"""Where TiltEstimator.process spends its time (prints figures, asserts nothing).

Times process() per sample on seeded data, then the pieces one call of it is
made of, each on its own in a loop of the same length: the filter's
predict + update, its one-call ``step`` (predict, tilt and correct: what
process() calls), the tilt measurement, the covariance copy ``filter.P``, the
``Result`` NamedTuple, and the deterministic cProfile table.  The
pieces do not add up exactly (call overhead, the checks in between), but
they show which ones a faster process() must cut.

Run: PYTHONPATH=src/balancin_kf python bench/bench_estimator_profile.py
"""

import cProfile
import io
import math
import pstats
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _report import emit  # noqa: E402

from balancin_kf.estimator import Result, TiltEstimator  # noqa: E402
from balancin_kf.kalman import TiltKalmanFilter  # noqa: E402
from balancin_kf.noise import FilterNoise  # noqa: E402
from balancin_kf.tilt import TiltFlag, measure_tilt  # noqa: E402

DT = 0.01
N = 100_000
NOISE = FilterNoise(sigma_v=1.02e-3, sigma_u=4.9e-5, sigma_a=0.0667, dt=DT)


def inputs(n, seed=0):
    rng = np.random.default_rng(seed)
    th = 0.2 * np.sin(np.arange(n) * DT)
    gyro = (rng.normal(0, 0.01, n) + 0.01).tolist()
    fy = (9.80665 * np.sin(th) + rng.normal(0, 0.0667, n)).tolist()
    fz = (9.80665 * np.cos(th) + rng.normal(0, 0.0667, n)).tolist()
    return [k * DT for k in range(n)], gyro, fy, fz


def per_sample(fn, repeats=3):
    best = math.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, (time.perf_counter() - t0) / N * 1e6)
    return best


def main():
    t, gyro, fy, fz = inputs(N)

    def process():
        est = TiltEstimator(kind='kalman', noise=NOISE)
        p = est.process
        for k in range(N):
            p(t[k], gyro[k], fy[k], fz[k])

    def kf_only():
        kf = TiltKalmanFilter(NOISE.sigma_v, NOISE.sigma_u)
        kf.initialize(0.0, 0.0, np.diag([1e-4, 1e-4]))
        R = (NOISE.sigma_a / 9.80665) ** 2
        for k in range(N):
            kf.predict(gyro[k], DT)
            kf.update(0.1, R)

    fused = TiltKalmanFilter(NOISE.sigma_v, NOISE.sigma_u)
    fused.initialize(0.0, 0.0, np.diag([1e-4, 1e-4]))

    def step_only():  # what process() calls per sample: predict + tilt + correct
        for k in range(N):
            fused.step(gyro[k], DT, fy[k], fz[k])

    def tilt_only():
        for k in range(N):
            measure_tilt('atan2', fy[k], fz[k], NOISE.sigma_a, 9.80665)

    kf = TiltKalmanFilter(NOISE.sigma_v, NOISE.sigma_u)
    kf.initialize(0.0, 0.0, np.eye(2))

    def p_copy():
        for _ in range(N):
            kf.P

    P = kf.P

    def result_only():
        for k in range(N):
            Result(
                stamp=t[k],
                theta=0.1,
                omega=0.0,
                bias=0.0,
                P=P,
                innovation=0.0,
                S=1.0,
                nis=0.0,
                updated=True,
                event='update',
                flags=TiltFlag.OK,
            )

    def floats_only():
        for k in range(N):
            float(t[k]), float(gyro[k]), float(fy[k]), float(fz[k])
            math.isfinite(t[k] + gyro[k] + fy[k] + fz[k])

    fig = dict(
        process=per_sample(process),
        kf_predict_update=per_sample(kf_only),
        filter_step=per_sample(step_only),
        measure_tilt=per_sample(tilt_only),
        P_copy=per_sample(p_copy),
        Result=per_sample(result_only),
        float_and_isfinite=per_sample(floats_only),
    )
    print(f'{N} samples, best of 3, us/sample')
    for k, v in fig.items():
        share = '' if k == 'process' else f'  ({100 * v / fig["process"]:.0f} % of process)'
        print(f'  {k:22s} {v:7.3f}{share}')

    pr = cProfile.Profile()
    pr.enable()
    est = TiltEstimator(kind='kalman', noise=NOISE)
    for k in range(N):
        est.process(t[k], gyro[k], fy[k], fz[k])
    pr.disable()
    buf = io.StringIO()
    pstats.Stats(pr, stream=buf).sort_stats('tottime').print_stats(12)
    print('cProfile of process() (tottime order; cProfile inflates small calls):')
    print('\n'.join(ln for ln in buf.getvalue().splitlines() if ln.strip())[:4000])
    top = sorted(((k, v) for k, v in fig.items() if k != 'process'), key=lambda kv: -kv[1])
    emit(
        'estimator_profile',
        fig,
        f'TiltEstimator.process {fig["process"]:.2f} us/sample; largest pieces: '
        + ', '.join(f'{k} {v:.2f} us' for k, v in top[:3]),
    )


if __name__ == '__main__':
    main()
