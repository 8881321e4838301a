"""Render bench/results.json as the Markdown table of docs/performance.md.

python bench/render_table.py [bench/results.json]  > table.md
"""

import json
import sys
from pathlib import Path


def _get(d, *keys, default=None):
    for k in keys:
        if not isinstance(d, dict) or k not in d:
            return default
        d = d[k]
    return d


def _losses(run: dict) -> str:
    """'**zero loss**', or the messages lost by graph readers and the bag together."""
    if run.get('zero_loss'):
        return '**zero loss**'
    return f'lost {run.get("graph_lost", 0) + (run.get("bag_lost_total") or 0):,}'


def render(res: dict) -> str:
    b = {k: v.get('figures', {}) for k, v in res['benches'].items()}
    m0, m1 = res['machine_start'], res.get('machine_end', {})
    lines = [
        f'Measured {res["started"]} on {m0["cpu"]}, nproc {m0["nproc"]}, Python {m0["python"]}; '
        f'load average (1, 5, 15 min) {", ".join(f"{x:.2f}" for x in m0["loadavg"])} at the start, '
        f'{", ".join(f"{x:.2f}" for x in m1.get("loadavg", []))} at the end.',
        '',
        '| What | Figure |',
        '|---|---|',
    ]

    def row(what, fig):
        lines.append(f'| {what} | {fig} |')

    p = b.get('bench_pipeline', {})
    if p:
        labels = {
            'serial': 'every filter, serial',
            'overlap': 'every filter, next chunk produced on a second thread',
            'threads': 'every filter, overlapped and the filters on two threads',
            'process': 'every filter, next chunk produced in a child process',
            'process_threads': 'every filter, child-process producer and two filter threads',
            'linear': 'course (consider off) + complementary only, serial',
        }
        skip = ('total', 'simulator', 'imu', 'metrics')
        for key, label in labels.items():
            t = p.get(key)
            if not t:
                continue
            stages = ' + '.join(f'{k} {v:.2f}' for k, v in t.items() if k not in skip)
            row(
                f'Pipeline, 1 h at 1 kHz ({p["samples"]:,} samples), {label}',
                f'**{t["total"]:.2f} s** = simulator {t["simulator"]:.2f} + IMU {t["imu"]:.2f} + '
                f'{stages} + metrics {t["metrics"]:.2f} s (stage times overlap when threaded)',
            )
        row('Pipeline warm-up (JIT compile or cache load)', f'{p["warmup_s"]:.2f} s')
        row(
            'Simulator: one output per call vs `Simulation.run`',
            f'{p["sim_stream_us"]:.1f} vs {p["sim_batch_us"]:.3f} µs/output: {p["sim_ratio"]:.0f}×',
        )
    pe = b.get('bench_peers', {})
    for r in pe.get('rows', []):
        row(f'{r["name"]} (100 Hz, 120 s)', f'{r["us"]:.3f} µs/sample, RMS {r["rms_deg"]:.4f}°')
    if pe:
        row(
            '`estimator_batch` course filter (kind kalman), 1 h at 1 kHz',
            f'{pe["estimator_batch_1h_1kHz_us"]:.3f} µs/sample',
        )
        for k, x in (pe.get('process_speedup_vs_filterpy') or {}).items():
            row(f'filterpy predict+update / `TiltEstimator.process` {k}', f'{x:.1f}×')
        if 'batch_speedup_vs_filterpy' in pe:
            row(
                'Batch vs filterpy per sample',
                f'{pe["batch_speedup_vs_filterpy"]:.0f}× (same record), '
                f'{pe["batch_speedup_vs_filterpy_1h"]:.0f}× (1 h at 1 kHz); RMS ours/filterpy − 1 = '
                f'{pe["rms_vs_filterpy"]:.1e}',
            )
        if 'rms_vs_best_ahrs' in pe:
            row('Our Kalman RMS / best ahrs RMS', f'{pe["rms_vs_best_ahrs"]:.2f}')
    ep = b.get('bench_estimator_profile', {})
    if ep:
        row(
            '`TiltEstimator.process` (Kalman)',
            f'{ep["process"]:.2f} µs/sample; pieces: Result {ep["Result"]:.2f}, predict+update '
            f'{ep["kf_predict_update"]:.2f}, P copy {ep["P_copy"]:.2f}, tilt {ep["measure_tilt"]:.2f} µs',
        )
    ig = b.get('bench_imu_generation', {})
    if ig:
        row('IMU error model batch, 1 h at 1 kHz, 6 axes', f'{ig["batch_1h_1kHz_s"]:.2f} s')
        row(
            'Memory floor: numpy allocate+fill of the same outputs',
            f'{ig["output_bytes"] / 1e6:.0f} MB in {ig["fill_s"]:.3f} s: the batch is '
            f'{ig["floor_ratio"]:.0f}× the floor',
        )
        if 'navego_s' in ig:
            row(
                f'NaveGo (Octave) vs ours, same record ({ig["navego_record_samples"]:,} samples, this run)',
                f'{ig["navego_s"]:.1f} s vs {ig["ours_same_record_s"] * 1e3:.1f} ms: '
                f'**{ig["navego_ratio"]:.0f}×**',
            )
        else:
            row('NaveGo', ig.get('navego', ''))
        row('IMU `step()`', f'{ig["stream_us_per_sample"]:.1f} µs/sample')
    mc = b.get('bench_montecarlo', {})
    if mc:
        row(
            'Monte Carlo 20 seeds × 120 s at 100 Hz',
            f'**{mc["target_wall_s"]:.2f} s** on {mc["cores"]} workers',
        )
        for s in mc.get('sweep', []):
            what = f'{s["duration"]:g} s at {s["rate"]:g} Hz' if 'rate' in s else '120 s'
            row(
                f'Monte Carlo sweep N = {s["seeds"]} ({what}), {s["workers"]} worker(s)',
                f'{s["wall_s"]:.2f} s, {s["seeds_per_s"]:.2f} seeds/s, {s["seeds_per_s_per_core"]:.2f} per core',
            )
    kt, pt = b.get('bench_kf_take', {}), b.get('bench_publish_take', {})
    if kt:
        row(f'Filter node input callback ({kt["kind"]})', f'{kt["us"]:.1f} µs of CPU per message')
    if pt:
        row(
            'Publish one Imu: message vs pre-serialised bytes',
            f'{pt["publish_msg_us"]:.1f} vs {pt["pack_publish_us"]:.1f} µs',
        )
        row(
            'Take one message (process CPU): Imu object, raw Imu, Clock',
            f'{pt["take_obj_us"]:.0f}, {pt["take_raw_us"]:.0f}, {pt["take_clock_us"]:.0f} µs',
        )
    for r in _get(b, 'graph_sweep', 'runs', default=[]):
        lat = r.get('latency_ms') or {}
        row(
            f'Graph in real time, {r["rate_hz"]:g} Hz, {r["duration_s"]:g} s, recorder '
            f'{"on" if r.get("recorder") else "off"}',
            f'{_losses(r)}; latency p50 / p99 / '
            f'max {lat.get("p50", float("nan")):.1f} / {lat.get("p99", float("nan")):.1f} / '
            f'{lat.get("max", float("nan")):.1f} ms; graph CPU {r.get("cpu_total_pct", 0):.0f} % '
            f'of a core; load {r["load_start"][0]:.1f} → {r["load_end"][0]:.1f}',
        )
    for r in _get(b, 'realtime_factor', 'runs', default=[]):
        row(
            f'Faster than real time at {r["rate_hz"]:g} Hz, {r["mode"]}, {r["rtf"]:g}× requested',
            f'{r["achieved_ratio"]:.1f}× achieved, {_losses(r)}',
        )
    return '\n'.join(lines)


if __name__ == '__main__':
    path = Path(sys.argv[1] if len(sys.argv) > 1 else Path(__file__).with_name('results.json'))
    print(render(json.loads(path.read_text())))
