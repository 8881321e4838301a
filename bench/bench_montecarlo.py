"""Monte Carlo throughput: 20 seeds x 120 s at 100 Hz with every filter of the
graph (the issue's target; the consider and bias-aware filters run the
streaming path) and a scaling sweep over N = 1, 2, 4, 8 seeds of 120 s at
1 kHz with the batch-kernel filters (plain course filter and complementary:
heavier seeds, so the pool start-up does not hide the scaling), in this
process (1 worker) and on one worker per core (prints figures, asserts
nothing).  Wall times include the process pool start-up.

Run: PYTHONPATH=src/balancin_sim:src/balancin_imu:src/balancin_kf:src/balancin_bringup \
     python bench/bench_montecarlo.py
"""

import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _report import emit  # noqa: E402

from balancin_analysis import montecarlo as MC  # noqa: E402
from balancin_analysis.pipeline import Scenario  # noqa: E402

BATCH_FILTERS = ('kalman', 'complementary')


def timed(seeds, workers, scenario):
    t0 = time.perf_counter()
    res = MC.run_many(seeds, scenario, workers=workers, progress=False)
    return time.perf_counter() - t0, res


def main():
    sc = Scenario(duration=120.0, rate=100.0).to_dict()
    cores = os.cpu_count() or 1
    MC.run_seed(0, dict(sc, duration=1.0))  # JIT cache warm
    wall, res = timed(range(20), None, sc)
    summ = MC.summarise(res, sc)
    fig = dict(
        target_wall_s=wall,
        cores=cores,
        rms_mean_deg={k: f['rms_mean_deg'] for k, f in summ['filters'].items()},
    )
    print(
        f'20 seeds x 120 s at 100 Hz on {cores} workers: {wall:.2f} s wall '
        f'({summ["wall_per_seed_s"]:.3f} s per seed inside a worker)'
    )
    sweep = []
    sc = Scenario(duration=120.0, rate=1000.0, filters=BATCH_FILTERS).to_dict()
    MC.run_seed(0, dict(sc, duration=1.0))
    for n in (1, 2, 4, 8):
        for workers in sorted({1, min(n, cores)}):
            w, _ = timed(range(n), workers, sc)
            sweep.append(
                dict(
                    seeds=n,
                    workers=workers,
                    duration=sc['duration'],
                    rate=sc['rate'],
                    wall_s=w,
                    seeds_per_s=n / w,
                    seeds_per_s_per_core=n / w / workers,
                )
            )
            print(
                f'  N = {n}, {workers} worker(s): {w:.2f} s, {n / w:.2f} seeds/s, '
                f'{n / w / workers:.2f} seeds/s per core'
            )
    fig['sweep'] = sweep
    emit('montecarlo', fig, f'20 seeds x 120 s in {wall:.1f} s on {cores} cores')


if __name__ == '__main__':
    main()
