"""balancin_montecarlo: N seeded offline runs over every core, with consistency tests.

Each seed is one ``pipeline.run`` (simulator -> IMU error model -> every
filter, batched, no ROS) done by ``run_seed``, a plain top-level function of
plain arguments returning plain data, spread by ``cluster`` over a local
process pool (default) or a Dask cluster (``--dask local|ADDRESS``), then
``summarise(results, scenario)``.

Reported per filter (after the convergence cut; M seeds, K samples each):

* RMS tilt error per seed, its mean, std, min and max [deg], the Farrenkopf
  steady-state sigma of the two-state model, and the ratio to the seed's tilt
  PCRB (bound.py: the best RMS any filter can reach with the full error model);
* time-averaged NEES (dof n: the kind's estimated states, balancin_kf.kinds)
  against the chi2 95 % band of a
  mean of N_eff independent values, chi2.ppf({0.025, 0.975}, n N_eff) / N_eff.
  NEES samples are correlated over the filter's memory (the bias error
  decorrelates over tens of seconds), so N_eff = M K / tau_int, with tau_int
  the integrated autocorrelation time of the NEES series (Sokal's automatic
  window, the ensemble mean removed so a per-seed offset counts as
  correlation).  The band for independent samples (tau_int = 1) is also
  given, and the ensemble test of Bar-Shalom: at each time the mean over the
  M seeds against chi2.ppf(., n M) / M, and the fraction of times inside
  (about 95 % if consistent);
* time-averaged NIS (dof: the kind's nis_dof) against chi2.ppf(., d Kn) / Kn
  (the innovations of a consistent filter are white);
* the fraction of samples within +-3 sigma of the published P_thth
  (99.7 % if consistent and Gaussian), and per accelerometer-bias axis for a
  kind that estimates them (each seed, and the worst).
"""

from __future__ import annotations

import argparse
import math
import os
import time
from pathlib import Path

import numpy as np

from balancin_kf.kinds import KINDS

from . import pipeline
from .bound import scenario_bound
from .cluster import executor, map_tasks, write_json
from .consistency import chi2_band, nees_band
from .pipeline import FILTERS, MATCHED, Scenario, random_walk_biases

DEG = 180.0 / math.pi
#: the ensemble NEES traces are kept every TRACE_POINTS-th of the run at most
TRACE_POINTS = 2000


def run_seed(seed: int, scenario: dict) -> dict:
    """One seeded run: plain int and dict in, plain dict out (JSON-able but
    for the numpy NEES traces).  Safe to hand to Dask or Ray unchanged."""
    sc = dict(scenario)
    n = int(round(sc.get('duration', 120.0) * sc.get('rate', 100.0)))
    if not sc.get('trace_every'):
        sc['trace_every'] = max(1, n // TRACE_POINTS)
    sc['seed'] = int(seed)
    t0 = time.perf_counter()
    res = pipeline.run(Scenario.from_dict(sc))
    tr = res.pop('traces')
    res['nees_trace'] = {k: tr[k + '_nees'] for k in res['filters']}
    res['t_trace'] = tr['t']
    res['bound'] = scenario_bound(Scenario.from_dict(sc))
    res['wall'] = time.perf_counter() - t0
    return res


def summarise(results: list, scenario: dict) -> dict:
    """Aggregate ``run_seed`` outputs (any order) into the report dict."""
    results = sorted(results, key=lambda r: r['scenario']['seed'])
    out = {
        'scenario': scenario,
        'seeds': [r['scenario']['seed'] for r in results],
        'farrenkopf_sigma_deg': results[0]['farrenkopf_sigma'] * DEG,
        'bound_deg': [r['bound'] * DEG for r in results],
    }
    out['filters'] = {k: _filter_summary(k, results, out) for k in results[0]['filters']}
    rms = {k: np.array(f['rms_deg']) for k, f in out['filters'].items()}
    for k, f in out['filters'].items():
        f['better_than'] = {o: int(np.sum(rms[k] < rms[o])) for o in rms if o != k}
    out['wall_per_seed_s'] = float(np.mean([r['wall'] for r in results]))
    return out


def _filter_summary(k: str, results: list, out: dict) -> dict:
    """The module docstring's figures of filter ``k`` over the seeds of ``results``
    (sorted); ``out``: the summary's seed-wide entries (the Farrenkopf sigma, bounds)."""
    M, f = len(results), [r['filters'][k] for r in results]
    dof, nis_dof = f[0]['nees_dof'], f[0].get('nis_dof', 1)
    rms, bound = np.array([x['rms'] for x in f]) * DEG, np.array(out['bound_deg'])
    K, Kn = sum(x['samples'] for x in f), sum(x['nis_samples'] for x in f)
    tr = np.array([r['nees_trace'][k] for r in results])[
        :, results[0]['t_trace'] >= out['scenario']['cut']
    ]
    ens, band_ens = np.nanmean(tr, axis=0), chi2_band(dof * M, M)
    # N_eff does not depend on the decimation of the traces (while it is finer than
    # tau_int); tau_int in samples of the run is then K / N_eff
    n_eff = nees_band(tr, dof)['n_eff']
    row = dict(
        rms_deg=rms.tolist(),
        rms_mean_deg=float(rms.mean()),
        rms_std_deg=float(rms.std(ddof=1)) if M > 1 else 0.0,
        rms_min_deg=float(rms.min()),
        rms_max_deg=float(rms.max()),
        rms_over_farrenkopf=float(rms.mean() / out['farrenkopf_sigma_deg']),
        rms_over_bound=(rms / bound).tolist(),
        rms_over_bound_mean=float(np.mean(rms / bound)),
        nees_mean=sum(x['nees'] * x['samples'] for x in f) / K,
        nees_dof=dof,
        nees_band=chi2_band(dof * n_eff, n_eff),
        nees_tau_int_s=K / n_eff / results[0]['scenario']['rate'],
        nees_n_eff=n_eff,
        nees_band_independent=chi2_band(dof * K, K),
        nees_ensemble_band=band_ens,
        nees_ensemble_fraction_inside=float(np.mean((ens >= band_ens[0]) & (ens <= band_ens[1]))),
        nis_mean=sum(x['nis'] * x['nis_samples'] for x in f) / max(Kn, 1),
        nis_dof=nis_dof,
        nis_band=chi2_band(nis_dof * Kn, Kn),
        in3sigma=float(np.mean([x['in3sigma'] for x in f])),
        in3sigma_min=float(np.min([x['in3sigma'] for x in f])),
        rejected=int(sum(x['rejected'] for x in f)),
    )
    if 'accel_bias_in3sigma' in f[0]:  # per seed [y, z], and each axis' worst seed
        ab = np.array([x['accel_bias_in3sigma'] for x in f])
        row.update(accel_bias_in3sigma=ab.tolist(), accel_bias_in3sigma_min=ab.min(0).tolist())
    return row


def run_many(seeds, scenario: dict, workers=None, progress=True, dask=None) -> list:
    """``run_seed`` for every seed on ``cluster.executor(workers, dask)``."""
    with executor(workers, dask) as ex:
        return map_tasks(run_seed, [(s,) for s in seeds], ex, 'seeds', progress, scenario=scenario)


def plot(summary: dict, results: list, out_dir: Path) -> list:
    """montecarlo_rms.png and montecarlo_nees.png in out_dir; returns the paths."""
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    paths = []
    fig, ax = plt.subplots(figsize=(7, 3.5))
    for k, f in summary['filters'].items():
        label = f'{k} (mean {f["rms_mean_deg"]:.3f} deg)'
        ax.plot(summary['seeds'], f['rms_deg'], 'o-', color=KINDS[k].color, label=label)
    ax.axhline(summary['farrenkopf_sigma_deg'], color='k', ls='--', label='Farrenkopf sigma')
    ax.plot(summary['seeds'], summary['bound_deg'], 'k:', label='tilt PCRB (bound.py)')
    ax.set_xlabel('seed')
    ax.set_ylabel('RMS tilt error [deg]')
    ax.set_yscale('log')
    ax.legend(fontsize=8)
    ax.set_title('Monte Carlo: RMS error per seed')
    fig.tight_layout()
    paths.append(out_dir / 'montecarlo_rms.png')
    fig.savefig(paths[-1], dpi=110)
    plt.close(fig)
    fig, axes = plt.subplots(
        len(summary['filters']), 1, figsize=(7, 2.6 * len(summary['filters'])), squeeze=False
    )
    t = results[0]['t_trace']
    for ax, (k, f) in zip(axes[:, 0], summary['filters'].items()):
        ens = np.nanmean(np.array([r['nees_trace'][k] for r in results]), axis=0)
        ax.semilogy(t, ens, lw=0.8, label=f'{k}: mean NEES over {len(results)} seeds')
        for b in f['nees_ensemble_band']:
            ax.axhline(b, color='k', ls='--', lw=0.8)
        ax.set_ylabel(f'NEES (dof {f["nees_dof"]})')
        ax.legend(fontsize=8, loc='upper right')
    axes[-1, 0].set_xlabel('t [s]')
    fig.suptitle('Ensemble NEES and its chi2 95 % band')
    fig.tight_layout()
    paths.append(out_dir / 'montecarlo_nees.png')
    fig.savefig(paths[-1], dpi=110)
    plt.close(fig)
    return paths


def parse_args(argv=None):
    p = argparse.ArgumentParser(prog='balancin_montecarlo', description=__doc__.split('\n\n')[0])
    p.add_argument('--seeds', type=int, default=20, help='number of seeds (default 20)')
    p.add_argument('--first-seed', type=int, default=0)
    p.add_argument('--duration', type=float, default=120.0, help='simulated s per seed')
    p.add_argument('--rate', type=float, default=100.0, help='IMU rate [Hz] (divisor of 1000)')
    p.add_argument('--profile', default='3dm_gx1')
    p.add_argument(
        '--matched',
        action='store_true',
        help='profile without accel static bias, scale factor, nonlinearity, quantisation',
    )
    p.add_argument(
        '--random-walk-bias',
        action='store_true',
        help='with --matched: bias instability as the random walk the filters model '
        '(pipeline.random_walk_biases)',
    )
    p.add_argument('--cut', type=float, default=20.0, help='convergence cut [s] (default 20)')
    p.add_argument(
        '--filters',
        default=','.join(FILTERS),
        help=f'comma-separated, of {", ".join(KINDS)} (default {",".join(FILTERS)})',
    )
    p.add_argument(
        '--workers', type=int, default=None, help='processes, or --dask local workers (every core)'
    )
    p.add_argument('--dask', metavar='ADDRESS', help='run on Dask: local, or tcp://HOST:8786')
    p.add_argument('--out', default='montecarlo', help='output directory')
    p.add_argument('--no-plots', action='store_true')
    a = p.parse_args(argv)
    if a.seeds < 1 or not a.duration > a.cut:
        p.error('need --seeds >= 1 and --duration > --cut')
    if a.workers is not None and a.workers < 1:
        p.error('--workers must be >= 1 processes')
    if a.random_walk_bias and not a.matched:
        p.error('--random-walk-bias needs --matched')
    a.filters = tuple(f for f in a.filters.split(',') if f)
    bad = [f for f in a.filters if f not in KINDS]
    if bad or not a.filters:
        p.error(f'--filters: unknown {bad}; valid: {", ".join(KINDS)}')
    return a


def overrides(a) -> dict:
    """Catalog overrides of the parsed options (--matched, --random-walk-bias)."""
    if not a.matched:
        return {}
    return {**MATCHED, **(random_walk_biases(a.profile) if a.random_walk_bias else {})}


def main(argv=None) -> int:
    a = parse_args(argv)
    scenario = Scenario(
        duration=a.duration,
        rate=a.rate,
        profile=a.profile,
        cut=a.cut,
        overrides=overrides(a),
        filters=a.filters,
    ).to_dict()
    scenario.pop('seed')
    t0 = time.perf_counter()
    results = run_many(
        range(a.first_seed, a.first_seed + a.seeds), scenario, a.workers, True, a.dask
    )
    summary = summarise(results, scenario)
    summary['wall_total_s'] = time.perf_counter() - t0
    summary['workers'] = a.workers or os.cpu_count() if a.dask in (None, 'local') else None
    summary['dask'] = a.dask
    out = Path(a.out)
    write_json(out / 'montecarlo.json', summary)
    if not a.no_plots:
        plot(summary, results, out)
    print_summary(summary, a)
    print(f'wrote {out / "montecarlo.json"}')
    return 0


def print_summary(summary: dict, a) -> None:
    """The figures of ``summary`` for the parsed options ``a``, a few lines per filter."""
    print(
        f'{a.seeds} seeds x {a.duration:g} s at {a.rate:g} Hz, {a.profile}'
        f'{" (matched)" if a.matched else ""}{" (random-walk biases)" if a.random_walk_bias else ""}'
        f', cut {a.cut:g} s: '
        f'{summary["wall_total_s"]:.1f} s wall on {summary["workers"] or "the"} workers'
        f'{f" of Dask {a.dask}" if a.dask else ""}'
    )
    b = np.array(summary['bound_deg'])
    print(
        f'Farrenkopf sigma {summary["farrenkopf_sigma_deg"]:.4f} deg; tilt PCRB (RMS over the '
        f'window) {b.mean():.4f} deg [{b.min():.4f}, {b.max():.4f}]'
    )
    for k, f in summary['filters'].items():
        lo, hi = f['nis_band']
        elo, ehi = f['nees_band']
        print(
            f'{k:14s} RMS {f["rms_mean_deg"]:.4f} +- {f["rms_std_deg"]:.4f} deg '
            f'[{f["rms_min_deg"]:.4f}, {f["rms_max_deg"]:.4f}]  within 3 sigma '
            f'{100 * f["in3sigma"]:.1f} %; RMS / PCRB {f["rms_over_bound_mean"]:.3f} '
            f'[{min(f["rms_over_bound"]):.3f}, {max(f["rms_over_bound"]):.3f}]\n'
            f'{"":14s} NEES {f["nees_mean"]:.3g} (dof {f["nees_dof"]}, '
            f'95 % band [{elo:.2f}, {ehi:.2f}] for N_eff {f["nees_n_eff"]:.0f}, tau_int '
            f'{f["nees_tau_int_s"]:.2f} s; ensemble in band '
            f'{100 * f["nees_ensemble_fraction_inside"]:.0f} %)  NIS {f["nis_mean"]:.3f} '
            f'(dof {f["nis_dof"]}, [{lo:.3f}, {hi:.3f}])'
        )
        if 'accel_bias_in3sigma_min' in f:
            y, z = (100 * v for v in f['accel_bias_in3sigma_min'])
            print(
                f'{"":14s} accelerometer bias within 3 sigma, worst seed: y {y:.1f} %, z {z:.1f} %'
            )
    best = min(summary['filters'], key=lambda k: summary['filters'][k]['rms_mean_deg'])
    wins = ', '.join(
        f'{o} on {n}/{a.seeds}' for o, n in summary['filters'][best]['better_than'].items()
    )
    print(f'lowest mean RMS: {best}; better per seed than {wins}')


if __name__ == '__main__':
    raise SystemExit(main())
