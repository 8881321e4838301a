"""Batch (whole-array) paths of the tilt filters, equal to the streaming ones.

Why a batch path exists
-----------------------
A linear Kalman filter's covariance recursion never reads the state::

    P-_k = F P+_{k-1} F^T + Q          S_k = H P-_k H^T + R_k
    K_k  = P-_k H^T / S_k              P+_k = (I - K_k H) P-_k (I - K_k H)^T + K_k R_k K_k^T

so the gains K_k are known before the data are filtered whenever R_k is.
The state recursion is then linear time-varying::

    x_k = A_k x_{k-1} + B_k u_k + K_k z_k,   A_k = (I - K_k H) F,  B_k = (I - K_k H) G

With constant dt and constant R the gain converges (Farrenkopf) and, after a
transient of m steps, A_k = A, B_k = B, K_k = K are constant: a fixed linear
filter.  Diagonalising A = V diag(lambda) V^-1 turns it into n first-order
recursions y_k = lambda y_{k-1} + (V^-1 v)_k, each one ``scipy.signal.lfilter``
call (``lti_states``).

Three levels, from the general to the tilt estimator:

* ``gain_sequence(filt, dt, R, ...)``: the exact gains of ANY filter object
  with the TiltKalmanFilter interface (``initialize(x0, b0, P0)``,
  ``predict(u, dt)``, ``update(z, R) -> (nu, S)``, ``P``), obtained from the
  object's own covariance code run on zero data (x = 0, u = 0, z = 1 gives
  x+ = K), stopped when K has converged.  ``linear_batch`` then runs the
  transient with those gains and the rest as the steady LTI system.  A filter
  whose gains change (a consider option, other Q) needs no code here.
* ``kalman_batch``: TiltKalmanFilter on arrays (u, z, R): constant R takes the
  gain-sequence + lfilter path; an R array (data-dependent gains) takes the
  compiled exact recursion ``_kf_span``.
* ``estimator_batch``: TiltEstimator.process on whole arrays.  The
  accelerometer R_k = sigma_a^2 / |f_k|^2 of the estimator depends on the
  measured specific force, so its gains are data-dependent (not on the state):
  regular spans run ``_kf_span`` (or, for the complementary filter, whose gain
  a = tau/(tau + dt) IS data-independent, one lfilter), and every irregular
  sample (non-finite, duplicate/backward stamp, gap, saturated, free fall, the
  first sample) goes through a real TiltEstimator for that sample, so the
  validation logic is the streaming one.

``_kf_span`` and ``_cf_span`` are compiled with numba when it is importable
(set BALANCIN_NO_JIT=1 to force plain Python: same source, same results to
rounding); without numba they run as Python loops (about 1 us/sample).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.signal import lfilter

from balancin_common.constants import STANDARD_GRAVITY
from balancin_common.jit import HAVE_JIT, jit

from .bias_kalman import BiasAwareTiltFilter
from .bias_kalman_batch import bias_span
from .complementary import ComplementaryFilter
from .consider import ConsiderTiltFilter
from .consider_batch import consider_span
from .kalman import TiltKalmanFilter, input_matrix, transition


# ---------------------------------------------------------------- generic
@dataclass(frozen=True)
class GainSequence:
    """Exact gains of a data-independent filter.

    K: (m, n) transient gains; P: (m, n, n) updated covariances; S: (m,)
    innovation variances; K_ss, P_ss, S_ss: the values every later step uses
    (converged: max |K_k - K_ss| / |K_ss| <= rtol for ``hold`` steps).
    """

    K: np.ndarray
    P: np.ndarray
    S: np.ndarray
    K_ss: np.ndarray
    P_ss: np.ndarray
    S_ss: float


def gain_sequence(
    filt, dt: float, R: float, P0, max_steps: int, rtol: float = 4e-16, hold: int = 16
) -> GainSequence:
    """Gains of ``filt`` (TiltKalmanFilter interface) from P0 at constant dt, R.

    Runs ``filt``'s own predict/update on zero data: with x = 0, u = 0 and
    z = 1 the updated state is x+ = K (x- = F 0 + G 0 = 0, x+ = 0 + K (1 - 0)).
    Stops after ``max_steps`` or once K has stayed within ``rtol`` of itself
    for ``hold`` steps (then every later gain equals K_ss to that tolerance).
    """
    Ks, Ps, Ss = [], [], []
    P = np.array(P0, dtype=float)
    still = 0
    for _ in range(int(max_steps)):
        filt.initialize(0.0, 0.0, P)
        filt.predict(0.0, dt)
        _, S = filt.update(1.0, R)
        K = filt.x
        P = filt.P
        if Ks and np.max(np.abs(K - Ks[-1])) <= rtol * np.max(np.abs(K)):
            still += 1
        else:
            still = 0
        Ks.append(K)
        Ps.append(P)
        Ss.append(S)
        if still >= hold:
            break
    K, P, S = np.array(Ks), np.array(Ps), np.array(Ss)
    return GainSequence(K=K, P=P, S=S, K_ss=K[-1], P_ss=P[-1], S_ss=float(S[-1]))


def lti_states(A: np.ndarray, v: np.ndarray, x_start: np.ndarray) -> np.ndarray:
    """x_k = A x_{k-1} + v_k for k = 0..N-1, x_{-1} = x_start; v: (N, n) -> (N, n).

    Modal form: A = V diag(lam) V^-1, y = V^-1 x, y_k = lam y_{k-1} + w_k with
    w = V^-1 v, one first-order lfilter per mode (complex for a complex pair,
    real arithmetic when every eigenvalue is real, the tilt filter's case).
    """
    lam, V = np.linalg.eig(A)
    if np.all(np.isreal(lam)):
        lam, V = lam.real, V.real
    Vinv = np.linalg.inv(V)
    n = len(lam)
    y0 = Vinv @ x_start
    # (N, n) @ (n, n) column by column: no BLAS threads for a 2 x 2 product
    y = [_combine(Vinv[i], v) for i in range(n)]
    y = [lfilter([1.0], [1.0, -lam[i]], y[i], zi=[lam[i] * y0[i]])[0] for i in range(n)]
    x = np.empty(v.shape, dtype=np.result_type(V, v))
    for i in range(n):
        x[:, i] = _combine(V[i], y, columns=False)
    return x.real if np.iscomplexobj(x) and np.isrealobj(A) else x


def _combine(coef, cols, columns=True):
    """sum_j coef[j] * cols[:, j] (columns) or sum_j coef[j] * cols[j] (list)."""
    out = coef[0] * (cols[:, 0] if columns else cols[0])
    for j in range(1, len(coef)):
        out = out + coef[j] * (cols[:, j] if columns else cols[j])
    return out


def linear_batch(F, G, H, gains: GainSequence, x_start, u, z):
    """States x_k of x_k = (I - K_k H)(F x_{k-1} + G u_k) + K_k z_k.

    F (n, n), G (n,), H (n,); u, z: (N,); gains from ``gain_sequence``
    (transient K_0..K_{m-1}, then K_ss).  Returns x (N, n) and the prior
    innovations nu_k = z_k - H (F x_{k-1} + G u_k).
    """
    F, G, H = (np.asarray(a, dtype=float) for a in (F, G, H))
    u, z = np.asarray(u, dtype=float), np.asarray(z, dtype=float)
    n, N = F.shape[0], len(u)
    x = np.empty((N, n))
    m = min(len(gains.K), N)
    xk = np.array(x_start, dtype=float)
    nu = np.empty(N)
    if m:  # transient: exact time-varying gains
        _ltv_span(F, G, H, np.ascontiguousarray(gains.K[:m]), xk, u, z, x, nu)
        xk = x[m - 1].copy()
    if N > m:  # steady state: one fixed linear filter
        K = gains.K_ss
        IKH = np.eye(n) - np.outer(K, H)
        A, B = IKH @ F, IKH @ G
        v = np.empty((N - m, n))
        for i in range(n):
            v[:, i] = B[i] * u[m:] + K[i] * z[m:]
        x[m:] = lti_states(A, v, xk)
        prev = x[m - 1 : N - 1]
        hx = np.zeros(N - m)
        for i in range(n):  # H (F x_{k-1} + G u_k), column by column
            if H[i] == 0.0:
                continue
            xm = G[i] * u[m:]
            for j in range(n):
                if F[i, j] != 0.0:
                    xm += F[i, j] * prev[:, j]
            hx += H[i] * xm
        nu[m:] = z[m:] - hx
    return x, nu


@jit
def _ltv_span(F, G, H, K, x, u, z, o_x, o_nu):
    """x- = F x + G u_k;  nu = z_k - H x-;  x = x- + K_k nu, for k < len(K)
    (x is updated in place; o_x[k], o_nu[k] written)."""
    n = x.shape[0]
    xm = np.empty(n)
    for k in range(K.shape[0]):
        hx = 0.0
        for i in range(n):
            acc = G[i] * u[k]
            for j in range(n):
                acc += F[i, j] * x[j]
            xm[i] = acc
            hx += H[i] * acc
        nu = z[k] - hx
        for i in range(n):
            x[i] = xm[i] + K[k, i] * nu
            o_x[k, i] = x[i]
        o_nu[k] = nu


# ------------------------------------------------ the 2-state tilt filter
@jit
def _kf_span(
    theta,
    b,
    p00,
    p01,
    p11,
    u,
    z,
    R,
    dt,
    qv,
    qu,
    exact_q,
    mid,
    o_theta,
    o_b,
    o_p00,
    o_p01,
    o_p11,
    o_nu,
    o_S,
):
    """TiltKalmanFilter.predict(u_k, dt_k) + update(z_k, R_k) for every k,
    same scalar expansion as kalman.py (so the same results to rounding).
    ``mid`` = 0.5 moves the interval-mean tilt to the stamp (tilt.midpoint_to_stamp:
    z + (u - b) dt / 2), 0 leaves it.  Returns the number of steps done (stops
    early if P stops being SPD)."""
    n = u.shape[0]
    for k in range(n):
        h = dt[k]
        theta += h * (u[k] - b)
        if exact_q:
            q00 = qv * h + qu * h * h * h / 3.0
            q01 = -0.5 * qu * h * h
        else:
            q00 = qv * h
            q01 = 0.0
        q11 = qu * h
        a00 = p00 - 2.0 * h * p01 + h * h * p11 + q00
        a01 = p01 - h * p11 + q01
        a11 = p11 + q11
        r = R[k]
        nu = z[k] + mid * h * (u[k] - b) - theta
        S = a00 + r
        k0 = a00 / S
        k1 = a01 / S
        theta += k0 * nu
        b += k1 * nu
        a = 1.0 - k0
        p00 = a * a * a00 + r * k0 * k0
        p01 = a * (a01 - k1 * a00) + r * k0 * k1
        p11 = a11 - 2.0 * k1 * a01 + k1 * k1 * a00 + r * k1 * k1
        if not (p00 > 0.0 and p00 * p11 - p01 * p01 > 0.0):
            return k
        o_theta[k] = theta
        o_b[k] = b
        o_p00[k] = p00
        o_p01[k] = p01
        o_p11[k] = p11
        o_nu[k] = nu
        o_S[k] = S
    return n


@jit
def _kf_gains(
    p00, p01, p11, r, h, qv, qu, exact_q, rtol, hold, o_k0, o_k1, o_p00, o_p01, o_p11, o_S
):
    """Covariance recursion of _kf_span alone at constant dt = h and R = r,
    until K has stayed within rtol (relative) for ``hold`` steps or the output
    arrays are full.  Returns the number of steps m written."""
    if exact_q:
        q00 = qv * h + qu * h * h * h / 3.0
        q01 = -0.5 * qu * h * h
    else:
        q00 = qv * h
        q01 = 0.0
    q11 = qu * h
    still = 0
    pk0 = 0.0
    pk1 = 0.0
    for k in range(o_k0.shape[0]):
        a00 = p00 - 2.0 * h * p01 + h * h * p11 + q00
        a01 = p01 - h * p11 + q01
        a11 = p11 + q11
        S = a00 + r
        k0 = a00 / S
        k1 = a01 / S
        a = 1.0 - k0
        p00 = a * a * a00 + r * k0 * k0
        p01 = a * (a01 - k1 * a00) + r * k0 * k1
        p11 = a11 - 2.0 * k1 * a01 + k1 * k1 * a00 + r * k1 * k1
        o_k0[k] = k0
        o_k1[k] = k1
        o_p00[k] = p00
        o_p01[k] = p01
        o_p11[k] = p11
        o_S[k] = S
        big = max(abs(k0), abs(k1))
        if k > 0 and max(abs(k0 - pk0), abs(k1 - pk1)) <= rtol * big:
            still += 1
            if still >= hold:
                return k + 1
        else:
            still = 0
        pk0 = k0
        pk1 = k1
    return o_k0.shape[0]


def kf_gain_sequence(
    kf: TiltKalmanFilter,
    dt: float,
    R: float,
    P0,
    max_steps: int,
    rtol: float = 4e-16,
    hold: int = 16,
) -> GainSequence:
    """``gain_sequence`` for TiltKalmanFilter itself, compiled (same recursion)."""
    P0 = np.asarray(P0, dtype=float)
    o = tuple(np.empty(int(max_steps)) for _ in range(6))
    m = _kf_gains(
        P0[0, 0],
        0.5 * (P0[0, 1] + P0[1, 0]),
        P0[1, 1],
        float(R),
        float(dt),
        kf.sigma_v**2,
        kf.sigma_u**2,
        kf.q_form == 'exact',
        rtol,
        hold,
        *o,
    )
    k0, k1, p00, p01, p11, S = (a[:m] for a in o)
    K = np.stack([k0, k1], -1)
    P = np.stack([np.stack([p00, p01], -1), np.stack([p01, p11], -1)], -2)
    return GainSequence(K=K, P=P, S=S, K_ss=K[-1], P_ss=P[-1], S_ss=float(S[-1]))


@jit
def _cf_span(theta, b, tau, u, z, dt, o_theta, o_nu):
    """ComplementaryFilter.predict(u_k, dt_k) + update(z_k) for every k
    (varying dt; the constant-dt case is one lfilter in ``cf_batch``)."""
    for k in range(u.shape[0]):
        h = dt[k]
        theta += (u[k] - b) * h
        nu = z[k] - theta
        theta += (h / (tau + h)) * nu
        o_theta[k] = theta
        o_nu[k] = nu


def kalman_batch(kf: TiltKalmanFilter, u, z, R, dt, x0, P0) -> dict:
    """TiltKalmanFilter from (x0, P0): predict(u_k, dt) + update(z_k, R_k) for all k.

    u [rad/s], z [rad]: (N,); dt [s] scalar; R [rad^2]: scalar (data-independent
    gains: exact transient + steady LTI via lfilter) or (N,) (exact compiled
    recursion).  Returns theta, bias, P (N, 2, 2), nu, S.
    """
    u, z = np.asarray(u, dtype=float), np.asarray(z, dtype=float)
    N = len(u)
    if np.ndim(R) == 0:
        gains = kf_gain_sequence(kf, dt, float(R), P0, max_steps=N)
        x, nu = linear_batch(
            transition(dt), input_matrix(dt), np.array([1.0, 0.0]), gains, x0, u, z
        )
        m = len(gains.K)
        P = np.empty((N, 2, 2))
        P[: min(m, N)] = gains.P[:N]
        P[m:] = gains.P_ss
        S = np.empty(N)
        S[: min(m, N)] = gains.S[:N]
        S[m:] = gains.S_ss
        return dict(theta=x[:, 0], bias=x[:, 1], P=P, nu=nu, S=S)
    out = _kf_arrays(N)
    P0 = np.asarray(P0, dtype=float)
    done = _kf_span(
        float(x0[0]),
        float(x0[1]),
        P0[0, 0],
        0.5 * (P0[0, 1] + P0[1, 0]),
        P0[1, 1],
        u,
        z,
        np.asarray(R, dtype=float),
        np.full(N, float(dt)),
        kf.sigma_v**2,
        kf.sigma_u**2,
        kf.q_form == 'exact',
        0.0,  # z is the tilt at the stamp already
        *out,
    )
    if done < N:
        raise np.linalg.LinAlgError(f'P lost positive definiteness at sample {done}')
    th, b, p00, p01, p11, nu, S = out
    P = np.stack([np.stack([p00, p01], -1), np.stack([p01, p11], -1)], -2)
    return dict(theta=th, bias=b, P=P, nu=nu, S=S)


def _kf_arrays(n):
    return tuple(np.empty(n) for _ in range(7))


def cf_batch(tau: float, b0: float, u, z, dt: float, theta_start: float) -> np.ndarray:
    """Complementary filter at constant dt: theta_k = a (theta_{k-1} + (u_k - b0) dt)
    + (1 - a) z_k, a = tau/(tau + dt): one first-order lfilter."""
    a = 1.0 - dt / (tau + dt)  # the streaming code forms 1 - a = dt/(tau + dt)
    v = a * (np.asarray(u, dtype=float) - b0) * dt + (1.0 - a) * np.asarray(z, dtype=float)
    y, _ = lfilter([1.0], [1.0, -a], v, zi=[a * theta_start])
    return y


# ------------------------------------------------- the estimator, batched
FIELDS = ('theta', 'omega', 'bias', 'p00', 'p01', 'p11', 'innovation', 'S', 'nis')


@jit
def _prep(t, u, fy, fz, sat, asin, sigma_a, g, min_norm, max_gap, o_z, o_R, o_clip, o_cand):
    """One pass of tilt.py + the regularity test of ``estimator_batch``.

    o_z, o_R: theta_M [rad] and R [rad^2] as tilt_atan2 / tilt_asin compute
    them; o_clip: asin CLIPPED; o_cand: finite here and before, not saturated,
    usable tilt (not LOW_NORM), finite R > 0 and 0 < dt <= max_gap."""
    prev_finite = False
    for k in range(t.shape[0]):
        fin = (
            math.isfinite(t[k])
            and math.isfinite(u[k])
            and math.isfinite(fy[k])
            and math.isfinite(fz[k])
        )
        ok = fin and not sat[k]
        o_clip[k] = False
        if not fin:
            o_z[k] = math.nan
            o_R[k] = math.nan
        elif asin:
            sv = fy[k] / g
            if sv > 1.0 or sv < -1.0:
                sv = math.copysign(1.0, sv)
                o_clip[k] = True
            th = math.asin(sv)
            sig = sigma_a / (g * max(math.cos(th), 0.05))
            o_z[k] = th
            o_R[k] = sig * sig
        else:
            norm = math.hypot(fy[k], fz[k])
            if norm < min_norm:
                ok = False
                norm = min_norm
            sig = sigma_a / norm
            o_z[k] = math.atan2(fy[k], fz[k])
            o_R[k] = sig * sig
        if ok:
            r = o_R[k]
            ok = math.isfinite(r) and r > 0.0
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
    sat = (
        np.zeros(N, dtype=bool)
        if saturated is None
        else np.ascontiguousarray(saturated, dtype=bool)
    )
    zm, Rm = np.empty(N), np.empty(N)
    clip, cand = np.empty(N, dtype=bool), np.empty(N, dtype=bool)
    _prep(
        t,
        u,
        fy,
        fz,
        sat,
        est.measurement == 'asin',
        float(est.noise.sigma_a),
        float(est.g),
        0.1 * STANDARD_GRAVITY,  # tilt_atan2's default min_norm
        float(est.max_gap),
        zm,
        Rm,
        clip,
        cand,
    )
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
    # do a filter without a compiled span and the state-dependent kernels without
    # numba (as Python loops they are slower than the streaming classes)
    span = SPANS.get(type(est.filter))
    stream_only = (
        est.imu_offset != 0.0
        or span is None
        or (not HAVE_JIT and span in (_bias_kalman_span, _consider_span))
    )
    if stream_only:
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
            if k < e:  # P stopped being SPD: the streaming path decides (reset)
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
    """Samples s..e-1 (all regular) in one kernel call, written straight into
    ``out``; returns how many were done and leaves est (filter state, last
    stamp, counters) as streaming would."""
    span = SPANS[type(est.filter)]
    sl = slice(s, e)
    dt = t[s:e] - t[s - 1 : e - 1]  # the streaming dt: stamp differences
    done = span(est, est.filter, sl, dt, u, fy, fz, zm, Rm, out)
    if done == 0:
        return 0
    d = slice(s, s + done)
    np.subtract(u[d], out['bias'][d], out=out['omega'][d])
    if est.spec.nis_dof == 1:  # scalar innovations: the NIS here
        nu = out['innovation'][d]
        np.divide(nu * nu, out['S'][d], out=out['nis'][d])
    _count(est, t, s, done, clip)
    return done


def _bias_kalman_span(est, f, sl, dt, u, fy, fz, zm, Rm, out) -> int:
    var = est.noise.sigma_a * est.noise.sigma_a
    spans = dict(
        theta=out['theta'][sl],
        bias=out['bias'][sl],
        accel_bias=out['accel_bias'][sl],
        P=out['P_full'][sl],
        nis=out['nis'][sl],
    )
    done = bias_span(f, u[sl], fy[sl], fz[sl], dt, var, var, out=spans)['done']
    d = slice(sl.start, sl.start + done)
    P = out['P_full'][d]
    out['p00'][d], out['p01'][d], out['p11'][d] = P[:, 0, 0], P[:, 0, 1], P[:, 1, 1]
    out['innovation'][d] = out['S'][d] = math.nan  # vectors: not in these fields
    return done


def _consider_span(est, f, sl, dt, u, fy, fz, zm, Rm, out) -> int:
    half = 0.5 if est.midpoint else 0.0
    r = consider_span(f, u[sl], zm[sl], Rm[sl], dt, half, est.measurement == 'asin', est.g)
    done = r['done']
    d = slice(sl.start, sl.start + done)
    for name, key in (('theta', 'theta'), ('bias', 'bias'), ('innovation', 'nu'), ('S', 'S')):
        out[name][d] = r[key][:done]
    for name in ('p00', 'p01', 'p11'):
        out[name][d] = r[name][:done]
    return done


def _kalman_span(est, f, sl, dt, u, fy, fz, zm, Rm, out) -> int:
    done = _kf_span(
        f.theta,
        f.bias,
        *_p_of(f),
        u[sl],
        zm[sl],
        Rm[sl],
        dt,
        f.sigma_v**2,
        f.sigma_u**2,
        f.q_form == 'exact',
        0.5 if est.midpoint else 0.0,
        *(out[name][sl] for name in ('theta', 'bias', 'p00', 'p01', 'p11', 'innovation', 'S')),
    )
    if done:
        last = sl.start + done - 1
        f.initialize(
            out['theta'][last],
            out['bias'][last],
            [[out['p00'][last], out['p01'][last]], [out['p01'][last], out['p11'][last]]],
        )
    return done


def _complementary_span(est, f, sl, dt, u, fy, fz, zm, Rm, out) -> int:
    s = sl.start
    th, nu = out['theta'][sl], out['innovation'][sl]
    z = zm[sl] + 0.5 * dt * (u[sl] - f.bias) if est.midpoint else zm[sl]
    if np.max(np.abs(dt - dt[0])) <= 1e-9 * dt[0]:  # constant dt (stamp rounding aside)
        th[:] = cf_batch(f.tau, f.bias, u[sl], z, dt[0], f.theta)
        nu[0] = z[0] - (f.theta + (u[s] - f.bias) * dt[0])
        nu[1:] = z[1:] - (th[:-1] + (u[s + 1 : sl.stop] - f.bias) * dt[1:])
    else:
        _cf_span(f.theta, f.bias, f.tau, u[sl], z, dt, th, nu)
    out['bias'][sl] = f.bias
    # elapsed time after each predict, summed in the streaming order
    elapsed = np.cumsum(np.concatenate(([f._elapsed], dt)))[1:]
    out['p00'][sl] = f.tilt_var(th, elapsed)
    out['p01'][sl] = 0.0
    out['p11'][sl] = f.gyro_offset_var(elapsed) if f.offsets is not None else f._var_b
    out['S'][sl] = f.innovation_var(Rm[sl], dt, elapsed)
    f._theta = float(th[-1])  # dt_acc stays 0: every step updated
    f._elapsed = float(elapsed[-1])
    return sl.stop - s


#: the compiled span of each filter class; a filter without one (a new kind) runs
#: every sample through the streaming estimator, with the same results
SPANS = {
    BiasAwareTiltFilter: _bias_kalman_span,
    ConsiderTiltFilter: _consider_span,
    TiltKalmanFilter: _kalman_span,
    ComplementaryFilter: _complementary_span,
}


def _count(est, t, s, done, clip) -> None:
    """Last stamp and counters after samples s .. s + done - 1, as streaming leaves them."""
    est.last_stamp = float(t[s + done - 1])
    est.counters['accepted'] += done
    est.counters['updates'] += done
    est.counters['clipped'] += int(np.count_nonzero(clip[s : s + done]))


def _p_of(f):
    P = f.P
    return float(P[0, 0]), float(P[0, 1]), float(P[1, 1])
