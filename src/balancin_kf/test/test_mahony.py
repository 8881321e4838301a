"""MahonyTiltFilter: reference loop, Lyapunov steady state, honest covariance,
the consider-augmented covariance on the full 3DM-GX1 profile, API.

Pure numpy, no ROS.  Noise: the MicroStrain 3DM-GX1 profile at 100 Hz
(noise.filter_noise).  Errors are e = truth - estimate, (theta, gyro bias).
"""

import dataclasses
import functools
import math

import numpy as np
import pytest
from scipy.stats import chi2

from balancin_common.constants import STANDARD_GRAVITY as G
from balancin_imu.catalog import load_profile
from balancin_imu.error_model import ImuErrorModel
from balancin_kf import mahony
from balancin_kf.consider import consider_prior, consider_transition
from balancin_kf.estimator import TiltEstimator
from balancin_kf.farrenkopf import steady_state
from balancin_kf.kalman import process_noise
from balancin_kf.mahony import OPTIONS, MahonyTiltFilter, default_gains, make, steady_covariance
from balancin_kf.noise import AccelBiasModel, FilterNoise, filter_noise
from balancin_kf.protocol import FilterSetup, TiltFilter
from balancin_kf.tilt import TiltFlag, TiltMeasurement, TiltSensor
from balancin_sim.simulation import Simulation

DT = 0.01


@functools.lru_cache(maxsize=None)
def gx1() -> FilterNoise:
    return filter_noise(load_profile('3dm_gx1'), DT)


def nominal_R() -> float:
    return (gx1().sigma_a / G) ** 2


def default_filter(sensor=None, q_form='exact') -> MahonyTiltFilter:
    n = gx1()
    kp, ki = default_gains(n.sigma_v, n.sigma_u, n.sigma_a / G, DT)
    return MahonyTiltFilter(kp, ki, n.sigma_v, n.sigma_u, q_form, sensor)


# --------------------------------------------------------------- the test's own model
def loop_matrices(kp, ki, sigma_v, sigma_u, R, dt, q_form='exact'):
    """A = (I - K H) F and B = (I - K H) Q (I - K H)^T + K R K^T, written from the
    equations (K = [kp dt, -ki dt]^T, Q = kalman.process_noise)."""
    F = np.array([[1.0, -dt], [0.0, 1.0]])
    K = np.array([[kp * dt], [-ki * dt]])
    M = np.eye(2) - K @ np.array([[1.0, 0.0]])
    Q = process_noise(sigma_v, sigma_u, dt, q_form)
    return M @ F, M @ Q @ M.T + R * (K @ K.T), F, Q


def lyapunov_by_doubling(A, B, iterations=60):
    """P = sum_k A^k B A^kT by squaring (Smith): 2^60 terms, no scipy."""
    P, Ak = B.copy(), A.copy()
    for _ in range(iterations):
        P = P + Ak @ P @ Ak.T
        Ak = Ak @ Ak
    return 0.5 * (P + P.T)


def reference_run(kp, ki, sigma_v, sigma_u, q_form, midpoint, x0, P0, steps):
    """The Mahony equations as a plain loop with numpy matrices.

    steps: (u, dt, theta_M, R, update) per sample.  Returns per-sample
    (theta, b, P00, P01, P11, nu, S, nis); nu = S = nis = 0 without update.
    """
    theta, b = x0
    P = np.array(P0, dtype=float)
    H = np.array([[1.0, 0.0]])
    out = []
    for u, dt, theta_m, R, update in steps:
        theta = theta + (u - b) * dt
        F = np.array([[1.0, -dt], [0.0, 1.0]])
        P = F @ P @ F.T + process_noise(sigma_v, sigma_u, dt, q_form)
        nu = S = nis = 0.0
        if update:
            z = theta_m + 0.5 * (u - b) * dt if midpoint else theta_m
            nu = z - theta
            S = P[0, 0] + R
            nis = nu * nu / S
            theta = theta + kp * dt * nu
            b = b - ki * dt * nu
            K = np.array([[kp * dt], [-ki * dt]])
            M = np.eye(2) - K @ H
            P = M @ P @ M.T + R * (K @ K.T)
        out.append((theta, b, P[0, 0], P[0, 1], P[1, 1], nu, S, nis))
    return np.array(out)


# ------------------------------------------------------------------ 1. reference loop
@pytest.mark.parametrize('midpoint', [False, True])
@pytest.mark.parametrize('q_form', ['exact', 'first_order'])
def test_equals_reference_loop(midpoint, q_form):
    rng = np.random.default_rng(7)
    n_steps = 3000
    kp, ki, sv, su = 2.3, 0.4, 2e-3, 3e-4
    dts = DT * (1.0 + 0.3 * rng.uniform(-1.0, 1.0, n_steps))  # jitter, h = dt throughout
    t = np.cumsum(dts)
    u = 0.5 * np.cos(1.7 * t) + 0.02 + 0.01 * rng.standard_normal(n_steps)
    theta_m = 0.3 * np.sin(1.7 * t) + 0.005 * rng.standard_normal(n_steps)
    R = 2.5e-5 * (1.0 + 0.1 * rng.uniform(size=n_steps))
    update = rng.uniform(size=n_steps) > 0.05  # a few predict-only samples
    x0, P0 = (0.01, -0.003), np.array([[1e-4, 2e-7], [2e-7, 1e-5]])
    ref = reference_run(kp, ki, sv, su, q_form, midpoint, x0, P0, zip(u, dts, theta_m, R, update))

    f = MahonyTiltFilter(kp, ki, sv, su, q_form, TiltSensor(midpoint=midpoint))
    f.start(TiltMeasurement(x0[0], 1e-4, TiltFlag.OK), x0[1], P0)
    got = []
    for k in range(n_steps):
        f.predict(u[k], dts[k])
        nu = S = nis = 0.0
        if update[k]:
            meas = TiltMeasurement(theta_m[k], R[k], TiltFlag.OK)
            nu, S, nis = f.correct(meas, 0.0, G, None, None, f.rate_estimate(u[k]), dts[k])
        P = f.P
        got.append((f.theta, f.bias, P[0, 0], P[0, 1], P[1, 1], nu, S, nis))
    got = np.array(got)
    # rounding only: the scalar expansion and the matrix products differ in order
    scale = np.max(np.abs(ref), axis=0)
    np.testing.assert_allclose(got / scale, ref / scale, rtol=1e-11, atol=1e-12)


def test_long_gap_bounds_the_step():
    """h = min(dt, 1/kp, 1/(ki dt)): after a 20 s gap theta lands on z (kp h = 1),
    the bias step is at most the drift rate nu/dt, and every step's A is stable."""
    f = MahonyTiltFilter(1.5, 0.065, 1e-3, 4e-5)
    f.start(TiltMeasurement(0.0, 1e-5, TiltFlag.OK), 0.0, np.diag([1e-5, 1e-6]))
    f.predict(0.01, 20.0)  # theta- = 0.2
    nu, S, nis = f.correct(TiltMeasurement(0.05, 1e-5, TiltFlag.OK), 0, G, None, None, 0.0, 20.0)
    assert nu == pytest.approx(-0.15)
    assert f.theta == pytest.approx(0.05, abs=1e-15)
    assert abs(f.bias) <= abs(nu) / 20.0 * (1 + 1e-12)
    assert np.all(np.linalg.eigvalsh(f.P) > 0.0)
    for kp, ki in [(1.5, 0.065), (50.0, 1e4), (0.1, 0.0)]:
        for dt in np.geomspace(1e-4, 1e4, 17):
            A, _ = mahony.error_model(kp, ki, 1e-3, 4e-5, 1e-5, dt)
            assert max(abs(np.linalg.eigvals(A))) <= 1.0 + 1e-12, (kp, ki, dt)


# --------------------------------------------------------- 2. covariance -> Lyapunov
@pytest.mark.parametrize(
    'gains, q_form', [(None, 'exact'), ((3.0, 0.5), 'exact'), ((0.8, 0.02), 'first_order')]
)
def test_covariance_converges_to_lyapunov(gains, q_form):
    n, R = gx1(), nominal_R()
    f = (
        default_filter(q_form=q_form)
        if gains is None
        else MahonyTiltFilter(*gains, n.sigma_v, n.sigma_u, q_form)
    )
    A, B, F, Q = loop_matrices(f.kp, f.ki, n.sigma_v, n.sigma_u, R, DT, q_form)
    P_ref = lyapunov_by_doubling(A, B)
    Pm_ref = F @ P_ref @ F.T + Q
    # the slowest error mode decays like rho(A)^(2k): run until that is e^-45
    steps = int(math.ceil(-45.0 / math.log(max(abs(np.linalg.eigvals(A))) ** 2)))
    f.start(TiltMeasurement(0.0, R, TiltFlag.OK), 0.0, np.diag([R, 1e-4]))
    meas = TiltMeasurement(0.0, R, TiltFlag.OK)
    for _ in range(steps):
        f.predict(0.0, DT)
        _, S, _ = f.correct(meas, 0.0, G, None, None, 0.0, DT)
    np.testing.assert_allclose(f.P, P_ref, rtol=1e-9, atol=1e-12 * P_ref[0, 0])
    assert S == pytest.approx(Pm_ref[0, 0] + R, rel=1e-9)
    P, Pm = steady_covariance(f.kp, f.ki, n.sigma_v, n.sigma_u, R, DT, q_form)
    np.testing.assert_allclose(P, P_ref, rtol=1e-9, atol=1e-12 * P_ref[0, 0])
    np.testing.assert_allclose(Pm, Pm_ref, rtol=1e-9, atol=1e-12 * P_ref[0, 0])
    if gains is None:
        # the default gains are the Kalman steady-state gain: Lyapunov = Riccati
        ss = steady_state(n.sigma_v, n.sigma_u, n.sigma_a / G, DT)
        np.testing.assert_allclose(P_ref, ss.P_plus, rtol=1e-7)
        assert Pm_ref[0, 0] == pytest.approx(ss.P_minus_thth, rel=1e-7)


def test_no_steady_state_without_integral_gain():
    with pytest.raises(ValueError, match='steady state'):
        steady_covariance(1.5, 0.0, 1e-3, 4e-5, 1e-5, DT)


# --------------------------------------------------- 3. honest covariance (matched)
def simulate(seed, duration, P0_draw=None, b0_std=0.0):
    """Matched-model truth: theta(t) smooth, b an exact random walk (sigma_u),
    u_k the mean of omega + b + eta over (t_{k-1}, t_k], f at t_k with sigma_a.

    Returns theta[0..N], b[0..N], u[1..N], f_y, f_z [0..N], and the initial
    errors (e_theta0, e_b0) if P0_draw is given (drawn from it), else None.
    """
    n = gx1()
    rng = np.random.default_rng(seed)
    N = int(round(duration / DT))
    t = np.arange(N + 1) * DT
    phase = rng.uniform(0.0, 2.0 * math.pi, 2)
    theta = 0.2 * np.sin(2.0 * math.pi * 0.3 * t + phase[0]) + 0.05 * np.sin(
        2.0 * math.pi * 1.1 * t + phase[1]
    )
    # (db, int_0^dt (b(s) - b_{k-1}) ds) of a walk of density sigma_u over one step
    su2 = n.sigma_u**2
    C = su2 * np.array([[DT, DT**2 / 2.0], [DT**2 / 2.0, DT**3 / 3.0]])
    inc = rng.standard_normal((N, 2)) @ np.linalg.cholesky(C).T
    e0 = None
    if P0_draw is not None:
        e0 = np.linalg.cholesky(P0_draw) @ rng.standard_normal(2)
        b_start = e0[1]  # estimate bias0 = 0, e_b = b - b_hat
    else:
        b_start = b0_std * rng.standard_normal()
    b = b_start + np.concatenate([[0.0], np.cumsum(inc[:, 0])])
    eta = n.sigma_v / math.sqrt(DT) * rng.standard_normal(N)
    u = np.diff(theta) / DT + b[:-1] + inc[:, 1] / DT + eta
    f_y = G * np.sin(theta) + n.sigma_a * rng.standard_normal(N + 1)
    f_z = G * np.cos(theta) + n.sigma_a * rng.standard_normal(N + 1)
    return theta, b, u, f_y, f_z, e0


def run_filter(f, theta, b, u, f_y, f_z, start_meas, P0):
    """Errors e_k = truth - estimate and P_k after each sample's correct."""
    f.start(start_meas, 0.0, P0)
    N = len(u)
    e = np.empty((N, 2))
    P = np.empty((N, 3))
    sensor = f.sensor
    for k in range(N):
        f.predict(u[k], DT)
        meas = sensor.measure(f_y[k + 1], f_z[k + 1])
        f.correct(meas, f_y[k + 1], f_z[k + 1], None, None, f.rate_estimate(u[k]), DT)
        e[k] = theta[k + 1] - f.theta, b[k + 1] - f.bias
        Pk = f.P
        P[k] = Pk[0, 0], Pk[0, 1], Pk[1, 1]
    return e, P


def nees(e, P):
    det = P[:, 0] * P[:, 2] - P[:, 1] ** 2
    return (
        P[:, 2] * e[:, 0] ** 2 - 2.0 * P[:, 1] * e[:, 0] * e[:, 1] + P[:, 0] * e[:, 1] ** 2
    ) / det


def nees_mean_dof(A, P, n):
    """Effective number of independent chi^2_2 terms in the mean of n consecutive
    stationary NEES values: 4 / Var(mean).  For Gaussian e with lag-j covariance
    E[e_{k+j} e_k^T] = A^j P, Cov(NEES_k, NEES_{k+j}) = 2 tr(A^jT P^-1 A^j P)."""
    Pi = np.linalg.inv(P)
    total, Aj = 4.0 * n, np.eye(2)
    for j in range(1, n):
        Aj = A @ Aj
        c = 2.0 * np.trace(Aj.T @ Pi @ Aj @ P)
        total += 2.0 * (n - j) * c
        if c < 1e-12:
            break
    return 4.0 * n * n / total


SEEDS = range(20)
DURATION = 120.0  # s per seed


def test_nees_honest_on_matched_model():
    """Mean 2-dof NEES over 20 seeds x 120 s at 100 Hz inside its chi^2 95% band.

    No cut: each run starts stationary (P0 = the steady state, the initial
    errors drawn from it), so the error process is stationary from the first
    sample.  The band counts the independent samples honestly: the NEES of
    one run is correlated over the loop's slowest mode (tau = 23 s), and the
    mean of n of them has the variance of ``nees_mean_dof`` independent
    chi^2_2 terms (~11 per run here, not 12000); seeds are independent, so the
    mean over all is ~ chi^2(2 N_eff) / N_eff, N_eff = 20 x that count.
    """
    n, R = gx1(), nominal_R()
    f = default_filter(TiltSensor('atan2', n.sigma_a, G, midpoint=False))
    A, B, _, _ = loop_matrices(f.kp, f.ki, n.sigma_v, n.sigma_u, R, DT)
    P_ss = lyapunov_by_doubling(A, B)
    values, inside, e_all, P_all = [], 0, [], []
    for seed in SEEDS:
        theta, b, u, f_y, f_z, e0 = simulate(seed, DURATION, P0_draw=P_ss)
        start = TiltMeasurement(theta[0] - e0[0], R, TiltFlag.OK)
        e, P = run_filter(f, theta, b, u, f_y, f_z, start, P_ss)
        values.append(nees(e, P))
        inside += np.count_nonzero(np.abs(e[:, 0]) <= 3.0 * np.sqrt(P[:, 0]))
        e_all.append(e)
        P_all.append(P)
    values = np.concatenate(values)
    e_all, P_all = np.concatenate(e_all), np.concatenate(P_all)
    n_eff = len(SEEDS) * nees_mean_dof(A, P_ss, int(round(DURATION / DT)))
    lo, hi = chi2.ppf([0.025, 0.975], 2.0 * n_eff) / n_eff
    mean = float(np.mean(values))
    frac = inside / len(values)
    figures = (
        f'NEES(2) mean {mean:.3f}, band [{lo:.3f}, {hi:.3f}] (N_eff {n_eff:.0f} of {len(values)}); '
        f'theta {np.mean(e_all[:, 0] ** 2 / P_all[:, 0]):.3f}, '
        f'bias {np.mean(e_all[:, 1] ** 2 / P_all[:, 2]):.3f}; |e_theta| <= 3 sigma {frac:.4f}'
    )
    assert lo <= mean <= hi, figures
    assert frac >= 0.97, figures


def test_nees_honest_in_the_transient_from_P0():
    """Started from the accelerometer tilt and the 3DM-GX1 turn-on bias prior
    (12 mrad/s, 56 times the steady bias std), P follows the error through
    the transient: at t = 0.1, 1, 5 s the NEES summed over 400 independent
    seeds is ~ chi^2(800).  Three checks at 99 % each (family-wise >= 97 %)."""
    n = gx1()
    sb0 = math.sqrt(n.gyro_bias_var)
    sensor = TiltSensor('atan2', n.sigma_a, G, midpoint=False)
    f = default_filter(sensor)
    check = [int(round(t / DT)) - 1 for t in (0.1, 1.0, 5.0)]
    totals = np.zeros(len(check))
    n_seeds = 400
    for seed in range(1000, 1000 + n_seeds):
        theta, b, u, f_y, f_z, _ = simulate(seed, 5.0, b0_std=sb0)
        meas0 = sensor.measure(f_y[0], f_z[0])
        e, P = run_filter(f, theta, b, u, f_y, f_z, meas0, np.diag([meas0.R, sb0**2]))
        totals += nees(e[check], P[check])
    lo, hi = chi2.ppf([0.005, 0.995], 2 * n_seeds)
    assert np.all((lo <= totals) & (totals <= hi)), totals / n_seeds


# ---------------------------------------------------------------------- 4. bad args
@pytest.mark.parametrize(
    'kwargs, name',
    [
        (dict(kp=0.0), 'kp'),
        (dict(kp=-1.0), 'kp'),
        (dict(kp=math.nan), 'kp'),
        (dict(kp=math.inf), 'kp'),
        (dict(kp='1'), 'kp'),
        (dict(ki=-0.1), 'ki'),
        (dict(ki=math.inf), 'ki'),
        (dict(ki=math.nan), 'ki'),
        (dict(sigma_v=-1e-3), 'sigma_v'),
        (dict(sigma_u=math.nan), 'sigma_u'),
        (dict(q_form='euler'), 'q_form'),
    ],
)
def test_bad_constructor_args_are_refused(kwargs, name):
    args = dict(kp=1.5, ki=0.065, sigma_v=1e-3, sigma_u=4e-5) | kwargs
    with pytest.raises(ValueError, match=name) as err:
        MahonyTiltFilter(**args)
    if name in ('kp', 'ki'):  # names the valid range too
        assert ('(0, inf)' if name == 'kp' else '[0, inf)') in str(err.value)


def test_ki_zero_holds_the_bias():
    f = MahonyTiltFilter(1.5, 0.0, 1e-3, 4e-5)
    f.start(TiltMeasurement(0.0, 1e-5, TiltFlag.OK), 0.01, np.diag([1e-5, 1e-6]))
    for _ in range(100):
        f.predict(0.3, DT)
        f.correct(TiltMeasurement(0.2, 1e-5, TiltFlag.OK), 0, G, None, None, 0.29, DT)
    assert f.bias == 0.01
    assert f.P[1, 1] == pytest.approx(1e-6 + 100 * DT * 4e-5**2)


def test_bad_step_args_are_refused():
    f = MahonyTiltFilter(1.5, 0.065, 1e-3, 4e-5)
    ok = TiltMeasurement(0.0, 1e-5, TiltFlag.OK)
    with pytest.raises(RuntimeError, match='start'):
        f.predict(0.0, DT)
    with pytest.raises(RuntimeError, match='start'):
        f.correct(ok, 0, G, None, None, 0.0, DT)
    for P0, what in [
        (np.diag([1e-5, -1.0]), 'positive definite'),
        ([[1e-5, 1e-3], [0.0, 1e-6]], 'symmetric'),
        (np.diag([math.nan, 1.0]), 'finite'),
    ]:
        with pytest.raises(ValueError, match=f'P0 must be {what}'):
            f.start(ok, 0.0, P0)
    with pytest.raises(ValueError, match='meas.theta'):
        f.start(TiltMeasurement(math.nan, math.nan, TiltFlag.NONFINITE), 0.0, np.eye(2))
    f.start(ok, 0.0, np.diag([1e-5, 1e-6]))
    for dt in (0.0, -DT, math.nan, math.inf):
        with pytest.raises(ValueError, match='dt'):
            f.predict(0.0, dt)
    with pytest.raises(ValueError, match='u must'):
        f.predict(math.inf, DT)
    for R in (0.0, -1.0, math.nan):
        with pytest.raises(ValueError, match='R must'):
            f.correct(TiltMeasurement(0.0, R, TiltFlag.OK), 0, G, None, None, 0.0, DT)
    with pytest.raises(ValueError, match='z must'):
        f.correct(TiltMeasurement(math.nan, 1e-5, TiltFlag.OK), 0, G, None, None, 0.0, DT)
    assert f.theta == 0.0 and f.bias == 0.0  # refused steps leave the state alone


@pytest.mark.parametrize('value', [math.nan, math.inf, 'fast', [1.0]])
def test_bad_options_are_refused(value):
    with pytest.raises(ValueError, match='option kp'):
        make(FilterSetup(noise=gx1(), options={'kp': value}))


def test_factory_needs_a_noise_model_to_derive_gains():
    n = gx1()
    no_dt = FilterNoise(n.sigma_v, n.sigma_u, n.sigma_a)
    with pytest.raises(ValueError, match='noise.dt'):
        make(FilterSetup(noise=no_dt))
    ideal = FilterNoise(0.0, 0.0, 0.0, dt=DT)
    with pytest.raises(ValueError, match='sigma_a'):
        make(FilterSetup(noise=ideal))
    f = make(FilterSetup(noise=no_dt, options={'kp': 2.0, 'ki': 0.1}))  # nothing to derive
    assert (f.kp, f.ki) == (2.0, 0.1)


# ------------------------------------------- 5. accelerometer bias: consider augmentation
def gm_model():
    """A bias model with every part: static, Gauss-Markov (y) and walk (z)."""
    return AccelBiasModel(
        static=(0.05, 0.08),
        instability=(0.01, 2e-3),
        corr_time=(30.0, math.inf),
        random_walk=(1e-4, 2e-4),
    )


def jittered_steps(seed, n_steps=2000):
    rng = np.random.default_rng(seed)
    dts = DT * (1.0 + 0.3 * rng.uniform(-1.0, 1.0, n_steps))
    t = np.cumsum(dts)
    u = 0.5 * np.cos(1.7 * t) + 0.02 + 0.01 * rng.standard_normal(n_steps)
    theta_m = 0.3 * np.sin(1.7 * t) + 0.005 * rng.standard_normal(n_steps)
    R = 2.5e-5 * (1.0 + 0.1 * rng.uniform(size=n_steps))
    update = rng.uniform(size=n_steps) > 0.05
    return u, dts, theta_m, R, update


def run_steps(f, steps, x0, P0):
    """(theta, b, P00, P01, P11) after every sample."""
    u, dts, theta_m, R, update = steps
    f.start(TiltMeasurement(x0[0], 1e-4, TiltFlag.OK), x0[1], P0)
    out = []
    for k in range(len(u)):
        f.predict(u[k], dts[k])
        if update[k]:
            meas = TiltMeasurement(theta_m[k], R[k], TiltFlag.OK)
            f.correct(meas, 0.0, G, None, None, f.rate_estimate(u[k]), dts[k])
        P = f.P
        out.append((f.theta, f.bias, P[0, 0], P[0, 1], P[1, 1]))
    return np.array(out)


X0, P0_TEST = (0.01, -0.003), np.array([[1e-4, 2e-7], [2e-7, 1e-5]])


def test_zero_bias_model_reduces_to_the_2x2_loop():
    """No accelerometer bias (None or is_zero()): the plain 2x2 propagation, bit for
    bit; and the 6x6 algebra itself, fed a zero model, gives the same P to rounding."""
    steps = jittered_steps(3)
    args = (2.3, 0.4, 2e-3, 3e-4)
    ref = run_steps(MahonyTiltFilter(*args), steps, X0, P0_TEST)
    zero = MahonyTiltFilter(*args, accel_bias_model=AccelBiasModel())
    assert zero.accel_bias_model is None and zero.P_aug is None
    np.testing.assert_array_equal(run_steps(zero, steps, X0, P0_TEST), ref)
    # a model that is not is_zero() but whose prior (1e-200 m/s^2)^2 underflows to 0
    forced = MahonyTiltFilter(*args, accel_bias_model=AccelBiasModel(static=(1e-200, 0.0)))
    assert not np.any(consider_prior(forced.accel_bias_model))
    got = run_steps(forced, steps, X0, P0_TEST)
    assert forced.P_aug.shape == (6, 6)
    scale = np.max(np.abs(ref), axis=0)
    np.testing.assert_allclose(got / scale, ref / scale, rtol=1e-12, atol=1e-13)


@pytest.mark.parametrize('midpoint', [False, True])
def test_augmented_covariance_equals_dense_joseph(midpoint):
    """The sparse 6x6 write-out against the equations with dense matrices; the
    estimate is that of the filter without the bias model."""
    steps = jittered_steps(11)
    kp, ki, sv, su = 2.3, 0.4, 2e-3, 3e-4
    model = gm_model()
    sensor = TiltSensor(midpoint=midpoint)
    f = MahonyTiltFilter(kp, ki, sv, su, sensor=sensor, accel_bias_model=model)
    got = run_steps(f, steps, X0, P0_TEST)
    plain = run_steps(MahonyTiltFilter(kp, ki, sv, su, sensor=sensor), steps, X0, P0_TEST)
    np.testing.assert_array_equal(got[:, :2], plain[:, :2])

    # dense reference
    u, dts, theta_m, R, update = steps
    Ppp = consider_prior(model)
    hp = np.tile(sensor.sensitivity(X0[0]), 2)
    Pa = np.zeros((6, 6))
    Pa[:2, :2], Pa[2:, 2:] = P0_TEST, Ppp
    Pa[0, 2:] = Pa[2:, 0] = -Ppp @ hp
    Pa[0, 0] += hp @ Ppp @ hp
    theta, b = X0
    ref = []
    for k in range(len(u)):
        dt = dts[k]
        theta_pred = theta + (u[k] - b) * dt
        Phi_p, Q_p = consider_transition(model, dt)
        Phi = np.zeros((6, 6))
        Phi[:2, :2], Phi[2:, 2:] = [[1.0, -dt], [0.0, 1.0]], Phi_p
        Q = np.zeros((6, 6))
        Q[:2, :2], Q[2:, 2:] = process_noise(sv, su, dt), Q_p
        Pa = Phi @ Pa @ Phi.T + Q
        theta = theta_pred
        if update[k]:
            z = sensor.at_stamp(theta_m[k], u[k] - b, dt)
            H = np.concatenate([[1.0, 0.0], np.tile(sensor.sensitivity(theta), 2)])[None, :]
            K = np.zeros((6, 1))
            K[0, 0], K[1, 0] = kp * dt, -ki * dt
            nu = z - theta
            theta, b = theta + kp * dt * nu, b - ki * dt * nu
            M = np.eye(6) - K @ H
            Pa = M @ Pa @ M.T + R[k] * (K @ K.T)
        ref.append((theta, b, Pa[0, 0], Pa[0, 1], Pa[1, 1]))
    ref = np.array(ref)
    scale = np.max(np.abs(ref), axis=0)
    np.testing.assert_allclose(got / scale, ref / scale, rtol=1e-10, atol=1e-11)
    np.testing.assert_allclose(f.P_aug, f.P_aug.T, rtol=0, atol=0)


def test_factory_considers_the_accel_bias():
    n = gx1()
    f = make(FilterSetup(noise=n))
    assert f.accel_bias_model == n.accel_bias and f.accel_bias is None
    meas = TiltMeasurement(0.1, 1e-5, TiltFlag.OK)
    f.start(meas, 0.0, np.diag([1e-5, 1e-6]))
    hp = np.tile(f.sensor.sensitivity(0.1), 2)
    Ppp = consider_prior(n.accel_bias)
    assert f.P[0, 0] == pytest.approx(1e-5 + hp @ Ppp @ hp, rel=1e-12)
    g = make(FilterSetup(noise=dataclasses.replace(n, accel_bias=None)))
    assert g.accel_bias_model is None


@pytest.fixture(scope='module')
def square_wave():
    """Perfect-IMU data of the default scenario (square wave +-10 deg), 120 s at 100 Hz."""
    return Simulation(output_rate=100.0, imu_output='mean', imu_offset=0.0).run(FULL_DURATION)


FULL_DURATION, FULL_CUT = 120.0, 20.0


def within_3_sigma(truth, profile, seeds, noise):
    """Fraction of samples after the cut with |e_theta| <= 3 sqrt(P00), over seeds."""
    keep = truth['t'] >= FULL_CUT
    inside = total = 0
    for seed in seeds:
        gyro, force = ImuErrorModel(profile, DT, seed=seed).generate(
            truth['imu_gyro'], truth['imu_specific_force']
        )
        est = TiltEstimator(kind='mahony', noise=noise)
        th, sg = np.empty(len(gyro)), np.empty(len(gyro))
        for k, t in enumerate(truth['t']):
            r = est.process(t, gyro[k, 0], force[k, 1], force[k, 2])
            th[k], sg[k] = r.theta, math.sqrt(r.P[0, 0])
        e = (th - truth['theta'])[keep]
        inside += np.count_nonzero(np.abs(e) <= 3.0 * sg[keep])
        total += len(e)
    return inside / total


def test_full_3dm_gx1_profile_keeps_97_percent_within_3_sigma(square_wave):
    """Full catalog 3DM-GX1 (10 mg static + Gauss-Markov accelerometer bias, turn-on
    gyro bias, ...): seeds 0-19 x 120 s at 100 Hz, cut 20 s.  With the bias model
    considered >= 97 % of the tilt errors lie within +-3 sigma; without it (the 2x2
    covariance, 2 seeds) fewer than half do, so the test sees the difference."""
    prof = load_profile('3dm_gx1')
    noise = filter_noise(prof, DT)
    frac = within_3_sigma(square_wave, prof, range(20), noise)
    assert frac >= 0.97, frac
    blind = within_3_sigma(square_wave, prof, range(2), dataclasses.replace(noise, accel_bias=None))
    assert blind < 0.5, blind


# ------------------------------------------------------------- factory and protocol
def test_factory_gains_and_options():
    n = gx1()
    sensor = TiltSensor('asin', n.sigma_a, G, midpoint=False)
    ss = steady_state(n.sigma_v, n.sigma_u, n.sigma_a / G, DT)
    f = make(FilterSetup(noise=n, sensor=sensor, q_form='first_order'))
    assert f.kp == pytest.approx(ss.gain[0] / DT, rel=1e-12)
    assert f.ki == pytest.approx(-ss.gain[1] / DT, rel=1e-12)
    assert f.sensor is sensor and f.q_form == 'first_order'
    # continuous-time limit (r = sigma_n^2 dt): ki ~ sigma_u / sqrt(r), kp ~ sqrt(sigma_v^2/r + 2 ki)
    r = (n.sigma_a / G) ** 2 * DT
    ki_c = n.sigma_u / math.sqrt(r)
    assert f.ki == pytest.approx(ki_c, rel=0.02)
    assert f.kp == pytest.approx(math.sqrt(n.sigma_v**2 / r + 2.0 * ki_c), rel=0.02)
    g = make(FilterSetup(noise=n, options={'kp': 4.0, 'ki': 0.0}))  # ki <= 0: derived
    assert (g.kp, g.ki) == (4.0, f.ki)
    g = make(FilterSetup(noise=n, options={'kp': -1.0, 'ki': 0.3}))
    assert (g.kp, g.ki) == (f.kp, 0.3)


def test_options_table():
    assert [o[0] for o in OPTIONS] == ['kp', 'ki']
    for name, default, description, unit, low, high in OPTIONS:
        assert default == 0.0 and low == 0.0 and high > 0.0
        assert isinstance(description, str) and unit in ('1/s', '1/s^2')


def test_protocol_surface():
    f = make(FilterSetup(noise=dataclasses.replace(gx1(), accel_bias=None)))
    for name in ('theta', 'bias', 'P', 'accel_bias', 'reset', 'start', 'predict', 'correct'):
        assert hasattr(TiltFilter, name) and hasattr(f, name), name
    assert MahonyTiltFilter.estimates_bias is True
    assert not f.initialized and f.accel_bias is None
    f.start(TiltMeasurement(0.1, 1e-5, TiltFlag.OK), 0.02, np.diag([1e-5, 1e-6]))
    assert f.initialized and (f.theta, f.bias) == (0.1, 0.02)
    P = f.P
    P[0, 0] = 99.0  # a copy
    np.testing.assert_array_equal(f.P, np.diag([1e-5, 1e-6]))
    assert f.rate_estimate(0.5) == pytest.approx(0.48)
    f.predict(0.5, DT)
    assert f.theta == pytest.approx(0.1 + 0.48 * DT)
    nu, S, nis = f.correct(TiltMeasurement(0.2, 1e-5, TiltFlag.OK), 0, G, None, None, 0.48, DT)
    assert isinstance(nu, float) and isinstance(S, float) and nis == pytest.approx(nu * nu / S)
    f.reset()
    assert not f.initialized
