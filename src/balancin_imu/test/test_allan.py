"""Allan deviation estimator, fits and theory (the CLI is tested in balancin_bringup).

Tolerance derivation used below (overlapping ADEV): for white rate noise the
equivalent degrees of freedom at tau on a record of length T is
edf ~ 1.5 T/tau (Howe/Stein white-FM approximation, m >> 1), and the relative
std of the ADEV estimate is 1/sqrt(2 edf) = 0.58 sqrt(tau/T).  For rate
random walk edf ~ T/tau (m << N), relative std 0.71 sqrt(tau/T).
Averaging the Allan VARIANCE over k independent axes divides the relative
std by sqrt(k).
"""

import math

import allantools
import numpy as np
import pytest

from balancin_imu import allan
from balancin_imu.catalog import load_profile
from balancin_imu.error_model import ImuErrorModel


def _record(profile, rate, hours, seed):
    dt = 1.0 / rate
    n = int(round(hours * 3600 * rate))
    z = np.zeros((n, 3))
    g, a = ImuErrorModel(profile, dt, seed=seed).generate(z, z)
    return dt, np.hstack([g, a])


def test_matches_allantools_oadev():
    y = np.random.default_rng(3).normal(size=(5000, 2)).cumsum(axis=0) * 1e-3 + 0.5
    curve = allan.overlapping_adev(y, 0.01, n_per_decade=8)
    assert curve.tau[0] == 0.01 and np.all(np.diff(np.log(curve.tau)) > 0)
    for c in range(2):
        t, ad, _, _ = allantools.oadev(y[:, c], rate=100.0, data_type='freq', taus=curve.tau)
        assert np.allclose(t, curve.tau)
        assert np.allclose(ad, curve.adev[:, c], rtol=1e-9)
    assert np.array_equal(curve.terms, 5001 - 2 * np.rint(curve.tau / 0.01).astype(int))


@pytest.mark.parametrize('rate', [100.0, 1000.0])
def test_adev_at_1s_equals_noise_density_independent_of_rate(rate):
    # white only, 1 h: edf = 1.5*3600 = 5400 at tau = 1 s -> relative std of
    # one axis' ADEV = 1/sqrt(10800) = 0.96 %; +-3 % is 3.1 sigma per axis.
    n_g, n_a = 1.0181e-3, 6.667e-3  # 3DM-GX1 ARW / VRW in SI
    p = load_profile('ideal', {'gyro.noise_density': n_g, 'accel.noise_density': n_a})
    dt, y = _record(p, rate, 1.0, seed=int(rate))
    curve = allan.overlapping_adev(y, dt, taus=[1.0])
    expected = np.array([n_g] * 3 + [n_a] * 3)
    assert curve.tau[0] == pytest.approx(1.0)
    ratio = curve.adev[0] / expected
    # rms over the 3 independent axes of a triad: relative std 0.96 %/sqrt(3)
    # = 0.55 %, so +-3 % is 5.4 sigma; each single axis within +-4 % (4.2 sigma).
    # (Measured over 30 seeds x 6 axes: per-axis relative std 0.92 %.)
    assert math.sqrt(np.mean(ratio[:3] ** 2)) == pytest.approx(1.0, abs=0.03)
    assert math.sqrt(np.mean(ratio[3:] ** 2)) == pytest.approx(1.0, abs=0.03)
    assert np.all(np.abs(ratio - 1.0) < 0.04), ratio
    # the -1/2 line fit (many taus, weighted) reads N at 1 s as well
    full = allan.overlapping_adev(y[:, [0, 3]], dt, n_per_decade=5)
    for c, nd in ((0, n_g), (1, n_a)):
        fit = allan.fit_allan(full.tau, full.adev[:, c])
        assert fit.arw == pytest.approx(nd, rel=0.03)


@pytest.mark.parametrize('rate', [100.0, 1000.0])
def test_rate_random_walk_level_independent_of_rate(rate):
    # N = 1e-3 and K = 3e-3 per axis: white/RRW crossing at sqrt(3) N/K = 0.58 s,
    # so at tau = 10 s white is (0.58/10)^2 = 0.3 % of the variance.  RRW edf ~
    # T/tau = 360 -> relative std of the AVAR per axis sqrt(2/360) = 7.5 %, mean
    # over 6 axes 3.0 %, of the ADEV 1.5 %.  Tolerance 5 % on the ADEV (3.3 sigma).
    # (NaveGo's K*dt increment would scale the level by sqrt(dt): 3.2x between rates.)
    nd, k, tau = 1e-3, 3e-3, 10.0
    p = load_profile(
        'ideal',
        {
            'gyro.noise_density': nd,
            'accel.noise_density': nd,
            'gyro.random_walk': k,
            'accel.random_walk': k,
        },
    )
    dt, y = _record(p, rate, 1.0, seed=7 + int(rate))
    curve = allan.overlapping_adev(y, dt, taus=[tau])
    measured = math.sqrt(np.mean(curve.adev[0] ** 2))
    rrw_line = k * math.sqrt(tau / 3.0)
    full = math.sqrt(allan.avar_white(tau, nd) + allan.avar_rrw(tau, k, dt))
    assert full == pytest.approx(rrw_line, rel=0.005)  # RRW dominates at this tau
    assert measured == pytest.approx(rrw_line, rel=0.05)


def test_gauss_markov_theory_matches_simulation():
    # 3DM-GX1 gyro+accel white + GM (tau_c = 100 s) at 100 Hz, 1 h, 6 axes; at
    # tau = 10 s: white edf 540, GM fewer (~T/tau_c-limited) -> take 8 % on the
    # 6-axis rms (per-axis ~4 %, /sqrt(6) ~1.7 % plus GM excess).
    p = load_profile('3dm_gx1', {'gyro.bits': 0, 'accel.bits': 0})
    dt, y = _record(p, 100.0, 1.0, seed=3)
    taus = [0.1, 10.0]
    curve = allan.overlapping_adev(y, dt, taus=taus)
    th = np.hstack(
        [allan.model_adev(p, 'gyro', curve.tau, dt), allan.model_adev(p, 'accel', curve.tau, dt)]
    )
    for i in range(len(taus)):
        ratio_g = math.sqrt(np.mean(curve.adev[i, :3] ** 2) / np.mean(th[i, :3] ** 2))
        ratio_a = math.sqrt(np.mean(curve.adev[i, 3:] ** 2) / np.mean(th[i, 3:] ** 2))
        assert ratio_g == pytest.approx(1.0, abs=0.08) and ratio_a == pytest.approx(1.0, abs=0.08)


def test_quantisation_adds_white_variance():
    # N = 1e-3 at 100 Hz -> sigma_d = 1e-2; range 16.384 rad/s, 12 bits -> LSB = 8e-3,
    # quantisation adds LSB^2/12 = 5.3e-6 to 1e-4 per sample: +2.6 % on the ADEV.
    # 1 h, tau = 1 s, rms over 3 axes: rel std 0.96 %/sqrt(3) = 0.55 %; tolerance 1.2 %.
    p = load_profile('ideal', {'gyro.noise_density': 1e-3, 'gyro.range': 16.384, 'gyro.bits': 12})
    dt, y = _record(p, 100.0, 1.0, seed=21)
    curve = allan.overlapping_adev(y[:, :3], dt, taus=[1.0])
    measured = math.sqrt(np.mean(curve.adev[0] ** 2))
    theory = allan.model_adev(p, 'gyro', [1.0], dt)[0, 0]
    assert theory == pytest.approx(1e-3 * math.sqrt(1 + 8e-3**2 / 12 / 1e-4), rel=1e-12)
    assert measured == pytest.approx(theory, rel=0.012)
    assert abs(measured / 1e-3 - 1) > 0.012  # the term is visible


def test_theory_formulas():
    # discrete GM against a brute-force covariance sum, continuous limit, RRW, white
    a, dt, tc, s = math.exp(-0.01 / 0.5), 0.01, 0.5, 2.0
    for m in (1, 4, 25):
        idx = np.arange(2 * m)
        r = s * s * a ** np.abs(idx[:, None] - idx[None, :])
        var = r[:m, :m].sum() / m**2
        cov = r[:m, m:].sum() / m**2
        assert allan.avar_gauss_markov(m * dt, s, tc, dt) == pytest.approx(var - cov, rel=1e-9)
    assert allan.avar_gauss_markov(50.0, s, tc, 1e-4) == pytest.approx(
        allan.avar_gauss_markov(50.0, s, tc), rel=1e-4
    )
    assert allan.avar_gauss_markov(3.0, 1e-3, math.inf) == pytest.approx(1e-6)
    assert allan.avar_rrw(300.0, 2.0) == pytest.approx(400.0)
    assert allan.avar_rrw(1.0, 1.0, dt=1.0) == pytest.approx(0.5)  # (2+1)/6
    assert allan.avar_white(4.0, 2.0) == 1.0
    assert allan.avar_angle_quantisation(2.0, 2.0) == pytest.approx(3.0)


def test_fits_on_exact_curves():
    # white meets the 0.664 B floor at (N/0.664B)^2 = 227 s, the floor meets
    # the RRW line at 3 (0.664B/K)^2 = 3307 s: all three regions are present.
    tau = np.logspace(-2, 5, 71)
    n, b, k = 1e-3, 1e-4, 2e-6
    white = allan.fit_allan(tau, n / np.sqrt(tau))
    assert white.arw == pytest.approx(n, rel=1e-12) and math.isnan(white.rrw) and white.min_at_end
    floor = np.maximum.reduce(
        [n / np.sqrt(tau), np.full_like(tau, 0.664 * b), k * np.sqrt(tau / 3)]
    )
    f = allan.fit_allan(tau, floor)
    assert f.arw == pytest.approx(n, rel=1e-12)
    assert f.bias_instability == pytest.approx(b, rel=1e-12)
    assert f.rrw == pytest.approx(k, rel=1e-12)
    assert f.arw_taus[1] < f.tau_min < f.rrw_taus[0] and not f.min_at_end
