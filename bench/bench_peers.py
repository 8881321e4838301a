"""Our tilt filters beside the peers on the same seeded single-axis data
(prints figures, asserts nothing).

Data: the closed-loop simulator (default square-wave reference) at 100 Hz for
120 s, through the 3DM-GX1 error model (seed 0) WITHOUT the accelerometer
static bias: no filter can remove that bias, and it would hide the
differences.  RMS tilt error after a 10 s convergence cut [deg]; time per
sample [us] (best of 3 runs; the ahrs filters once, they are slow).

Peers (benchmark-only extras, bench/requirements.txt): filterpy
``KalmanFilter`` with our F, G, H and exact Q, R at the level value
(sigma_a/g)^2; ahrs ``Complementary``, ``Madgwick``, ``Mahony`` with their
defaults and ``EKF`` with our gyro / accelerometer variances.  Their roll is
taken from the quaternion; its sign is fixed by agreement with the
accelerometer tilt (never with the truth).

Ours: TiltKalmanFilter.predict+update (R at the level value, the filterpy
model), and for every kind of the registry (kinds.KINDS) TiltEstimator.process
(validations, R from |f|, one sample per call, Python floats in) and the batch
path (balancin_kf.batch.estimator_batch, the same filter code looped in
compiled code), plus the batch path on 1 h at 1 kHz.  The per-sample ratio
filterpy / TiltEstimator.process is given for every kind, and the RMS ratio
against the best ahrs filter for the graph's default estimator (bias_kalman
on imu/data) and for the course filter.

Run: PYTHONPATH=src/balancin_sim:src/balancin_imu:src/balancin_kf:src/balancin_bringup \
     python bench/bench_peers.py
"""

import math
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _report import emit  # noqa: E402

from balancin_imu.catalog import load_profile  # noqa: E402
from balancin_imu.error_model import ImuErrorModel  # noqa: E402
from balancin_kf import batch  # noqa: E402
from balancin_kf.estimator import TiltEstimator  # noqa: E402
from balancin_kf.kalman import TiltKalmanFilter, input_matrix, process_noise, transition  # noqa: E402
from balancin_kf.kinds import KINDS  # noqa: E402
from balancin_kf.noise import filter_noise  # noqa: E402
from balancin_sim.simulation import Simulation  # noqa: E402

G = 9.80665
DEG = 180.0 / math.pi
CUT = 10.0


def dataset(duration=120.0, rate=100.0, seed=0):
    p = load_profile('3dm_gx1', {'accel.static_bias': 0.0})
    s = Simulation(output_rate=rate).run(duration)
    w, f = ImuErrorModel(p, 1.0 / rate, seed=seed).generate(s['imu_gyro'], s['imu_specific_force'])
    return s['t'], s['theta'], w, f, filter_noise(p, 1.0 / rate)


def best_of(fn, repeats=3):
    best, out = math.inf, None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return best, out


def ours_kf(u, z, R, dt, P0):
    kf = TiltKalmanFilter(NOISE.sigma_v, NOISE.sigma_u)
    kf.initialize(z[0], 0.0, P0)
    out = np.empty(len(u))
    out[0] = z[0]
    for k in range(1, len(u)):
        kf.predict(u[k], dt)
        kf.update(z[k], R)
        out[k] = kf.theta
    return out


def estimator(kind, t, u, fy, fz, noise=None):
    """TiltEstimator.process sample by sample, on Python floats (what the node passes)."""
    est = TiltEstimator(kind=kind, noise=noise or NOISE)
    t, u, fy, fz = (np.asarray(a, dtype=float).tolist() for a in (t, u, fy, fz))
    p = est.process
    out = [p(t[k], u[k], fy[k], fz[k]).theta for k in range(len(t))]
    return np.array(out)


def estimator_batch(kind, t, u, fy, fz, noise=None):
    est = TiltEstimator(kind=kind, noise=noise or NOISE)
    return batch.estimator_batch(est, t, u, fy, fz)['theta']


def filterpy_kf(u, z, R, dt, P0):
    from filterpy.kalman import KalmanFilter

    kf = KalmanFilter(dim_x=2, dim_z=1, dim_u=1)
    kf.F = transition(dt)
    kf.B = input_matrix(dt).reshape(2, 1)
    kf.H = np.array([[1.0, 0.0]])
    kf.Q = process_noise(NOISE.sigma_v, NOISE.sigma_u, dt)
    kf.R = np.array([[R]])
    kf.x = np.array([[z[0]], [0.0]])
    kf.P = np.array(P0, dtype=float)
    out = np.empty(len(u))
    out[0] = z[0]
    for k in range(1, len(u)):
        kf.predict(u=u[k])
        kf.update(z[k])
        out[k] = kf.x[0, 0]
    return out


def roll_of(Q):
    w, x, y, zq = Q.T
    return np.arctan2(2.0 * (w * x + y * zq), 1.0 - 2.0 * (x * x + y * y))


def ahrs_filter(name, w, f, rate):
    import ahrs.filters as F

    sg = NOISE.sigma_v * math.sqrt(rate)  # per-sample gyro std [rad/s]
    kw = dict(frequency=rate)
    if name == 'EKF':
        # ahrs normalises the accelerometer: its variance in units of g^2
        kw.update(frame='NED', noises=[sg**2, (NOISE.sigma_a / G) ** 2, 0.8**2])
    return roll_of(getattr(F, name)(gyr=w, acc=f, **kw).Q)


def rms(est, truth, t):
    keep = t >= CUT
    return float(np.sqrt(np.mean((est[keep] - truth[keep]) ** 2))) * DEG


def main():
    global NOISE
    t, th, w, f, NOISE = dataset()
    n = len(t)
    dt = 1.0 / 100.0
    u, fy, fz = w[:, 0].copy(), f[:, 1].copy(), f[:, 2].copy()
    z = np.arctan2(fy, fz)
    R = (NOISE.sigma_a / G) ** 2
    P0 = np.diag([R, math.radians(1.0) ** 2])
    for kind in KINDS:  # compile (or load the JIT cache)
        estimator(kind, t[:50], u[:50], fy[:50], fz[:50])
        estimator_batch(kind, t[:50], u[:50], fy[:50], fz[:50])
    rows = []

    def add(label, seconds, est, group):
        sign = 1.0 if np.dot(est - est.mean(), z - z.mean()) >= 0 else -1.0
        rows.append(
            dict(name=label, us=seconds / n * 1e6, rms_deg=rms(sign * est, th, t), group=group)
        )

    add('TiltKalmanFilter predict+update', *best_of(lambda: ours_kf(u, z, R, dt, P0)), 'ours')
    for kind in KINDS:
        add(
            f'TiltEstimator.process {kind}',
            *best_of(lambda: estimator(kind, t, u, fy, fz)),
            'ours',
        )
        add(
            f'estimator_batch {kind}',
            *best_of(lambda: estimator_batch(kind, t, u, fy, fz)),
            'ours',
        )
    try:
        add('filterpy KalmanFilter', *best_of(lambda: filterpy_kf(u, z, R, dt, P0)), 'filterpy')
    except ImportError:
        print('filterpy not installed (pip install -r bench/requirements.txt)')
    try:
        for name in ('Complementary', 'Madgwick', 'Mahony', 'EKF'):
            add(f'ahrs {name}', *best_of(lambda: ahrs_filter(name, w, f, 100.0), 1), 'ahrs')
    except ImportError:
        print('ahrs not installed (pip install -r bench/requirements.txt)')

    # the batch path at scale: 1 h at 1 kHz, every kind
    tl, _, wl, fl, noise_l = dataset(3600.0, 1000.0)
    nl = len(tl)
    long_us = {}
    for kind in KINDS:
        s_long, _ = best_of(
            lambda: estimator_batch(kind, tl, wl[:, 0], fl[:, 1], fl[:, 2], noise_l), 1
        )
        long_us[kind] = s_long / nl * 1e6

    print(
        f'data: {n} samples at 100 Hz (120 s), 3DM-GX1 without accel static bias, seed 0; '
        f'RMS after t >= {CUT:g} s'
    )
    print(f'{"filter":42s} {"us/sample":>10s} {"RMS [deg]":>10s}')
    for r in rows:
        print(f'{r["name"]:42s} {r["us"]:10.3f} {r["rms_deg"]:10.4f}')
    for kind, us in long_us.items():
        print(f'{"estimator_batch " + kind + ", 1 h at 1 kHz":42s} {us:10.4f}')
    by = {r['name']: r for r in rows}
    fig = dict(
        rows=rows,
        samples=n,
        estimator_batch_1h_1kHz_us=long_us['kalman'],  # the course filter, as before
        estimator_batch_1h_1kHz_us_by_kind=long_us,
    )
    parts = []
    if 'filterpy KalmanFilter' in by:
        fp = by['filterpy KalmanFilter']
        ours = by['TiltKalmanFilter predict+update']
        speed = {k: fp['us'] / by[f'TiltEstimator.process {k}']['us'] for k in KINDS}
        fig.update(
            rms_vs_filterpy=ours['rms_deg'] / fp['rms_deg'] - 1.0,
            process_speedup_vs_filterpy=speed,
            batch_speedup_vs_filterpy=fp['us'] / by['estimator_batch kalman']['us'],
            batch_speedup_vs_filterpy_1h=fp['us'] / long_us['kalman'],
            batch_speedup_vs_filterpy_1h_by_kind={k: fp['us'] / long_us[k] for k in KINDS},
        )
        print(f'RMS ours / filterpy - 1 = {fig["rms_vs_filterpy"]:+.2e}')
        print(
            'filterpy predict+update / TiltEstimator.process per sample: '
            + ', '.join(f'{k} {v:.1f}x' for k, v in speed.items())
        )
        parts.append(
            'process vs filterpy per sample ' + ', '.join(f'{k} {v:.1f}x' for k, v in speed.items())
        )
    ah = [r for r in rows if r['group'] == 'ahrs']
    if ah:
        best = min(ah, key=lambda r: r['rms_deg'])
        d = by['TiltEstimator.process bias_kalman']
        k = by['TiltEstimator.process consider']
        fig['rms_vs_best_ahrs'] = d['rms_deg'] / best['rms_deg']
        fig['course_rms_vs_best_ahrs'] = k['rms_deg'] / best['rms_deg']
        print(
            f'RMS / best ahrs ({best["name"]}): graph default bias_kalman '
            f'{fig["rms_vs_best_ahrs"]:.2f}, course filter {fig["course_rms_vs_best_ahrs"]:.2f}'
        )
        parts.append(
            f'RMS {fig["rms_vs_best_ahrs"]:.2f}x best ahrs ({best["name"]}), course filter '
            f'{fig["course_rms_vs_best_ahrs"]:.2f}x'
        )
    parts.append(
        'TiltEstimator.process '
        + ', '.join(f'{k} {by[f"TiltEstimator.process {k}"]["us"]:.2f} us' for k in KINDS)
    )
    emit('peers', fig, '; '.join(parts))


if __name__ == '__main__':
    main()
