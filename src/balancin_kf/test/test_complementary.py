"""Complementary filter: bias -> b*tau offset, tracking, crossover tau, API."""

import math

import numpy as np
import pytest

from balancin_kf.complementary import ComplementaryFilter, crossover_tau, steady_variance

DT = 0.01


def run(cf, omega, theta_meas, gyro_bias=0.0):
    out = np.empty(len(omega))
    for k in range(len(omega)):
        cf.predict(omega[k] + gyro_bias, DT)
        cf.update(theta_meas[k + 1], 1e-4)
        out[k] = cf.theta
    return out


def truth(n, seed=0):
    # theta_{k+1} = theta_k + omega_k dt exactly (rate held over the step).
    t = np.arange(n) * DT
    omega = 0.8 * np.cos(1.3 * t) + 0.3 * np.sin(4.1 * t)
    theta = np.concatenate([[0.0], np.cumsum(omega) * DT])
    return omega, theta


@pytest.mark.parametrize('tau', [0.2, 0.7, 3.0])
def test_constant_bias_gives_offset_b_tau(tau):
    # e_k = a (e_{k-1} + b dt)  ->  e_inf = a b dt / (1 - a) = b tau exactly.
    b = 0.01
    omega, theta = truth(int(40 * tau / DT) + 2000)
    cf = ComplementaryFilter(tau)
    cf.initialize(0.0, 0.0, np.zeros((2, 2)))
    est = run(cf, omega, theta, gyro_bias=b)
    err = est[-500:] - theta[1:][-500:]
    np.testing.assert_allclose(err, b * tau, rtol=1e-9)


def test_tracks_and_forgets_initial_error():
    tau = 0.5
    omega, theta = truth(3000)
    cf = ComplementaryFilter(tau)
    cf.initialize(0.3, 0.0, np.zeros((2, 2)))  # 0.3 rad wrong start
    est = run(cf, omega, theta)
    err = est - theta[1:]
    a = tau / (tau + DT)
    np.testing.assert_allclose(err, 0.3 * a ** np.arange(1, 3001), rtol=1e-8, atol=1e-13)
    assert abs(err[-1]) < 1e-12


def test_known_bias_is_removed():
    omega, theta = truth(3000)
    cf = ComplementaryFilter(0.5)
    cf.initialize(0.0, 0.02, np.zeros((2, 2)))
    est = run(cf, omega, theta, gyro_bias=0.02)
    assert np.max(np.abs(est[-500:] - theta[1:][-500:])) < 1e-10
    assert cf.rate_estimate(1.02) == pytest.approx(1.0)


def test_skipped_update_blends_elapsed_time():
    cf1, cf2 = ComplementaryFilter(0.5), ComplementaryFilter(0.5)
    for cf in (cf1, cf2):
        cf.initialize(0.0, 0.0, np.zeros((2, 2)))
    cf1.predict(0.1, DT)
    cf1.predict(0.1, DT)
    cf1.update(0.5, 1e-4)
    cf2.predict(0.1, 2 * DT)
    cf2.update(0.5, 1e-4)
    assert cf1.theta == pytest.approx(cf2.theta, rel=1e-14)


def test_crossover_tau_equates_psds():
    sv, su, sn = 1.02e-3, 4.9e-5, 6.8e-3
    tau = crossover_tau(sv, su, sn, DT)
    w = 1.0 / tau
    assert sv**2 / w**2 + su**2 / w**4 == pytest.approx(sn**2 * DT, rel=1e-12)
    assert crossover_tau(sv, 0.0, sn, DT) == pytest.approx(sn * math.sqrt(DT) / sv)
    with pytest.raises(ValueError):
        crossover_tau(0.0, 0.0, sn, DT)


def test_steady_variance_matches_simulation():
    # Static truth, white gyro + accel noise; N = 4e5 correlated samples.
    # The CF error is AR(1) with pole a: the sample variance has relative std
    # ~ sqrt(2 (1 + a^2)/(1 - a^2) / N) = 0.018 for tau = 0.1 (a = 0.909);
    # 4 of those -> 7 % tolerance.
    sv, sn, tau, n = 0.02, 0.01, 0.1, 400_000
    cf = ComplementaryFilter.from_noise(sv, 0.0, sn, DT, tau=tau)
    var_plus, var_minus = steady_variance(tau, sv, sn, DT)
    assert cf.P[0, 0] == var_plus and cf.var_minus == var_minus
    rng = np.random.default_rng(7)
    g = rng.normal(0, sv / math.sqrt(DT), n)
    z = rng.normal(0, sn, n)
    cf.initialize(0.0, 0.0, np.diag([0.0, 1e-6]))
    e = np.empty(n)
    nus = np.empty(n)
    for k in range(n):
        cf.predict(g[k], DT)
        nus[k], S = cf.update(z[k], sn**2)
        e[k] = cf.theta
    assert np.var(e[1000:]) == pytest.approx(var_plus, rel=0.07)
    assert np.var(nus[1000:]) == pytest.approx(S, rel=0.07)
    assert cf.P[1, 1] == 1e-6


def test_api_guards():
    with pytest.raises(ValueError):
        ComplementaryFilter(0.0)
    cf = ComplementaryFilter(1.0)
    with pytest.raises(RuntimeError):
        cf.predict(0.0, DT)
    cf.initialize(0.0, 0.0, np.zeros((2, 2)))
    with pytest.raises(ValueError):
        cf.predict(0.0, 0.0)
    with pytest.raises(ValueError):
        cf.update(math.nan, 1e-4)
    cf.reset()
    assert not cf.initialized
