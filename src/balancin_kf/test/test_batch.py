"""The batch path (batch.py) runs the streaming filters' own steps: equal to
TiltEstimator.process for every kind, bit for bit, over whole seeded runs."""

import dataclasses
import math

import numpy as np
import pytest

from balancin_kf import batch
from balancin_kf.estimator import Result, TiltEstimator
from balancin_kf.kinds import KINDS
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
TOL = 1e-9  # rad
FIELDS_EXACT = batch.FIELDS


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


def test_batch_kalman_equals_matrix_reference():
    """The batch path of the course filter against its equations with matrices,
    on the estimator's own tilt and R (midpoint convention)."""
    n = 5000
    t, gyro, fy, fz, _ = data(n, seed=3)
    est = TiltEstimator(kind='kalman', noise=NOISE)
    b = batch.estimator_batch(est, t, gyro, fy, fz)
    z, R = np.arctan2(fy, fz), NOISE.sigma_a**2 / (fy**2 + fz**2)
    F, G = np.array([[1.0, -DT], [0.0, 1.0]]), np.array([DT, 0.0])
    q = (NOISE.sigma_v**2, NOISE.sigma_u**2)
    Q = np.array(
        [[q[0] * DT + q[1] * DT**3 / 3, -q[1] * DT**2 / 2], [-q[1] * DT**2 / 2, q[1] * DT]]
    )
    H = np.array([1.0, 0.0])
    x, P = np.array([z[0], 0.0]), np.diag([R[0], math.radians(1.0) ** 2])
    for k in range(1, n):
        dt = t[k] - t[k - 1]
        x = F @ x + G * gyro[k]
        P = F @ P @ F.T + Q
        zk = z[k] + 0.5 * (gyro[k] - x[1]) * dt  # the interval-mean tilt moved to the stamp
        S = H @ P @ H + R[k]
        K = P @ H / S
        x = x + K * (zk - x[0])
        IKH = np.eye(2) - np.outer(K, H)
        P = IKH @ P @ IKH.T + R[k] * np.outer(K, K)
        assert abs(b['theta'][k] - x[0]) < TOL and abs(b['bias'][k] - x[1]) < TOL
        np.testing.assert_allclose([b['p00'][k], b['p01'][k], b['p11'][k]], P.ravel()[[0, 1, 3]],
                                   rtol=1e-9)  # fmt: skip
        assert b['S'][k] == pytest.approx(S, rel=1e-9)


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


@pytest.mark.parametrize('kind', list(KINDS))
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
    # one code path through two drivers: bit for bit
    for name in FIELDS_EXACT + (('accel_bias', 'P_full') if kind == 'bias_kalman' else ()):
        np.testing.assert_array_equal(b[name], s[name], err_msg=name)
    if dirty:
        assert e_s.counters['resets'] >= 1 and e_s.counters['gap'] >= 1
        assert e_s.counters['stamp_jump'] == 3  # gap, jump back, stray stamp: first sample each
        assert e_s.counters['nonfinite'] == 7 and e_s.counters['saturated'] == 50
