"""balancin_qrmap: RMS tilt error of the Kalman filter over a grid of Q and R scale factors.

The derived values (noise.py: sigma_v, sigma_u from the gyro's catalog
figures, sigma_a from the accelerometer's) are scaled by s_Q on Q
(sigma_v^2 and sigma_u^2 together) and s_R on R (sigma_a^2), each over
2^-4 .. 2^4, on the same seeded data (same simulator run, same IMU errors:
only the filter changes).  The heat map marks the derived point (1, 1) and the
grid minimum.  On a matched model (``--matched``: no accelerometer static
bias, scale factor, nonlinearity or quantisation) the derived point should sit
at the minimum; on the full profile the unmodelled accelerometer bias moves it.
"""

from __future__ import annotations

import argparse
import math
import time
from pathlib import Path

import numpy as np

from balancin_kf.kinds import KINDS

from . import pipeline
from .cluster import executor, map_tasks, write_json
from .pipeline import MATCHED, Scenario

DEG = 180.0 / math.pi
SCALES = tuple(2.0**k for k in range(-4, 5))
#: the course filter as the students write it (x = [theta, b], no consider state):
#: its Q and R are what the assignment asks them to determine
FILTER = 'kalman'


def qr_point(sq: float, sr: float, scenario: dict, kind: str = FILTER) -> dict:
    """Metrics of filter ``kind`` at noise scale (sq, sr): a plain top-level task."""
    sc = Scenario.from_dict({**scenario, 'filters': (kind,), 'noise_scale': (sq, sr)})
    f = pipeline.run(sc)['filters'][kind]
    return dict(sq=sq, sr=sr, rms_deg=f['rms'] * DEG, nees=f['nees'], in3sigma=f['in3sigma'])


def qr_map(scenario: dict, ex=None, scales=SCALES, kind: str = FILTER, progress=True) -> dict:
    """Grid of qr_point over scales x scales on executor ``ex`` (cluster.executor; None: in
    this process); rms[i, j] at (s_Q = scales[i], s_R = scales[j])."""
    jobs = [(sq, sr, scenario, kind) for sq in scales for sr in scales]
    pts = map_tasks(qr_point, jobs, ex, 'runs', progress)
    n = len(scales)
    rms = np.array([p['rms_deg'] for p in pts]).reshape(n, n)
    in3 = np.array([p['in3sigma'] for p in pts]).reshape(n, n)
    i, j = np.unravel_index(np.argmin(rms), rms.shape)
    c = scales.index(1.0)
    return dict(
        scenario=scenario,
        filter=kind,
        scales=list(scales),
        rms_deg=rms.tolist(),
        in3sigma=in3.tolist(),
        derived=dict(sq=1.0, sr=1.0, rms_deg=float(rms[c, c])),
        best=dict(sq=scales[i], sr=scales[j], rms_deg=float(rms[i, j])),
    )


def plot(m: dict, path: Path, title: str) -> None:
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    lg = np.log2(m['scales'])
    rms = np.array(m['rms_deg'])
    fig, ax = plt.subplots(figsize=(5.6, 5.6))
    im = ax.imshow(
        rms,
        origin='lower',
        cmap='viridis',
        extent=[lg[0] - 0.5, lg[-1] + 0.5, lg[0] - 0.5, lg[-1] + 0.5],
        norm=matplotlib.colors.LogNorm(),
    )
    fig.colorbar(im, ax=ax, label='RMS tilt error [deg]')
    ax.plot(0, 0, 'r*', ms=14, label=f'derived Q, R: {m["derived"]["rms_deg"]:.3f} deg')
    ax.plot(
        math.log2(m['best']['sr']),
        math.log2(m['best']['sq']),
        'wo',
        mfc='none',
        ms=12,
        label=f'grid minimum: {m["best"]["rms_deg"]:.3f} deg',
    )
    ax.plot(lg, lg, 'w--', lw=0.8, label='same Q/R ratio as derived (same gains)')
    ax.set_xlabel('log2 s_R (R = s_R sigma_a^2/|f|^2)')
    ax.set_ylabel('log2 s_Q (Q scaled)')
    ax.set_title(title, fontsize=9)
    ax.legend(fontsize=7, loc='upper center', bbox_to_anchor=(0.5, -0.14), ncol=1)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog='balancin_qrmap', description=__doc__.split('\n\n')[0])
    p.add_argument('--duration', type=float, default=120.0)
    p.add_argument('--rate', type=float, default=100.0)
    p.add_argument('--profile', default='3dm_gx1')
    p.add_argument('--seed', type=int, default=0)
    p.add_argument('--cut', type=float, default=10.0)
    p.add_argument('--workers', type=int, default=None, help='processes (default every core)')
    p.add_argument('--dask', metavar='ADDRESS', help='run on Dask: local, or tcp://HOST:8786')
    p.add_argument('--out', default='qrmap')
    p.add_argument(
        '--filter', default=FILTER, choices=tuple(KINDS), help='filter kind (default %(default)s)'
    )
    a = p.parse_args(argv)
    if a.workers is not None and a.workers < 1:
        p.error('--workers must be >= 1 processes')
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    res, common = {}, dict(duration=a.duration, rate=a.rate, profile=a.profile, seed=a.seed)
    with executor(a.workers, a.dask) as ex:
        for name, ov in (('matched', MATCHED), ('full', {})):
            sc = Scenario(**common, cut=a.cut, overrides=ov).to_dict()
            t0 = time.perf_counter()
            res[name] = m = qr_map(sc, ex, kind=a.filter)
            m['wall_s'] = time.perf_counter() - t0
            plot(
                m,
                out / f'qrmap_{name}.png',
                f'{a.filter}, {a.profile} {"matched model" if ov else "full profile"}, '
                f'seed {a.seed}, {a.duration:g} s at {a.rate:g} Hz',
            )
            print(
                f'{name:8s} derived (1, 1): {m["derived"]["rms_deg"]:.4f} deg; grid minimum '
                f'{m["best"]["rms_deg"]:.4f} deg at s_Q = {m["best"]["sq"]:g}, '
                f's_R = {m["best"]["sr"]:g}  ({m["wall_s"]:.1f} s, {len(SCALES) ** 2} runs)'
            )
    write_json(out / 'qrmap.json', res)
    print(f'wrote {out}/qrmap.json, qrmap_matched.png, qrmap_full.png')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
