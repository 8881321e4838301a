"""Bias-aware EKF: equations against a brute-force EKF, observability on a seeded run."""

import dataclasses
import math

import numpy as np
import pytest
from scipy.linalg import expm
from scipy.stats import chi2

from balancin_imu.catalog import load_profile
from balancin_imu.error_model import ImuErrorModel
from balancin_kf.batch import estimator_batch
from balancin_kf.bias_kalman import BiasAwareTiltFilter, initial_covariance
from balancin_kf.estimator import TiltEstimator
from balancin_kf.noise import AccelBiasModel, filter_noise
from balancin_sim.reference import sequence
from balancin_sim.simulation import Simulation

G = 9.80665
SV, SU = 1.0e-3, 5.0e-5
MODEL = AccelBiasModel(static=(0.098, 0.098), instability=(2e-3, 2e-3), corr_time=(100.0, 100.0))


# --------------------------------------------------------- brute-force reference
class BruteEKF:
    """Generic EKF: Van Loan discretisation, central-difference Jacobian of h.

    State [theta, b_g, b_ay, b_az] plus, with ``gm`` = [(sigma, tau) of the
    gyro, y, z parts], the Gauss-Markov parts m_g, m_ay, m_az: b = s + m."""

    def __init__(self, x0, P0, qc, gm=(), curve=((1.0, 0.0), (1.0, 0.0))):
        n = 4 + len(gm)
        self.curve = curve  # (G, c) of y and z: a(f) = G f + c (G f)^2
        self.n = n
        self.x, self.P = np.array(x0, float), np.array(P0, float)
        A = np.zeros((n, n))
        A[0, 1] = -1.0
        T = np.zeros((4, n))
        T[:, :4] = np.eye(4)
        for j, (sig, tau) in enumerate(gm):
            A[4 + j, 4 + j] = -1.0 / tau
            T[1 + j, 4 + j] = 1.0
        if gm:
            A[0, 4] = -1.0
        self.A, self.T = A, T
        self.Qc = np.diag(list(qc) + [2 * sig**2 / tau for sig, tau in gm])
        self.u = self.dt = 0.0

    def predict(self, u, dt):
        n = self.n
        M = np.zeros((2 * n, 2 * n))
        M[:n, :n], M[:n, n:], M[n:, n:] = -self.A, self.Qc, self.A.T
        E = expm(M * dt)
        Phi = E[n:, n:].T
        self.x = Phi @ self.x + np.eye(n)[0] * dt * u
        self.P = Phi @ self.P @ Phi.T + Phi @ E[:n, n:]
        self.u, self.dt = u, dt

    def h(self, x):
        b = self.T @ x
        th_mid = b[0] - 0.5 * self.dt * (self.u - b[1])  # tilt at the interval midpoint
        (gy, cy), (gz, cz) = self.curve
        fy, fz = gy * G * math.sin(th_mid), gz * G * math.cos(th_mid)
        return np.array([fy + cy * fy**2 + b[2], fz + cz * fz**2 + b[3]])

    def update(self, z, Rdiag):
        eps = 1e-7
        H = np.column_stack(
            [
                (self.h(self.x + eps * e) - self.h(self.x - eps * e)) / (2 * eps)
                for e in np.eye(self.n)
            ]
        )
        S = H @ self.P @ H.T + np.diag(Rdiag)
        K = self.P @ H.T @ np.linalg.inv(S)
        self.x = self.x + K @ (z - self.h(self.x))
        IKH = np.eye(self.n) - K @ H
        self.P = IKH @ self.P @ IKH.T + K @ np.diag(Rdiag) @ K.T


def drive(f, ref, seed=5, steps=400):
    """Random rates, steps and forces through both filters."""
    rng = np.random.default_rng(seed)
    th = 0.1
    for _ in range(steps):
        dt, u = rng.uniform(0.005, 0.02), rng.normal(0.0, 1.0)
        th += dt * u
        f.predict(u, dt)
        ref.predict(u, dt)
        z = np.array([G * math.sin(th) + 0.05, G * math.cos(th) - 0.08]) + rng.normal(0, 0.07, 2)
        f.update(z[0], z[1], 0.0045, 0.005)
        ref.update(z, [0.0045, 0.005])


def test_random_walk_form_matches_brute_force_ekf():
    """gauss_markov off: every bias one random walk of the short-term PSD.
    The agreement with the generic EKF is to rounding/Jacobian error."""
    qa = MODEL.walk_density(0) ** 2
    hc = np.array([math.cos(0.1), -math.sin(0.1)]) / G
    P0 = initial_covariance(4.6e-5, 1e-4, MODEL, hc)
    f = BiasAwareTiltFilter(SV, SU, MODEL, gauss_markov=False)
    f.initialize(0.1, 0.0, P0)
    ref = BruteEKF([0.1, 0.0, 0.0, 0.0], P0, [SV**2, SU**2, qa, qa])
    drive(f, ref)
    np.testing.assert_allclose(f.x, ref.x, rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(f.P, ref.P, rtol=1e-5, atol=1e-14)


def test_transfer_curve_matches_brute_force_ekf():
    """Scale factor and nonlinearity (exaggerated a hundredfold) in h: the
    analytic H of the curve a(f) = G f + c (G f)^2 agrees with central differences."""
    model = dataclasses.replace(MODEL, scale_factor=(0.01, -0.02), curvature=(2e-3, -3e-3))
    qa = model.walk_density(0) ** 2
    hc = np.array([math.cos(0.1), -math.sin(0.1)]) / G
    P0 = initial_covariance(4.6e-5, 1e-4, model, hc)
    f = BiasAwareTiltFilter(SV, SU, model, gauss_markov=False)
    f.initialize(0.1, 0.0, P0)
    curve = ((1.01, 2e-3), (0.98, -3e-3))
    ref = BruteEKF([0.1, 0.0, 0.0, 0.0], P0, [SV**2, SU**2, qa, qa], curve=curve)
    drive(f, ref)
    np.testing.assert_allclose(f.x, ref.x, rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(f.P, ref.P, rtol=1e-5, atol=1e-14)


def test_gauss_markov_states_match_brute_force_ekf():
    """Gyro and accelerometer biases = static + Gauss-Markov, each part a state:
    the published x = T x and P = T P T^T agree with a 7-state generic EKF
    whose prior splits each bias as Var(m) = sigma^2, Var(s) = the rest."""
    sg, tg, kg = 3.5e-4, 100.0, 1e-12  # gyro GM sigma [rad/s], tau [s], K^2
    hc = np.array([math.cos(0.1), -math.sin(0.1)]) / G
    P0 = initial_covariance(4.6e-5, 1e-4, MODEL, hc)
    f = BiasAwareTiltFilter(SV, SU, MODEL, gyro_gm=(sg, tg, kg))
    f.initialize(0.1, 0.0, P0)
    assert f.n == 7
    gm = [(sg, tg), (MODEL.instability[0], 100.0), (MODEL.instability[1], 100.0)]
    # the reference prior, split the way the module docstring says
    Pi = np.zeros((7, 7))
    Pi[:4, :4] = P0
    for j, (sig, _) in enumerate(gm):
        i, k = 1 + j, 4 + j
        frac = sig**2 / P0[i, i]
        Pi[k, :4] = Pi[:4, k] = frac * P0[i, :4]
        Pi[i, :4] *= 1 - frac
        Pi[:4, i] *= 1 - frac
    for j, (sig, _) in enumerate(gm):  # s, m independent; cross terms between biases kept
        i, k = 1 + j, 4 + j
        Pi[i, i], Pi[k, k], Pi[i, k], Pi[k, i] = P0[i, i] - sig**2, sig**2, 0.0, 0.0
        for jj in range(3):
            if jj != j:
                i2, k2 = 1 + jj, 4 + jj
                f1, f2 = sig**2 / P0[i, i], gm[jj][0] ** 2 / P0[i2, i2]
                Pi[i, i2] = (1 - f1) * (1 - f2) * P0[i, i2]
                Pi[k, k2] = f1 * f2 * P0[i, i2]
                Pi[i, k2] = (1 - f1) * f2 * P0[i, i2]
                Pi[k, i2] = f1 * (1 - f2) * P0[i, i2]
    ref = BruteEKF([0.1] + [0.0] * 6, Pi, [SV**2, kg, 0.0, 0.0], gm)
    np.testing.assert_allclose(ref.T @ Pi @ ref.T.T, P0, rtol=1e-12, atol=1e-18)
    drive(f, ref)
    np.testing.assert_allclose(f.x, ref.T @ ref.x, rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(f.P, ref.T @ ref.P @ ref.T.T, rtol=1e-5, atol=1e-14)


def test_initial_covariance_is_that_of_the_accelerometer_tilt():
    """theta0 = atan2 of a biased reading: P0 from the formula equals the sample
    covariance of (theta - theta0, b_y, b_z) over biases drawn from the prior."""
    rng = np.random.default_rng(0)
    th, n = 0.3, 200_000
    b = rng.normal(0.0, 0.098, (n, 2))
    v = rng.normal(0.0, 0.0667, (n, 2))
    f = np.column_stack(
        [G * math.sin(th) + b[:, 0] + v[:, 0], G * math.cos(th) + b[:, 1] + v[:, 1]]
    )
    err = np.column_stack([th - np.arctan2(f[:, 0], f[:, 1]), b])
    emp = np.cov(err.T)
    model = AccelBiasModel(static=(0.098, 0.098))
    P = initial_covariance(
        (0.0667 / G) ** 2, 1.0, model, np.array([math.cos(th), -math.sin(th)]) / G
    )
    sel = [0, 2, 3]
    # sample-covariance std of a product of independent normals: sigma_i sigma_j / sqrt(n)
    tol = 5.0 * np.sqrt(np.outer(np.diag(emp), np.diag(emp)) / n)
    assert np.all(np.abs(P[np.ix_(sel, sel)] - emp) <= tol), (P[np.ix_(sel, sel)], emp)


def test_rejects_bad_input():
    f = BiasAwareTiltFilter(SV, SU, MODEL)
    with pytest.raises(RuntimeError):
        f.predict(0.0, 0.01)
    f.initialize(0.0, 0.0, np.eye(4) * 1e-4)
    with pytest.raises(ValueError):
        f.update(math.nan, 9.8, 1e-3, 1e-3)
    with pytest.raises(ValueError):
        f.update(0.0, 9.8, 0.0, 1e-3)


# ------------------------------------------------------------------ observability
@pytest.fixture(scope='module')
def hold_then_steps():
    """20 s held at 0.2 rad, then steps between 0.2 and -0.1 rad every 4 s (60 s)."""
    times = [0.0, 20.0] + [20.0 + 4.0 * k for k in range(1, 11)]
    values = [0.2, -0.1] + [0.2 if k % 2 else -0.1 for k in range(1, 11)]
    sim = Simulation(reference=sequence(times, values), theta0=0.2, output_rate=100.0)
    truth = sim.run(60.0)
    # matched model: no scale factor, nonlinearity or quantisation (static + GM biases on)
    prof = load_profile(
        '3dm_gx1',
        {'accel.nonlinearity': 0.0, 'accel.bits': 0, 'gyro.nonlinearity': 0.0, 'gyro.bits': 0},
    )
    model = ImuErrorModel(prof, 0.01, seed=4)
    gyro, force, _, abias = model.generate_with_bias(truth['imu_gyro'], truth['imu_specific_force'])
    est = TiltEstimator(kind='bias_kalman', noise=filter_noise(prof, 0.01))
    res = [est.process(t, gyro[k, 0], force[k, 1], force[k, 2]) for k, t in enumerate(truth['t'])]
    return truth, abias, res, est


def test_accel_bias_does_not_move_while_theta_is_held(hold_then_steps):
    """At constant theta the combination c = cos th b_y - sin th b_z (the tilt
    error direction) is unobservable: its sigma stays at the prior sigma and its
    estimate near the prior mean 0 (it only wanders along (1, -g cos th, g sin th)
    with the gyro's angle random walk, bounded by about g sigma_v sqrt(t) = 0.045
    m/s^2 at 20 s; seeds 0-4 give at most 0.015), never reaching the truth
    (|c| ~ prior); the orthogonal combination is learned."""
    truth, abias, res, est = hold_then_steps
    th0 = 0.2
    u = np.array([math.cos(th0), -math.sin(th0)])  # unobservable bias direction
    w = np.array([math.sin(th0), math.cos(th0)])  # observable one (f-norm direction)
    prior = math.sqrt(est.filter.bias_model.prior_var(0))
    for r in res[100:1990]:  # 1 s .. 19.9 s, theta held
        b, P = np.array(r.accel_bias), r.P[2:, 2:]
        assert abs(u @ b) < 0.25 * prior
        assert math.sqrt(u @ P @ u) > 0.97 * prior
    assert abs(u @ abias[1000, 1:]) > 0.5 * prior  # so "not learned" is visible
    r = res[1990]
    assert math.sqrt(w @ r.P[2:, 2:] @ w) < 0.1 * prior  # learned: |f| fixes it
    assert abs(w @ (np.array(r.accel_bias) - abias[1990, 1:])) < 3 * math.sqrt(w @ r.P[2:, 2:] @ w)


def test_accel_bias_converges_after_tilt_changes(hold_then_steps):
    """After ten tilt changes both biases are within 3 sigma of the truth and
    sigma is below a fifth of the prior."""
    truth, abias, res, est = hold_then_steps
    prior = math.sqrt(est.filter.bias_model.prior_var(0))
    r = res[-1]
    err = np.array(r.accel_bias) - abias[-1, 1:]
    sig = np.sqrt(np.diag(r.P)[2:])
    assert np.all(np.abs(err) <= 3 * sig), (err, sig)
    assert np.all(sig < 0.2 * prior), sig
    assert abs(r.theta - truth['theta'][-1]) <= 3 * math.sqrt(r.P[0, 0])


@pytest.fixture(scope='module')
def full_profile_runs():
    """The hold-then-steps trajectory through the full 3DM-GX1 profile (accelerometer
    nonlinearity 0.2 % FS, 16-bit quantisation, static and GM biases), seeds 0-7:
    per seed the accelerometer-bias errors over their published sigmas, (K, 2), over
    t >= 24 s (the first tilt change 4 s behind)."""
    times = [0.0, 20.0] + [20.0 + 4.0 * k for k in range(1, 11)]
    values = [0.2, -0.1] + [0.2 if k % 2 else -0.1 for k in range(1, 11)]
    truth = Simulation(reference=sequence(times, values), theta0=0.2, output_rate=100.0).run(60.0)
    prof = load_profile('3dm_gx1')
    keep, out = truth['t'] >= 24.0, []
    for seed in range(8):
        model = ImuErrorModel(prof, 0.01, seed=seed)
        w, f, _, ab = model.generate_with_bias(truth['imu_gyro'], truth['imu_specific_force'])
        est = TiltEstimator(kind='bias_kalman', noise=filter_noise(prof, 0.01))
        r = estimator_batch(est, truth['t'], w[:, 0], f[:, 1], f[:, 2])
        sig = np.sqrt(np.einsum('kii->ki', r['P_full'][:, 2:, 2:]))
        out.append(((r['accel_bias'] - ab[:, 1:]) / sig)[keep])
    return out


def test_accel_bias_errors_within_their_sigma_on_the_full_profile(full_profile_runs):
    """On both axes the mean normalised square error is inside the chi2 99.9 % band
    of N_eff = 8 seeds x 36 s / 26 s independent values (26 s: the correlation time
    of the bias errors in the demo Monte Carlo), and at most one seed of eight has
    fewer than 97 % of its samples within +-3 sigma (over 100 demo seeds 3 % do, as
    does the filter linearised at the truth: P(> 1 of 8) = 2 %).  Without the
    transfer curve in h, z is off by c g^2 = 3.9e-3 m/s^2, about three sigmas."""
    z = np.concatenate(full_profile_runs)
    n_eff = 8 * 36.0 / 26.0
    lo, hi = chi2.ppf([0.0005, 0.9995], n_eff) / n_eff
    msq = np.mean(z**2, axis=0)
    assert np.all((msq >= lo) & (msq <= hi)), (msq, lo, hi)
    inside = np.array([np.mean(np.abs(r) <= 3.0, axis=0) for r in full_profile_runs])
    assert np.all(np.sum(inside < 0.97, axis=0) <= 1), inside
