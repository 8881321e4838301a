"""Offline pipeline, no ROS: simulator -> IMU error model -> every filter, batched.

One run (``run(Scenario)``) processes the data in chunks of ``chunk`` samples
so memory stays flat for hours of data at 1 kHz:

1. ``balancin_sim.batch.run_batch``: the closed loop (equal to Simulation.run);
2. ``ImuErrorModel.generate_with_bias``: measured gyro / specific force and
   the true additive biases (equal to the streaming ``step``);
3. ``balancin_kf.batch.estimator_batch`` for each filter (equal to
   TiltEstimator.process), with the Kalman node's saturation rule;
4. running sums of the metrics below, after the convergence cut t >= ``cut``.

Filters (``Scenario.filters``): names of the filter registry
(balancin_kf.kinds).  Each runs its compiled kernel on regular samples
(balancin_kf.batch), or the streaming estimator where it has none.

Metrics per filter (e = theta_hat - theta_true [rad], P the published
covariance; samples where the estimator returned a Result)::

    RMS      = sqrt(mean e^2)
    NEES     = e^T P^-1 e over the kind's estimated states (Kind.states:
               [theta, b], [theta, b, b_ay, b_az] for bias_kalman, theta alone
               for complementary, whose bias is a constant it does not estimate)
    NIS      = nu^T S^-1 nu on updated samples (Kind.nis_dof)
    in3sigma = fraction with |e_theta| <= 3 sqrt(P_thth)

b_true and b_a,true are the error model's total additive gyro-x and
accelerometer y, z biases (static + instability + random walk); scale
factor, nonlinearity and quantisation are errors the filters do not model,
and the NEES shows them.
"""

from __future__ import annotations

import dataclasses
import math
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field

import numpy as np

from balancin_bringup import chunk_process
from balancin_common.constants import STANDARD_GRAVITY
from balancin_common.jit import jit
from balancin_imu.catalog import as_axes, load_profile
from balancin_imu.error_model import ImuErrorModel
from balancin_kf.batch import estimator_batch, prepare
from balancin_kf.estimator import SATURATION_FRACTION, TiltEstimator
from balancin_kf.farrenkopf import steady_state
from balancin_kf.kinds import KINDS
from balancin_kf.noise import FilterNoise, filter_noise
from balancin_sim.batch import run_batch
from balancin_sim.seesaw import SeesawParams
from balancin_sim.simulation import Simulation

#: the filters a scenario runs by default: every registered kind, in registry order (a
#: kind with run_span runs compiled, any other through the streaming estimator)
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
    """Overrides replacing every Gauss-Markov bias instability (sigma_b, tau) of
    the profile by the random walk the filters model: tau = inf with the same
    short-term PSD 2 sigma_b^2 / tau (noise.py), sigma_rw = sigma_b sqrt(2 / tau).

    With MATCHED this makes the data follow the filters' process model exactly
    (docs/estimation.md, "Matched model"): the GM's mean reversion over the
    filters' bias memory (~50 s against tau = 100 s on the 3DM-GX1) is the one
    difference left by MATCHED alone.
    """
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
        d = dict(d)
        for k in ('filters', 'noise_scale'):
            if k in d:
                d[k] = tuple(d[k])
        return cls(**d)

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


def filter_noise_for(sc: Scenario, profile) -> FilterNoise:
    """FilterNoise of the profile at sc.rate, scaled by sc.noise_scale."""
    base = filter_noise(profile, 1.0 / sc.rate)
    sq, sr = sc.noise_scale
    return dataclasses.replace(
        base,
        sigma_v=base.sigma_v * math.sqrt(sq),
        sigma_u=base.sigma_u * math.sqrt(sq),
        sigma_a=base.sigma_a * math.sqrt(sr),
    )


def make_estimator(name: str, noise: FilterNoise) -> TiltEstimator:
    """A fresh TiltEstimator of the registered kind ``name``."""
    return TiltEstimator(kind=name, noise=noise)


def farrenkopf_sigma(noise: FilterNoise, g: float = STANDARD_GRAVITY) -> float:
    """Steady-state sqrt(P+_thth) [rad] at the level tilt std sigma_a / g."""
    return math.sqrt(
        steady_state(noise.sigma_v, noise.sigma_u, noise.sigma_a / g, noise.dt).P_plus[0, 0]
    )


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
    """out[k] = err_k^T P_k^-1 err_k = |L_k^-1 err_k|^2 (P_k = L_k L_k^T, Cholesky)
    where ok[k]; NaN where P_k is not positive definite."""
    n = err.shape[1]
    L = np.empty((n, n))
    y = np.empty(n)
    for k in range(err.shape[0]):
        if not ok[k]:
            continue
        good = True
        for i in range(n):
            for j in range(i + 1):
                acc = P[k, i, j]
                for m in range(j):
                    acc -= L[i, m] * L[j, m]
                if i == j:
                    if not acc > 0.0:
                        good = False
                        break
                    L[i, i] = math.sqrt(acc)
                else:
                    L[i, j] = acc / L[j, j]
            if not good:
                break
        if not good:
            out[k] = math.nan
            continue
        q = 0.0
        for i in range(n):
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
    """'serial', 'thread' or 'process' for run()'s ``overlap`` (False, True, 'thread',
    'process'); 'process' falls back to 'thread' where no child can be forked."""
    if overlap in (False, None, 'serial'):
        return 'serial'
    if overlap in (True, 'thread'):
        return 'thread'
    if overlap == 'process':
        return 'process' if chunk_process.available() else 'thread'
    raise ValueError(f"overlap must be False, True, 'thread' or 'process' (got {overlap!r})")


def _drive(produce, consume, account, n_chunks: int, mode: str, chunk: int) -> None:
    """Produce and consume every chunk in order.  'thread': chunk i+1 is simulated
    and corrupted on a second thread while chunk i is filtered; 'process': in a
    forked child (chunk_process), so the two share no GIL.  Each stage still runs
    its chunks in order, so results are unchanged."""
    if mode == 'process' and n_chunks > 1:
        for item in chunk_process.produced(produce, n_chunks, chunk):
            consume(*account(item))
    elif mode == 'thread' and n_chunks > 1:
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


def run(sc: Scenario, overlap: bool = False, threads: int = 1) -> dict:
    """Run the pipeline; returns metrics per filter, timings per stage [s],
    counters, the Farrenkopf bound and (if trace_every) decimated traces.

    ``overlap``: produce the next chunk on a second thread (True or 'thread') or in
    a child process ('process'); ``threads`` > 1: run the filters of a chunk on
    that many threads.  All give the same results bit for bit (each filter and
    each stage keeps its chunk order).
    """
    mode = overlap_mode(overlap)
    profile = load_profile(sc.profile, sc.overrides or None)
    params = SeesawParams(disturbance_std=sc.disturbance_std, disturbance_seed=sc.seed)
    sim = Simulation(params=params, output_rate=sc.rate, imu_offset=sc.imu_offset)
    dt = 1.0 / sc.rate
    imu = ImuErrorModel(profile, dt, seed=sc.seed)
    noise = filter_noise_for(sc, profile)
    ests = {k: make_estimator(k, noise) for k in sc.filters}
    sums = {k: np.zeros(9) for k in sc.filters}
    arange = as_axes(profile.accel.range) * SATURATION_FRACTION
    timing = dict(simulator=0.0, imu=0.0, **{k: 0.0 for k in sc.filters}, metrics=0.0)
    traces = {'t': [], 'theta': []}
    for k in sc.filters:
        traces.update({k: [], k + '_sigma': [], k + '_nees': []})
    n_total = int(round(sc.duration * sc.rate))
    sizes = [min(sc.chunk, n_total - d) for d in range(0, n_total, sc.chunk)]

    def produce(i):
        """Chunk i of simulator + IMU (only ever called in chunk order)."""
        c0 = time.perf_counter()
        s = run_batch(
            sim,
            sizes[i] / sc.rate,
            include_initial=(i == 0),
            fields=('t', 'theta', 'imu_gyro', 'imu_specific_force'),
        )
        c1 = time.perf_counter()
        w, f, bg, ba = imu.generate_with_bias(s['imu_gyro'], s['imu_specific_force'])
        return s, w, f, bg, ba, c1 - c0, time.perf_counter() - c1

    def filter_one(k, est, prep, th, bias_true, ba):
        """One filter over one chunk, and its running sums."""
        c3 = time.perf_counter()
        r = estimator_batch(est, prep=prep)
        c4 = time.perf_counter()
        nees = nees_of(est.kind, r, th, bias_true, ba[:, 1:3])
        _sums_kernel(
            sums[k], r['accepted'], r['updated'], prep[0], sc.cut, r['theta'], r['p00'],
            r['nis'], th, nees,
        )  # fmt: skip
        if sc.trace_every:
            sl = slice(0, None, sc.trace_every)
            traces[k].append(r['theta'][sl] - th[sl])
            traces[k + '_sigma'].append(np.sqrt(r['p00'][sl]))
            traces[k + '_nees'].append(nees[sl])
        with timing_lock:
            timing[k] += c4 - c3
            timing['metrics'] += time.perf_counter() - c4

    def consume(s, w, f, bg, ba):
        t, th = s['t'], s['theta']
        sat = (np.abs(f[:, 1]) >= arange[1]) | (np.abs(f[:, 2]) >= arange[2])
        first = next(iter(ests.values()))  # same noise and measurement: one prep for all
        prep = prepare(first, t, w[:, 0], f[:, 1], f[:, 2], sat)
        bias_true = np.ascontiguousarray(bg[:, 0])
        jobs = [(k, est, prep, th, bias_true, ba) for k, est in ests.items()]
        if filter_pool is None:
            for job in jobs:
                filter_one(*job)
        else:  # every filter of this chunk at once; each keeps its chunk order
            for fut in [filter_pool.submit(filter_one, *job) for job in jobs]:
                fut.result()
        if sc.trace_every:
            traces['t'].append(t[:: sc.trace_every])
            traces['theta'].append(th[:: sc.trace_every])

    def account(item):
        timing['simulator'] += item[5]
        timing['imu'] += item[6]
        return item[:5]

    filter_pool = ThreadPoolExecutor(max_workers=threads) if threads > 1 else None
    timing_lock = threading.Lock()
    try:
        _drive(produce, consume, account, len(sizes), mode, sc.chunk)
    finally:
        if filter_pool is not None:
            filter_pool.shutdown()
    out = dict(
        scenario=sc.to_dict(),
        samples=n_total + 1,
        timing=timing,
        farrenkopf_sigma=farrenkopf_sigma(noise),
        filters={
            k: _sums_result(sums[k], KINDS[k].nees_dof, KINDS[k].nis_dof)
            | {'counters': dict(ests[k].counters), 'kind': ests[k].kind}
            for k in sc.filters
        },
    )
    if sc.trace_every:
        out['traces'] = {k: np.concatenate(v) for k, v in traces.items()}
    return out


def main(argv=None) -> int:
    """``python -m balancin_bringup.pipeline [--duration S] [--rate HZ] ...``: one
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
        choices=('serial', 'thread', 'process'),
        default='serial',
        help='simulate/corrupt the next chunk on a second thread (--overlap, as before, or '
        '--overlap thread) or in a child process (--overlap process)',
    )
    a = ap.parse_args(argv)
    sc = Scenario(
        duration=a.duration,
        rate=a.rate,
        profile=a.profile,
        seed=a.seed,
        overrides=MATCHED if a.matched else {},
    )
    run(Scenario(duration=1.0, rate=a.rate))  # compile / warm up
    t0 = time.perf_counter()
    res = run(sc, overlap=a.overlap)
    res['timing']['total'] = time.perf_counter() - t0
    print(json.dumps(res, indent=1))
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
