"""Run every bench script in turn (each in its own process), collect their figures into
bench/results.json and print the Markdown table of docs/performance.md.  Nothing is asserted.

    ./env.sh python bench/run_all.py [--only NAME ...] [--out bench/results.json]
    python bench/run_all.py --table bench/results.json     # the table of an earlier run

``make bench`` runs it.  Each script prints its figures and one ``SUMMARY`` line; with
BENCH_JSON set it also writes its figures (bench/_report.py), gathered here with the
machine's nproc, CPU and load.  bench/README.md says what each script measures.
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
    'estimation_figures.py',
    'bench_publish_take.py',
    'bench_kf_take.py',
    'bench_report.py',  # the report on a recorded demo bag
    'graph_sweep.py',  # ROS graph runs: about 25 min
    'realtime_factor.py',  # ROS graph runs: a few minutes
    'bench_foxglove.py',  # ROS graph runs with the live view: about 3 min
]
SRC = [p.name for p in sorted((ROOT / 'src').glob('balancin_*')) if p.is_dir()]

sys.path.insert(0, str(HERE))
from _report import machine  # noqa: E402


def report_bag(env: dict) -> str:
    """The bag bench_report.py reads: $BENCH_REPORT_BAG, else runs/latest/bag (make demo's),
    else one recorded here as make demo records it (lockstep, 120 s)."""
    for bag in (env.get('BENCH_REPORT_BAG'), ROOT / 'runs' / 'latest' / 'bag'):
        if bag and Path(bag).is_dir():
            return str(bag)
    bag = Path(tempfile.mkdtemp(prefix='bench_report_')) / 'bag'
    launch = [sys.executable, '-m', 'balancin_bringup.launcher', '--lockstep', '--record']
    subprocess.run([*launch, str(bag), '--duration', '120'], env=env, cwd=ROOT, check=True)
    return str(bag)


def run_one(script: str, env: dict) -> dict:
    """Run one script; its figures (BENCH_JSON), return code and wall time."""
    with tempfile.NamedTemporaryFile(suffix='.json', delete=False) as tmp:
        env = dict(env, BENCH_JSON=tmp.name)
    args = [report_bag(env)] if script == 'bench_report.py' else []
    t0 = time.perf_counter()
    rc = subprocess.run([sys.executable, str(HERE / script), *args], env=env, cwd=ROOT).returncode
    entry = dict(returncode=rc, wall_s=time.perf_counter() - t0)
    try:
        with open(env['BENCH_JSON']) as fh:
            entry.update(json.load(fh))
    except (OSError, ValueError):
        pass
    os.unlink(env['BENCH_JSON'])
    return entry


def _losses(run: dict) -> str:
    if run.get('zero_loss'):
        return '**zero loss**'
    return f'lost {run.get("graph_lost", 0) + (run.get("bag_lost_total") or 0):,}'


def _rows(b: dict, summaries: dict):
    """(what, figure) rows of the table, from the figures of each bench."""
    p = b.get('bench_pipeline', {})
    for key, label in (
        ('serial', 'serial'),
        ('overlap', 'thread producer'),
        ('threads', 'thread producer + 2 filter threads'),
    ):
        if key in p:
            yield f'Pipeline, 1 h at 1 kHz, every filter, {label}', f'**{p[key]["total"]:.2f} s**'
    if 'linear' in p:
        yield 'Pipeline, 1 h at 1 kHz, course + complementary only', f'{p["linear"]["total"]:.2f} s'
        yield 'Simulator: one output per call / `Simulation.run`', f'{p["sim_ratio"]:.0f}×'
    pe = b.get('bench_peers', {})
    for r in pe.get('rows', []):
        yield f'{r["name"]} (100 Hz, 120 s)', f'{r["us"]:.3f} µs/sample, RMS {r["rms_deg"]:.4f}°'
    if 'batch_speedup_vs_filterpy_1h' in pe:
        yield (
            'Batch vs filterpy per sample, 1 h at 1 kHz',
            f'{pe["batch_speedup_vs_filterpy_1h"]:.0f}×',
        )
    if 'rms_vs_best_ahrs' in pe:
        yield 'Our Kalman RMS / best ahrs RMS', f'{pe["rms_vs_best_ahrs"]:.2f}'
    if ep := b.get('bench_estimator_profile', {}):
        yield '`TiltEstimator.process` (Kalman)', f'{ep["process"]:.2f} µs/sample'
    if ig := b.get('bench_imu_generation', {}):
        yield (
            'IMU error model batch, 1 h at 1 kHz, 6 axes',
            f'{ig["batch_1h_1kHz_s"]:.2f} s ({ig["floor_ratio"]:.0f}× the numpy fill)',
        )
        if 'navego_ratio' in ig:
            yield 'NaveGo (Octave) / ours, same record', f'{ig["navego_ratio"]:.0f}×'
    if mc := b.get('bench_montecarlo', {}):
        yield (
            'Monte Carlo 20 seeds × 120 s at 100 Hz',
            f'**{mc["target_wall_s"]:.2f} s** on {mc["cores"]} workers',
        )
    if pt := b.get('bench_publish_take', {}):
        yield (
            'Publish an Imu: build + `publish(msg)` / template + `publish(bytes)`',
            f'{pt["build_imu_us"] + pt["publish_msg_us"]:.1f} / {pt["pack_publish_us"]:.1f} µs',
        )
        yield (
            'Take an Imu (process CPU): object / raw bytes',
            f'{pt["take_obj_us"]:.0f} / {pt["take_raw_us"]:.0f} µs',
        )
    if kt := b.get('bench_kf_take', {}):
        yield f'Filter node input callback ({kt["kind"]})', f'{kt["us"]:.1f} µs of CPU per message'
    if br := summaries.get('bench_report'):
        yield 'Report on the demo bag', br
    for r in b.get('graph_sweep', {}).get('runs', []):
        lat = r.get('latency_ms') or {}
        yield (
            f'Graph in real time, {r["rate_hz"]:g} Hz, recorder {"on" if r.get("recorder") else "off"}',
            f'{_losses(r)}; p50 / p99 {lat.get("p50", float("nan")):.1f} / {lat.get("p99", float("nan")):.1f} ms; '
            f'{r.get("cpu_total_pct", 0):.0f} % of a core',
        )
    best = {}
    for r in b.get('realtime_factor', {}).get('runs', []):
        if r.get('zero_loss'):
            best[r['mode']] = max(best.get(r['mode'], 0.0), r['achieved_ratio'])
    for mode, x in best.items():
        yield f'Highest zero-loss real-time factor at 100 Hz, {mode}', f'{x:.1f}×'
    if fx := b.get('bench_foxglove', {}).get('runs'):
        yield (
            'Foxglove bridge, one client',
            ', '.join(f'{r["rate_hz"]:g} Hz {r["one_client"]["cpu_pct"]:.0f} %' for r in fx),
        )


def _mechanisms(b: dict):
    """(mechanism, what it serves, on/off ratio) of every speed-only mechanism."""
    p, pt = b.get('bench_pipeline', {}), b.get('bench_publish_take', {})
    c = b.get('graph_sweep', {}).get('compose') or {}
    if 'overlap_ratio' in p:
        yield 'pipeline overlap, thread producer', 'pipeline wall time', p['overlap_ratio']
        yield 'pipeline overlap + 2 filter threads', 'pipeline wall time', p['threads_ratio']
    if 'template_ratio' in pt:
        yield (
            'CDR templates (`serialized.CdrTemplate`)',
            'CPU per published message',
            1 / pt['template_ratio'],
        )
        yield (
            'raw takes (`serialized.CdrReader`)',
            'CPU per taken message',
            1 / pt['raw_take_ratio'],
        )
    if c:
        yield (
            f'`--compose` at {c["rate_hz"]:g} Hz',
            'graph CPU (p99 latency)',
            c['cpu_ratio'],
            c['p99_ratio'],
        )


def render(res: dict) -> str:
    """The Markdown of docs/performance.md's table and mechanism table."""
    b = {k: v.get('figures', {}) for k, v in res['benches'].items()}
    m0, m1 = res['machine_start'], res.get('machine_end', {})
    load = ', '.join(f'{x:.2f}' for x in m0['loadavg'])
    out = [
        f'Measured {res["started"]} on {m0["cpu"]}, nproc {m0["nproc"]}, Python {m0["python"]}; '
        f'load average (1, 5, 15 min) {load} at the start, '
        f'{", ".join(f"{x:.2f}" for x in m1.get("loadavg", []))} at the end; `make bench`.',
        '',
        '| What | Figure |',
        '|---|---|',
    ]
    summaries = {k: v.get('summary') for k, v in res['benches'].items()}
    out += [f'| {w} | {f} |' for w, f in _rows(b, summaries)]
    out += ['', '| Mechanism | Serves | With / without |', '|---|---|---|']
    for name, serves, ratio, *more in _mechanisms(b):
        extra = f' ({more[0]:.2f})' if more else ''
        out.append(f'| {name} | {serves} | {ratio:.2f}{extra} |')
    return '\n'.join(out)


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument('--only', nargs='*', help='script names (without .py) to run')
    ap.add_argument('--out', default=str(HERE / 'results.json'))
    ap.add_argument('--table', metavar='RESULTS', help='print the table of a results.json only')
    a = ap.parse_args(argv)
    if a.table:
        print(render(json.loads(Path(a.table).read_text())))
        return 0
    env = dict(os.environ)
    paths = [str(ROOT / 'src' / p) for p in SRC]
    env['PYTHONPATH'] = os.pathsep.join(paths + [env.get('PYTHONPATH', '')]).rstrip(os.pathsep)
    results = dict(
        started=time.strftime('%Y-%m-%dT%H:%M:%SZ', time.gmtime()),
        machine_start=machine(),
        benches={},
    )
    for s in SCRIPTS:
        if a.only and s[:-3] not in a.only:
            continue
        print(f'=== {s}', flush=True)
        if not (HERE / s).exists():
            print(f'{s}: not in this checkout, skipped')
            continue
        results['benches'][s[:-3]] = run_one(s, env)
    results['machine_end'] = machine()
    Path(a.out).write_text(json.dumps(results, indent=1, default=float))
    for k, v in results['benches'].items():
        print(f'{k}: {v.get("summary", "no summary (rc %s)" % v["returncode"])}')
    print(f'wrote {a.out}\n\n{render(results)}')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
