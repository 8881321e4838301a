"""Bias-aware tilt EKF: theta, the gyro bias and the accelerometer biases, z = (f_y, f_z).

Every catalog bias is b = s + m: a turn-on part s, constant over the run
(prior B^2, plus the rate random walk K), and a Gauss-Markov part m
(sigma_b, tau; noise.py).  With ``gauss_markov`` on (default) each GM part
with a finite tau is a state of its own, so the filter's process model is the
error model's exactly; off, or with tau = inf, the bias is one random-walk
state (the GM as the walk of the same short-term PSD 2 sigma_b^2 / tau, the
course filter's treatment, which overstates the drift over the filter's
~50 s bias memory).  State (n = 4 + number of GM states)::

    x = [theta, s_g, s_ay, s_az, m_g, m_ay, m_az]    (GM states only where present)
    published: [theta, b_g, b_ay, b_az] = T x,  P = T P_x T^T   (b = s + m)

Continuous model, u = omega_M the mean gyro rate over the step::

    theta' = u - s_g - m_g - eta_omega              eta_omega ~ sigma_v^2
    s'     = eta_s                                  q_s = K^2 (+ sigma_b^2, tau = inf)
    m'     = -m / tau + eta_m                       q_m = 2 sigma_b^2 / tau

Discrete over dt (Van Loan, exact for the model; cached per dt)::

    F = expm(A dt),  Q = integral_0^dt e^{A s} Qc e^{A^T s} ds,  x- = F x + [u dt, 0, ...]
    (F_mm = exp(-dt/tau), F_theta,m = -tau (1 - exp(-dt/tau)))

Measurement: the interval-mean specific force (simulation.py convention)
corresponds to the tilt at the interval midpoint, to O(alpha dt^2 / 12)::

    theta_m = theta - (u - b_g) dt / 2
    h(x)    = [g sin theta_m + b_ay,  g cos theta_m + b_az]
    H       = dh/dx: d/dtheta = (g cos theta_m, -g sin theta_m),
              d/ds_g = d/dm_g = (g cos theta_m, -g sin theta_m) dt / 2,
              d/ds_ay = d/dm_ay = (1, 0),  d/ds_az = d/dm_az = (0, 1)
    R       = diag(var_y, var_z)                        [m^2/s^4]

(``midpoint=False``: theta_m = theta, for instantaneous samples.)  EKF update,
Joseph form::

    nu = z - h(x-),  S = H P- H^T + R,  K = P- H^T S^-1
    x+ = x- + K nu,  P+ = (I - K H) P- (I - K H)^T + K R K^T,  NIS = nu^T S^-1 nu ~ chi2(2)

The prior is given in the published coordinates (``initial_covariance``):
each bias with a GM state is split as Var(m) = sigma_b^2 (stationary),
Var(s) = the rest, and its covariance with theta in the same proportion.

Why the linearisation is benign: h is linear in the biases and the theta
prior is far tighter (< 1 deg) than the curvature scale of sin/cos (1 rad).

Observability (docs/estimation.md): at constant theta the two measurements
fix only g sin th + b_ay and g cos th + b_az, so the direction
d = (1, -g cos th, g sin th) of (theta, b_ay, b_az) is unobservable; a tilt
change to th' rotates d, and only the component of the bias along the change
(0, g sin th, g cos th) dth becomes observable.  s and m of one bias are told
apart only by m's decay, so their sum is what the data fix.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.linalg import expm

from balancin_common.jit import jit

from .kalman import Q_FORMS
from .noise import AccelBiasModel
from .tilt import TiltMeasurement, TiltSensor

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
# compiled (balancin_common.jit): on 4..7 states numpy's per-call overhead was
# most of the ~35 us of a predict + update; compiled they take about 1 us.
# Sums run in the order numpy's matmul uses, so results agree to rounding.
@jit
def _predict_step(x, P, F, Q, u, dt, W, xn):
    """x = F x + [u dt, 0, ...];  P = (F P) F^T + Q, in place (W, xn scratch)."""
    n = x.shape[0]
    for i in range(n):
        acc = 0.0
        for k in range(n):
            acc += F[i, k] * x[k]
        xn[i] = acc
    for i in range(n):
        x[i] = xn[i]
    x[0] += u * dt
    for i in range(n):
        for j in range(n):
            acc = 0.0
            for k in range(n):
                acc += F[i, k] * P[k, j]
            W[i, j] = acc
    for i in range(n):
        for j in range(n):
            acc = 0.0
            for k in range(n):
                acc += W[i, k] * F[j, k]
            P[i, j] = acc + Q[i, j]


@jit
def _update_step(x, P, T, g, half_rate, half_dt, fy, fz, vy, vz, H, M, K, W):
    """EKF update (module docstring) in place.  Returns (code, nu_y, nu_z, S00,
    S01, S11, nis); code 0 = done, 1 = S not positive definite (nothing
    changed), 2 = a diagonal of P+ not > 0 (x, P updated, as numpy did)."""
    n = x.shape[0]
    b0 = b2 = b3 = 0.0  # the published theta, b_ay, b_az: rows 0, 2, 3 of T x
    for k in range(n):
        b0 += T[0, k] * x[k]
        b2 += T[2, k] * x[k]
        b3 += T[3, k] * x[k]
    th_m = b0 - half_rate
    sn, cs = math.sin(th_m), math.cos(th_m)
    h0, h1 = g * sn + b2, g * cs + b3
    # H = H4 T, H4 = [[g c, g c dt/2, 1, 0], [-g s, -g s dt/2, 0, 1]]
    for k in range(n):
        H[0, k] = g * cs * T[0, k] + g * cs * half_dt * T[1, k] + T[2, k]
        H[1, k] = -g * sn * T[0, k] - g * sn * half_dt * T[1, k] + T[3, k]
    for i in range(n):
        for r in range(2):
            acc = 0.0
            for k in range(n):
                acc += P[i, k] * H[r, k]
            M[i, r] = acc
    s00 = s01 = s10 = s11 = 0.0  # S = H M + R
    for i in range(n):
        s00 += H[0, i] * M[i, 0]
        s01 += H[0, i] * M[i, 1]
        s10 += H[1, i] * M[i, 0]
        s11 += H[1, i] * M[i, 1]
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
    for i in range(n):  # W = P - K M^T - M K^T + (K S) K^T
        ks0 = K[i, 0] * s00 + K[i, 1] * s01
        ks1 = K[i, 0] * s01 + K[i, 1] * s11
        for j in range(n):
            kmt = K[i, 0] * M[j, 0] + K[i, 1] * M[j, 1]
            mkt = M[i, 0] * K[j, 0] + M[i, 1] * K[j, 1]
            W[i, j] = P[i, j] - kmt - mkt + (ks0 * K[j, 0] + ks1 * K[j, 1])
    ok = True
    for i in range(n):
        for j in range(n):
            P[i, j] = 0.5 * (W[i, j] + W[j, i])
        ok = ok and P[i, i] > 0.0
    nis = nu0 * (i00 * nu0 + i01 * nu1) + nu1 * (i01 * nu0 + i11 * nu1)
    return (0 if ok else 2), nu0, nu1, s00, s01, s11, nis


@jit
def _published_cov(T, P, W, out):
    """out = T P T^T (4x4); W (4, n) scratch."""
    n = P.shape[0]
    for r in range(4):
        for j in range(n):
            acc = 0.0
            for k in range(n):
                acc += T[r, k] * P[k, j]
            W[r, j] = acc
    for r in range(4):
        for q in range(4):
            acc = 0.0
            for k in range(n):
                acc += W[r, k] * T[q, k]
            out[r, q] = acc


class BiasAwareTiltFilter:
    """EKF for [theta rad, b_g rad/s, b_ay m/s^2, b_az m/s^2] (module docstring).

    Public API as TiltKalmanFilter except ``update(f_y, f_z, var_y, var_z)``;
    ``x``, ``P`` are in the published coordinates (4, 4x4: P[0, 0] tilt,
    P[1, 1] gyro bias), ``accel_bias`` = x[2:].  Implements protocol.TiltFilter.
    """

    estimates_bias = True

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
        for name, val in (('sigma_v', sigma_v), ('sigma_u', sigma_u)):
            if not (math.isfinite(val) and val >= 0.0):
                raise ValueError(f'{name} must be finite and >= 0, got {val!r}')
        if q_form not in Q_FORMS:
            raise ValueError(f'q_form must be one of {Q_FORMS}, got {q_form!r}')
        self.sigma_v, self.sigma_u, self.q_form = float(sigma_v), float(sigma_u), q_form
        self.sensor = sensor if sensor is not None else TiltSensor()
        self.bias_model, self.g, self.midpoint = bias_model, self.sensor.g, self.sensor.midpoint
        self._layout(gyro_gm if gauss_markov else None, bool(gauss_markov))
        self._cache = (None, None, None)
        self.reset()
        self._warm_up()

    def _warm_up(self, dt: float = 0.01) -> None:
        """Run the compiled steps once on scratch data, so that numba compiles them
        (or loads them from its cache) now, not at the first sample: that costs
        seconds on a fresh machine, and a node would fall behind by as much."""
        cache = self._cache
        F, Q = self._matrices(dt)
        self._cache = cache
        x, P = np.zeros(self.n), np.eye(self.n)
        W, xn, H, M = self._scratch
        _predict_step(x, P, F, Q, 0.0, dt, W, xn)
        _update_step(x, P, self.T, self.g, 0.0, 0.0, 0.0, self.g, 1.0, 1.0, H, M, self._Kbuf, W)
        _published_cov(self.T, P, self._TW, np.empty((4, 4)))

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
        self._scratch = (np.empty((n, n)), np.empty(n), np.empty((2, n)), np.empty((n, 2)))
        self._Kbuf, self._TW = np.empty((n, 2)), np.empty((4, n))
        # where b_g = x[1] (+ x[j]) lives, for the cheap scalar path of predict
        self._gyro = [1] + [4 + j for j, (i, _, _) in enumerate(gm) if i == 1]

    def reset(self) -> None:
        """Forget the state; ``initialize`` must be called again."""
        self._x = np.zeros(self.n)
        self._P = np.eye(self.n)
        self._half_rate = 0.0  # (u - b_g) dt / 2 of the last prediction [rad]
        self._half_dt = 0.0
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
        self._x = np.concatenate([x0, np.zeros(self.n - 4)])
        self._P = P
        self._half_rate = self._half_dt = 0.0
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
        _published_cov(self.T, self._P, self._TW, out)
        return out

    @property
    def theta(self) -> float:
        """Tilt estimate [rad]."""
        return float(self._x[0])

    @property
    def bias(self) -> float:
        """Gyro bias estimate [rad/s]."""
        x = self._x
        return float(sum(x[j] for j in self._gyro))

    @property
    def accel_bias(self) -> np.ndarray:
        """Accelerometer bias estimate (b_ay, b_az) [m/s^2]."""
        return self.T[2:] @ self._x

    def rate_estimate(self, u: float) -> float:
        """Bias-corrected rate u - b_g [rad/s]."""
        return float(u) - self.bias

    # ------------------------------------------------------------------- steps
    def _matrices(self, dt: float):
        """(F, Q) over dt (module docstring), cached."""
        cdt, F, Q = self._cache
        if cdt is not None and abs(dt - cdt) <= DT_REUSE * cdt:
            return F, Q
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
        self._cache = (dt, F, Q)
        return F, Q

    def predict(self, u: float, dt: float) -> None:
        """x- = F x + [u dt, 0, ...], P- = F P F^T + Q (u [rad/s] mean over dt [s])."""
        self._check_ready()
        if not (math.isfinite(dt) and dt > 0.0):
            raise ValueError(f'dt must be finite and > 0, got {dt!r}')
        if not math.isfinite(u):
            raise ValueError(f'u must be finite, got {u!r}')
        F, Q = self._matrices(dt)
        rate = u - self.bias
        W, xn = self._scratch[0], self._scratch[1]
        _predict_step(self._x, self._P, F, Q, float(u), float(dt), W, xn)
        if self.midpoint:
            self._half_rate, self._half_dt = 0.5 * dt * rate, 0.5 * dt

    def update(self, f_y: float, f_z: float, var_y: float, var_z: float):
        """EKF update with specific force (f_y, f_z) [m/s^2], variances [m^2/s^4].

        Returns (nu (2,) [m/s^2], S (2x2)); ``self.nis`` = nu^T S^-1 nu (2 dof).
        """
        self._check_ready()
        if not (math.isfinite(f_y) and math.isfinite(f_z)):
            raise ValueError('f_y, f_z must be finite')
        if not (var_y > 0.0 and var_z > 0.0 and math.isfinite(var_y + var_z)):
            raise ValueError(f'var_y, var_z must be finite and > 0, got {var_y!r}, {var_z!r}')
        W, _, H, M = self._scratch
        code, nu0, nu1, s00, s01, s11, nis = _update_step(
            self._x, self._P, self.T, self.g, self._half_rate, self._half_dt,
            float(f_y), float(f_z), float(var_y), float(var_z), H, M, self._Kbuf, W,
        )  # fmt: skip
        S = np.array([[s00, s01], [s01, s11]])
        if code == 1:
            det = s00 * s11 - s01 * s01
            raise np.linalg.LinAlgError(f'innovation covariance not positive definite: det {det!r}')
        self.nis = nis
        if code == 2:
            raise np.linalg.LinAlgError(f'P lost positive definiteness: {self.P!r}')
        nu = np.array([nu0, nu1])
        return nu, S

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

    def is_spd(self) -> bool:
        """True if P is positive definite (Cholesky)."""
        try:
            np.linalg.cholesky(self._P)
        except np.linalg.LinAlgError:
            return False
        return True

    def _check_ready(self) -> None:
        if not self.initialized:
            raise RuntimeError('BiasAwareTiltFilter.initialize() must be called first')
