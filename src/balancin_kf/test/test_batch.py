"""Batch paths (batch.py) equal the streaming filters to 1e-9 rad over whole seeded runs."""

import dataclasses
import math

import numpy as np
import pytest

from balancin_kf import batch
from balancin_kf.complementary import ComplementaryFilter
from balancin_kf.estimator import Result, TiltEstimator
from balancin_kf.farrenkopf import steady_state
from balancin_kf.kalman import TiltKalmanFilter
from balancin_kf.noise import AccelBiasModel, FilterNoise
from balancin_kf.tilt import STANDARD_GRAVITY as G

DT = 0.01
NOISE = FilterNoise(sigma_v=1.02e-3, sigma_u=4.9e-5, sigma_a=0.0667, dt=DT)
#: with every bias the CF considers (turn-on and random-walk parts): its P and S vary
BIASED = dataclasses.replace(
    NOISE,
    accel_bias=AccelBiasModel(static=(0.1, 0.08), random_walk=(2e-3, 1e-3)),
    gyro_bias_var=1.5e-4,
    gyro_bias_walk=1e-8,
)
#: the consider filter's Gauss-Markov states: finite tau on y, a random walk on z
BIASED_GM = dataclasses.replace(
    BIASED,
    accel_bias=AccelBiasModel(
        static=(0.1, 0.08),
        instability=(5e-3, 4e-3),
        corr_time=(50.0, math.inf),
        random_walk=(2e-3, 1e-3),
    ),
)
TOL = 1e-9  # rad, the requirement


def data(n, seed=0, dt=DT):
    """Seeded single-axis data: sine tilt, biased noisy gyro, noisy accelerometer."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) * dt
    th = 0.2 * np.sin(0.5 * t) + 0.1 * np.sign(np.sin(0.05 * t))
    w = np.gradient(th, dt)
    gyro = w + 0.01 + rng.normal(0.0, NOISE.sigma_v / math.sqrt(dt), n)
    fy = G * np.sin(th) + rng.normal(0.0, NOISE.sigma_a, n)
    fz = G * np.cos(th) + rng.normal(0.0, NOISE.sigma_a, n)
    return t, gyro, fy, fz, th


def stream_kf(u, z, R, dt, x0, P0):
    kf = TiltKalmanFilter(NOISE.sigma_v, NOISE.sigma_u)
    kf.initialize(x0[0], x0[1], P0)
    th, b, P, nu, S = [], [], [], [], []
    for k in range(len(u)):
        kf.predict(u[k], dt)
        n_, s_ = kf.update(z[k], R if np.ndim(R) == 0 else R[k])
        th.append(kf.theta), b.append(kf.bias), P.append(kf.P), nu.append(n_), S.append(s_)
    return dict(theta=np.array(th), bias=np.array(b), P=np.array(P), nu=np.array(nu), S=np.array(S))


def test_generic_gains_equal_compiled_gains_and_farrenkopf():
    """The object-driven gain sequence (any filter with the KF interface) and the
    compiled one agree, and both converge to Farrenkopf's closed form."""
    R = (NOISE.sigma_a / G) ** 2
    P0 = np.diag([R, math.radians(1.0) ** 2])
    kf = TiltKalmanFilter(NOISE.sigma_v, NOISE.sigma_u)
    g1 = batch.gain_sequence(kf, DT, R, P0, max_steps=3000, rtol=0.0, hold=10**9)
    g2 = batch.kf_gain_sequence(kf, DT, R, P0, max_steps=3000, rtol=0.0, hold=10**9)
    assert len(g1.K) == len(g2.K) == 3000
    np.testing.assert_allclose(g1.K, g2.K, rtol=1e-12, atol=0.0)
    np.testing.assert_allclose(g1.S, g2.S, rtol=1e-12)
    full = batch.kf_gain_sequence(kf, DT, R, P0, max_steps=200_000)
    assert len(full.K) < 200_000  # converged
    ss = steady_state(NOISE.sigma_v, NOISE.sigma_u, math.sqrt(R), DT)
    np.testing.assert_allclose(full.K_ss, ss.gain, rtol=1e-8)
    np.testing.assert_allclose(full.P_ss, ss.P_plus, rtol=1e-7)


def test_lti_states_equals_recursion():
    rng = np.random.default_rng(1)
    A = np.array([[0.98, -0.01], [0.002, 0.999]])
    v = rng.normal(size=(5000, 2))
    x0 = np.array([0.3, -0.2])
    ref = np.empty_like(v)
    x = x0
    for k in range(len(v)):
        x = A @ x + v[k]
        ref[k] = x
    np.testing.assert_allclose(batch.lti_states(A, v, x0), ref, atol=1e-11)


def test_kalman_batch_constant_R_equals_streaming():
    """Constant R: exact transient gains, then the steady LTI filter (lfilter)."""
    n = 60_000
    _, gyro, fy, fz, _ = data(n)
    z = np.arctan2(fy, fz)
    R = (NOISE.sigma_a / G) ** 2
    x0, P0 = (z[0], 0.0), np.diag([R, math.radians(1.0) ** 2])
    kf = TiltKalmanFilter(NOISE.sigma_v, NOISE.sigma_u)
    gains = batch.kf_gain_sequence(kf, DT, R, P0, max_steps=n)
    assert len(gains.K) < n / 2  # most of the run is the LTI part
    b = batch.kalman_batch(kf, gyro, z, R, DT, x0, P0)
    s = stream_kf(gyro, z, R, DT, x0, P0)
    assert np.max(np.abs(b['theta'] - s['theta'])) < TOL
    assert np.max(np.abs(b['bias'] - s['bias'])) < TOL
    np.testing.assert_allclose(b['P'], s['P'], rtol=1e-10)
    np.testing.assert_allclose(b['S'], s['S'], rtol=1e-12)
    assert np.max(np.abs(b['nu'] - s['nu'])) < TOL


def test_kalman_batch_varying_R_equals_streaming():
    n = 20_000
    _, gyro, fy, fz, _ = data(n, seed=3)
    z = np.arctan2(fy, fz)
    R = NOISE.sigma_a**2 / (fy**2 + fz**2)
    x0, P0 = (z[0], 0.0), np.diag([R[0], 1e-4])
    kf = TiltKalmanFilter(NOISE.sigma_v, NOISE.sigma_u)
    b = batch.kalman_batch(kf, gyro, z, R, DT, x0, P0)
    s = stream_kf(gyro, z, R, DT, x0, P0)
    assert np.max(np.abs(b['theta'] - s['theta'])) < TOL
    np.testing.assert_allclose(b['P'], s['P'], rtol=1e-10)


def test_cf_batch_equals_streaming():
    n = 20_000
    _, gyro, fy, fz, _ = data(n, seed=4)
    z = np.arctan2(fy, fz)
    cf = ComplementaryFilter(0.5)
    cf.initialize(z[0], 0.002, np.eye(2))
    ref = []
    for k in range(n):
        cf.predict(gyro[k], DT)
        cf.update(z[k], 1e-4)
        ref.append(cf.theta)
    got = batch.cf_batch(0.5, 0.002, gyro, z, DT, z[0])
    assert np.max(np.abs(got - np.array(ref))) < TOL


def corrupt(t, gyro, fy, fz):
    """Inject every irregular case the estimator handles."""
    t, gyro, fy, fz = t.copy(), gyro.copy(), fy.copy(), fz.copy()
    sat = np.zeros(len(t), dtype=bool)
    gyro[500] = np.nan  # nonfinite
    fy[900:905] = np.nan
    t[1500] = t[1499]  # duplicate stamp
    t[2000:] += 0.5  # gap > max_gap
    t[3000:] -= 1.05  # the time line jumps back (confirmed by the next sample) -> reset
    t[3500] = 0.0  # one stray stamp: an outlier, counted, the state kept
    sat[4000:4050] = True  # saturated: predict only
    fy[5000], fz[5000] = 0.1, 0.1  # free fall: LOW_NORM, predict only
    fz[5500] = np.inf
    return t, gyro, fy, fz, sat


def stream_est(est, t, gyro, fy, fz, sat):
    out = {k: np.full(len(t), np.nan) for k in batch.FIELDS}
    acc = np.zeros(len(t), dtype=bool)
    upd = np.zeros(len(t), dtype=bool)
    for k in range(len(t)):
        r = est.process(t[k], gyro[k], fy[k], fz[k], bool(sat[k]))
        if isinstance(r, Result):
            acc[k], upd[k] = True, r.updated
            for name, v in zip(
                batch.FIELDS,
                (
                    r.theta,
                    r.omega,
                    r.bias,
                    r.P[0, 0],
                    r.P[0, 1],
                    r.P[1, 1],
                    r.innovation if r.nis_dof == 1 else math.nan,
                    r.S if r.nis_dof == 1 else math.nan,
                    r.nis,
                ),
            ):
                out[name][k] = v
            if r.accel_bias is not None:
                out.setdefault('accel_bias', np.full((len(t), 2), np.nan))[k] = r.accel_bias
                out.setdefault('P_full', np.full((len(t), 4, 4), np.nan))[k] = r.P
    out['accepted'], out['updated'] = acc, upd
    return out


@pytest.mark.parametrize('kind', ['kalman', 'consider', 'bias_kalman', 'complementary'])
@pytest.mark.parametrize('measurement,gap_policy', [('atan2', 'predict'), ('asin', 'reset')])
@pytest.mark.parametrize('dirty', [False, True])
@pytest.mark.parametrize('imu_output', ['mean', 'instantaneous'])
@pytest.mark.parametrize('noise', [NOISE, BIASED, BIASED_GM], ids=['white', 'biased', 'biased-gm'])
def test_estimator_batch_equals_streaming(kind, measurement, gap_policy, dirty, imu_output, noise):
    n = 8000
    t, gyro, fy, fz, _ = data(n, seed=7)
    sat = np.zeros(n, dtype=bool)
    if dirty:
        t, gyro, fy, fz, sat = corrupt(t, gyro, fy, fz)
    if measurement == 'asin':
        fy[6000:6003] = 1.05 * G  # asin CLIPPED: used with its maximum R
    kw = dict(
        kind=kind,
        noise=noise,
        measurement=measurement,
        gap_policy=gap_policy,
        imu_output=imu_output,
    )
    e_s, e_b = TiltEstimator(**kw), TiltEstimator(**kw)
    # the vector innovation of bias_kalman is in none of these fields: NaN on both paths
    s = stream_est(e_s, t, gyro, fy, fz, sat)
    calls = []
    process = e_b.process
    e_b.process = lambda *a: calls.append(a) or process(*a)
    b = batch.estimator_batch(e_b, t, gyro, fy, fz, sat)
    assert len(calls) < n // 50  # the kernels did the regular samples, not process()
    np.testing.assert_array_equal(b['accepted'], s['accepted'])
    np.testing.assert_array_equal(b['updated'], s['updated'])
    assert e_b.counters == e_s.counters
    for name in ('theta', 'bias', 'omega') + (('innovation',) if kind != 'bias_kalman' else ()):
        np.testing.assert_array_equal(np.isnan(b[name]), np.isnan(s[name]))
        assert np.nanmax(np.abs(b[name] - s[name])) < TOL, name
    for name in ('p00', 'p01', 'p11', 'S'):
        np.testing.assert_allclose(b[name], s[name], rtol=1e-9, atol=1e-18, err_msg=name)
    if kind == 'bias_kalman':
        assert np.nanmax(np.abs(b['accel_bias'] - s['accel_bias'])) < TOL
        np.testing.assert_allclose(b['P_full'], s['P_full'], rtol=1e-9, atol=1e-18)
    # NIS = nu^2/S: an innovation equal to 1e-9 rad gives NIS equal to ~1e-9 absolute
    np.testing.assert_allclose(b['nis'], s['nis'], rtol=1e-9, atol=1e-9)
    if dirty:
        assert e_s.counters['resets'] >= 1 and e_s.counters['gap'] >= 1
        assert e_s.counters['stamp_jump'] == 3  # gap, jump back, stray stamp: first sample each
        assert e_s.counters['nonfinite'] == 7 and e_s.counters['saturated'] == 50
