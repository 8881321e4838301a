"""Compiled span of the bias-aware EKF: BiasAwareTiltFilter over arrays of samples.

``bias_span(f, u, fy, fz, dt, var_y, var_z)`` runs, for k = 0..n-1, what the
streaming calls ``f.predict(u[k], dt[k]); f.update(fy[k], fz[k], var_y, var_z)``
do (bias_kalman.py), in one numba kernel (``_span``): about 0.15-0.2 us per
sample instead of ~30-40 us (bench/bench_bias_kalman_batch.py), so 1 h at
1 kHz (3.6 M samples) in under a second.  About a third of that is writing
the outputs (P alone is 128 B per sample); ``out=`` lets a chunked caller
write straight into its own result arrays.  With BALANCIN_NO_JIT=1 the same
source runs as Python (slower than the streaming path: use it for checking).

Padded state
------------
Every configuration (n = 4..7 internal states) runs in one fixed layout of 7::

    x = [theta, s_g, s_ay, s_az, m_g, m_ay, m_az]

an absent Gauss-Markov state has x = 0, zero rows/columns of P and Q.  The
padding is exact: each term an absent state adds is an exact +0.0, and its
own entries stay 0 (F row 0 does not read it, M = P H^T has a zero row there,
so K is zero there).  The published map T (bias_kalman.py) becomes the fixed
sum of the groups {0}, {1, 4}, {2, 5}, {3, 6}::

    b_g = s_g + m_g,  b_ay = s_ay + m_ay,  b_az = s_az + m_az,  P_pub = T P T^T

Sparse prediction
-----------------
F = expm(A dt) (f._matrices, same cache and DT_REUSE rule) is the identity
except row 0 (theta reads s_g and m_g) and the GM diagonal; with
F = diag(d) + e_0 r^T, r = (0, F01, 0, 0, F04, 0, 0)::

    x-_0 = F00 x_0 + F01 x_1 + F04 x_4 + u dt,    x-_i = d_i x_i  (i >= 1)
    W_0j = F00 P_0j + F01 P_1j + F04 P_4j         (row 0 of F P)
    P-_00 = W_00 F00 + W_01 F01 + W_04 F04 + Q_00
    P-_0j = W_0j d_j + Q_0j,   P-_ij = (d_i P_ij) d_j + Q_ij   (i, j >= 1)

Update (midpoint tilt theta_m = theta - (u - b_g) dt / 2, c, s = cos, sin of it)::

    H row 0 = (g c, g c dt/2, 1, 0, g c dt/2, 1, 0)
    H row 1 = (-g s, -g s dt/2, 0, 1, -g s dt/2, 0, 1)
    M = P- H^T (7x2),  S = H M + diag(var_y, var_z) (symmetrised),  K = M S^-1
    nu = (f_y - g s - b_ay, f_z - g c - b_az),  x+ = x- + K nu,  NIS = nu^T S^-1 nu
    P+ = P- - K M^T - M K^T + K S K^T   (Joseph form, expanded)
       = P- - (K G^T + G K^T),  G = M - K S / 2   (the same for any K; exactly symmetric)

The floating-point operations are the streaming ones up to the order of a
few sums (no BLAS) and the Joseph regrouping, so the results agree to
rounding (tests: |d theta| <= 1e-9 rad, P to 1e-9 of sqrt(P_ii P_jj), over
10^5 samples).

Control flow: the kernel stops at sample k when the DT_REUSE rule says F, Q
must be recomputed (the wrapper calls ``f._matrices(dt[k])``, bit-identical
to streaming, and resumes), or when the streaming calls would raise at k:
bad input (dt not finite > 0, u, f_y, f_z not finite), det S <= 0, or a
diagonal of P+ not > 0.  Sample k is then left undone (state as after k-1).
"""

from __future__ import annotations

import math

import numpy as np

from balancin_common.jit import jit

from .bias_kalman import DT_REUSE, BiasAwareTiltFilter

N_PAD = 7
#: padded index of the GM part of published state i (1 gyro, 2 b_ay, 3 b_az)
GM_SLOT = {1: 4, 2: 5, 3: 6}

#: kernel exit codes
DONE, RECOMPUTE, FAIL = 0, 1, 2


@jit
def _span(
    x,
    P,
    Pw,
    half,
    F0,
    Fd,
    Q,
    cdt,
    reuse,
    active,
    u,
    fy,
    fz,
    dt,
    var_y,
    var_z,
    g,
    mid,
    k0,
    o_theta,
    o_bias,
    o_ab,
    o_P,
    o_nis,
    last_nis,
):
    """Samples k0.. of predict(u_k, dt_k) + update(fy_k, fz_k) (module docstring).

    x (7,), P (7, 7) and half = (half_rate, half_dt) are updated in place (P
    holds the result on return; Pw is scratch); F0 = row 0 of F, Fd = diag F,
    Q (7, 7), all for the cached step cdt [s]; active (7,) bool: states that
    exist (their P diagonal must stay > 0).  Writes o_*[k] for each sample
    done and last_nis[0] = the NIS of the last one.  Returns (k, code): k the
    first sample not done, code DONE (k = n), RECOMPUTE (F, Q needed at dt_k)
    or FAIL (the streaming calls would raise at k)."""
    n = u.shape[0]
    x0, x1, x2, x3, x4, x5, x6 = x[0], x[1], x[2], x[3], x[4], x[5], x[6]
    hr, hd = half[0], half[1]
    f00, f01, f04 = F0[0], F0[1], F0[4]
    W = np.empty(N_PAD)
    M0 = np.empty(N_PAD)
    M1 = np.empty(N_PAD)
    K0 = np.empty(N_PAD)
    K1 = np.empty(N_PAD)
    G0 = np.empty(N_PAD)
    G1 = np.empty(N_PAD)
    A = np.empty((N_PAD, N_PAD))
    swapped = False
    code = DONE
    k = k0
    while k < n:
        h = dt[k]
        uk = u[k]
        if not (math.isfinite(h) and h > 0.0 and math.isfinite(uk)):
            code = FAIL
            break
        if not abs(h - cdt) <= reuse * cdt:
            code = RECOMPUTE
            break
        fyk = fy[k]
        fzk = fz[k]
        if not (math.isfinite(fyk) and math.isfinite(fzk)):
            code = FAIL
            break
        # ---- predict: x- = F x + [u dt, 0...], P- = F P F^T + Q
        rate = uk - (x1 + x4)
        y0 = f00 * x0 + f01 * x1 + f04 * x4 + uk * h
        y1 = Fd[1] * x1
        y2 = Fd[2] * x2
        y3 = Fd[3] * x3
        y4 = Fd[4] * x4
        y5 = Fd[5] * x5
        y6 = Fd[6] * x6
        for j in range(N_PAD):
            W[j] = f00 * P[0, j] + f01 * P[1, j] + f04 * P[4, j]
        Pw[0, 0] = W[0] * f00 + W[1] * f01 + W[4] * f04 + Q[0, 0]
        for j in range(1, N_PAD):
            v = W[j] * Fd[j] + Q[0, j]
            Pw[0, j] = v
            Pw[j, 0] = v
        for i in range(1, N_PAD):
            di = Fd[i]
            for j in range(i, N_PAD):
                v = (di * P[i, j]) * Fd[j] + Q[i, j]
                Pw[i, j] = v
                Pw[j, i] = v
        if mid:
            nhr = 0.5 * h * rate
            nhd = 0.5 * h
        else:
            nhr = hr
            nhd = hd
        # ---- update: h(x-), H, S, K
        th_m = y0 - nhr
        s = math.sin(th_m)
        c = math.cos(th_m)
        gc = g * c
        gs = g * s
        gch = gc * nhd
        gsh = gs * nhd
        for i in range(N_PAD):
            m0 = gc * Pw[i, 0] + gch * (Pw[i, 1] + Pw[i, 4]) + (Pw[i, 2] + Pw[i, 5])
            m1 = -gs * Pw[i, 0] - gsh * (Pw[i, 1] + Pw[i, 4]) + (Pw[i, 3] + Pw[i, 6])
            M0[i] = m0
            M1[i] = m1
        s00 = gc * M0[0] + gch * (M0[1] + M0[4]) + (M0[2] + M0[5]) + var_y
        s01 = gc * M1[0] + gch * (M1[1] + M1[4]) + (M1[2] + M1[5])
        s10 = -gs * M0[0] - gsh * (M0[1] + M0[4]) + (M0[3] + M0[6])
        s11 = -gs * M1[0] - gsh * (M1[1] + M1[4]) + (M1[3] + M1[6]) + var_z
        s01 = 0.5 * (s01 + s10)
        det = s00 * s11 - s01 * s01
        if not det > 0.0:
            code = FAIL
            break
        i00 = s11 / det
        i01 = -s01 / det
        i11 = s00 / det
        nu0 = fyk - (gs + (y2 + y5))
        nu1 = fzk - (gc + (y3 + y6))
        for i in range(N_PAD):
            a0 = M0[i] * i00 + M1[i] * i01
            a1 = M0[i] * i01 + M1[i] * i11
            K0[i] = a0
            K1[i] = a1
            # G = M - (K S) / 2, so that -K M^T - M K^T + K S K^T = -(K G^T + G K^T)
            G0[i] = M0[i] - 0.5 * (a0 * s00 + a1 * s01)
            G1[i] = M1[i] - 0.5 * (a0 * s01 + a1 * s11)
        # ---- Joseph form in place on Pw: P- - (K G^T + G K^T)
        for i in range(N_PAD):
            for j in range(N_PAD):
                A[i, j] = K0[i] * G0[j] + K1[i] * G1[j]
        ok = True
        for i in range(N_PAD):
            for j in range(N_PAD):
                Pw[i, j] -= A[i, j] + A[j, i]
            if active[i] and not Pw[i, i] > 0.0:
                ok = False
        if not ok:
            code = FAIL
            break
        # ---- commit sample k
        x0 = y0 + (K0[0] * nu0 + K1[0] * nu1)
        x1 = y1 + (K0[1] * nu0 + K1[1] * nu1)
        x2 = y2 + (K0[2] * nu0 + K1[2] * nu1)
        x3 = y3 + (K0[3] * nu0 + K1[3] * nu1)
        x4 = y4 + (K0[4] * nu0 + K1[4] * nu1)
        x5 = y5 + (K0[5] * nu0 + K1[5] * nu1)
        x6 = y6 + (K0[6] * nu0 + K1[6] * nu1)
        hr = nhr
        hd = nhd
        P, Pw = Pw, P
        swapped = not swapped
        nis = (nu0 * i00 + nu1 * i01) * nu0 + (nu0 * i01 + nu1 * i11) * nu1
        last_nis[0] = nis
        o_nis[k] = nis
        o_theta[k] = x0
        o_bias[k] = x1 + x4
        o_ab[k, 0] = x2 + x5
        o_ab[k, 1] = x3 + x6
        _publish(P, o_P, k)
        k += 1
    if swapped:  # the caller's P array holds the result
        for i in range(N_PAD):
            for j in range(N_PAD):
                Pw[i, j] = P[i, j]
    x[0], x[1], x[2], x[3], x[4], x[5], x[6] = x0, x1, x2, x3, x4, x5, x6
    half[0] = hr
    half[1] = hd
    return k, code


@jit
def _publish(P, o_P, k):
    """o_P[k] = T P T^T: sums over the groups {0}, {1, 4}, {2, 5}, {3, 6}."""
    p01 = P[0, 1] + P[0, 4]
    p02 = P[0, 2] + P[0, 5]
    p03 = P[0, 3] + P[0, 6]
    p12 = (P[1, 2] + P[4, 2]) + (P[1, 5] + P[4, 5])
    p13 = (P[1, 3] + P[4, 3]) + (P[1, 6] + P[4, 6])
    p23 = (P[2, 3] + P[5, 3]) + (P[2, 6] + P[5, 6])
    o_P[k, 0, 0] = P[0, 0]
    o_P[k, 1, 1] = (P[1, 1] + P[4, 1]) + (P[1, 4] + P[4, 4])
    o_P[k, 2, 2] = (P[2, 2] + P[5, 2]) + (P[2, 5] + P[5, 5])
    o_P[k, 3, 3] = (P[3, 3] + P[6, 3]) + (P[3, 6] + P[6, 6])
    o_P[k, 0, 1] = o_P[k, 1, 0] = p01
    o_P[k, 0, 2] = o_P[k, 2, 0] = p02
    o_P[k, 0, 3] = o_P[k, 3, 0] = p03
    o_P[k, 1, 2] = o_P[k, 2, 1] = p12
    o_P[k, 1, 3] = o_P[k, 3, 1] = p13
    o_P[k, 2, 3] = o_P[k, 3, 2] = p23


def _slots(f: BiasAwareTiltFilter) -> np.ndarray:
    """Padded index of each internal state of f (0..3, then one per GM state)."""
    return np.array([0, 1, 2, 3] + [GM_SLOT[i] for i, _, _ in f.gm], dtype=np.intp)


def _padded_matrices(f, slots):
    """(F0, Fd, Q, cdt) of f's cached (F, Q), padded to 7 (ValueError if F
    is not identity + row 0 + diagonal, which the model's A guarantees)."""
    cdt, F, Q = f._cache
    Fp = np.eye(N_PAD)
    Fp[np.ix_(slots, slots)] = F
    Qp = np.zeros((N_PAD, N_PAD))
    Qp[np.ix_(slots, slots)] = Q
    off = Fp.copy()
    off[0] = 0.0
    np.fill_diagonal(off, 0.0)
    if np.any(off != 0.0) or np.any(Fp[0, [2, 3, 5, 6]] != 0.0):
        raise ValueError('F does not have the sparsity bias_span assumes')
    return np.ascontiguousarray(Fp[0]), np.diagonal(Fp).copy(), Qp, float(cdt)


def bias_span(f, u, fy, fz, dt, var_y, var_z, out=None) -> dict:
    """Advance BiasAwareTiltFilter f (initialized) by predict(u[k], dt[k]) + update(fy[k], fz[k], var_y, var_z)
    for k = 0..n-1, exactly as the streaming calls would (same results to rounding, |d theta| <= 1e-9 rad over 3.6 M samples).

    u [rad/s], fy, fz [m/s^2], dt [s]: float arrays (n,); var_y, var_z [m^2/s^4]: scalars.
    Returns dict(done=int, theta (n,), bias (n,) gyro bias, accel_bias (n, 2), P (n, 4, 4) published covariance T P T^T,
    nis (n,)), arrays filled for the first ``done`` samples; leaves f's state (_x, _P, _half_rate, _half_dt, nis, _cache)
    exactly as the streaming calls for those ``done`` samples would.  done < n only when the streaming calls would have
    raised at sample ``done`` (bad input: dt not finite > 0, u/fy/fz/var not finite or var <= 0; S not PD; a diagonal
    of P not > 0): that sample is left undone so the caller can run it through the streaming path.

    ``out`` (optional): dict of float64 arrays theta (n,), bias (n,), accel_bias (n, 2), P (n, 4, 4), nis (n,)
    (e.g. slices of the caller's result arrays) written in place instead of fresh ones; returned in the dict.
    """
    if not f.initialized:
        raise RuntimeError('BiasAwareTiltFilter.initialize() must be called first')
    u, fy, fz, dt = (np.ascontiguousarray(a, dtype=float) for a in (u, fy, fz, dt))
    n = len(u)
    if not (len(fy) == len(fz) == len(dt) == n):
        raise ValueError('u, fy, fz, dt must have the same length')
    shapes = dict(theta=(n,), bias=(n,), accel_bias=(n, 2), P=(n, 4, 4), nis=(n,))
    if out is None:
        out = {name: np.empty(shape) for name, shape in shapes.items()}
    else:
        out = {name: out[name] for name in shapes}
        for name, shape in shapes.items():
            a = out[name]
            if a.shape != shape or a.dtype != np.float64:
                raise ValueError(
                    f'out[{name!r}] must be float64 of shape {shape}, got {a.dtype} {a.shape}'
                )
    out['done'] = 0
    var_y, var_z = float(var_y), float(var_z)
    if n == 0 or not (var_y > 0.0 and var_z > 0.0 and math.isfinite(var_y + var_z)):
        return out  # the streaming update raises at sample 0 (or nothing to do)
    slots = _slots(f)
    x = np.zeros(N_PAD)
    x[slots] = f._x
    P = np.zeros((N_PAD, N_PAD))
    P[np.ix_(slots, slots)] = f._P
    Pw = np.empty((N_PAD, N_PAD))
    half = np.array([f._half_rate, f._half_dt], dtype=float)
    active = np.zeros(N_PAD, dtype=np.bool_)
    active[slots] = True
    last_nis = np.array([f.nis], dtype=float)
    mats = _padded_matrices(f, slots) if f._cache[0] is not None else None
    k, prev_cache = 0, None
    while True:
        F0, Fd, Q, cdt = mats if mats is not None else (x, x, P, math.nan)  # nan: recompute
        k_new, code = _span(
            x,
            P,
            Pw,
            half,
            F0,
            Fd,
            Q,
            cdt,
            DT_REUSE,
            active,
            u,
            fy,
            fz,
            dt,
            var_y,
            var_z,
            f.g,
            f.midpoint,
            k,
            out['theta'],
            out['bias'],
            out['accel_bias'],
            out['P'],
            out['nis'],
            last_nis,
        )
        if code == RECOMPUTE:
            prev_cache, k = f._cache, k_new
            f._matrices(float(dt[k]))  # the streaming predict's call, bit for bit
            mats = _padded_matrices(f, slots)
            continue
        if code == FAIL and prev_cache is not None and k_new == k:
            f._cache = prev_cache  # streaming's predict at k never completed
        k = k_new
        break
    out['done'] = k
    f._x = x[slots].copy()
    f._P = P[np.ix_(slots, slots)].copy()
    f._half_rate, f._half_dt = float(half[0]), float(half[1])
    f.nis = float(last_nis[0])
    return out
