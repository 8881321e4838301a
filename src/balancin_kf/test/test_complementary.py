"""Complementary filter: bias -> b*tau offset, tracking, crossover tau, API."""

import math

import numpy as np
import pytest
from scipy.signal import lfilter
from scipy.stats import chi2

from balancin_kf.complementary import (
    BiasOffsets,
    ComplementaryFilter,
    crossover_tau,
    steady_variance,
)

DT = 0.01


def cf_reference(tau, u, z, dt, theta_start, b0=0.0):
    """theta_k = a (theta_{k-1} + (u_k - b0) dt) + (1 - a) z_k, a = tau / (tau + dt):
    the filter at constant dt as one first-order linear filter."""
    a = tau / (tau + dt)
    v = a * (np.asarray(u) - b0) * dt + (1.0 - a) * np.asarray(z)
    return lfilter([1.0], [1.0, -a], v, zi=[a * theta_start])[0]


def test_matches_the_linear_filter_reference():
    rng = np.random.default_rng(4)
    u, z = rng.normal(0.01, 0.1, 20_000), rng.normal(0.1, 0.01, 20_000)
    cf = ComplementaryFilter(0.5)
    cf.initialize(z[0], 0.002, np.eye(2))
    got = np.empty(len(u))
    for k in range(len(u)):
        cf.predict(u[k], DT)
        cf.update(z[k], 1e-4)
        got[k] = cf.theta
    assert np.max(np.abs(got - cf_reference(0.5, u, z, DT, z[0], 0.002))) < 1e-9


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


@pytest.mark.parametrize('measurement', ['atan2', 'asin'])
def test_considered_offsets_make_the_published_sigma_honest(measurement):
    """M runs at a fixed tilt, each with its own gyro offset db ~ N(0, V_g) and
    accelerometer bias b_a ~ N(0, V_a): the end error e = db tau + h_c . b_a +
    white must match the published P_thth, so sum(e^2 / P) ~ chi2(M)."""
    M, n, theta0, g = 2000, 400, 0.3, 9.80665
    sv, sn = 1.0e-3, 6.8e-3
    tau = 0.5
    off = BiasOffsets(gyro_var=0.012**2, accel_var=(0.1**2, 0.08**2), measurement=measurement, g=g)
    cf = ComplementaryFilter.from_noise(sv, 0.0, sn, DT, tau, offsets=off)
    cf.initialize(theta0, 0.0, np.eye(2))
    rng = np.random.default_rng(11)
    db = rng.normal(0.0, 0.012, M)
    ba = rng.normal(0.0, [0.1, 0.08], (M, 2))
    e = np.empty(M)
    for m in range(M):
        u = db[m] + rng.normal(0.0, sv / math.sqrt(DT), n)
        fy = g * math.sin(theta0) + ba[m, 0] + rng.normal(0.0, sn * g, n)
        fz = g * math.cos(theta0) + ba[m, 1] + rng.normal(0.0, sn * g, n)
        z = np.arctan2(fy, fz) if measurement == 'atan2' else np.arcsin(np.clip(fy / g, -1, 1))
        e[m] = cf_reference(tau, u, z, DT, theta0)[-1] - theta0
    P = cf.tilt_var(theta0, n * DT)
    if measurement == 'asin':  # h_c = (1 / (g cos theta), 0)
        accel = 0.1**2 / (g * math.cos(theta0)) ** 2
    else:  # h_c = (cos theta, -sin theta) / g
        accel = (math.cos(theta0) ** 2 * 0.1**2 + math.sin(theta0) ** 2 * 0.08**2) / g**2
    assert P == pytest.approx(cf.var_plus + tau**2 * 0.012**2 + accel, rel=1e-12)
    # 99.9 % two-sided band of the chi2(M) mean, 1 +- 0.10: fails if P is 15 % off
    lo, hi = chi2.ppf([0.0005, 0.9995], M) / M
    assert lo < np.mean(e * e / P) < hi
    assert np.mean(np.abs(e) <= 3.0 * math.sqrt(P)) > 0.99


def test_offsets_grow_with_the_random_walk_and_enter_s():
    off = BiasOffsets(gyro_var=1e-4, gyro_walk=1e-6, accel_var=(0.0, 0.0), accel_walk=(1e-4, 0.0))
    cf = ComplementaryFilter(0.5, 1e-6, 2e-6, offsets=off)
    cf.initialize(0.0, 0.0, np.eye(2))
    for _ in range(1000):
        cf.predict(0.0, DT)
    nu, S = cf.update(0.0, 1e-4)
    t = 1000 * DT
    vg = 1e-4 + 1e-6 * t
    assert cf.P[1, 1] == pytest.approx(vg, rel=1e-12)
    assert cf.P[0, 0] == pytest.approx(1e-6 + 0.25 * vg + 1e-4 * t / 9.80665**2, rel=1e-9)
    assert S == pytest.approx(2e-6 + 1e-4 + (0.5 + t) ** 2 * vg, rel=1e-12)
    plain = ComplementaryFilter(0.5, 1e-6, 2e-6)
    plain.initialize(0.0, 0.0, np.diag([0.0, 3e-4]))
    assert plain.P[0, 0] == 1e-6 and plain.P[1, 1] == 3e-4
