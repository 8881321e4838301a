"""Two-state tilt Kalman filter (the course filter): x = [theta, b_omega]^T, u = omega_M,
z = theta_M.  Equations and their derivation: docs/kalman-filter.md ("Filter model").

    theta_dot = omega_M - b - eta_omega     sigma_v [rad/s/sqrt(Hz)]
    b_dot     = eta_alpha                   sigma_u [rad/s^2/sqrt(Hz)]
    theta_M   = theta + eta_theta           R = sigma_theta^2 [rad^2], given per update

Discrete over dt, gyro held over the step::

    F = [[1, -dt], [0, 1]]    G = [dt, 0]^T    H = [1, 0]    L = [[-dt, 0], [0, dt]]
    Q ("exact", Van Loan) = [[sigma_v^2 dt + sigma_u^2 dt^3/3, -sigma_u^2 dt^2/2],
                             [-sigma_u^2 dt^2/2,               sigma_u^2 dt     ]]
    Q ("first_order")     = L diag(sigma_v^2/dt, sigma_u^2/dt) L^T = diag(sigma_v^2 dt, sigma_u^2 dt)

z also carries the accelerometer-bias term h_c . b_a, which x cannot represent:
consider.py adds it to P as a Schmidt consider state, bias_kalman.py estimates
it (docs/estimation.md).  This module also holds the compiled tilt core that
the course, consider and Mahony kinds share.
"""

from __future__ import annotations

import math

import numpy as np

from balancin_common.jit import jit

from .protocol import Q_FORMS, FilterBase, check_noise, check_prior
from .tilt import MIN_NORM as TILT_MIN_NORM
from .tilt import TiltMeasurement, TiltSensor, force_sensitivity, measure_kernel


def transition(dt: float) -> np.ndarray:
    """State transition F(dt) = [[1, -dt], [0, 1]] (dt in s)."""
    return np.array([[1.0, -dt], [0.0, 1.0]])


def input_matrix(dt: float) -> np.ndarray:
    """Input matrix G(dt) = [dt, 0]^T: theta gains u*dt [rad per rad/s]."""
    return np.array([dt, 0.0])


def noise_matrix(dt: float) -> np.ndarray:
    """Noise input L(dt) = [[-dt, 0], [0, dt]] for w = [eta_omega_k, eta_alpha_k]."""
    return np.array([[-dt, 0.0], [0.0, dt]])


def process_noise(sigma_v: float, sigma_u: float, dt: float, q_form: str = 'exact') -> np.ndarray:
    """Discrete process-noise covariance Q(dt) [[rad^2, rad^2/s], [., rad^2/s^2]].

    Args:
        sigma_v: gyro white-noise density [rad/s/sqrt(Hz)].
        sigma_u: bias random-walk density [rad/s^2/sqrt(Hz)].
        dt: step [s].
        q_form: "exact" (Van Loan integral) or "first_order" (L W L^T).
    """
    qv, qu = sigma_v**2, sigma_u**2
    if q_form == 'exact':
        return np.array(
            [[qv * dt + qu * dt**3 / 3.0, -qu * dt**2 / 2.0], [-qu * dt**2 / 2.0, qu * dt]]
        )
    if q_form == 'first_order':
        L = noise_matrix(dt)
        W = np.diag([qv / dt, qu / dt])  # per-sample variances of w_k
        return L @ W @ L.T
    raise ValueError(f'q_form must be one of {Q_FORMS}, got {q_form!r}')


# ------------------------------------------------ the one compiled tilt core
# The predict and correct arithmetic of the course filter (this module), its
# consider form (consider.py) and Mahony's loop (mahony.py): x = [theta, b] and
# P = the 2x2 covariance, or the 6x6 consider-augmented one (consider.py
# docstring).  The streaming classes call ``tilt_predict`` / ``tilt_correct``
# once per sample; ``tilt_span`` loops over them for the batch path
# (batch.py), so both run the same code.  ``c`` holds the constants (indices
# below) and the per-dt cache of the consider transition.
QV, QU, EXACT, MID, ASIN, G, FIXED, KP, KI = range(9)
TAU, SB, KW = 9, 11, 13  # (y, z) pairs of the accelerometer consider model
CDT, AY, AZ, QY, QZ = 15, 16, 17, 18, 19
SIGMA_A, MIN_NORM = 20, 21  # the sensor's, for tilt.measure_kernel
N_CONST = 22


def tilt_constants(sigma_v, sigma_u, q_form, sensor, bias_model=None, gains=None) -> np.ndarray:
    """The constants array ``c`` of the tilt core: noise, Q form, the sensor's
    midpoint / measurement / g, the consider model (noise.AccelBiasModel) and
    the fixed gains (kp [1/s], ki [1/s^2]) or None for the Kalman gain."""
    c = np.zeros(N_CONST)
    c[QV], c[QU], c[EXACT] = sigma_v**2, sigma_u**2, q_form == 'exact'
    c[MID], c[ASIN], c[G] = 0.5 * sensor.midpoint, sensor.measurement == 'asin', sensor.g
    if gains is not None:
        c[FIXED], c[KP], c[KI] = 1.0, gains[0], gains[1]
    if bias_model is not None:
        for i in (0, 1):
            c[TAU + i] = bias_model.corr_time[i]
            c[SB + i] = bias_model.instability[i]
            c[KW + i] = bias_model.random_walk[i]
    c[CDT] = math.nan
    c[SIGMA_A], c[MIN_NORM] = sensor.sigma_a, TILT_MIN_NORM
    return c


def rerun_span(kernel, state, *args):
    """``kernel(*state, *args)``: a span kernel over the arrays args[0], ... that
    returns the samples done (or (done, code), code 2 a failure).  When it stopped
    at a sample that failed, ``state`` (the filter's arrays, updated in place) is
    put back as after the sample before: restored from a copy and the samples
    before run again (the same code on the same data, so the same state, bit for
    bit; a failure is rare, so no per-sample snapshot).  Returns what kernel did."""
    saved = [a.copy() for a in state]
    res = kernel(*state, *args)
    done, failed = (res, res < len(args[0])) if isinstance(res, int) else (res[0], res[1] == 2)
    if failed:
        for a, s in zip(state, saved):
            a[...] = s
        if done:
            kernel(*state, *(a[:done] if isinstance(a, np.ndarray) else a for a in args))
    return res


@jit
def gm_transition(dt, tau, sb, k):
    """(a, q) of one Gauss-Markov (tau finite) or random-walk consider state over dt
    (consider.consider_transition): a = exp(-dt/tau), q = sb^2 (1 - a^2) + k^2 dt."""
    if math.isfinite(tau):
        a = math.exp(-dt / tau)
        q = sb * sb * -math.expm1(-2.0 * dt / tau)
    else:
        a = 1.0
        q = sb * sb * dt
    return a, q + k * k * dt


@jit
def _q(qv, qu, exact, dt):
    """(q00, q01, q11) of process_noise, written out."""
    if exact:
        return qv * dt + qu * dt**3 / 3.0, -0.5 * qu * dt**2, qu * dt
    return qv * dt, 0.0, qu * dt  # first_order: L diag(sigma_v^2/dt, sigma_u^2/dt) L^T


@jit
def predict2(theta, b, p00, p01, p11, u, dt, qv, qu, exact):
    """The 2x2 time update on scalars: (theta-, p00-, p01-, p11-); b- = b."""
    q00, q01, q11 = _q(qv, qu, exact, dt)
    # F P F^T with F = [[1, -dt], [0, 1]]
    return (
        theta + dt * (u - b),
        p00 - 2.0 * dt * p01 + dt * dt * p11 + q00,
        p01 - dt * p11 + q01,
        p11 + q11,
    )


@jit
def update2(theta, b, p00, p01, p11, z, R, fixed, k0, k1):
    """The 2x2 measurement update on scalars, Joseph form with I - K H =
    [[1 - k0, 0], [-k1, 1]] written out (gain: Kalman unless ``fixed``):
    (theta+, b+, p00+, p01+, p11+, nu, S)."""
    nu = z - theta
    S = p00 + R
    if not fixed:
        k0, k1 = p00 / S, p01 / S
    a = 1.0 - k0
    return (
        theta + k0 * nu,
        b + k1 * nu,
        a * a * p00 + R * k0 * k0,
        a * (p01 - k1 * p00) + R * k0 * k1,
        p11 - 2.0 * k1 * p01 + k1 * k1 * p00 + R * k1 * k1,
        nu,
        S,
    )


@jit
def tilt_predict(x, P, c, u, dt):
    """x- = F x + G u;  P- = F P F^T + Q (2x2, predict2), or Phi_a P Phi_a^T + Q_a
    (6x6), in place."""
    if P.shape[0] == 2:
        x[0], P[0, 0], p01, P[1, 1] = predict2(
            x[0], x[1], P[0, 0], P[0, 1], P[1, 1], u, dt, c[QV], c[QU], c[EXACT]
        )
        P[0, 1] = P[1, 0] = p01
        return
    x[0] += dt * (u - x[1])
    q00, q01, q11 = _q(c[QV], c[QU], c[EXACT], dt)
    if c[CDT] != dt:
        c[AY], c[QY] = gm_transition(dt, c[TAU], c[SB], c[KW])
        c[AZ], c[QZ] = gm_transition(dt, c[TAU + 1], c[SB + 1], c[KW + 1])
        c[CDT] = dt
    ay, az = c[AY], c[AZ]
    for j in range(6):  # Phi_a P: row 0 -= dt row 1, Gauss-Markov rows scaled
        P[0, j] -= dt * P[1, j]
    for i in range(6):  # (Phi_a P) Phi_a^T: col 0 -= dt col 1
        P[i, 0] -= dt * P[i, 1]
    for j in range(6):
        P[4, j] *= ay
        P[5, j] *= az
    for i in range(6):
        P[i, 4] *= ay
        P[i, 5] *= az
    P[0, 0] += q00
    P[0, 1] += q01
    P[1, 0] += q01
    P[1, 1] += q11
    P[4, 4] += c[QY]
    P[5, 5] += c[QZ]


@jit
def tilt_update(x, P, z, R, hy, hz, fixed, k0, k1, w):
    """Measurement update with tilt z [rad], variance R [rad^2]; returns (code, nu, S).

    Gain: the Kalman gain P- H^T / S (Schmidt for the 6x6: K_p = 0) unless
    ``fixed`` (k0, k1).  2x2: the Joseph form with I - K H = [[1 - k0, 0],
    [-k1, 1]] written out; 6x6: H_a = [1, 0, hy, hz, hy, hz],
    Pa+ = Pa- - K M^T - M K^T + S K K^T with M = Pa- H_a^T (consider.py).
    code 0: done; 1: z or R not finite (R > 0), nothing changed; 2: P lost
    positive definiteness (x, P updated)."""
    if not (math.isfinite(z) and math.isfinite(R) and R > 0.0):
        return 1, 0.0, 0.0
    if P.shape[0] == 2:
        x[0], x[1], P[0, 0], p01, P[1, 1], nu, S = update2(
            x[0], x[1], P[0, 0], P[0, 1], P[1, 1], z, R, fixed, k0, k1
        )
        P[0, 1] = P[1, 0] = p01
        return (0 if spd2(P[0, 0], p01, P[1, 1]) else 2), nu, S
    nu = z - x[0]
    for i in range(6):  # M = Pa- H_a^T
        w[i] = P[i, 0] + hy * (P[i, 2] + P[i, 4]) + hz * (P[i, 3] + P[i, 5])
    S = w[0] + hy * (w[2] + w[4]) + hz * (w[3] + w[5]) + R
    if not fixed:
        k0, k1 = w[0] / S, w[1] / S
    for i in range(2):  # only rows/cols 0, 1 change
        ki = k0 if i == 0 else k1
        for j in range(6):
            kj = k0 if j == 0 else (k1 if j == 1 else 0.0)
            P[i, j] -= ki * w[j] + w[i] * kj - S * ki * kj
    for j in range(2, 6):  # mirror the changed rows
        P[j, 0], P[j, 1] = P[0, j], P[1, j]
    P[1, 0] = P[0, 1] = 0.5 * (P[0, 1] + P[1, 0])
    x[0] += k0 * nu
    x[1] += k1 * nu
    return (0 if spd2(P[0, 0], P[0, 1], P[1, 1]) else 2), nu, S


@jit
def spd2(p00, p01, p11):
    """The (theta, bias) covariance is positive definite (Sylvester)."""
    return p00 > 0.0 and p00 * p11 - p01 * p01 > 0.0


@jit
def fixed_gain_step(kp, ki, dt):
    """Mahony's correction step h = min(dt, 1/kp, 1/(ki dt)) [s] (mahony.py)."""
    h = dt
    if kp * h > 1.0:
        h = 1.0 / kp
    if ki * dt * h > 1.0:
        h = 1.0 / (ki * dt)
    return h


@jit
def stamp_tilt(theta_m, mid, rate, dt):
    """TiltSensor.at_stamp: the interval-mean tilt moved to the stamp (mid = 0.5)."""
    return theta_m + mid * rate * dt if mid != 0.0 else theta_m


@jit
def gain(c, dt):
    """(fixed, k0, k1): Mahony's fixed gain kp h, -ki h (fixed_gain_step), or the
    Kalman gain (fixed False: tilt_update forms it)."""
    if c[FIXED] != 0.0:
        h = fixed_gain_step(c[KP], c[KI], dt)
        return True, c[KP] * h, -c[KI] * h
    return False, 0.0, 0.0


@jit
def tilt_correct(x, P, c, w, theta_m, R, rate, dt):
    """protocol.TiltFilter.correct: z = the tilt at the stamp, h_c at theta-, the
    gain (Kalman, or Mahony's kp h, -ki h with h = mahony.step_h); returns
    (code, nu, S, nis) as tilt_update."""
    z = stamp_tilt(theta_m, c[MID], rate, dt)
    hy = hz = 0.0
    if P.shape[0] == 6:
        g = c[G]
        hy, hz = force_sensitivity(c[ASIN], g * math.sin(x[0]), g * math.cos(x[0]), g)
    fixed, k0, k1 = gain(c, dt)
    code, nu, S = tilt_update(x, P, z, R, hy, hz, fixed, k0, k1, w)
    return code, nu, S, (nu * nu / S if code != 1 else 0.0)


@jit
def tilt_step(x, P, c, w, u, dt, f_y, f_z, o_P):
    """One sample as TiltEstimator runs it: tilt_predict, the tilt of (f_y, f_z)
    (tilt.measure_kernel) and, unless it is LOW_NORM, tilt_correct.  Returns
    (flags, code, nu, S, nis, theta, b), code as tilt_update; the (theta, b)
    block of P into o_P (2x2)."""
    tilt_predict(x, P, c, u, dt)
    th, R, flags = measure_kernel(c[ASIN] != 0.0, f_y, f_z, c[SIGMA_A], c[G], c[MIN_NORM], 0.05)
    code, nu, S, nis = 0, 0.0, 0.0, 0.0
    if not flags & 4:  # TiltFlag.LOW_NORM: predict only
        code, nu, S, nis = tilt_correct(x, P, c, w, th, R, u - x[1], dt)
    o_P[0, 0], o_P[0, 1], o_P[1, 0], o_P[1, 1] = P[0, 0], P[0, 1], P[1, 0], P[1, 1]
    return flags, code, nu, S, nis, x[0], x[1]


@jit
def tilt_span(x, P, c, w, u, zm, R, dt, o_theta, o_b, o_p00, o_p01, o_p11, o_nu, o_S, o_nis):
    """tilt_predict(u_k, dt_k) + tilt_correct(zm_k, R_k, u_k - b, dt_k) for every k,
    outputs written per sample (the 2x2: the same scalar steps, predict2 and
    update2, with the state in locals).  Returns the number of samples done; at
    a sample that fails it stops (``rerun_span`` restores the state before it)."""
    if P.shape[0] == 6:
        for k in range(u.shape[0]):
            tilt_predict(x, P, c, u[k], dt[k])
            code, nu, S, nis = tilt_correct(x, P, c, w, zm[k], R[k], u[k] - x[1], dt[k])
            if code != 0:
                return k
            o_theta[k], o_b[k], o_nu[k], o_S[k], o_nis[k] = x[0], x[1], nu, S, nis
            o_p00[k], o_p01[k], o_p11[k] = P[0, 0], P[0, 1], P[1, 1]
        return u.shape[0]
    th, b, p00, p01, p11 = x[0], x[1], P[0, 0], P[0, 1], P[1, 1]
    qv, qu, exact, mid = c[QV], c[QU], c[EXACT], c[MID]
    for k in range(u.shape[0]):
        h, uk, r = dt[k], u[k], R[k]
        th, p00, p01, p11 = predict2(th, b, p00, p01, p11, uk, h, qv, qu, exact)
        z = stamp_tilt(zm[k], mid, uk - b, h)
        if not (math.isfinite(z) and math.isfinite(r) and r > 0.0):
            return k
        fixed, k0, k1 = gain(c, h)
        th, b, p00, p01, p11, nu, S = update2(th, b, p00, p01, p11, z, r, fixed, k0, k1)
        if not spd2(p00, p01, p11):
            return k
        o_theta[k], o_b[k], o_nu[k], o_S[k], o_nis[k] = th, b, nu, S, nu * nu / S
        o_p00[k], o_p01[k], o_p11[k] = p00, p01, p11
        x[0], x[1], P[0, 0], P[0, 1], P[1, 0], P[1, 1] = th, b, p00, p01, p01, p11
    return u.shape[0]


class TiltCore(FilterBase):
    """State, streaming steps and batch span of the tilt core (above): the base of
    TiltKalmanFilter, ConsiderTiltFilter and MahonyTiltFilter."""

    #: the consider-augmented state (6x6 P) instead of the 2x2
    augmented = False

    def _init_core(self, c: np.ndarray) -> None:
        self._c = c
        self._w = np.empty(6)
        self._x = np.zeros(2)
        n = 6 if self.augmented else 2
        self._P = np.eye(n)
        self.initialized = False
        # compile (or load from numba's cache) every step now, not at the first sample
        x, P, c, w = self._x.copy(), self._P.copy(), c.copy(), self._w
        tilt_span(x, P, c, w, *(np.zeros(1),) * 4, *(np.empty(1),) * 8)
        tilt_predict(x, P, c, 0.0, 1.0)
        tilt_correct(x, P, c, w, 0.0, 0.0, 0.0, 1.0)
        tilt_update(x, P, 0.0, 0.0, 0.0, 0.0, False, 0.0, 0.0, w)
        tilt_step(x, P, c, w, 0.0, 1.0, 0.0, 9.8, np.empty((2, 2)))

    def reset(self) -> None:
        """Forget the state; ``initialize`` / ``start`` must be called again."""
        self._x[:] = 0.0
        self._P[:] = np.eye(self._P.shape[0])
        self.initialized = False

    def _set(self, theta0: float, bias0: float, P: np.ndarray) -> None:
        self._x[0], self._x[1] = theta0, bias0
        self._P[:] = P
        self.initialized = True

    @property
    def P(self) -> np.ndarray:
        """Covariance copy of (theta, bias), 2x2 (with the consider block: Pxx, the
        considered error included)."""
        P = self._P
        return P.copy() if P.shape[0] == 2 else P[:2, :2].copy()

    def is_spd(self) -> bool:
        """True if the (theta, bias) covariance is positive definite (Sylvester)."""
        P = self._P
        return bool(P[0, 0] > 0.0 and P[0, 0] * P[1, 1] - P[0, 1] ** 2 > 0.0)

    def predict(self, u: float, dt: float) -> None:
        """Time update with gyro rate u [rad/s] held over dt [s] (tilt_predict)."""
        self._check_predict(u, dt)
        tilt_predict(self._x, self._P, self._c, u, dt)

    def _error(self, code: int) -> Exception:
        if code == 1:
            return ValueError('z must be finite and R must be finite and > 0')
        return np.linalg.LinAlgError(f'P lost positive definiteness: {self.P!r}')

    def step(self, u: float, dt: float, f_y: float, f_z: float) -> tuple:
        """Protocol (optional): predict + measure + correct in one call (tilt_step)."""
        P = np.empty((2, 2))
        flags, code, nu, S, nis, th, b = tilt_step(
            self._x, self._P, self._c, self._w, u, dt, f_y, f_z, P
        )
        return flags, (self._error(code) if code else None), nu, S, nis, th, b, P, None

    def correct(self, meas: TiltMeasurement, f_y, f_z, var_y, var_z, rate, dt) -> tuple:
        """Protocol: the update with z = the tilt at the stamp (tilt_correct)."""
        self._ready()
        code, nu, S, nis = tilt_correct(self._x, self._P, self._c, self._w, meas.theta, meas.R,
                                        rate, dt)  # fmt: skip
        if code:
            raise self._error(code)
        return nu, S, nis

    def run_span(self, u, fy, fz, zm, R, dt, out) -> int:
        """Protocol (batch): predict + correct over arrays (tilt_span), ``out`` the
        output arrays of the span; returns the number of samples done."""
        state = (self._x, self._P, self._c, self._w)
        return rerun_span(tilt_span, state, u, zm, R, dt, *(out[k] for k in SPAN_FIELDS))


#: what run_span writes, in tilt_span's order
SPAN_FIELDS = ('theta', 'bias', 'p00', 'p01', 'p11', 'innovation', 'S', 'nis')


class TiltKalmanFilter(TiltCore):
    """Linear KF for tilt theta [rad] and gyro bias b [rad/s].

    The caller supplies dt from message stamps; the filter never reads a clock.
    Implements protocol.TiltFilter (``start``, ``correct``, ``run_span``).
    """

    def __init__(
        self,
        sigma_v: float,
        sigma_u: float,
        q_form: str = 'exact',
        sensor: TiltSensor | None = None,
    ):
        """Args: sigma_v [rad/s/sqrt(Hz)], sigma_u [rad/s^2/sqrt(Hz)], q_form,
        sensor: the tilt measurement ``correct`` forms (default TiltSensor())."""
        self.sigma_v, self.sigma_u = check_noise(sigma_v, sigma_u, q_form)
        self.q_form = q_form
        self.sensor = sensor if sensor is not None else TiltSensor()
        self._init_core(tilt_constants(self.sigma_v, self.sigma_u, q_form, self.sensor))

    def initialize(self, theta0: float, bias0: float, P0) -> None:
        """Set x = [theta0 rad, bias0 rad/s] and P = P0 (2x2 SPD)."""
        self._set(float(theta0), float(bias0), check_prior(theta0, bias0, P0))

    def update(self, z: float, R: float) -> tuple[float, float]:
        """Measurement update with tilt z [rad], variance R [rad^2].

            nu = z - H x-              S = H P- H^T + R
            K  = P- H^T / S
            x+ = x- + K nu
            P+ = (I - K H) P- (I - K H)^T + K R K^T     (Joseph form)

        Returns (nu [rad], S [rad^2]); NIS = nu^2 / S.  ValueError on non-finite z or
        R <= 0, numpy.linalg.LinAlgError if P is no longer SPD afterwards.
        """
        self._ready()
        code, nu, S = tilt_update(self._x, self._P, float(z), float(R), 0.0, 0.0, False, 0.0,
                                  0.0, self._w)  # fmt: skip
        if code:
            raise self._error(code)
        return nu, S

    def start(self, meas: TiltMeasurement, bias0: float, P0) -> None:
        """Protocol: x = [meas.theta, bias0], P = P0."""
        self.initialize(meas.theta, bias0, P0)
