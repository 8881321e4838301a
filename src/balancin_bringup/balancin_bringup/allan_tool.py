"""``balancin_allan``: Allan-deviation analysis of a static IMU record.

Either synthesise the record offline through the SAME error model the ROS
node uses::

    balancin_allan --profile 3dm_gx1 --hours 2 --rate 100 --seed 1 --out DIR

or read a rosbag2 (sensor_msgs/msg/Imu) recorded from the node::

    balancin_allan --bag PATH --topic /imu/data_raw [--profile 3dm_gx1] --out DIR

It prints, per axis of gyro and accel, the fitted ARW / bias instability /
RRW next to the same fit applied to the model's theoretical curve and the
profile's parameters, and saves ``allan_<name>.png`` (log-log, theory
dashed) and ``allan_<name>.npz`` (the curves) in DIR.  Exit code 2 on bad
input (unknown profile, missing bag or topic).
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np

from balancin_common import graph
from balancin_common.constants import STANDARD_GRAVITY
from balancin_common.stamps import header_seconds
from balancin_imu import allan
from balancin_imu.catalog import load_profile
from balancin_imu.error_model import ImuErrorModel

G0 = STANDARD_GRAVITY
R2D = 180.0 / math.pi

# (label, SI unit, datasheet unit, factor SI -> datasheet) per sensor and quantity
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


class UsageError(Exception):
    """Bad user input: reported on stderr with exit code 2."""


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog='balancin_allan', description=__doc__.split('\n\n')[0])
    p.add_argument(
        '--profile',
        default=None,
        help='IMU profile (generation, and theory overlay); default 3dm_gx1 when generating',
    )
    p.add_argument(
        '--catalog',
        action='append',
        default=[],
        metavar='YAML',
        help='extra sensor YAML file(s) to add profiles',
    )
    p.add_argument(
        '--hours', type=float, default=2.0, help='synthetic record length [h] (default 2)'
    )
    p.add_argument(
        '--rate', type=float, default=100.0, help='synthetic sample rate [Hz] (default 100)'
    )
    p.add_argument('--seed', type=int, default=1, help='error-model seed (default 1)')
    p.add_argument(
        '--tilt', type=float, default=0.0, help='static tilt th [deg]: f = (0, g sin th, g cos th)'
    )
    p.add_argument(
        '--bag', default=None, help='rosbag2 directory (or .db3/.mcap) to analyse instead'
    )
    p.add_argument(
        '--topic', default='/' + graph.IMU_RAW.name, help='sensor_msgs/msg/Imu topic in the bag'
    )
    p.add_argument('--out', default='.', help='output directory for the PNG and NPZ')
    p.add_argument('--points-per-decade', type=int, default=10)
    p.add_argument('--no-plot', action='store_true', help='skip the PNG')
    return p


def synth_record(
    profile, hours: float, rate: float, seed: int, tilt_deg: float = 0.0, chunk: int = 1_000_000
):
    """Static record through :class:`ImuErrorModel`: (dt, gyro[N,3], accel[N,3])."""
    if not (hours > 0 and rate > 0):
        raise UsageError('--hours and --rate must be > 0')
    dt = 1.0 / rate
    n = int(round(hours * 3600.0 * rate))
    if n < 100:
        raise UsageError(f'record too short ({n} samples); increase --hours or --rate')
    model = ImuErrorModel(profile, dt, seed=seed)
    th = math.radians(tilt_deg)
    f0 = np.array([0.0, G0 * math.sin(th), G0 * math.cos(th)])
    gyro = np.empty((n, 3))
    acc = np.empty((n, 3))
    for a in range(0, n, chunk):
        b = min(n, a + chunk)
        w = np.zeros((b - a, 3))
        f = np.broadcast_to(f0, (b - a, 3))
        gyro[a:b], acc[a:b] = model.generate(w, f)
    return dt, gyro, acc


def read_bag(path: str, topic: str):
    """Read sensor_msgs/msg/Imu from a rosbag2: (dt, gyro[N,3], accel[N,3])."""
    bag = Path(path)
    if not bag.exists():
        raise UsageError(f'bag not found: {path}')
    try:
        from rosbags.highlevel import AnyReader
        from rosbags.typesys import Stores, get_typestore
    except ImportError as exc:  # pragma: no cover - depends on the environment
        raise UsageError(
            f"reading bags needs the 'rosbags' package (pip install rosbags): {exc}"
        ) from None
    store = get_typestore(Stores.ROS2_JAZZY)
    t, w, f = [], [], []
    try:
        with AnyReader([bag], default_typestore=store) as reader:
            conns = [c for c in reader.connections if c.topic == topic]
            if not conns:
                topics = sorted({c.topic for c in reader.connections})
                raise UsageError(
                    f'topic {topic!r} not in bag {path}; topics: {", ".join(topics) or "(none)"}'
                )
            for conn, stamp, raw in reader.messages(connections=conns):
                msg = reader.deserialize(raw, conn.msgtype)
                ts = header_seconds(msg)
                t.append(ts if ts > 0 else stamp * 1e-9)
                av, la = msg.angular_velocity, msg.linear_acceleration
                w.append((av.x, av.y, av.z))
                f.append((la.x, la.y, la.z))
    except UsageError:
        raise
    except Exception as exc:
        raise UsageError(f'cannot read bag {path}: {exc}') from None
    if len(t) < 100:
        raise UsageError(f'only {len(t)} messages on {topic}; need at least 100')
    t = np.asarray(t)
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
    return dt, np.asarray(w)[order], np.asarray(f)[order]


_NAN_FIT = allan.AllanFit(
    math.nan, math.nan, math.nan, math.nan, (math.nan, math.nan), (math.nan, math.nan), False
)


def _safe_fit(tau, adev):
    """fit_allan, or all-nan when the curve is empty/zero (e.g. ideal profile)."""
    try:
        return allan.fit_allan(tau, adev)
    except ValueError:
        return _NAN_FIT


def _fmt(x):
    return '      nan' if not np.isfinite(x) else f'{x:9.3e}'


def analyse(dt, gyro, acc, profile=None, points_per_decade=10):
    """Curves, fits (measured and theoretical) and the printable report lines."""
    result = {'dt': dt, 'n': gyro.shape[0]}
    lines = [
        f'record: {gyro.shape[0]} samples at {1.0 / dt:.6g} Hz '
        f'({gyro.shape[0] * dt / 3600.0:.3g} h)'
    ]
    for sensor, data in (('gyro', gyro), ('accel', acc)):
        curve = allan.overlapping_adev(data, dt, n_per_decade=points_per_decade)
        theory = allan.model_adev(profile, sensor, curve.tau, dt) if profile is not None else None
        result[sensor] = {'tau': curve.tau, 'adev': curve.adev, 'theory': theory}
        rep = _REPORT[sensor]
        lines.append(f'\n{sensor} (ADEV in {rep["unit"]}; datasheet units in brackets)')
        lines.append(
            f'  {"axis":4s} {"quantity":17s} {"measured":>9s} {"theory fit":>10s} {"profile":>9s}'
            f'   [{"measured":>9s} {"profile":>9s}  unit]'
        )
        errs = getattr(profile, sensor) if profile is not None else None
        fits = []
        for i, ax in enumerate('xyz'):
            fm = _safe_fit(curve.tau, curve.adev[:, i])
            ft = _safe_fit(curve.tau, theory[:, i]) if theory is not None else None
            fits.append(fm)
            prof = (
                {
                    'arw': errs.axis('noise_density')[i],
                    'bias_instability': errs.axis('bias_instability')[i],
                    'rrw': errs.axis('random_walk')[i],
                }
                if errs is not None
                else {}
            )
            for q in ('arw', 'bias_instability', 'rrw'):
                unit, fac = rep[q]
                meas = getattr(fm, q)
                th = getattr(ft, q) if ft is not None else math.nan
                pv = prof.get(q, math.nan)
                note = (
                    ' (min at end: upper bound)'
                    if q == 'bias_instability' and fm.min_at_end
                    else ''
                )
                lines.append(
                    f'  {ax:4s} {q:17s} {_fmt(meas)} {_fmt(th):>10s} {_fmt(pv)}'
                    f'   [{_fmt(meas * fac)} {_fmt(pv * fac)}  {unit}]{note}'
                )
        result[sensor]['fits'] = fits
    if profile is not None:
        lines.append(
            "\n'theory fit' = the same fits applied to the model's theoretical ADEV; for a "
            'Gauss-Markov instability it is the value to compare (min/0.664 is not sigma_GM).'
        )
    return result, lines


def plot(result, path: Path, title: str):
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(12, 5))
    for axp, sensor, unit in ((axes[0], 'gyro', 'rad/s'), (axes[1], 'accel', 'm/s$^2$')):
        r = result[sensor]
        for i, (ax, col) in enumerate(zip('xyz', ('tab:red', 'tab:green', 'tab:blue'))):
            axp.loglog(r['tau'], r['adev'][:, i], color=col, label=f'{ax} measured')
            if r['theory'] is not None:
                axp.loglog(
                    r['tau'], r['theory'][:, i], color=col, ls='--', lw=1, label=f'{ax} theory'
                )
        axp.set_xlabel(r'averaging time $\tau$ [s]')
        axp.set_ylabel(f'Allan deviation [{unit}]')
        axp.set_title(f'{sensor}')
        axp.grid(True, which='both', alpha=0.3)
        axp.legend(fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv=None) -> int:
    args = _parser().parse_args(argv)
    try:
        profile = None
        name = args.profile
        if args.bag is None and name is None:
            name = '3dm_gx1'
        if name is not None:
            try:
                profile = load_profile(name, extra_paths=args.catalog)
            except (ValueError, OSError) as exc:
                raise UsageError(str(exc)) from None
        if args.bag is not None:
            dt, gyro, acc = read_bag(args.bag, args.topic)
            label = Path(args.bag).name
            title = f'{args.bag} {args.topic}'
        else:
            dt, gyro, acc = synth_record(profile, args.hours, args.rate, args.seed, args.tilt)
            label = name
            title = f'{name} synthetic, {args.hours:g} h at {args.rate:g} Hz, seed {args.seed}'
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
    except UsageError as exc:
        print(f'balancin_allan: error: {exc}', file=sys.stderr)
        return 2
    result, lines = analyse(dt, gyro, acc, profile, args.points_per_decade)
    print('\n'.join(lines))
    npz = out / f'allan_{label}.npz'
    np.savez(
        npz,
        dt=dt,
        **{
            f'{s}_{k}': result[s][k]
            for s in ('gyro', 'accel')
            for k in ('tau', 'adev')
            if result[s][k] is not None
        },
    )
    print(f'\ncurves: {npz}')
    if not args.no_plot:
        png = out / f'allan_{label}.png'
        plot(result, png, title + (f' vs {profile.name} theory' if profile is not None else ''))
        print(f'plot:   {png}')
    return 0


if __name__ == '__main__':  # pragma: no cover
    sys.exit(main())
