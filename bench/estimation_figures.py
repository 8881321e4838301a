"""The figures of docs/estimation.md: the tilt filters on the demo scenario (no ROS,
asserts nothing).

simulator core (balancin_sim.simulation) -> error model batch
(balancin_imu.error_model, one seed per run) -> TiltEstimator of every registered kind.
Prints, per filter and over the seeds, after a convergence cut:
RMS error, error std, mean published sigma, RMS/sigma, std/sigma and the
fraction of samples within +-3 sigma.  ``--observability`` prints instead the
bias-aware EKF's accelerometer-bias sigma over time on one seed (every tilt change
shrinks the sigma of the component it makes observable; between changes it stays).

    ./env.sh python bench/estimation_figures.py [--seeds 0 1 2 3 4] [--data full]
    ./env.sh python bench/estimation_figures.py --observability [--seeds 0]
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np

from balancin_imu.catalog import load_profile
from balancin_imu.error_model import ImuErrorModel
from balancin_kf.estimator import Result, TiltEstimator
from balancin_kf.kinds import KINDS
from balancin_kf.noise import filter_noise
from balancin_sim.simulation import Simulation

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _report import emit  # noqa: E402

MG = 9.80665e-3  # m/s^2 per mg

NO_ACCEL_BIAS = {'accel.static_bias': 0.0, 'accel.bias_instability': 0.0}
MATCHED = dict(
    NO_ACCEL_BIAS,
    **{
        'accel.scale_factor': 0.0,
        'accel.nonlinearity': 0.0,
        'accel.bits': 0,
        'gyro.bits': 0,
        'gyro.nonlinearity': 0.0,
        'gyro.scale_factor': 0.0,
    },
)
MATCHED_BIAS = {k: v for k, v in MATCHED.items() if k not in NO_ACCEL_BIAS}


def simulate(duration, imu_output, imu_offset=0.0):
    """Ground truth and perfect IMU arrays of the default scenario."""
    return Simulation(output_rate=100.0, imu_output=imu_output, imu_offset=imu_offset).run(duration)


def corrupt(truth, profile, seed):
    """(gyro, force, gyro_bias, accel_bias) of the error model batch path."""
    model = ImuErrorModel(profile, 0.01, seed=seed)
    return model.generate_with_bias(truth['imu_gyro'], truth['imu_specific_force'])


def run_filter(est, t, gyro, force):
    """theta, sigma_theta, accel-bias (y, z) estimates and their sigmas per sample."""
    n = len(t)
    out = np.full((n, 6), np.nan)
    for k in range(n):
        r = est.process(t[k], gyro[k, 0], force[k, 1], force[k, 2])
        if isinstance(r, Result):
            ab = getattr(r, 'accel_bias', None)
            out[k, 0] = r.theta
            out[k, 1] = math.sqrt(r.P[0, 0])
            if ab is not None:
                out[k, 2:4] = ab
                out[k, 4:6] = np.sqrt(np.diag(r.P)[2:4])
    return out


def accel_only(force, sigma_a):
    th = np.arctan2(force[:, 1], force[:, 2])
    return np.column_stack([th, sigma_a / np.hypot(force[:, 1], force[:, 2])])


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--seeds', type=int, nargs='+', default=[0, 1, 2, 3, 4])
    ap.add_argument('--duration', type=float, default=120.0)
    ap.add_argument('--cut', type=float, default=20.0, help='convergence cut [s]')
    ap.add_argument('--profile', default='3dm_gx1')
    ap.add_argument(
        '--data', choices=('full', 'no_accel_bias', 'matched', 'matched_bias'), default='full'
    )
    ap.add_argument('--imu-output', choices=('mean', 'instantaneous'), default='mean')
    ap.add_argument('--imu-offset', type=float, default=0.0)
    ap.add_argument('--kinds', nargs='+', default=list(KINDS))
    ap.add_argument('--observability', action='store_true', help='bias sigma over time')
    ap.add_argument('--every', type=float, default=2.0, help='--observability print period [s]')
    ap.add_argument(
        '--est-kw', default='', help='extra TiltEstimator kwargs, k=v,k=v (python literals)'
    )
    a = ap.parse_args(argv)
    if a.observability:
        return observability(a)
    over = {
        'full': None,
        'no_accel_bias': NO_ACCEL_BIAS,
        'matched': MATCHED,
        'matched_bias': MATCHED_BIAS,
    }[a.data]
    profile = load_profile(a.profile, over)
    noise = filter_noise(profile, 0.01)
    extra = {}
    for kv in filter(None, a.est_kw.split(',')):
        k, v = kv.split('=')
        extra[k] = eval(v)  # noqa: S307 (bench script, local use)
    truth = simulate(a.duration, a.imu_output, a.imu_offset)
    t, th = truth['t'], truth['theta']
    keep = t >= a.cut
    errs = {k: [] for k in a.kinds + ['accel_only']}
    sig = {k: [] for k in errs}
    bias_err = {k: [] for k in errs}
    for seed in a.seeds:
        gyro, force, _, abias = corrupt(truth, profile, seed)
        for kind in a.kinds:
            kw = dict(extra)
            kw.setdefault('imu_output', a.imu_output)  # the filter assumes the data's convention
            if a.imu_offset:
                kw.setdefault('imu_offset', a.imu_offset)
            est = TiltEstimator(kind=kind, noise=noise, **kw)
            out = run_filter(est, t, gyro, force)
            errs[kind].append((out[:, 0] - th)[keep])
            sig[kind].append(out[:, 1][keep])
            if kind == 'bias_kalman':
                bias_err[kind].append(
                    np.column_stack([out[keep, 2:4] - abias[keep, 1:3], out[keep, 4:6]])
                )
        ao = accel_only(force, noise.sigma_a)
        errs['accel_only'].append((ao[:, 0] - th)[keep])
        sig['accel_only'].append(ao[:, 1][keep])
    print(
        f'profile {a.profile} data={a.data} imu_output={a.imu_output} imu_offset={a.imu_offset} '
        f'duration {a.duration:g} s cut {a.cut:g} s seeds {a.seeds}'
    )
    print(
        f'{"filter":>18} {"RMS deg":>8} {"RMS/seed":>24} {"std deg":>8} {"sigma":>7} '
        f'{"RMS/sig":>7} {"std/sig":>7} {"in3sig":>7}'
    )
    rows = {}
    for kind in errs:
        e = np.concatenate(errs[kind])
        s = np.concatenate(sig[kind])
        per = [math.degrees(math.sqrt(np.mean(x * x))) for x in errs[kind]]
        rms = math.sqrt(np.mean(e * e))
        # std: remove each seed's mean (a constant offset per run)
        std = math.sqrt(np.mean(np.concatenate([x - x.mean() for x in errs[kind]]) ** 2))
        srms = math.sqrt(np.mean(s * s))
        frac = np.mean(np.abs(e) <= 3 * s)
        rows[kind] = dict(rms_deg=math.degrees(rms), sigma_deg=math.degrees(srms), in3sigma=frac)
        print(
            f'{kind:>18} {math.degrees(rms):8.4f} {" ".join(f"{p:.3f}" for p in per):>24} '
            f'{math.degrees(std):8.4f} {math.degrees(srms):7.4f} {rms / srms:7.3f} '
            f'{std / srms:7.3f} {100 * frac:6.1f}%'
        )
    for kind, lst in bias_err.items():
        if lst:
            b = np.concatenate(lst)
            z = b[:, :2] / b[:, 2:]
            print(
                f'{kind}: accel-bias error RMS y,z = {np.sqrt(np.mean(b[:, 0] ** 2)) * 1e3 / 9.80665:.3f},'
                f' {np.sqrt(np.mean(b[:, 1] ** 2)) * 1e3 / 9.80665:.3f} mg; mean sigma y,z = '
                f'{np.mean(b[:, 2]) * 1e3 / 9.80665:.3f}, {np.mean(b[:, 3]) * 1e3 / 9.80665:.3f} mg; '
                f'within 3 sigma {100 * np.mean(np.abs(z) <= 3):.1f}%'
            )
    best = min((k for k in rows if k != 'accel_only'), key=lambda k: rows[k]['rms_deg'])
    emit(
        'estimation_figures',
        dict(data=a.data, seeds=a.seeds, rows=rows),
        f'{a.data} data, seeds {a.seeds}: best RMS {best} {rows[best]["rms_deg"]:.3f} deg, '
        + ', '.join(f'{k} {v["rms_deg"]:.3f}' for k, v in rows.items() if k != best),
    )


def observability(a):
    """The bias-aware EKF's accelerometer-bias sigmas and errors every ``a.every`` s."""
    prof = load_profile(a.profile)
    truth = simulate(a.duration, 'mean')
    gyro, force, _, ab = corrupt(truth, prof, a.seeds[0])
    est = TiltEstimator(kind='bias_kalman', noise=filter_noise(prof, 0.01))
    step = int(round(a.every * 100))
    print(f'profile {a.profile} seed {a.seeds[0]}: u = (cos th, -sin th) at the current tilt')
    print(
        f'{"t s":>6} {"theta deg":>9} {"sig_by mg":>9} {"sig_bz mg":>9} {"sig_u mg":>8} '
        f'{"err_by mg":>9} {"err_bz mg":>9} {"sig_th deg":>10} {"err_th deg":>10}'
    )
    for k, t in enumerate(truth['t']):
        r = est.process(t, gyro[k, 0], force[k, 1], force[k, 2])
        if k % step == step - 1 or k == 0:
            u = np.array([math.cos(r.theta), -math.sin(r.theta)])
            pb, e = r.P[2:, 2:], np.array(r.accel_bias) - ab[k, 1:]
            print(
                f'{t:6.1f} {math.degrees(truth["theta"][k]):9.2f} {math.sqrt(pb[0, 0]) / MG:9.3f} '
                f'{math.sqrt(pb[1, 1]) / MG:9.3f} {math.sqrt(u @ pb @ u) / MG:8.3f} '
                f'{e[0] / MG:9.3f} {e[1] / MG:9.3f} {math.degrees(math.sqrt(r.P[0, 0])):10.4f} '
                f'{math.degrees(r.theta - truth["theta"][k]):10.4f}'
            )


if __name__ == '__main__':
    main()
