"""Run every bench script in turn (each in its own process) and collect their
figures into bench/results.json.  Nothing is asserted.

    python bench/run_all.py [--only NAME ...] [--out bench/results.json]

Each script prints its figures and one ``SUMMARY`` line; with BENCH_JSON set it
also writes its figures, which are gathered here with the machine's nproc and
load.  Use the bench environment (project requirements + bench/requirements.txt)
for the peers and the JIT; NAVEGO_DIR=<NaveGo checkout> and octave on PATH add
the paired NaveGo timing.  graph_sweep and realtime_factor start ROS graphs: run
this inside ./env.sh (``make bench`` does), under the CPU lock.
"""

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
SCRIPTS = [
    'bench_pipeline.py',
    'bench_peers.py',
    'bench_estimator_profile.py',
    'bench_imu_generation.py',
    'bench_montecarlo.py',
    'bench_kf_update.py',
    'bench_kf_take.py',
    'bench_publish_take.py',
    'graph_sweep.py',  # ROS graph runs: about 25 min (two sweeps of five 60 s runs)
    'realtime_factor.py',  # ROS graph runs: a few minutes
    'bench_foxglove.py',  # ROS graph runs with the live view: about 3 min
]
SRC = [
    'balancin_sim',
    'balancin_imu',
    'balancin_kf',
    'balancin_analysis',
    'balancin_bringup',
    'balancin_common',
]

sys.path.insert(0, str(HERE))
from _report import machine  # noqa: E402


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument('--only', nargs='*', help='script names (without .py) to run')
    ap.add_argument('--out', default=str(HERE / 'results.json'))
    a = ap.parse_args(argv)
    scripts = [s for s in SCRIPTS if not a.only or s[:-3] in a.only]
    env = dict(os.environ)
    paths = [str(ROOT / 'src' / p) for p in SRC if (ROOT / 'src' / p).is_dir()]
    env['PYTHONPATH'] = os.pathsep.join(paths + [env.get('PYTHONPATH', '')]).rstrip(os.pathsep)
    results = dict(
        started=time.strftime('%Y-%m-%dT%H:%M:%SZ', time.gmtime()),
        machine_start=machine(),
        benches={},
    )
    for s in scripts:
        print(f'=== {s}', flush=True)
        with tempfile.NamedTemporaryFile(suffix='.json', delete=False) as tmp:
            env['BENCH_JSON'] = tmp.name
        t0 = time.perf_counter()
        rc = subprocess.run([sys.executable, str(HERE / s)], env=env, cwd=ROOT).returncode
        entry = dict(returncode=rc, wall_s=time.perf_counter() - t0)
        try:
            with open(env['BENCH_JSON']) as fh:
                entry.update(json.load(fh))
        except (OSError, ValueError):
            pass
        os.unlink(env['BENCH_JSON'])
        results['benches'][s[:-3]] = entry
    results['machine_end'] = machine()
    Path(a.out).write_text(json.dumps(results, indent=1, default=float))
    print(
        '\n'.join(
            f'{k}: {v.get("summary", "no summary (rc %s)" % v["returncode"])}'
            for k, v in results['benches'].items()
        )
    )
    print(f'wrote {a.out}')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
