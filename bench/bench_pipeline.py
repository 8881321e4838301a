"""The offline pipeline on 1 h at 1 kHz (3.6 M samples), stage by stage, and the
simulator's batch against its streaming loop (prints figures, asserts nothing).

Stages (balancin_analysis.pipeline): closed-loop simulator (Simulation.run),
IMU error model batch (6 axes), every filter of pipeline.FILTERS on its
compiled kernel (balancin_kf.batch, every validation kept): the course filter
as a consider filter (kind consider) and plain (kind kalman), the bias-aware EKF, the
complementary filter; then the metrics.  The JIT compile (or cache load) is
done by a 1 s warm-up run and quoted separately.  Serial, overlapped (the next
chunk produced on a second thread) and overlapped with the filters on two
threads give the same numbers (tested); each is timed, and its wall time over the
serial one printed: what each overlap mode buys (it needs an idle second core).
Then the two kernel-only filters once more, and the simulator's batch against its
one-output-per-call loop.

Run: ./env.sh python bench/bench_pipeline.py [--duration 3600] [--rate 1000]
"""

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _report import emit  # noqa: E402

from balancin_analysis import pipeline as P  # noqa: E402
from balancin_common.jit import HAVE_JIT  # noqa: E402

#: every filter (pipeline.FILTERS), and the two of the earlier table
FILTERS = P.FILTERS
LINEAR = ('kalman', 'complementary')
from balancin_sim.simulation import Simulation  # noqa: E402


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument('--duration', type=float, default=3600.0)
    ap.add_argument('--rate', type=float, default=1000.0)
    a = ap.parse_args(argv)
    t0 = time.perf_counter()
    P.run(P.Scenario(duration=1.0, rate=a.rate, filters=FILTERS))
    warm = time.perf_counter() - t0
    n = int(round(a.duration * a.rate))
    fig = dict(samples=n, warmup_s=warm, jit=HAVE_JIT)
    runs = [('serial', FILTERS, False, 1), ('overlap', FILTERS, True, 1)]
    runs += [('threads', FILTERS, True, 2), ('linear', LINEAR, False, 1)]
    for key, filters, overlap, threads in runs:
        sc = P.Scenario(duration=a.duration, rate=a.rate, filters=filters)
        t0 = time.perf_counter()
        res = P.run(sc, overlap=overlap, threads=threads)
        total = time.perf_counter() - t0
        fig[key] = dict(res['timing'], total=total)
        st = ', '.join(f'{k} {v:.2f}' for k, v in res['timing'].items())
        print(
            f'pipeline {key:7s}: {n} samples ({a.duration:g} s at {a.rate:g} Hz) in {total:.2f} s '
            f'= {total / n * 1e9:.0f} ns/sample, {a.duration / total:.0f}x real time  [{st}]'
        )
    kf = res['filters']['kalman']
    print(
        f'  (warm-up incl. JIT compile/cache load: {warm:.2f} s; numba {"on" if HAVE_JIT else "OFF"}; '
        f'Kalman RMS {kf["rms"] * 57.29578:.3f} deg)'
    )
    m = int(min(20.0, a.duration) * a.rate)
    sim = Simulation(output_rate=a.rate)
    t0 = time.perf_counter()
    for _ in range(m):  # the node's path: one output per call, the same compiled loop
        sim.advance_to_next_output()
    stream = (time.perf_counter() - t0) / m
    sim = Simulation(output_rate=a.rate)
    t0 = time.perf_counter()
    sim.run(a.duration)
    bat = (time.perf_counter() - t0) / n
    fig.update(sim_stream_us=stream * 1e6, sim_batch_us=bat * 1e6, sim_ratio=stream / bat)
    print(
        f'simulator: advance_to_next_output {stream * 1e6:.1f} us/output (on {m} outputs), Simulation.run '
        f'{bat * 1e6:.3f} us/output (all fields) -> {stream / bat:.0f}x'
    )
    fig['overlap_ratio'] = fig['overlap']['total'] / fig['serial']['total']
    fig['threads_ratio'] = fig['threads']['total'] / fig['serial']['total']
    print(
        f'overlap modes against serial: thread producer {fig["overlap_ratio"]:.2f}x, '
        f'+ two filter threads {fig["threads_ratio"]:.2f}x of the serial wall time'
    )
    emit(
        'pipeline',
        fig,
        f'{n} samples sim->IMU->{len(FILTERS)} filters: serial {fig["serial"]["total"]:.2f} s, '
        f'overlap {fig["overlap"]["total"]:.2f} s (x{fig["overlap_ratio"]:.2f}), '
        f'threads {fig["threads"]["total"]:.2f} s (x{fig["threads_ratio"]:.2f}); '
        f'IMU {fig["serial"]["imu"]:.2f} s of it; '
        f'2 linear filters {fig["linear"]["total"]:.2f} s; simulator batch {stream / bat:.0f}x',
    )


if __name__ == '__main__':
    main()
