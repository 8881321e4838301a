"""ImuErrorModel: exactness (ideal, batch == streaming, determinism), the
statistics of each random term, saturation and quantisation.

Statistical tolerances are derived from the sample size in the comment of
each test (fixed seeds, so the tests are deterministic; the margins say how
unlikely a false failure would be with another seed).
"""

import math

import numpy as np
import pytest

from balancin_imu.catalog import load_profile
from balancin_imu.error_model import ErrorOptions, ImuErrorModel

RNG = np.random.default_rng(12345)


def _inputs(n, seed=0):
    r = np.random.default_rng(seed)
    return r.normal(0, 2.0, (n, 3)), r.normal(0, 20.0, (n, 3))


def _full_profile():
    """3DM-GX1 with every term switched on (RRW, misalignment, scale, tau=inf axis)."""
    return load_profile(
        '3dm_gx1',
        {
            'gyro.random_walk': 1e-5,
            'accel.random_walk': 1e-4,
            'gyro.misalignment': 1e-2,
            'accel.misalignment': [1e-2, 2e-2, 5e-3],
            'gyro.scale_factor': [0.01, -0.02, 0.005],
            'accel.scale_factor': 0.01,
            'gyro.corr_time': [100, 100, math.inf],
        },
    )


def _zero(n):
    return np.zeros((n, 3))


# ----------------------------------------------------------------- exactness
def test_ideal_profile_output_equals_input_exactly():
    w, f = _inputs(5000)
    w[0] = [1e9, -1e9, 0.0]
    m = ImuErrorModel('ideal', 0.001, seed=7)
    wm, fm = m.generate(w, f)
    assert np.array_equal(wm, w) and np.array_equal(fm, f)
    ws, fs = m.step(w[1], f[1])
    assert np.array_equal(ws, w[1]) and np.array_equal(fs, f[1])
    assert all(np.all(c == 0) for c in m.saturation_counts())


def test_batch_equals_streaming_bit_for_bit_all_terms_on():
    p = _full_profile()
    n = 9000  # crosses two block boundaries at block_size 4096
    w, f = _inputs(n, seed=3)  # +-2 rad/s, +-20 m/s^2 sigma: saturates sometimes
    batch = ImuErrorModel(p, 0.01, seed=42, block_size=4096)
    stream = ImuErrorModel(p, 0.01, seed=42, block_size=4096)
    chunked = ImuErrorModel(p, 0.01, seed=42, block_size=4096)
    wb, fb = batch.generate(w, f)
    out = [stream.step(w[i], f[i]) for i in range(n)]
    ws = np.array([o[0] for o in out])
    fs = np.array([o[1] for o in out])
    assert np.array_equal(wb, ws) and np.array_equal(fb, fs)
    parts = [
        chunked.generate(w[a:b], f[a:b]) for a, b in [(0, 1), (1, 4095), (4095, 4097), (4097, n)]
    ]
    assert np.array_equal(np.vstack([q[0] for q in parts]), wb)
    assert np.array_equal(np.vstack([q[1] for q in parts]), fb)
    for a, b in zip(batch.saturation_counts(), stream.saturation_counts()):
        assert np.array_equal(a, b) and a.sum() > 0
    assert np.array_equal(batch.gyro_bias(), stream.gyro_bias())
    assert np.array_equal(batch.accel_bias(), stream.accel_bias())


def test_default_block_size_streaming_matches_batch():
    p = _full_profile()
    n = 16384 + 50
    w, f = _inputs(n, seed=9)
    wb, fb = ImuErrorModel(p, 0.002, seed=1).generate(w, f)
    s = ImuErrorModel(p, 0.002, seed=1)
    s.generate(w[:16370], f[:16370])
    tail = [s.step(w[i], f[i]) for i in range(16370, n)]
    assert np.array_equal(np.array([t[0] for t in tail]), wb[16370:])
    assert np.array_equal(np.array([t[1] for t in tail]), fb[16370:])


def test_seed_determinism_and_seed_sensitivity():
    p = _full_profile()
    w, f = _inputs(3000)
    a = ImuErrorModel(p, 0.01, seed=5).generate(w, f)
    b = ImuErrorModel(p, 0.01, seed=5).generate(w, f)
    c = ImuErrorModel(p, 0.01, seed=6).generate(w, f)
    assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])
    assert not np.array_equal(a[0], c[0]) and not np.array_equal(a[1], c[1])


def test_generate_with_bias_matches_generate_and_terms_use_separate_streams():
    p = _full_profile()
    w, f = _zero(2000), _zero(2000)
    wm, fm, bg, ba = ImuErrorModel(p, 0.01, seed=2).generate_with_bias(w, f)
    w2, f2 = ImuErrorModel(p, 0.01, seed=2).generate(w, f)
    assert np.array_equal(wm, w2) and np.array_equal(fm, f2)
    # switching the white noise off must not change the bias realisation
    _, _, bg0, ba0 = ImuErrorModel(p, 0.01, seed=2, options={'white': False}).generate_with_bias(
        w, f
    )
    assert np.array_equal(bg, bg0) and np.array_equal(ba, ba0)
    m = ImuErrorModel(p, 0.01, seed=2)
    m.generate(w, f)
    assert np.array_equal(m.gyro_bias(), bg[-1]) and np.array_equal(m.accel_bias(), ba[-1])


# ----------------------------------------------------------------- white
def test_white_sigma_and_sample_std():
    p = load_profile('ideal', {'gyro.noise_density': 1e-3, 'accel.noise_density': 2e-3})
    dt = 0.001
    m = ImuErrorModel(p, dt, seed=1)
    sg, sa = m.white_sigma()
    assert np.allclose(sg, 1e-3 / math.sqrt(dt)) and np.allclose(sa, 2e-3 / math.sqrt(dt))
    # 2e5 iid samples per axis: relative std of the sample std = 1/sqrt(2n) = 0.16 %,
    # tolerance 1 % (> 6 sigma).
    g, a = m.generate(_zero(200_000), _zero(200_000))
    assert np.allclose(g.std(axis=0), sg, rtol=0.01)
    assert np.allclose(a.std(axis=0), sa, rtol=0.01)
    assert np.all(ImuErrorModel(p, dt, seed=1, options={'white': False}).white_sigma()[0] == 0)


# ----------------------------------------------------------------- static bias
def test_static_bias_modes():
    p = load_profile('3dm_gx1')
    B = np.array([p.gyro.static_bias] * 3 + [p.accel.static_bias] * 3)
    signs = []
    for seed in range(20):
        g, a = ImuErrorModel(p, 0.01, seed=seed).static_bias()
        s = np.concatenate([g, a])
        assert np.allclose(np.abs(s), B, rtol=0, atol=0)  # magnitude exactly B
        signs.append(np.sign(s))
        g, a = ImuErrorModel(
            p, 0.01, seed=seed, options={'static_bias_mode': 'navego'}
        ).static_bias()
        s = np.concatenate([g, a])
        assert np.all(s >= 0.9 * B) and np.all(s <= 1.1 * B)  # same sign, +-10 %
    signs = np.array(signs)
    assert (signs > 0).any() and (signs < 0).any()
    g = np.array(
        [
            ImuErrorModel(p, 0.01, seed=s, options={'static_bias_mode': 'gaussian'}).static_bias()[
                0
            ]
            for s in range(20)
        ]
    )
    assert len(np.unique(np.round(np.abs(g) / B[0], 6))) > 10
    with pytest.raises(ValueError, match='static_bias_mode'):
        ErrorOptions(static_bias_mode='whatever')
    with pytest.raises(ValueError, match='unknown option'):
        ImuErrorModel(p, 0.01, options={'whit': False})


# ----------------------------------------------------------------- Gauss-Markov
def _gm_only(sigma, tau):
    return load_profile(
        'ideal',
        {
            'gyro.bias_instability': sigma,
            'accel.bias_instability': sigma,
            'gyro.corr_time': tau,
            'accel.corr_time': tau,
        },
    )


def test_gauss_markov_stationary_std_and_lag1_autocorrelation():
    # dt/tau = 0.2 so the exact a = exp(-0.2) = 0.8187 differs clearly from
    # Euler's 1 - dt/tau = 0.8, and an Euler drive sigma*sqrt(2 dt/tau) would
    # give a stationary std sqrt(0.4/(1-a^2)) = 1.10 sigma.
    sigma, tau, dt, n = 1e-3, 0.05, 0.01, 100_000
    a = math.exp(-dt / tau)
    b = ImuErrorModel(_gm_only(sigma, tau), dt, seed=11).generate(_zero(n), _zero(n))
    b = np.hstack(b)  # (n, 6) independent axes
    # Stationary variance with known zero mean: the AR(1) effective sample size
    # is n (1-a^2)/(1+a^2) = 0.197 n per axis; pooled over 6 axes
    # N_eff = 1.18e5 -> rel. std of var = sqrt(2/N_eff) = 0.41 %, of std 0.21 %.
    # Tolerance 1 % on the std (~5 sigma).
    std = math.sqrt(np.mean(b * b))
    assert std == pytest.approx(sigma, rel=0.01)
    # Lag-1 autocorrelation estimator of an AR(1): std ~ sqrt((1-a^2)/N) with
    # N = 6e5 pooled samples -> 7.4e-4.  Tolerance 3e-3 (4 sigma); Euler's a
    # would be 0.0187 away.
    r1 = np.sum(b[1:] * b[:-1]) / np.sum(b[:-1] * b[:-1])
    assert r1 == pytest.approx(a, abs=3e-3)


def test_gauss_markov_initial_state_is_stationary_not_plus_sigma():
    # b_0 over 400 seeds x 6 axes = 2400 draws of N(0, sigma^2):
    # std of the mean = sigma/sqrt(2400) = 0.02 sigma (tolerance 0.1 sigma: NaveGo's
    # b_0 = +sigma would fail), rel. std of the variance sqrt(2/2400) = 2.9 %
    # (tolerance 15 %).
    sigma = 1.0
    p = _gm_only(sigma, 100.0)
    b0 = np.array(
        [
            np.concatenate([m.gyro_bias(), m.accel_bias()])
            for m in (ImuErrorModel(p, 0.01, seed=s, block_size=1) for s in range(400))
        ]
    )
    assert abs(b0.mean()) < 0.1 * sigma
    assert np.mean(b0**2) == pytest.approx(sigma**2, rel=0.15)


def test_infinite_corr_time_axis_is_random_walk_others_stay_gauss_markov():
    sigma, dt, n = 1e-3, 0.01, 200_000
    p = load_profile(
        'ideal',
        {
            'gyro.bias_instability': sigma,
            'gyro.corr_time': [1.0, 1.0, math.inf],
            'accel.bias_instability': sigma,
            'accel.corr_time': 1.0,
        },
    )
    g, acc = ImuErrorModel(p, dt, seed=4).generate(_zero(n), _zero(n))
    z = g[:, 2]
    assert z[0] == 0.0 and np.all(g[0, :2] != 0.0)
    dz = np.diff(z)
    # random-walk increments are iid N(0, sigma^2 dt): rel. std of the sample
    # std = 1/sqrt(2n) = 0.16 % (tolerance 1 %); their lag-1 correlation has
    # std 1/sqrt(n) = 0.0022 (tolerance 0.01).
    assert dz.std() == pytest.approx(sigma * math.sqrt(dt), rel=0.01)
    assert abs(np.corrcoef(dz[1:], dz[:-1])[0, 1]) < 0.01
    a = math.exp(-dt / 1.0)
    for col in (g[:, 0], g[:, 1], acc[:, 0], acc[:, 1], acc[:, 2]):
        # AR(1) coefficient estimate: std sqrt((1-a^2)/n) = 3.2e-4, tolerance 2e-3.
        r1 = np.sum(col[1:] * col[:-1]) / np.sum(col[:-1] ** 2)
        assert r1 == pytest.approx(a, abs=2e-3)
        # stationary std: N_eff = n (1-a^2)/(1+a^2) = 2010 -> rel std 1.6 %, tol 7 %.
        assert math.sqrt(np.mean(col**2)) == pytest.approx(sigma, rel=0.07)
    assert np.sum(z[1:] * z[:-1]) / np.sum(z[:-1] ** 2) > 0.9999


# ----------------------------------------------------------------- deterministic terms
def test_misalignment_scale_and_nonlinearity_forms():
    p = load_profile(
        'ideal',
        {
            'gyro.misalignment': 0.01,
            'gyro.range': 10.0,
            'gyro.scale_factor': 0.02,
            'gyro.nonlinearity': 0.005,
        },
    )
    m = ImuErrorModel(p, 0.01, seed=3)
    M, Ma = m.misalignment_matrices()
    assert np.all(np.diag(M) == 1.0) and np.all(M[~np.eye(3, dtype=bool)] != 0.0)
    assert np.array_equal(Ma, np.eye(3))
    w, f = _inputs(1000)
    w = np.clip(w, -9, 9)
    u = (w @ M.T) * 1.02
    u = u + 0.005 / 10.0 * u * u
    wm, fm = m.generate(w, f)
    assert np.allclose(wm, u, rtol=1e-12, atol=1e-12)
    assert np.array_equal(fm, f)
    off = {'misalignment': False, 'scale_factor': False, 'nonlinearity': False}
    assert np.array_equal(ImuErrorModel(p, 0.01, seed=3, options=off).generate(w, f)[0], w)


# ----------------------------------------------------------------- saturation / quantisation
def test_saturation_clips_and_counts():
    p = load_profile('ideal', {'gyro.range': 1.0, 'accel.range': [10.0, 20.0, 30.0]})
    x = np.linspace(-2.0, 2.0, 4001)
    w = np.column_stack([x, x, x])
    f = np.column_stack([15 * x, 15 * x, 15 * x])
    m = ImuErrorModel(p, 0.01, seed=0)
    wm, fm = m.generate(w, f)
    assert wm.max() == 1.0 and wm.min() == -1.0
    assert fm[:, 0].max() == 10.0 and fm[:, 2].max() == 30.0
    cg, ca = m.saturation_counts()
    assert np.array_equal(cg, [np.sum(np.abs(x) > 1.0)] * 3)
    assert np.array_equal(ca, [np.sum(np.abs(15 * x) > r) for r in (10.0, 20.0, 30.0)])
    inside = np.abs(x) <= 1.0
    assert np.array_equal(wm[inside, 0], x[inside])
    m.step([5.0, 0.0, 0.0], [0.0, 0.0, 0.0])
    assert m.saturation_counts()[0][0] == cg[0] + 1


def test_quantisation_on_lsb_grid_mid_tread_twos_complement():
    # gyro: range 1 rad/s, 8 bits -> LSB = 2/256 = 0.0078125 (exact in binary)
    # accel: range 10 m/s^2, 4 bits -> LSB = 20/16 = 1.25
    p = load_profile(
        'ideal', {'gyro.range': 1.0, 'gyro.bits': 8, 'accel.range': 10.0, 'accel.bits': 4}
    )
    m = ImuErrorModel(p, 0.01, seed=0)
    lg, la = m.lsb()
    assert np.all(lg == 0.0078125) and np.all(la == 1.25)
    x = np.linspace(-1.5, 1.5, 30001)
    wm, fm = m.generate(np.column_stack([x, x, x]), np.column_stack([10 * x, 10 * x, 10 * x]))
    codes = wm / lg
    assert np.array_equal(codes, np.rint(codes))  # exactly on the grid
    assert codes.max() == 127 and codes.min() == -128  # two's complement codes
    assert (
        np.array_equal(fm / la, np.rint(fm / la)) and (fm / la).max() == 7 and (fm / la).min() == -8
    )
    # mid-tread: |x| < LSB/2 -> 0, rounding to the nearest step elsewhere
    s = m.step([0.4 * lg[0], 0.6 * lg[0], -0.6 * lg[0]], [0.3, 0.7, -1.9])
    assert np.array_equal(s[0], [0.0, lg[0], -lg[0]])
    assert np.array_equal(s[1], [0.0, 1.25, -2.5])
    assert np.max(np.abs(wm[:, 0] - np.clip(x, -1.0, 1.0 - lg[0]))) <= lg[0] / 2


def test_input_validation():
    with pytest.raises(ValueError, match='dt'):
        ImuErrorModel('ideal', 0.0)
    with pytest.raises(ValueError, match=r'\(N, 3\)'):
        ImuErrorModel('ideal', 0.01).generate(np.zeros((5, 2)), np.zeros((5, 2)))
    with pytest.raises(ValueError, match='unknown IMU profile'):
        ImuErrorModel('nope', 0.01)


def test_non_finite_inputs_saturate_or_pass_through_on_their_axis():
    """inf and 1e308 clip to +-R (quantised, counted); NaN stays NaN on its axis and
    is not counted; the other axes are untouched (no misalignment here)."""
    p = load_profile('ideal', {'gyro.range': 1.0, 'gyro.bits': 8, 'accel.range': 10.0})
    m = ImuErrorModel(p, 0.01, seed=0)
    w = np.array([[math.inf, -1e308, math.nan], [0.25, math.nan, -math.inf]])
    f = np.array([[math.nan, 3.0, -math.inf], [1e308, -2.0, 0.5]])
    wm, fm = m.generate(w, f)
    lsb = m.lsb()[0][0]
    want_w = [[1.0 - lsb, -1.0, math.nan], [0.25, math.nan, -1.0]]  # top code 127 LSB
    np.testing.assert_array_equal(wm, want_w)
    np.testing.assert_array_equal(fm, [[math.nan, 3.0, -10.0], [10.0, -2.0, 0.5]])
    assert [c.tolist() for c in m.saturation_counts()] == [[1, 1, 1], [1, 0, 1]]
    np.testing.assert_array_equal(m.step(w[1], f[1])[0], want_w[1])
