"""Bias-aware tilt EKF: theta, the gyro bias and the accelerometer biases, z = (f_y, f_z).

Model, prior split and observability: docs/estimation.md sec. 2.  Each catalog
bias is b = s + m, s a random walk (prior B^2, PSD K^2), m Gauss-Markov
(sigma_b, tau), a state of its own when ``gauss_markov`` and tau is finite
(else one walk state of PSD 2 sigma_b^2 / tau)::

    x = [theta, s_g, s_ay, s_az, m_g, m_ay, m_az]    (GM states only where present)
    published: [theta, b_g, b_ay, b_az] = T x,  P = T P_x T^T
    theta' = u - s_g - m_g - eta_omega,  s' = eta_s,  m' = -m / tau + eta_m   (q_m = 2 sigma_b^2 / tau)
    F = expm(A dt),  Q = integral_0^dt e^{A s} Qc e^{A^T s} ds   (Van Loan, cached per dt)

Measurement at the interval midpoint (``midpoint=False``: theta_m = theta)::

    theta_m = theta - (u - b_g) dt / 2
    h(x) = [a_y(g sin theta_m) + b_ay,  a_z(g cos theta_m) + b_az],  R = diag(var_y, var_z) [m^2/s^4]
    a(f) = G f + c (G f)^2    the catalog's transfer curve: G = 1 + scale factor, c = k / range
    H: d/dtheta = (a_y' g cos theta_m, -a_z' g sin theta_m), a' = G + 2 c G^2 f,
       d/ds_g = d/dm_g = that * dt / 2, d/db_ay = (1, 0), d/db_az = (0, 1)
    nu = z - h(x-),  S = H P- H^T + R,  K = P- H^T S^-1,  NIS = nu^T S^-1 nu ~ chi2(2)
    x+ = x- + K nu,  P+ = (I - K H) P- (I - K H)^T + K R K^T        (Joseph form)
"""

from __future__ import annotations

import math

import numpy as np
from scipy.linalg import expm

from balancin_common.jit import jit

from .kalman import rerun_span
from .noise import AccelBiasModel
from .protocol import FilterBase, check_noise
from .tilt import MIN_NORM, TiltMeasurement, TiltSensor, measure_kernel

#: a step within this relative difference of the cached one reuses its F and Q
DT_REUSE = 1e-9

#: smallest accelerometer-bias prior variance [m^2/s^4] (keeps P0 definite
#: for a bias-free profile; (1 micro-g)^2 is far below any sensor's bias)
PRIOR_FLOOR = (1e-5) ** 2


def initial_covariance(
    R_theta: float, P_gyro_bias: float, bias_model: AccelBiasModel, hc0
) -> np.ndarray:
    """P0 (4x4) when theta0 is the accelerometer tilt of a biased sensor.

    theta0 = theta + h_c . b_a + eta, so the error theta - theta0 =
    -(h_c . b_a + eta) gives P_thth = R_theta + h_c Pa h_c^T and
    P_th,ba = -h_c Pa (errors are truth - estimate, b_a0 = 0) with Pa = diag(prior_var y, z), floored at PRIOR_FLOOR.
    P_gyro_bias [rad^2/s^2].
    """
    pa = np.maximum([bias_model.prior_var(0), bias_model.prior_var(1)], PRIOR_FLOOR)
    hc = np.asarray(hc0, dtype=float)
    P = np.zeros((4, 4))
    P[0, 0] = R_theta + float(hc @ (pa * hc))
    P[1, 1] = P_gyro_bias
    P[2, 2], P[3, 3] = pa
    P[0, 2:] = P[2:, 0] = -hc * pa
    return P


# The steps below are the numpy expressions of the class written as loops and
# compiled (balancin_common.jit).  Sums run in the order numpy's matmul uses, so
# results agree to rounding.  The streaming methods call them once per sample and
# ``_span`` (the batch path, batch.py) loops over the same functions.  The whole
# state is one array ``st`` (n_slots, n, n), so that a call passes one array:
ST_P, ST_F, ST_Q, ST_W, ST_M, ST_K, ST_V = range(7)  # ST_V rows: x, w0, aux
N_SLOTS = 7


@jit
def _predict_step(st, u, dt, gi, mid):
    """x = F x + [u dt, 0, ...];  P = (F P) F^T + Q, in place, for the F of this
    model: the identity but for row 0 and the Gauss-Markov diagonal (module
    docstring), so only row 0 of F P is a full sum (the exact zeros of the dense
    product left out).  aux = (half_rate, half_dt): with ``mid`` the midpoint
    shift (u - b_g) dt / 2 of the update, b_g = x[1] + x[gi] (gi < 0: none)."""
    x, P, F, Q, w0, aux = st[ST_V, 0], st[ST_P], st[ST_F], st[ST_Q], st[ST_V, 1], st[ST_V, 2]
    n = x.shape[0]
    b = _grouped(x[1], x[gi], gi)
    if mid:
        aux[0], aux[1] = 0.5 * dt * (u - b), 0.5 * dt
    # row 0 of F: F00, F01 and F0g (theta reads s_g and m_g), every other entry 0
    f00, f01 = F[0, 0], F[0, 1]
    f0g = F[0, gi] if gi >= 0 else 0.0
    acc = f00 * x[0] + f01 * x[1]
    if gi >= 0:
        acc += f0g * x[gi]
    for i in range(1, n):
        x[i] = F[i, i] * x[i]
    x[0] = acc + u * dt
    for j in range(n):  # row 0 of F P, from the old P
        acc = f00 * P[0, j] + f01 * P[1, j]
        if gi >= 0:
            acc += f0g * P[gi, j]
        w0[j] = acc
    for i in range(1, n):  # rows 1.. of F P are d_i P[i, :]; P- is symmetric
        d = F[i, i]
        for j in range(i, n):
            v = (d * P[i, j]) * F[j, j] + Q[i, j]
            P[i, j] = v
            P[j, i] = v
    acc = w0[0] * f00 + w0[1] * f01
    if gi >= 0:
        acc += w0[gi] * f0g
    P[0, 0] = acc + Q[0, 0]
    for j in range(1, n):
        v = w0[j] * F[j, j] + Q[0, j]
        P[0, j] = v
        P[j, 0] = v


@jit
def _grouped(a, b, ga):
    """a + b, or a when ga < 0: a published quantity b = s + m (module docstring),
    a = the entry of s, b = that of m (index ga; read anyway, unused when < 0)."""
    return a + b if ga >= 0 else a


@jit
def _update_step(st, grp, c, fy, fz, vy, vz):
    """EKF update (module docstring) in place, c = (g, ..., G_y, c_y, G_z, c_z)
    (``_step``).  Returns (code, nu_y, nu_z, S00, S01, S11, nis); code 0 = done,
    1 = S not positive definite (nothing changed), 2 = a diagonal of P+ not > 0.

    H = H4 T, H4 = [[a_y' g c, a_y' g c dt/2, 1, 0], [-a_z' g s, -a_z' g s dt/2, 0, 1]],
    with T the group sums of grp: only its non-zero terms are formed."""
    x, P, M, K, W = st[ST_V, 0], st[ST_P], st[ST_M], st[ST_K], st[ST_W]
    half_rate, half_dt = st[ST_V, 2, 0], st[ST_V, 2, 1]
    n = x.shape[0]
    gi, g2, g3 = grp[1, 1], grp[2, 1], grp[3, 1]
    g, ky, cy, kz, cz = c[0], c[4], c[5], c[6], c[7]
    th_m = x[0] - half_rate
    uy, uz = ky * (g * math.sin(th_m)), kz * (g * math.cos(th_m))  # G f
    h0 = uy + cy * (uy * uy) + _grouped(x[2], x[g2], g2)
    h1 = uz + cz * (uz * uz) + _grouped(x[3], x[g3], g3)
    gc = g * math.cos(th_m) * (ky + 2.0 * cy * ky * uy)  # a_y' g cos theta_m
    gs = g * math.sin(th_m) * (kz + 2.0 * cz * kz * uz)  # a_z' g sin theta_m
    gch, gsh = gc * half_dt, gs * half_dt
    for i in range(n):  # M = P H^T
        b = _grouped(P[i, 1], P[i, gi], gi)
        M[i, 0] = gc * P[i, 0] + gch * b + _grouped(P[i, 2], P[i, g2], g2)
        M[i, 1] = -gs * P[i, 0] - gsh * b + _grouped(P[i, 3], P[i, g3], g3)
    b0, b1 = _grouped(M[1, 0], M[gi, 0], gi), _grouped(M[1, 1], M[gi, 1], gi)
    s00 = gc * M[0, 0] + gch * b0 + _grouped(M[2, 0], M[g2, 0], g2)  # S = H M + R
    s01 = gc * M[0, 1] + gch * b1 + _grouped(M[2, 1], M[g2, 1], g2)
    s10 = -gs * M[0, 0] - gsh * b0 + _grouped(M[3, 0], M[g3, 0], g3)
    s11 = -gs * M[0, 1] - gsh * b1 + _grouped(M[3, 1], M[g3, 1], g3)
    s00 += vy
    s11 += vz
    s01 = 0.5 * (s01 + s10)
    det = s00 * s11 - s01 * s01
    if not det > 0.0:
        return 1, 0.0, 0.0, s00, s01, s11, 0.0
    i00, i01, i11 = s11 / det, -s01 / det, s00 / det
    nu0, nu1 = fy - h0, fz - h1
    for i in range(n):
        K[i, 0] = M[i, 0] * i00 + M[i, 1] * i01
        K[i, 1] = M[i, 0] * i01 + M[i, 1] * i11
    for i in range(n):
        x[i] += K[i, 0] * nu0 + K[i, 1] * nu1
    # Joseph form P - K M^T - M K^T + K S K^T = P - (K G^T + G K^T) with
    # G = M - K S / 2 (any gain), on the upper triangle: P stays exactly symmetric
    for i in range(n):
        W[i, 0] = M[i, 0] - 0.5 * (K[i, 0] * s00 + K[i, 1] * s01)
        W[i, 1] = M[i, 1] - 0.5 * (K[i, 0] * s01 + K[i, 1] * s11)
    ok = True
    for i in range(n):
        k0, k1, g0, g1 = K[i, 0], K[i, 1], W[i, 0], W[i, 1]
        for j in range(i, n):
            v = P[i, j] - ((k0 * W[j, 0] + k1 * W[j, 1]) + (g0 * K[j, 0] + g1 * K[j, 1]))
            P[i, j] = v
            P[j, i] = v
        ok = ok and P[i, i] > 0.0
    nis = nu0 * (i00 * nu0 + i01 * nu1) + nu1 * (i01 * nu0 + i11 * nu1)
    return (0 if ok else 2), nu0, nu1, s00, s01, s11, nis


@jit
def _published(st, grp, out):
    """out = T P T^T (4x4) with T the sums of the groups grp[r] = (r, its GM state
    or -1): the terms of the dense product that are not exact zeros, in its order.
    Returns the published state (theta, b_g, b_ay, b_az) = T x."""
    x, P = st[ST_V, 0], st[ST_P]
    for r in range(4):
        gr = grp[r, 1]
        for q in range(4):
            gq = grp[q, 1]
            a = _grouped(P[r, q], P[gr, q], gr)
            if gq >= 0:
                a += _grouped(P[r, gq], P[gr, gq], gr)
            out[r, q] = a
    g1, g2, g3 = grp[1, 1], grp[2, 1], grp[3, 1]
    return x[0], _grouped(x[1], x[g1], g1), _grouped(x[2], x[g2], g2), _grouped(x[3], x[g3], g3)


@jit
def _step(st, grp, c, u, dt, f_y, f_z, o_nu, o_S, o_P):
    """One sample as TiltEstimator runs it: _predict_step, the tilt flags of
    (f_y, f_z) (tilt.measure_kernel) and, unless LOW_NORM, _update_step with
    var = sigma_a^2; c = (g, sigma_a, midpoint, asin, G_y, c_y, G_z, c_z).  Returns (flags, code, nis,
    theta, b_g, b_ay, b_az); nu (2,), S (2x2), the published P (4x4) into o_nu,
    o_S, o_P."""
    g, sigma_a, asin = c[0], c[1], c[3] != 0.0
    _predict_step(st, u, dt, grp[1, 1], c[2] != 0.0)
    _, _, flags = measure_kernel(asin, f_y, f_z, sigma_a, g, MIN_NORM, 0.05)
    code, nis = 0, 0.0
    o_nu[0] = o_nu[1] = o_S[0, 0] = o_S[0, 1] = o_S[1, 0] = o_S[1, 1] = 0.0
    if not flags & 4:  # TiltFlag.LOW_NORM: predict only
        var = sigma_a * sigma_a
        code, n0, n1, s00, s01, s11, nis = _update_step(st, grp, c, f_y, f_z, var, var)
        o_nu[0], o_nu[1] = n0, n1
        o_S[0, 0], o_S[0, 1], o_S[1, 0], o_S[1, 1] = s00, s01, s01, s11
    th, b, ay, az = _published(st, grp, o_P)
    return flags, code, nis, th, b, ay, az


@jit
def _span(st, grp, u, fy, fz, dt, c, mid, var, cdt, o_th, o_b, o_ab, o_P, o_p, o_nis):
    """``predict(u_k, dt_k); update(fy_k, fz_k, var, var)`` for every k with the
    cached (F, Q) of dt = cdt; the published state into o_th, o_b, o_ab (n, 2), P into
    o_P (n, 4, 4) and its (00, 01, 11) into o_p (3 arrays).
    Returns (done, code): code 0 all done, 1 dt[done] needs new (F, Q) (DT_REUSE),
    2 sample ``done`` failed (the state as it left it: ``run_span`` restores it)."""
    for k in range(u.shape[0]):
        h = dt[k]
        if not abs(h - cdt) <= DT_REUSE * cdt:
            return k, 1
        _predict_step(st, u[k], h, grp[1, 1], mid)
        code, _, _, _, _, _, nis = _update_step(st, grp, c, fy[k], fz[k], var, var)
        if code != 0:
            return k, 2
        o_th[k], o_b[k], o_ab[k, 0], o_ab[k, 1] = _published(st, grp, o_P[k])
        o_p[0][k], o_p[1][k], o_p[2][k], o_nis[k] = o_P[k, 0, 0], o_P[k, 0, 1], o_P[k, 1, 1], nis
    return u.shape[0], 0


@jit
def _bound_span(st, grp, c, theta_m, half_dt, var, out):
    """P_thth after predict + update at each true midpoint tilt theta_m[k]: x pinned
    to the truth, so H is the truth's and P follows the PCRB recursion
    (``BiasAwareTiltFilter.bound``).  Returns the number of samples done."""
    x, aux = st[ST_V, 0], st[ST_V, 2]
    for k in range(theta_m.shape[0]):
        _predict_step(st, 0.0, 0.0, grp[1, 1], False)
        x[0], aux[0], aux[1] = theta_m[k], 0.0, half_dt
        if _update_step(st, grp, c, 0.0, 0.0, var, var)[0] != 0:
            return k
        out[k] = st[ST_P, 0, 0]
    return theta_m.shape[0]


class BiasAwareTiltFilter(FilterBase):
    """EKF for [theta rad, b_g rad/s, b_ay m/s^2, b_az m/s^2] (module docstring).

    Public API as TiltKalmanFilter except ``update(f_y, f_z, var_y, var_z)``;
    ``x``, ``P`` are in the published coordinates (4, 4x4: P[0, 0] tilt,
    P[1, 1] gyro bias), ``accel_bias`` = x[2:].  Implements protocol.TiltFilter.
    """

    def __init__(
        self,
        sigma_v: float,
        sigma_u: float,
        bias_model: AccelBiasModel,
        q_form: str = 'exact',
        sensor: TiltSensor | None = None,
        gyro_gm: tuple | None = None,
        gauss_markov: bool = True,
    ):
        """Args: sigma_v [rad/s/sqrt(Hz)]; sigma_u [rad/s^2/sqrt(Hz)], the gyro
        bias walk when it has no GM state; accelerometer AccelBiasModel;
        q_form ("exact": Van Loan, "first_order": Qc dt); sensor: its g [m/s^2]
        and midpoint (see module) and sigma_a (default TiltSensor()); gyro_gm: (sigma_b [rad/s], tau [s], K^2 [rad^2/s^3]) of
        the gyro bias, None = no GM state for it; gauss_markov: GM parts as
        states (off: every bias a single random walk)."""
        self.sigma_v, self.sigma_u = check_noise(sigma_v, sigma_u, q_form)
        self.q_form = q_form
        self.sensor = sensor if sensor is not None else TiltSensor()
        self.bias_model, self.g, self.midpoint = bias_model, self.sensor.g, self.sensor.midpoint
        self._layout(gyro_gm if gauss_markov else None, bool(gauss_markov))
        self._cache = None
        self.reset()
        self._warm_up()

    def _warm_up(self, dt: float = 0.01) -> None:
        """Run the compiled steps once on scratch data, so that numba compiles them
        (or loads them from its cache) now, not at the first sample: that costs
        seconds on a fresh machine, and a node would fall behind by as much."""
        saved, cache = self._st.copy(), self._cache
        self._matrices(dt)
        st = self._st.copy()
        st[ST_P] = np.eye(self.n)
        self._st[:], self._cache = saved, cache
        one, P = np.ones(1), np.empty((1, 4, 4))
        _step(st, self._grp, self._c, 0.0, dt, 0.0, self.g, np.empty(2), np.empty((2, 2)), P[0])
        o = (one, one, np.empty((1, 2)), P, (one, one, one), one)
        _span(st, self._grp, one, one, one, one, self._c, self.midpoint, 1.0, math.nan, *o)

    def _layout(self, gyro_gm, gauss_markov):
        """GM states, the maps T (published <- internal) and the continuous A, Qc."""
        qc = [self.sigma_v**2, self.sigma_u**2, 0.0, 0.0]
        gm = []  # (published index 1..3, sigma_b, tau)
        if gyro_gm is not None and math.isfinite(gyro_gm[1]) and gyro_gm[0] > 0.0:
            gm.append((1, float(gyro_gm[0]), float(gyro_gm[1])))
            qc[1] = float(gyro_gm[2])
        m = self.bias_model
        for i in (0, 1):
            # the unbounded part walks on s; a finite-tau GM part is a state of its own
            qc[2 + i] = m.walk_rate(i) if gauss_markov else m.walk_density(i) ** 2
            tau, sb = m.corr_time[i], m.instability[i]
            if gauss_markov and math.isfinite(tau) and sb > 0.0:
                gm.append((2 + i, sb, tau))
        self.gm = tuple(gm)
        n = 4 + len(gm)
        self.n = n
        T = np.zeros((4, n))
        T[:, :4] = np.eye(4)
        A = np.zeros((n, n))
        A[0, 1] = -1.0
        for j, (i, sb, tau) in enumerate(gm):
            T[i, 4 + j] = 1.0
            A[4 + j, 4 + j] = -1.0 / tau
            qc.append(2.0 * sb * sb / tau)
            if i == 1:
                A[0, 4 + j] = -1.0
        self.T, self.A, self.Qc = T, A, np.diag(qc)
        # the state and workspace of the compiled steps, one array (the ST_ slots);
        # aux = the (u - b_g) dt / 2 and dt / 2 of the last prediction (see reset)
        self._st = np.zeros((N_SLOTS, n, n))
        self._x, self._P, self._aux = self._st[ST_V, 0], self._st[ST_P], self._st[ST_V, 2]
        sensor = self.sensor
        G, c = 1.0 + np.asarray(m.scale_factor), np.asarray(m.curvature)
        self._c = np.array([sensor.g, sensor.sigma_a, sensor.midpoint,
                            sensor.measurement == 'asin', G[0], c[0], G[1], c[1]])  # fmt: skip
        # the GM state of each published one (-1: none), b_g = x[1] + x[gi]
        self._grp = np.array([[r, -1] for r in range(4)], dtype=np.int64)
        for j, (i, _, _) in enumerate(gm):
            self._grp[i, 1] = 4 + j
        self._gi = int(self._grp[1, 1])
        self._accel_gm = (int(self._grp[2, 1]), int(self._grp[3, 1]))

    def reset(self) -> None:
        """Forget the state; ``initialize`` must be called again."""
        self._x[:], self._P[:], self._aux[:] = 0.0, np.eye(self.n), 0.0
        self.nis = 0.0  # NIS of the last update (2 dof)
        self.initialized = False

    def initialize(self, theta0: float, bias0: float, P0, accel_bias0=(0.0, 0.0)) -> None:
        """x = [theta0, bias0, *accel_bias0], P = P0 (4x4 SPD, e.g. initial_covariance),
        in the published coordinates; each GM part starts at 0 (module docstring)."""
        P0 = np.array(P0, dtype=float).reshape(4, 4)
        x0 = np.array([theta0, bias0, *accel_bias0], dtype=float)
        if not np.all(np.isfinite(x0)) or not np.all(np.isfinite(P0)):
            raise ValueError('initial state and P0 must be finite')
        if not np.allclose(P0, P0.T, rtol=0, atol=1e-15 * max(1.0, np.abs(P0).max())):
            raise ValueError('P0 must be symmetric')
        np.linalg.cholesky(P0)  # LinAlgError if not positive definite
        P0 = 0.5 * (P0 + P0.T)
        # internal = D published, with rows of D splitting each GM'd bias into s, m
        D = np.zeros((self.n, 4))
        D[:4, :4] = np.eye(4)
        frac = [min(sb * sb / P0[i, i], 0.999) for i, sb, _ in self.gm]  # share of the GM part
        for j, (i, _, _) in enumerate(self.gm):
            D[i, i], D[4 + j, i] = 1.0 - frac[j], frac[j]
        P = D @ P0 @ D.T
        # s and m are independent: replace the perfect correlation the split made
        # (adds f (1 - f) v [[1, -1], [-1, 1]], PSD, and keeps T P T^T = P0)
        for j, (i, _, _) in enumerate(self.gm):
            k, v = 4 + j, P0[i, i]
            P[i, i], P[k, k] = (1.0 - frac[j]) * v, frac[j] * v
            P[i, k] = P[k, i] = 0.0
        self._x[:], self._P[:], self._aux[:] = 0.0, P, 0.0
        self._x[:4] = x0
        self.initialized = True

    # ------------------------------------------------------------------ state
    @property
    def x(self) -> np.ndarray:
        """State [theta, b_g, b_ay, b_az] (b = s + m)."""
        return self.T @ self._x

    @property
    def P(self) -> np.ndarray:
        """Covariance (4x4) of the published state (a new array)."""
        out = np.empty((4, 4))
        _published(self._st, self._grp, out)
        return out

    @property
    def bias(self) -> float:
        """Gyro bias estimate [rad/s]."""
        gi = self._gi
        return self._x.item(1) + self._x.item(gi) if gi >= 0 else self._x.item(1)

    @property
    def accel_bias(self) -> tuple:
        """Accelerometer bias estimate (b_ay, b_az) [m/s^2], a pair of floats."""
        x, (gy, gz) = self._x, self._accel_gm
        y = x.item(2) + x.item(gy) if gy >= 0 else x.item(2)
        return y, (x.item(3) + x.item(gz) if gz >= 0 else x.item(3))

    # ------------------------------------------------------------------- steps
    def _matrices(self, dt: float):
        """(F, Q) over dt (module docstring) into the state's F and Q slots, kept
        while the step stays within DT_REUSE of it."""
        cdt = self._cache
        if cdt is not None and abs(dt - cdt) <= DT_REUSE * cdt:
            return
        n = self.n
        if self.q_form == 'exact':
            M = np.zeros((2 * n, 2 * n))
            M[:n, :n], M[:n, n:], M[n:, n:] = -self.A, self.Qc, self.A.T
            E = expm(M * dt)
            F = E[n:, n:].T
            Q = F @ E[:n, n:]
            Q = 0.5 * (Q + Q.T)
        else:  # first_order
            F = expm(self.A * dt)
            Q = self.Qc * dt
        self._st[ST_F], self._st[ST_Q], self._cache = F, Q, dt

    def predict(self, u: float, dt: float) -> None:
        """x- = F x + [u dt, 0, ...], P- = F P F^T + Q (u [rad/s] mean over dt [s])."""
        self._check_predict(u, dt)
        self._matrices(dt)
        _predict_step(self._st, float(u), float(dt), self._gi, self.midpoint)

    def update(self, f_y: float, f_z: float, var_y: float, var_z: float):
        """EKF update with specific force (f_y, f_z) [m/s^2], variances [m^2/s^4].

        Returns (nu (2,) [m/s^2], S (2x2)); ``self.nis`` = nu^T S^-1 nu (2 dof).
        """
        self._ready()
        if not (math.isfinite(f_y) and math.isfinite(f_z)):
            raise ValueError('f_y, f_z must be finite')
        if not (var_y > 0.0 and var_z > 0.0 and math.isfinite(var_y + var_z)):
            raise ValueError(f'var_y, var_z must be finite and > 0, got {var_y!r}, {var_z!r}')
        code, nu0, nu1, s00, s01, s11, nis = _update_step(
            self._st, self._grp, self._c, float(f_y), float(f_z), float(var_y), float(var_z)
        )
        S = np.array([[s00, s01], [s01, s11]])
        if code != 1:
            self.nis = nis
        if code:
            raise self._error(code, S)
        return np.array([nu0, nu1]), S

    def start(self, meas: TiltMeasurement, bias0: float, P0) -> None:
        """Protocol: P from the 2x2 prior and the accelerometer-bias prior (initial_covariance)."""
        hc = self.sensor.sensitivity(meas.theta)
        P = initial_covariance(P0[0, 0], P0[1, 1], self.bias_model, hc)
        P[0, 1] = P[1, 0] = P0[0, 1]
        self.initialize(meas.theta, bias0, P)

    def correct(self, meas: TiltMeasurement, f_y, f_z, var_y, var_z, rate, dt) -> tuple:
        """Protocol: the EKF update on the force itself, (f_y, f_z) [m/s^2]."""
        if var_y is None:
            var_y = var_z = self.sensor.sigma_a * self.sensor.sigma_a
        nu, S = self.update(f_y, f_z, var_y, var_z)
        return nu, S, self.nis

    def step(self, u: float, dt: float, f_y: float, f_z: float) -> tuple:
        """Protocol (optional): predict + measure + update in one call (``_step``)."""
        cdt = self._cache
        if cdt is None or not abs(dt - cdt) <= DT_REUSE * cdt:
            self._matrices(dt)
        nu, S, P = np.empty(2), np.empty((2, 2)), np.empty((4, 4))
        flags, code, nis, th, b, ay, az = _step(
            self._st, self._grp, self._c, u, dt, f_y, f_z, nu, S, P
        )
        if code != 1 and not flags & 4:
            self.nis = nis
        err = self._error(code, S) if code else None
        return flags, err, nu, S, nis, th, b, P, (ay, az)

    def _error(self, code: int, S: np.ndarray) -> Exception:
        """The failure of an update: code 1 S not positive definite, 2 P lost it."""
        if code == 1:
            return np.linalg.LinAlgError(f'innovation covariance not positive definite: {S!r}')
        return np.linalg.LinAlgError(f'P lost positive definiteness: {self.P!r}')

    def run_span(self, u, fy, fz, zm, R, dt, out) -> int:
        """Protocol (batch): predict + update over arrays (``_span``), with the
        force variance sigma_a^2; ``out`` the span's output arrays.  Returns the
        number of samples done (a failed one is left undone)."""
        var = self.sensor.sigma_a * self.sensor.sigma_a
        n, k = len(u), 0
        o_p = (out['p00'], out['p01'], out['p11'])
        while k < n:
            self._matrices(float(dt[k]))
            done, code = rerun_span(
                _span, (self._st, self._grp), u[k:], fy[k:], fz[k:], dt[k:], self._c,
                self.midpoint, var, self._cache, out['theta'][k:], out['bias'][k:],
                out['accel_bias'][k:], out['P_full'][k:], tuple(a[k:] for a in o_p),
                out['nis'][k:],
            )  # fmt: skip
            k += done
            if code != 1:
                break
        return k

    def bound(self, theta_m, dt: float, var: float) -> np.ndarray:
        """The posterior Cramer-Rao bound of the tilt [rad^2] after each of the steps
        dt [s] to the true midpoint tilts ``theta_m`` [rad], from the present P: this
        model's Riccati recursion with H at the truth, var [m^2/s^4] on f_y and f_z
        (docs/estimation.md, "How close to the best").  The state is left as it was."""
        theta_m = np.ascontiguousarray(theta_m, dtype=float)
        saved, cache, out = self._st.copy(), self._cache, np.empty(theta_m.shape[0])
        self._matrices(float(dt))
        done = _bound_span(self._st, self._grp, self._c, theta_m,
                           0.5 * dt if self.midpoint else 0.0, float(var), out)  # fmt: skip
        self._st[:], self._cache = saved, cache
        if done < len(out):
            raise np.linalg.LinAlgError(f'bound: the recursion lost P at step {done}')
        return out
