"""Throughput of the balancin_imu error model, NaveGo side by side, and the
memory-bandwidth floor (prints figures, asserts nothing).

* Batch: 1 h at 1 kHz on 6 axes (3.6 M samples per axis), 3DM-GX1 profile with
  every term on (RRW, misalignment and scale factor added).
* NaveGo: gyro_gen + acc_gen (Octave) against our generate() on the SAME record
  (static, --navego-seconds at 1 kHz, same figures), timed in this run, when
  ``octave`` is on PATH and NAVEGO_DIR names a NaveGo checkout (driver:
  bench/navego_imu_gen.m).  Otherwise the recorded figure is printed, labelled.
* Floor: the bytes the batch writes (its two (N, 3) float64 outputs) against a
  plain numpy allocate-and-fill of the same arrays.
* Streaming: ImuErrorModel.step() samples per second.

Run: PYTHONPATH=src/balancin_imu python bench/bench_imu_generation.py [--navego-seconds 60]
"""

import argparse
import math
import os
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _report import emit  # noqa: E402

from balancin_imu.catalog import load_profile  # noqa: E402
from balancin_imu.error_model import ImuErrorModel  # noqa: E402

RECORDED_NAVEGO = (
    'recorded in issue 11 (no date given there): Octave 7.3, NaveGo gyro_gen + acc_gen, '
    'full 3DM-GX1 profile on both sensors, 1 h at 1 kHz, three paired whole-process '
    'runs: NaveGo 1,393-1,801 s, ours 4.5-4.9 s, median ratio 314x'
)
HERE = Path(__file__).resolve().parent


def profile():
    return load_profile(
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


def time_generate(p, n, rate=1000.0, repeats=2):
    w = np.zeros((n, 3))
    f = np.tile([0.0, 0.0, 9.80665], (n, 1))
    best = math.inf
    for _ in range(repeats):
        m = ImuErrorModel(p, 1.0 / rate, seed=1)
        t0 = time.perf_counter()
        m.generate(w, f)
        best = min(best, time.perf_counter() - t0)
    return best


def time_fill(n, repeats=3):
    """Fresh (N, 3) x 2 float64 arrays written once: allocation + page faults + stores."""
    best = math.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        a, b = np.empty((n, 3)), np.empty((n, 3))
        a.fill(1.0)
        b.fill(1.0)
        best = min(best, time.perf_counter() - t0)
        del a, b
    return best


def navego(seconds, rate=1000.0):
    """(tic/toc s, whole-process s) of NaveGo on the record, or None if unavailable."""
    root = os.environ.get('NAVEGO_DIR')
    if not (shutil.which('octave') and root and Path(root, 'simulation', 'gyro_gen.m').is_file()):
        return None
    t0 = time.perf_counter()
    out = subprocess.run(
        ['octave', '--no-gui', '-q', str(HERE / 'navego_imu_gen.m'), root, str(seconds), str(rate)],
        capture_output=True,
        text=True,
        timeout=3600,
    )
    wall = time.perf_counter() - t0
    m = re.search(r'navego_seconds ([0-9.eE+-]+)', out.stdout)
    return (float(m.group(1)), wall) if m else None


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument(
        '--navego-seconds',
        type=float,
        default=60.0,
        help='record length for the paired NaveGo run [s at 1 kHz]',
    )
    a = ap.parse_args(argv)
    p = profile()
    n = 3_600_000
    fig = {}
    best = time_generate(p, n)
    fig['batch_1h_1kHz_s'] = best
    print(
        f'batch  : {n} samples x 6 axes (1 h at 1 kHz) in {best:.2f} s '
        f'= {n / best / 1e6:.2f} M six-axis samples/s ({6 * n / best / 1e6:.1f} M axis-samples/s)'
    )

    nbytes = 2 * n * 3 * 8
    fill = time_fill(n)
    fig.update(output_bytes=nbytes, fill_s=fill, floor_ratio=best / fill)
    print(
        f'floor  : the batch writes {nbytes / 1e6:.0f} MB of outputs; numpy allocate+fill of the '
        f'same arrays takes {fill:.3f} s ({nbytes / fill / 1e9:.1f} GB/s): generate() is '
        f'{best / fill:.1f}x that floor'
    )

    nav = navego(a.navego_seconds)
    k = int(round(a.navego_seconds * 1000.0))
    if nav is None:
        print(f'NaveGo : not timed here (needs octave on PATH and NAVEGO_DIR); {RECORDED_NAVEGO}')
        fig['navego'] = RECORDED_NAVEGO
        nav_txt = 'NaveGo recorded 314x (issue 11)'
    else:
        ours = time_generate(p, k, repeats=3)
        fig.update(
            navego_record_samples=k,
            navego_s=nav[0],
            navego_process_s=nav[1],
            ours_same_record_s=ours,
            navego_ratio=nav[0] / ours,
        )
        print(
            f'NaveGo : same record ({k} samples, {a.navego_seconds:g} s at 1 kHz, 6 axes), this run: '
            f'NaveGo {nav[0]:.2f} s (tic/toc; {nav[1]:.2f} s whole Octave process), ours '
            f'{ours * 1e3:.1f} ms in-process -> {nav[0] / ours:.0f}x '
            f'(NaveGo per sample {nav[0] / k * 1e6:.0f} us, so ~{nav[0] / k * n:.0f} s for 1 h)'
        )
        nav_txt = f'NaveGo {nav[0] / ours:.0f}x slower on {k} samples'

    m = ImuErrorModel(p, 1.0 / 1000.0, seed=1)
    ks = 50_000
    wi = np.zeros(3)
    fi = np.array([0.0, 0.0, 9.80665])
    t0 = time.perf_counter()
    for _ in range(ks):
        m.step(wi, fi)
    dt = time.perf_counter() - t0
    fig['stream_us_per_sample'] = 1e6 * dt / ks
    print(
        f'stream : step() {ks / dt:,.0f} samples/s ({1e6 * dt / ks:.1f} us/sample, '
        f'{ks / dt / 1000.0:.0f}x real time at 1 kHz)'
    )
    emit(
        'imu_generation',
        fig,
        f'1 h at 1 kHz x 6 axes in {best:.2f} s, {best / fill:.1f}x the '
        f'numpy-fill floor, {nav_txt}, step() {1e6 * dt / ks:.1f} us',
    )


if __name__ == '__main__':
    main()
