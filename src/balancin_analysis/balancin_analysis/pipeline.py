"""Offline pipeline, no ROS: simulator -> IMU error model -> every filter, batched.

``run(Scenario)`` processes the data in chunks of ``chunk`` samples, so memory stays
flat for hours at 1 kHz: the closed loop (``Simulation.run``), the
measured gyro / specific force and true biases (``ImuErrorModel.generate_with_bias``),
each filter of ``Scenario.filters`` (registry names, balancin_kf.kinds) through its
compiled kernel (``balancin_kf.batch.estimator_batch``, equal to TiltEstimator.process,
with the node's saturation rule), then running sums after the cut t >= ``cut``.

Metrics per filter, over the samples with a Result (e = estimate - truth, P the
published covariance)::

    RMS      = sqrt(mean e_theta^2)                      [rad]
    NEES     = e^T P^-1 e over the kind's states (Kind.states)
    NIS      = nu^T S^-1 nu on updated samples (Kind.nis_dof)
    in3sigma = fraction with |e_theta| <= 3 sqrt(P_thth)  (and per accelerometer-bias
               axis for a kind that estimates them: accel_bias_in3sigma, y and z)

The true biases are the error model's total additive gyro-x and accelerometer y, z
biases; scale factor, nonlinearity and quantisation are not biases (the bias-aware
filter has the transfer curve in its h, docs/estimation.md sec. 2).
"""

from __future__ import annotations

import dataclasses
import math
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field

import numpy as np

from balancin_common.jit import jit
from balancin_imu.catalog import as_axes, load_profile
from balancin_imu.error_model import ImuErrorModel
from balancin_kf.batch import estimator_batch, prepare
from balancin_kf.estimator import SATURATION_FRACTION, TiltEstimator
from balancin_kf.farrenkopf import steady_sigma
from balancin_kf.kinds import KINDS
from balancin_kf.noise import FilterNoise, filter_noise
from balancin_sim.seesaw import SeesawParams
from balancin_sim.simulation import Simulation

#: the filters a scenario runs by default: every registered kind, in registry order
FILTERS = tuple(KINDS)
#: catalog overrides of a profile whose errors the 2-state filter models exactly
#: (no accelerometer static bias, scale factor, nonlinearity or quantisation)
MATCHED = {
    'accel.static_bias': 0.0,
    'gyro.scale_factor': 0.0,
    'accel.scale_factor': 0.0,
    'gyro.nonlinearity': 0.0,
    'accel.nonlinearity': 0.0,
    'gyro.bits': 0,
    'accel.bits': 0,
}


def random_walk_biases(profile_name: str) -> dict:
    """Overrides replacing every Gauss-Markov bias instability (sigma_b, tau) of the
    profile by the random walk the filters model, of the same short-term PSD
    2 sigma_b^2 / tau: tau = inf, sigma_rw = sigma_b sqrt(2 / tau).  With MATCHED the
    data then follow the filters' process model exactly (docs/estimation.md)."""
    profile = load_profile(profile_name)
    out = {}
    for sensor in ('gyro', 'accel'):
        errors = getattr(profile, sensor)
        sig, tau = as_axes(errors.bias_instability), as_axes(errors.corr_time)
        with np.errstate(divide='ignore'):
            rw = np.where(np.isfinite(tau), sig * np.sqrt(2.0 / tau), sig)
        out[f'{sensor}.bias_instability'] = [float(v) for v in rw]
        out[f'{sensor}.corr_time'] = [math.inf] * 3
    return out


@dataclass(frozen=True)
class Scenario:
    """One offline run (JSON-friendly: plain numbers, strings and dicts).

    duration [s]; rate: IMU / filter rate [Hz] (physics runs at 1 kHz, so a
    divisor of 1000); profile: catalog name; overrides: flat catalog
    overrides (``MATCHED`` for a matched model); seed: IMU error seed (the
    simulator has no randomness unless disturbance_std > 0, seeded the same);
    imu_offset [m]; cut: convergence cut [s]; noise_scale: (sQ, sR) factors on
    (sigma_v^2, sigma_u^2) and sigma_a^2 (the Q/R map); trace_every: keep every
    n-th sample of the error traces (0: none); chunk: samples per chunk.
    """

    duration: float = 120.0
    rate: float = 100.0
    profile: str = '3dm_gx1'
    overrides: dict = field(default_factory=dict)
    seed: int = 0
    imu_offset: float = 0.0
    disturbance_std: float = 0.0
    cut: float = 10.0
    filters: tuple = FILTERS
    noise_scale: tuple = (1.0, 1.0)
    trace_every: int = 0
    chunk: int = 1 << 16

    def __post_init__(self):
        bad = [f for f in self.filters if f not in KINDS]
        if bad:
            raise ValueError(f'filters: unknown {bad}; valid: {", ".join(KINDS)}')

    @classmethod
    def from_dict(cls, d: dict) -> 'Scenario':
        return cls(**{k: tuple(v) if k in ('filters', 'noise_scale') else v for k, v in d.items()})

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


def filter_noise_for(sc: Scenario, profile) -> FilterNoise:
    """FilterNoise of the profile at sc.rate, scaled by sc.noise_scale."""
    n = filter_noise(profile, 1.0 / sc.rate)
    q, r = (math.sqrt(x) for x in sc.noise_scale)
    return dataclasses.replace(
        n, sigma_v=n.sigma_v * q, sigma_u=n.sigma_u * q, sigma_a=n.sigma_a * r
    )


def make_estimator(name: str, noise: FilterNoise) -> TiltEstimator:
    """A fresh TiltEstimator of the registered kind ``name``."""
    return TiltEstimator(kind=name, noise=noise)


@jit
def _sums_kernel(acc, accepted, updated, t, cut, theta, p00, nis, theta_true, nees):
    """One pass over a chunk; acc = [n, sum e^2, max|e|, sum e, sum NEES,
    n within 3 sigma, sum NIS, n NIS, n rejected] is updated in place."""
    for k in range(theta.shape[0]):
        if not accepted[k]:
            acc[8] += 1.0
            continue
        if t[k] < cut:
            continue
        e = theta[k] - theta_true[k]
        acc[0] += 1.0
        acc[1] += e * e
        acc[2] = max(acc[2], abs(e))
        acc[3] += e
        acc[4] += nees[k]
        if e * e <= 9.0 * p00[k]:
            acc[5] += 1.0
        if updated[k]:
            acc[6] += nis[k]
            acc[7] += 1.0


def nees_of(kind: str, r: dict, theta_true, bias_true, accel_true) -> np.ndarray:
    """Per-sample NEES (module docstring); NaN where the sample was rejected.

    r: estimator_batch output; theta_true [rad], bias_true [rad/s] (N,),
    accel_true (N, 2) [m/s^2] (y, z)."""
    e = r['theta'] - theta_true
    dof = KINDS[kind].nees_dof
    if dof == 1:
        return e * e / r['p00']
    if dof == 2:
        out = np.empty(len(e))
        _nees2(e, r['bias'], bias_true, r['p00'], r['p01'], r['p11'], out)
        return out
    err = np.column_stack([e, r['bias'] - bias_true, r['accel_bias'] - accel_true])
    out = np.full(len(e), np.nan)
    _nees_chol(r['P_full'], err, r['accepted'], out)
    return out


@jit
def _nees2(e, bias, bias_true, p00, p01, p11, out):
    """out[k] = [e, eb] P^-1 [e, eb]^T for the 2x2 P = [[p00, p01], [p01, p11]], in
    closed form: (p11 e^2 - 2 p01 e eb + p00 eb^2) / (p00 p11 - p01^2)."""
    for k in range(e.shape[0]):
        eb = bias[k] - bias_true[k]
        out[k] = (p11[k] * e[k] * e[k] - 2.0 * p01[k] * e[k] * eb + p00[k] * eb * eb) / (
            p00[k] * p11[k] - p01[k] * p01[k]
        )


@jit
def _nees_chol(P, err, ok, out):
    """out[k] = err_k^T P_k^-1 err_k = |y|^2 with L y = err_k (P_k = L L^T, Cholesky, row
    by row with the forward substitution) where ok[k]; NaN where P_k is not positive
    definite."""
    n = err.shape[1]
    L = np.empty((n, n))
    y = np.empty(n)
    for k in range(err.shape[0]):
        if not ok[k]:
            continue
        q = 0.0
        for i in range(n):
            for j in range(i + 1):
                acc = P[k, i, j]
                for m in range(j):
                    acc -= L[i, m] * L[j, m]
                if j < i:
                    L[i, j] = acc / L[j, j]
                else:  # NaN when P_k is not positive definite: it propagates to out[k]
                    L[i, i] = math.sqrt(acc) if acc > 0.0 else math.nan
            acc = err[k, i]
            for m in range(i):
                acc -= L[i, m] * y[m]
            y[i] = acc / L[i, i]
            q += y[i] * y[i]
        out[k] = q


def _sums_result(acc, nees_dof: int, nis_dof: int) -> dict:
    n = max(acc[0], 1.0)
    return dict(
        samples=int(acc[0]),
        rms=math.sqrt(acc[1] / n),
        mean_error=acc[3] / n,
        max_abs_error=float(acc[2]),
        nees=acc[4] / n,
        nees_dof=nees_dof,
        in3sigma=acc[5] / n,
        nis=acc[6] / max(acc[7], 1.0),
        nis_dof=nis_dof,
        nis_samples=int(acc[7]),
        rejected=int(acc[8]),
    )


def overlap_mode(overlap) -> str:
    """'serial' or 'thread' for run()'s ``overlap`` (False, True, 'serial', 'thread')."""
    if overlap in (False, None, 'serial'):
        return 'serial'
    if overlap in (True, 'thread'):
        return 'thread'
    raise ValueError(f"overlap must be False, True, 'serial' or 'thread' (got {overlap!r})")


def _drive(produce, consume, account, n_chunks: int, mode: str) -> None:
    """Produce and consume every chunk in order.  'thread': chunk i+1 is simulated
    and corrupted on a second thread while chunk i is filtered.  Each stage still
    runs its chunks in order, so results are unchanged."""
    if mode == 'thread' and n_chunks > 1:
        with ThreadPoolExecutor(max_workers=1) as pool:
            fut = pool.submit(produce, 0)
            for i in range(n_chunks):
                item = account(fut.result())
                if i + 1 < n_chunks:
                    fut = pool.submit(produce, i + 1)
                consume(*item)
    else:
        for i in range(n_chunks):
            consume(*account(produce(i)))


class _Filters:
    """Every filter of a scenario over the chunks: its estimator, running sums
    (``_sums_kernel``), decimated traces and time per stage [s]."""

    def __init__(self, sc: Scenario, noise: FilterNoise, profile, threads: int):
        self.sc = sc
        self.ests = {k: make_estimator(k, noise) for k in sc.filters}
        self.sums = {k: np.zeros(9) for k in sc.filters}
        self.accel = {k: np.zeros(3) for k in sc.filters if KINDS[k].accel_bias}
        self.arange = as_axes(profile.accel.range) * SATURATION_FRACTION
        self.timing = dict(simulator=0.0, imu=0.0, **{k: 0.0 for k in sc.filters}, metrics=0.0)
        self.traces = {'t': [], 'theta': []}
        for k in sc.filters:
            self.traces.update({k: [], k + '_sigma': [], k + '_nees': []})
        self.pool = ThreadPoolExecutor(max_workers=threads) if threads > 1 else None
        self.lock = threading.Lock()

    def consume(self, s, w, f, bg, ba):
        """Filter one chunk (s: simulator fields; w, f: measured gyro, specific force;
        bg, ba: true biases), every filter at once on the pool if there is one."""
        t, th, every = s['t'], s['theta'], self.sc.trace_every
        sat = (np.abs(f[:, 1]) >= self.arange[1]) | (np.abs(f[:, 2]) >= self.arange[2])
        first = next(iter(self.ests.values()))  # same noise and measurement: one prep for all
        prep = prepare(first, t, w[:, 0], f[:, 1], f[:, 2], sat)
        bias_true = np.ascontiguousarray(bg[:, 0])
        jobs = [(k, prep, th, bias_true, ba) for k in self.ests]
        if self.pool is None:
            for job in jobs:
                self._filter(*job)
        else:  # each filter still runs its chunks in order
            for fut in [self.pool.submit(self._filter, *job) for job in jobs]:
                fut.result()
        if every:
            self.traces['t'].append(t[::every])
            self.traces['theta'].append(th[::every])

    def _filter(self, k, prep, th, bias_true, ba):
        """One filter over one chunk, and its running sums."""
        c0 = time.perf_counter()
        est = self.ests[k]
        r = estimator_batch(est, prep=prep)
        c1 = time.perf_counter()
        nees = nees_of(est.kind, r, th, bias_true, ba[:, 1:3])
        _sums_kernel(
            self.sums[k], r['accepted'], r['updated'], prep[0], self.sc.cut, r['theta'],
            r['p00'], r['nis'], th, nees,
        )  # fmt: skip
        if k in self.accel:
            self._accel_sums(k, r, prep[0], ba[:, 1:3])
        if every := self.sc.trace_every:
            self.traces[k].append(r['theta'][::every] - th[::every])
            self.traces[k + '_sigma'].append(np.sqrt(r['p00'][::every]))
            self.traces[k + '_nees'].append(nees[::every])
        with self.lock:
            self.timing[k] += c1 - c0
            self.timing['metrics'] += time.perf_counter() - c1

    def _accel_sums(self, k, r, t, truth):
        """Count the samples after the cut and those whose accelerometer-bias error
        (truth (N, 2), y and z) lies within +-3 sigma of the published P, per axis."""
        keep = r['accepted'] & (t >= self.sc.cut)
        e = (r['accel_bias'] - truth)[keep]
        var = np.einsum('kii->ki', r['P_full'][keep][:, 2:, 2:])
        self.accel[k] += [len(e), *np.sum(e * e <= 9.0 * var, axis=0)]

    def result(self) -> dict:
        """Metrics and counters per filter (and the accelerometer-bias in3sigma, y
        and z, of a kind that estimates them)."""
        out = {
            k: _sums_result(self.sums[k], KINDS[k].nees_dof, KINDS[k].nis_dof)
            | {'counters': dict(est.counters), 'kind': est.kind}
            for k, est in self.ests.items()
        }
        for k, (n, y, z) in self.accel.items():
            out[k]['accel_bias_in3sigma'] = [y / max(n, 1.0), z / max(n, 1.0)]
        return out


def run(sc: Scenario, overlap: bool = False, threads: int = 1) -> dict:
    """Run the pipeline; returns metrics per filter, timings per stage [s], counters,
    the Farrenkopf bound and (if trace_every) decimated traces.

    ``overlap``: produce the next chunk on a second thread (True or 'thread');
    ``threads`` > 1: run the filters of a chunk on that many threads.  All give the
    same results bit for bit (each filter and each stage keeps its chunk order).
    """
    mode = overlap_mode(overlap)
    profile = load_profile(sc.profile, sc.overrides or None)
    params = SeesawParams(disturbance_std=sc.disturbance_std, disturbance_seed=sc.seed)
    sim = Simulation(params=params, output_rate=sc.rate, imu_offset=sc.imu_offset)
    imu = ImuErrorModel(profile, 1.0 / sc.rate, seed=sc.seed)
    noise = filter_noise_for(sc, profile)
    filters = _Filters(sc, noise, profile, threads)
    n_total = int(round(sc.duration * sc.rate))
    sizes = [min(sc.chunk, n_total - d) for d in range(0, n_total, sc.chunk)]
    fields = ('t', 'theta', 'imu_gyro', 'imu_specific_force')

    def produce(i):
        """Chunk i of simulator + IMU (only ever called in chunk order)."""
        c0 = time.perf_counter()
        s = sim.run(sizes[i] / sc.rate, include_initial=(i == 0), fields=fields)
        c1 = time.perf_counter()
        w, f, bg, ba = imu.generate_with_bias(s['imu_gyro'], s['imu_specific_force'])
        return s, w, f, bg, ba, c1 - c0, time.perf_counter() - c1

    def account(item):
        filters.timing['simulator'] += item[5]
        filters.timing['imu'] += item[6]
        return item[:5]

    try:
        _drive(produce, filters.consume, account, len(sizes), mode)
    finally:
        if filters.pool is not None:
            filters.pool.shutdown()
    out = dict(scenario=sc.to_dict(), samples=n_total + 1, timing=filters.timing)
    out.update(farrenkopf_sigma=steady_sigma(noise, noise.dt), filters=filters.result())
    if sc.trace_every:
        out['traces'] = {k: np.concatenate(v) for k, v in filters.traces.items()}
    return out


def main(argv=None) -> int:
    """``python -m balancin_analysis.pipeline [--duration S] [--rate HZ] ...``: one
    run, its metrics and the time of each stage."""
    import argparse
    import json

    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--duration', type=float, default=3600.0)
    ap.add_argument('--rate', type=float, default=1000.0)
    ap.add_argument('--profile', default='3dm_gx1')
    ap.add_argument('--seed', type=int, default=0)
    ap.add_argument('--matched', action='store_true', help='profile overrides MATCHED')
    ap.add_argument(
        '--overlap',
        nargs='?',
        const='thread',
        choices=('serial', 'thread'),
        default='serial',
        help='produce the next chunk on a second thread',
    )
    a = ap.parse_args(argv)
    sc = Scenario(
        a.duration, a.rate, a.profile, overrides=MATCHED if a.matched else {}, seed=a.seed
    )
    run(Scenario(duration=1.0, rate=a.rate))  # compile / warm up
    t0 = time.perf_counter()
    res = run(sc, overlap=a.overlap)
    res['timing']['total'] = time.perf_counter() - t0
    print(json.dumps(res, indent=1))
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
