"""The Monte Carlo task function handed to Dask unchanged (prints, asserts nothing).

Runs ``montecarlo.run_seed`` for N seeds on a local Dask cluster (loopback
only, one single-threaded worker process per core), then the same seeds on
the project's own process pool, and prints whether every per-seed figure is
identical and the wall time of each.  Needs ``dask[distributed]``, which is
not a project dependency (bench/requirements-dask.txt pins it):

    python3 -m venv /tmp/venv-dask && /tmp/venv-dask/bin/pip install -r bench/requirements-dask.txt
    PYTHONPATH=/tmp/venv-dask/lib/python3.11/site-packages ./env.sh python bench/dask_handover.py
"""

import argparse
import json
import os
import time

from dask.distributed import Client, LocalCluster

from balancin_bringup.montecarlo import run_many, run_seed, summarise
from balancin_bringup.pipeline import Scenario


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument('--seeds', type=int, default=20)
    ap.add_argument('--duration', type=float, default=120.0)
    a = ap.parse_args(argv)
    scenario = Scenario(duration=a.duration).to_dict()
    scenario.pop('seed')
    workers = os.cpu_count()
    t0 = time.perf_counter()
    with (
        LocalCluster(
            n_workers=workers, threads_per_worker=1, host='127.0.0.1', dashboard_address=None
        ) as cluster,
        Client(cluster) as client,
    ):
        t1 = time.perf_counter()
        futures = client.map(run_seed, range(a.seeds), scenario=scenario)
        on_dask = client.gather(futures)
        t2 = time.perf_counter()
    local = run_many(range(a.seeds), scenario, workers=workers, progress=False)
    t3 = time.perf_counter()

    def figures(results):
        s = summarise(results, scenario)['filters']
        return json.dumps({k: (f['rms_deg'], f['nees_mean'], f['nis_mean']) for k, f in s.items()})

    same = figures(on_dask) == figures(local)
    print(
        f'{a.seeds} seeds x {a.duration:g} s on {workers} workers: Dask {t2 - t1:.1f} s '
        f'(+{t1 - t0:.1f} s cluster start), process pool {t3 - t2:.1f} s; '
        f'per-seed RMS, NEES and NIS identical: {same}'
    )
    print(f'SUMMARY dask_handover: run_seed unchanged on Dask, identical results: {same}')


if __name__ == '__main__':
    main()
