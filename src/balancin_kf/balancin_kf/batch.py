"""The batch (whole-array) path of TiltEstimator: the same filter code, looped in
compiled code.

``estimator_batch(est, ...)`` is TiltEstimator.process over whole arrays.
Every filter kind owns its arithmetic once, as compiled predict / correct
steps on its state arrays: the streaming class calls them for one sample, and
its optional ``run_span`` (protocol.TiltFilter) loops over them in compiled
code for a run of *regular* samples.  This module keeps only what is generic:
the tilt measurement of every sample (``prepare``, tilt.measure_kernel), the
split into regular runs and the time line and counters of the estimator.
Every irregular sample (non-finite, duplicate/backward stamp, gap,
saturated, free fall, the first sample, the one after a rejected one) goes
through ``est.process`` itself, so the validation logic is the streaming
one.  A kind without ``run_span``, the lever-arm removal (imu_offset != 0)
and a run without numba (BALANCIN_NO_JIT=1: the loops would be Python) take
the streaming path for every sample, with the same results.
"""

from __future__ import annotations

import math

import numpy as np

from balancin_common.jit import HAVE_JIT, jit

from .tilt import MIN_NORM, measure_kernel

FIELDS = ('theta', 'omega', 'bias', 'p00', 'p01', 'p11', 'innovation', 'S', 'nis')


@jit
def _prep(t, u, fy, fz, sat, asin, sigma_a, g, min_norm, max_gap, o_z, o_R, o_clip, o_cand):
    """The tilt of every sample (tilt.measure_kernel) and the regularity test of
    ``estimator_batch``: o_cand = finite here and before, not saturated, usable
    tilt (not LOW_NORM or non-finite), finite R > 0 and 0 < dt <= max_gap."""
    prev_finite = False
    for k in range(t.shape[0]):
        fin = (
            math.isfinite(t[k])
            and math.isfinite(u[k])
            and math.isfinite(fy[k])
            and math.isfinite(fz[k])
        )
        th, r, flags = measure_kernel(asin, fy[k], fz[k], sigma_a, g, min_norm, 0.05)
        o_z[k], o_R[k], o_clip[k] = th, r, (flags & 2) != 0  # TiltFlag.CLIPPED
        ok = fin and not sat[k] and (flags & 4) == 0 and math.isfinite(r) and r > 0.0  # LOW_NORM
        if ok and k > 0 and prev_finite:
            h = t[k] - t[k - 1]
            o_cand[k] = h > 0.0 and h <= max_gap
        else:
            o_cand[k] = False
        prev_finite = fin


def prepare(est, stamps, gyro_x, f_y, f_z, saturated=None):
    """Inputs of ``estimator_batch`` for ``est``'s configuration: (t, u, f_y,
    f_z, saturated, theta_M, R, clipped, regular).  Compute once, pass as
    ``prep`` to several estimators of the same configuration."""
    t, u, fy, fz = (np.ascontiguousarray(a, dtype=float) for a in (stamps, gyro_x, f_y, f_z))
    N = len(t)
    sat = np.zeros(N, dtype=bool) if saturated is None else np.ascontiguousarray(saturated, bool)
    zm, Rm = np.empty(N), np.empty(N)
    clip, cand = np.empty(N, dtype=bool), np.empty(N, dtype=bool)
    sensor = (est.measurement == 'asin', float(est.noise.sigma_a), float(est.g), MIN_NORM)
    _prep(t, u, fy, fz, sat, *sensor, float(est.max_gap), zm, Rm, clip, cand)
    return t, u, fy, fz, sat, zm, Rm, clip, cand


def estimator_batch(
    est, stamps=None, gyro_x=None, f_y=None, f_z=None, saturated=None, prep=None
) -> dict:
    """TiltEstimator.process over whole arrays; ``est`` is a fresh TiltEstimator
    (its configuration is used and its state/counters are advanced; calling it
    again on the next chunk continues the stream).

    Returns arrays (N,) of FIELDS plus ``accepted`` (a Result was returned),
    ``updated``; rejected samples hold NaN.  For "bias_kalman" also
    ``accel_bias`` (N, 2) [m/s^2] and ``P_full`` (N, 4, 4); its innovation
    and S are vectors, so those two fields hold NaN and ``nis`` has 2 dof.  est.counters end as after the
    streaming run.  A sample is *regular* when it and its predecessor are
    finite, its predecessor was accepted and updated, 0 < dt <= max_gap, it is
    not saturated and its tilt is usable; maximal runs of regular samples go
    through the batch kernels, every other sample through ``est.process``.
    """
    if prep is None:
        prep = prepare(est, stamps, gyro_x, f_y, f_z, saturated)
    t, u, fy, fz, sat, zm, Rm, clip, cand = prep
    N = len(t)
    breaks = np.flatnonzero(~cand)  # the samples that end a regular run
    out = {k: np.empty(N) for k in FIELDS}  # every sample is written below
    if est.spec.accel_bias:
        n = est.spec.nees_dof
        out['accel_bias'] = np.full((N, 2), math.nan)
        out['P_full'] = np.full((N, n, n), math.nan)
    accepted = np.zeros(N, dtype=bool)
    updated = np.zeros(N, dtype=bool)
    # lever-arm removal (R from the estimated rate) runs the streaming path, and so
    # do a filter without a span and every kind without numba (module docstring)
    if est.imu_offset != 0.0 or not HAVE_JIT or not hasattr(est.filter, 'run_span'):
        cand = np.zeros_like(cand)  # no regular run: every sample goes through est.process
    k = 0
    while k < N:
        f = est.filter
        last_ok = (
            k > 0
            and accepted[k - 1]
            and updated[k - 1]
            and f.initialized
            and est.last_stamp == t[k - 1]
        )
        if cand[k] and last_ok:
            j = np.searchsorted(breaks, k + 1)
            e = int(breaks[j]) if j < len(breaks) else N
            done = _batch_span(est, k, e, t, u, fy, fz, zm, Rm, clip, out)
            accepted[k : k + done] = True
            updated[k : k + done] = True
            k += done
            if k < e:  # the sample failed (P not SPD): the streaming path decides (reset)
                _stream_one(est, k, t, u, fy, fz, sat, out, accepted, updated)
                k += 1
            continue
        _stream_one(est, k, t, u, fy, fz, sat, out, accepted, updated)
        k += 1
    out['accepted'] = accepted
    out['updated'] = updated
    return out


def _stream_one(est, k, t, u, fy, fz, sat, out, accepted, updated):
    """The streaming path for sample k (est keeps its state between calls)."""
    r = est.process(t[k], u[k], fy[k], fz[k], bool(sat[k]))
    if not hasattr(r, 'theta'):
        for name in FIELDS:
            out[name][k] = math.nan
        return
    accepted[k] = True
    updated[k] = r.updated
    nu, S = (r.innovation, r.S) if r.nis_dof == 1 else (math.nan, math.nan)
    vals = (r.theta, r.omega, r.bias, r.P[0, 0], r.P[0, 1], r.P[1, 1], nu, S, r.nis)
    for name, v in zip(FIELDS, vals):
        out[name][k] = v
    if r.accel_bias is not None:
        out['accel_bias'][k] = r.accel_bias
        out['P_full'][k] = r.P


def _batch_span(est, s, e, t, u, fy, fz, zm, Rm, clip, out) -> int:
    """Samples s..e-1 (all regular) through the filter's ``run_span``, written
    straight into ``out``; returns how many were done and leaves est (filter
    state, last stamp, counters) as streaming would."""
    sl = slice(s, e)
    dt = t[s:e] - t[s - 1 : e - 1]  # the streaming dt: stamp differences
    done = est.filter.run_span(u[sl], fy[sl], fz[sl], zm[sl], Rm[sl], dt,
                               {k: v[sl] for k, v in out.items()})  # fmt: skip
    if done == 0:
        return 0
    d = slice(s, s + done)
    np.subtract(u[d], out['bias'][d], out=out['omega'][d])
    if est.spec.nis_dof != 1:  # vector innovations: not in these fields
        out['innovation'][d] = out['S'][d] = math.nan
    _count(est, t, s, done, clip)
    return done


def _count(est, t, s, done, clip) -> None:
    """Last stamp and counters after samples s .. s + done - 1, as streaming leaves them."""
    est.last_stamp = float(t[s + done - 1])
    est.counters['accepted'] += done
    est.counters['updates'] += done
    est.counters['clipped'] += int(np.count_nonzero(clip[s : s + done]))
