"""Covariance analysis of the two-state filter on a Gauss-Markov gyro bias
(equivalent_walk.py), checked against its limit and against brute force."""

import math

import numpy as np
import pytest

from balancin_kf.equivalent_walk import (
    equivalent_walk_density,
    expected_nees,
    true_error_covariance,
)
from balancin_kf.farrenkopf import steady_state

SIGMA_V = 1.0181e-3  # 3DM-GX1: 3.5 deg/sqrt(h)
SIGMA_B, TAU = math.radians(0.02), 100.0
SIGMA_N = 6.8e-3  # tilt std per sample at 100 Hz [rad]


def test_walk_limit_is_the_optimal_filter():
    # tau -> inf with the same short-term PSD: the data follow the filter's own
    # model, so the true error covariance is the Riccati solution (E[NEES] = 2)
    tau = 1e8
    sb = SIGMA_B * math.sqrt(tau / TAU)
    su = math.sqrt(2 * sb**2 / tau)
    for dt in (0.01, 0.05):
        P_true, P_f = true_error_covariance(su, SIGMA_V, SIGMA_N, dt, sb, tau)
        np.testing.assert_allclose(P_true[:2, :2], P_f, rtol=2e-5)
        assert expected_nees(su, SIGMA_V, SIGMA_N, dt, sb, tau) == pytest.approx(2.0, abs=1e-4)


@pytest.mark.parametrize('random_walk', [0.0, 2e-5])
def test_equivalent_walk_is_honest_and_smaller(random_walk):
    q0 = random_walk**2 + 2 * SIGMA_B**2 / TAU
    args = (SIGMA_V, SIGMA_N, 0.01, SIGMA_B, TAU, random_walk)
    su = equivalent_walk_density(*args)
    assert su**2 < q0  # the short-term walk overstates the drift over the memory
    assert expected_nees(math.sqrt(q0), *args) < 2.0  # conservative
    assert expected_nees(su, *args) == pytest.approx(2.0, abs=1e-8)


@pytest.mark.parametrize('tau', [math.inf, 0.0])
def test_needs_a_gauss_markov_part(tau):
    with pytest.raises(ValueError, match='corr_time'):
        equivalent_walk_density(SIGMA_V, SIGMA_N, 0.01, SIGMA_B, tau)


def simulate_errors(gains, dt, sigma_n, n_steps, chains, substeps, seed):
    """Brute force: chains of catalog-model data (GM bias integrated on a finer
    grid, interval-mean gyro) through fixed-gain filters; final errors
    [e_theta, e_b] per filter, each (chains, 2)."""
    rng = np.random.default_rng(seed)
    h = dt / substeps
    a = math.exp(-h / TAU)
    s_m = SIGMA_B * math.sqrt(1 - a * a)
    m = rng.normal(0.0, SIGMA_B, chains)  # stationary start
    e_th = [np.zeros(chains) for _ in gains]
    b_hat = [np.zeros(chains) for _ in gains]
    for _ in range(n_steps):
        int_b = np.zeros(chains)
        for _ in range(substeps):
            int_b += m * h
            m = a * m + s_m * rng.standard_normal(chains)
        eta = SIGMA_V * math.sqrt(dt) * rng.standard_normal(chains)
        v = sigma_n * rng.standard_normal(chains)
        for i, (k_th, k_b) in enumerate(gains):
            e_pred = e_th[i] - (int_b - dt * b_hat[i]) - eta
            nu = e_pred + v  # z - theta_hat^-
            e_th[i] = e_pred - k_th * nu
            b_hat[i] = b_hat[i] + k_b * nu
    return [np.column_stack([e_th[i], m - b_hat[i]]) for i in range(len(gains))]


def test_covariance_analysis_matches_brute_force():
    # 20 Hz keeps the brute force short; the analysis holds at any dt
    dt, chains = 0.05, 20_000
    q0 = 2 * SIGMA_B**2 / TAU
    sn = SIGMA_N * math.sqrt(0.01 / dt)  # same noise density
    args = (SIGMA_V, sn, dt, SIGMA_B, TAU)
    su_star = equivalent_walk_density(*args)
    cases = [math.sqrt(q0), su_star]
    gains = [tuple(steady_state(SIGMA_V, su, sn, dt).gain) for su in cases]
    # burn-in: 8 time constants of the slowest closed-loop pole (~22 s)
    errs = simulate_errors(gains, dt, sn, n_steps=int(180 / dt), chains=chains, substeps=2, seed=7)
    tol = 4 * math.sqrt(2 / chains)  # 4 sigma of a sample variance, relative
    for su, e in zip(cases, errs):
        P_true, P_f = true_error_covariance(su, *args)
        var = e.var(axis=0)
        np.testing.assert_allclose(var, np.diag(P_true)[:2], rtol=tol)
    # the short-term walk's P_bb overstates the error by more than the tolerance,
    # the equivalent walk's does not
    P_f0 = steady_state(SIGMA_V, cases[0], sn, dt).P_plus
    P_fs = steady_state(SIGMA_V, cases[1], sn, dt).P_plus
    assert errs[0][:, 1].var() / P_f0[1, 1] < 1 - tol
    assert errs[1][:, 1].var() / P_fs[1, 1] == pytest.approx(1.0, abs=tol)
    assert errs[1][:, 0].var() / P_fs[0, 0] == pytest.approx(1.0, abs=tol)
