"""``balancin_allan``: Allan-deviation analysis of a static IMU record.

The record: synthesised offline through the IMU node's error model (``--profile``,
``--hours``, ``--rate``, ``--seed``, ``--tilt``), or a sensor_msgs/Imu topic of a rosbag2
(``--bag``, ``--topic``).  Printed per axis of gyro and accel: the fitted ARW / bias
instability / RRW beside the same fit of the model's theoretical curve and the profile's
parameters; ``allan_<name>.png`` (log-log, theory dashed) and ``allan_<name>.npz`` (the
curves) go into ``--out``.  Exit code 2 on bad input (docs/tools.md).
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np

from balancin_bringup import columns
from balancin_common import graph
from balancin_common.constants import STANDARD_GRAVITY
from balancin_imu import allan
from balancin_imu.catalog import load_profile
from balancin_imu.error_model import ImuErrorModel

G0 = STANDARD_GRAVITY
R2D = 180.0 / math.pi
QUANTITIES = ('arw', 'bias_instability', 'rrw')
#: per sensor: the ADEV unit, and (datasheet unit, factor SI -> datasheet) per quantity
_REPORT = {
    'gyro': {
        'unit': 'rad/s',
        'arw': ('deg/sqrt(h)', R2D * 60.0),
        'bias_instability': ('deg/h', R2D * 3600.0),
        'rrw': ('deg/h/sqrt(h)', R2D * 3600.0 * 60.0),
    },
    'accel': {
        'unit': 'm/s^2',
        'arw': ('m/s/sqrt(h)', 60.0),
        'bias_instability': ('mg', 1e3 / G0),
        'rrw': ('m/s/h/sqrt(h)', 3600.0 * 60.0),
    },
}
#: the Imu fields of the gyro and the accelerometer record
_VECTORS = ('angular_velocity', 'linear_acceleration')
#: the catalog's parameter of each fitted quantity
_PROFILE_KEYS = dict(zip(QUANTITIES, ('noise_density', 'bias_instability', 'random_walk')))
_NAN_FIT = allan.AllanFit(*[math.nan] * 4, (math.nan,) * 2, (math.nan,) * 2, False)


class UsageError(Exception):
    """Bad user input: reported on stderr with exit code 2."""


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog='balancin_allan', description=__doc__.split('\n\n')[0])
    add = p.add_argument
    add(
        '--profile',
        help='IMU profile (generation, and theory overlay); default 3dm_gx1 when generating',
    )
    add('--catalog', action='append', default=[], metavar='YAML',
        help='extra sensor YAML file(s) to add profiles')  # fmt: skip
    add('--hours', type=float, default=2.0, help='synthetic record length [h] (default 2)')
    add('--rate', type=float, default=100.0, help='synthetic sample rate [Hz] (default 100)')
    add('--seed', type=int, default=1, help='error-model seed (default 1)')
    add('--tilt', type=float, default=0.0, help='static tilt th [deg]: f = (0, g sin th, g cos th)')
    add('--bag', help='rosbag2 directory (or .db3/.mcap) to analyse instead')
    add('--topic', default='/' + graph.IMU_RAW.name, help='sensor_msgs/msg/Imu topic in the bag')
    add('--out', default='.', help='output directory for the PNG and NPZ')
    add('--points-per-decade', type=int, default=10)
    add('--no-plot', action='store_true', help='skip the PNG')
    return p


def synth_record(profile, hours: float, rate: float, seed: int, tilt_deg=0.0, chunk=1_000_000):
    """Static record through :class:`ImuErrorModel`: (dt [s], gyro (N, 3), accel (N, 3))."""
    if not (hours > 0 and rate > 0):
        raise UsageError('--hours and --rate must be > 0')
    dt, n = 1.0 / rate, int(round(hours * 3600.0 * rate))
    if n < 100:
        raise UsageError(f'record too short ({n} samples); increase --hours or --rate')
    model = ImuErrorModel(profile, dt, seed=seed)
    th = math.radians(tilt_deg)
    f0 = np.array([0.0, G0 * math.sin(th), G0 * math.cos(th)])
    gyro, acc = np.empty((n, 3)), np.empty((n, 3))
    for a in range(0, n, chunk):
        b = min(n, a + chunk)
        gyro[a:b], acc[a:b] = model.generate(np.zeros((b - a, 3)), np.broadcast_to(f0, (b - a, 3)))
    return dt, gyro, acc


def read_bag(path: str, topic: str):
    """sensor_msgs/Imu of a rosbag2, in stamp order: (dt [s], gyro (N, 3), accel (N, 3));
    a message without a header stamp takes its bag time."""
    if not Path(path).exists():
        raise UsageError(f'bag not found: {path}')
    try:
        rd, data = columns.read(path, topics=[topic])
    except Exception as exc:  # noqa: BLE001 - BagError, or rosbags on a corrupt message
        raise UsageError(f'cannot read bag {path}: {exc}') from None
    if topic not in rd.topics:
        topics = ', '.join(sorted(rd.topics)) or '(none)'
        raise UsageError(f'topic {topic!r} not in bag {path}; topics: {topics}')
    msgs = data.get(topic, [])
    if len(msgs) < 100:
        raise UsageError(f'only {len(msgs)} messages on {topic}; need at least 100')
    stamp = msgs.seconds()
    t = np.where(stamp > 0, stamp, msgs.t * 1e-9)
    w, f = (np.column_stack([msgs[f'{v}.{a}'] for a in 'xyz']) for v in _VECTORS)
    order = np.argsort(t, kind='stable')
    dts = np.diff(t[order])
    dt = float(np.median(dts))
    if not dt > 0:
        raise UsageError('bag timestamps do not increase')
    if np.max(dts) > 1.5 * dt:
        print(
            f'warning: irregular sampling (max gap {np.max(dts):.4g} s vs median {dt:.4g} s); '
            'ADEV assumes uniform samples',
            file=sys.stderr,
        )
    return dt, w[order], f[order]


def _safe_fit(tau, adev):
    """fit_allan, or all-nan when the curve is empty/zero (e.g. ideal profile)."""
    try:
        return allan.fit_allan(tau, adev)
    except ValueError:
        return _NAN_FIT


def _fmt(x):
    return '      nan' if not np.isfinite(x) else f'{x:9.3e}'


def _axis_lines(ax: str, rep: dict, measured, theory, profile: dict) -> list[str]:
    """One line per quantity of one axis: measured, theory fit, profile, in SI and
    datasheet units."""
    lines = []
    for q in QUANTITIES:
        unit, fac = rep[q]
        meas, pv = getattr(measured, q), profile.get(q, math.nan)
        th = getattr(theory, q) if theory is not None else math.nan
        end = (
            ' (min at end: upper bound)' if q == 'bias_instability' and measured.min_at_end else ''
        )
        lines.append(
            f'  {ax:4s} {q:17s} {_fmt(meas)} {_fmt(th):>10s} {_fmt(pv)}'
            f'   [{_fmt(meas * fac)} {_fmt(pv * fac)}  {unit}]{end}'
        )
    return lines


def analyse(dt, gyro, acc, profile=None, points_per_decade=10):
    """Curves, fits (measured and theoretical) and the printable report lines."""
    n = gyro.shape[0]
    result = {'dt': dt, 'n': n}
    lines = [f'record: {n} samples at {1.0 / dt:.6g} Hz ({n * dt / 3600.0:.3g} h)']
    for sensor, data in (('gyro', gyro), ('accel', acc)):
        curve = allan.overlapping_adev(data, dt, n_per_decade=points_per_decade)
        theory = allan.model_adev(profile, sensor, curve.tau, dt) if profile is not None else None
        rep = _REPORT[sensor]
        lines.append(f'\n{sensor} (ADEV in {rep["unit"]}; datasheet units in brackets)')
        lines.append(
            f'  {"axis":4s} {"quantity":17s} {"measured":>9s} {"theory fit":>10s} {"profile":>9s}'
            f'   [{"measured":>9s} {"profile":>9s}  unit]'
        )
        errs = getattr(profile, sensor) if profile is not None else None
        fits = []
        for i, ax in enumerate('xyz'):
            fits.append(_safe_fit(curve.tau, curve.adev[:, i]))
            ft = _safe_fit(curve.tau, theory[:, i]) if theory is not None else None
            prof = (
                {q: errs.axis(k)[i] for q, k in _PROFILE_KEYS.items()} if errs is not None else {}
            )
            lines += _axis_lines(ax, rep, fits[-1], ft, prof)
        result[sensor] = {'tau': curve.tau, 'adev': curve.adev, 'theory': theory, 'fits': fits}
    if profile is not None:
        lines.append(
            "\n'theory fit' = the same fits applied to the model's theoretical ADEV; for a "
            'Gauss-Markov instability it is the value to compare (min/0.664 is not sigma_GM).'
        )
    return result, lines


def plot(result, path: Path, title: str):
    """Measured (solid) and theoretical (dashed) ADEV per axis, gyro and accel side by side."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(12, 5))
    for axp, sensor, unit in zip(fig.subplots(1, 2), ('gyro', 'accel'), ('rad/s', 'm/s$^2$')):
        r = result[sensor]
        for i, (ax, col) in enumerate(zip('xyz', ('tab:red', 'tab:green', 'tab:blue'))):
            axp.loglog(r['tau'], r['adev'][:, i], color=col, label=f'{ax} measured')
            if r['theory'] is not None:
                axp.loglog(
                    r['tau'], r['theory'][:, i], color=col, ls='--', lw=1, label=f'{ax} theory'
                )
        axp.set(
            xlabel=r'averaging time $\tau$ [s]', ylabel=f'Allan deviation [{unit}]', title=sensor
        )
        axp.grid(True, which='both', alpha=0.3)
        axp.legend(fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def _load(args):
    """(profile or None, (dt, gyro, accel), file label, plot title) of the command line."""
    name = args.profile or (None if args.bag else '3dm_gx1')
    try:
        profile = load_profile(name, extra_paths=args.catalog) if name else None
    except (ValueError, OSError) as exc:
        raise UsageError(str(exc)) from None
    if args.bag is not None:
        record = read_bag(args.bag, args.topic)
        return profile, record, Path(args.bag).name, f'{args.bag} {args.topic}'
    record = synth_record(profile, args.hours, args.rate, args.seed, args.tilt)
    title = f'{name} synthetic, {args.hours:g} h at {args.rate:g} Hz, seed {args.seed}'
    return profile, record, name, title


def main(argv=None) -> int:
    args = _parser().parse_args(argv)
    try:
        profile, (dt, gyro, acc), label, title = _load(args)
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
    except UsageError as exc:
        print(f'balancin_allan: error: {exc}', file=sys.stderr)
        return 2
    result, lines = analyse(dt, gyro, acc, profile, args.points_per_decade)
    print('\n'.join(lines))
    npz = out / f'allan_{label}.npz'
    curves = {f'{s}_{k}': result[s][k] for s in ('gyro', 'accel') for k in ('tau', 'adev')}
    np.savez(npz, dt=dt, **curves)
    print(f'\ncurves: {npz}')
    if not args.no_plot:
        png = out / f'allan_{label}.png'
        plot(result, png, title + (f' vs {profile.name} theory' if profile is not None else ''))
        print(f'plot:   {png}')
    return 0


if __name__ == '__main__':  # pragma: no cover
    sys.exit(main())
