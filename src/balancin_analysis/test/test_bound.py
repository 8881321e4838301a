"""The tilt PCRB: against a brute-force batch posterior, and against the filter it bounds."""

import dataclasses
import math

import numpy as np
from scipy.linalg import expm

from balancin_analysis.bound import scenario_bound
from balancin_analysis.pipeline import Scenario, filter_noise_for
from balancin_imu.catalog import load_profile
from balancin_kf.bias_kalman import BiasAwareTiltFilter, initial_covariance
from balancin_kf.farrenkopf import steady_sigma
from balancin_kf.noise import AccelBiasModel

G = 9.80665
SV, SU, VAR = 1.0e-3, 5.0e-5, 4.4e-3
MODEL = AccelBiasModel(
    static=(0.098, 0.098), instability=(2e-3, 2e-3), corr_time=(100.0, 100.0),
    scale_factor=(0.01, -0.02), curvature=(2e-3, -3e-3),
)  # fmt: skip


def trajectory(n, dt):
    """True tilt theta_k and rates u_k (theta_k = theta_{k-1} + u_k dt) of a swing
    through +-0.35 rad, and the midpoint tilts theta_k - u_k dt / 2."""
    t = dt * np.arange(n + 1)
    u = 0.7 * np.cos(0.5 * t)
    th = 0.1 + np.concatenate([[0.0], np.cumsum(u[1:] * dt)])
    return th, u, th - 0.5 * u * dt


def start(f, th0):
    """The filter at th0 with the prior of an accelerometer tilt there."""
    hc = np.array([math.cos(th0), -math.sin(th0)]) / G
    f.initialize(th0, 0.0, initial_covariance(VAR / G**2, 1e-4, f.bias_model, hc))


def brute_force_bound(P0, qc, dt, theta_m, var):
    """Posterior covariance of theta_N given z_1..z_N, from the joint Gaussian of
    x_0..x_N and z_1..z_N built by stacking (no recursion): x = Phi xi, xi =
    (x_0, w_0, .., w_{N-1}) with Cov(xi) = diag(P0, Q, .., Q), z = H x + v.
    F, Q: Van Loan of theta' = -b_g, biases walking with densities qc[1:]."""
    n, N = 4, len(theta_m)
    A = np.zeros((n, n))
    A[0, 1] = -1.0
    M = np.zeros((2 * n, 2 * n))
    M[:n, :n], M[:n, n:], M[n:, n:] = -A, np.diag(qc), A.T
    E = expm(M * dt)
    F = E[n:, n:].T
    Q = F @ E[:n, n:]
    Phi = np.zeros((n * (N + 1), n * (N + 1)))
    for k in range(N + 1):
        for j in range(k + 1):  # x_k = F^k x_0 + sum_j F^(k-j) w_(j-1)
            Phi[n * k : n * k + n, n * j : n * j + n] = np.linalg.matrix_power(F, k - j)
    C = np.zeros_like(Phi)
    C[:n, :n] = P0
    for j in range(1, N + 1):
        C[n * j : n * j + n, n * j : n * j + n] = Q
    Sx = Phi @ C @ Phi.T
    H = np.zeros((2 * N, n * (N + 1)))
    (gy, cy), (gz, cz) = [(1.0 + MODEL.scale_factor[i], MODEL.curvature[i]) for i in (0, 1)]
    for k, th in enumerate(theta_m):
        fy, fz = gy * G * math.sin(th), gz * G * math.cos(th)
        dy = G * math.cos(th) * gy * (1.0 + 2.0 * cy * fy)  # d a_y(g sin th) / d th
        dz = -G * math.sin(th) * gz * (1.0 + 2.0 * cz * fz)
        c = n * (k + 1)
        H[2 * k, c : c + 4] = [dy, dy * dt / 2, 1.0, 0.0]
        H[2 * k + 1, c : c + 4] = [dz, dz * dt / 2, 0.0, 1.0]
    S = H @ Sx @ H.T + var * np.eye(2 * N)
    Sn = Sx[-n:, :]
    post = Sx[-n:, -n:] - Sn @ H.T @ np.linalg.solve(S, H @ Sn.T)
    return post[0, 0]


def test_bound_equals_brute_force_posterior():
    """The recursion with H at the truth against the batch posterior of the stacked
    model, at several horizons of a 3 s swing (steps of 50 ms)."""
    dt, n = 0.05, 60
    th, _, thm = trajectory(n, dt)
    f = BiasAwareTiltFilter(SV, SU, MODEL, gauss_markov=False)
    start(f, th[0])
    P0 = f.P
    qc = [SV**2, SU**2, MODEL.walk_density(0) ** 2, MODEL.walk_density(1) ** 2]
    bound = f.bound(thm[1:], dt, VAR)
    for N in (1, 7, 30, 60):
        ref = brute_force_bound(P0, qc, dt, thm[1 : N + 1], VAR)
        assert math.isclose(bound[N - 1], ref, rel_tol=1e-7), (N, bound[N - 1], ref)
    np.testing.assert_array_equal(f.P, P0)  # the filter's own state is left alone
    assert np.all(np.diff(bound[:5]) < 0.0)  # information accumulates


def test_bound_is_the_filters_covariance_on_exact_data():
    """Noise-free data from the filter's own model, started at the truth: the
    innovations are zero, the EKF stays on the truth and its P_thth is the bound
    (Gauss-Markov states and the transfer curve on)."""
    dt, n = 0.01, 3000
    th, u, thm = trajectory(n, dt)
    gm = (3.5e-4, 100.0, 0.0)
    f = BiasAwareTiltFilter(SV, SU, MODEL, gyro_gm=gm)
    start(f, th[0])
    bound = f.bound(thm[1:], dt, VAR)
    (gy, cy), (gz, cz) = [(1.0 + MODEL.scale_factor[i], MODEL.curvature[i]) for i in (0, 1)]
    p = np.empty(n)
    for k in range(1, n + 1):
        f.predict(u[k], dt)
        fy, fz = gy * G * math.sin(thm[k]), gz * G * math.cos(thm[k])
        f.update(fy + cy * fy * fy, fz + cz * fz * fz, VAR, VAR)
        p[k - 1] = f.P[0, 0]
    assert abs(f.x[0] - th[-1]) < 1e-9
    np.testing.assert_allclose(p, bound, rtol=1e-9)


def test_demo_bound_lies_above_the_two_state_sigma():
    """On the demo scenario the bound is above the two-state Farrenkopf sigma (it pays
    for the accelerometer biases, at most half again), and the same trajectory gives
    the same bound for every seed."""
    sc = Scenario(duration=60.0, cut=20.0)
    b0, b1 = scenario_bound(sc), scenario_bound(dataclasses.replace(sc, seed=7))
    assert b0 == b1
    profile = load_profile(sc.profile)
    sigma = steady_sigma(filter_noise_for(sc, profile), 1.0 / sc.rate)
    assert sigma < b0 < 1.5 * sigma, (b0, sigma)
