"""TiltEstimator: validation, rejection counters, resets, never-NaN output."""

import math

import numpy as np
import pytest

from balancin_kf.estimator import Rejection, Result, TiltEstimator
from balancin_kf.noise import AccelBiasModel, FilterNoise
from balancin_kf.tilt import STANDARD_GRAVITY as G
from balancin_kf.tilt import TiltFlag

NOISE = FilterNoise(sigma_v=1.02e-3, sigma_u=4.9e-5, sigma_a=0.0667, dt=0.01)
#: with the 3DM-GX1 accelerometer bias model: consider (kalman) and bias_kalman use it
NOISE_B = FilterNoise(
    sigma_v=1.02e-3,
    sigma_u=4.9e-5,
    sigma_a=0.0667,
    dt=0.01,
    accel_bias=AccelBiasModel(
        static=(0.098, 0.098), instability=(2e-3, 2e-3), corr_time=(100.0, 100.0)
    ),
)


def f_of(theta):
    return G * math.sin(theta), G * math.cos(theta)


@pytest.fixture(params=['kalman', 'complementary', 'consider', 'bias_kalman'])
def est(request):
    kind = request.param
    noise = NOISE if request.param in ('kalman', 'complementary') else NOISE_B
    return TiltEstimator(kind=kind, noise=noise, max_gap=0.1)


def feed(est, n, t0=0.0, theta=0.1, gyro=0.0, dt=0.01):
    out = []
    for k in range(n):
        out.append(est.process(t0 + k * dt, gyro, *f_of(theta)))
    return out


def test_init_then_updates(est):
    out = feed(est, 50)
    assert out[0].event == 'init' and not out[0].updated
    assert all(isinstance(r, Result) and r.updated and r.event == 'update' for r in out[1:])
    assert out[-1].theta == pytest.approx(0.1, abs=1e-3)
    assert est.counters['accepted'] == 50 and est.counters['updates'] == 49
    r = out[-1]
    if r.nis_dof == 1:
        assert r.nis == pytest.approx(r.innovation**2 / r.S)
        assert r.P.shape == (2, 2) and r.accel_bias is None
    else:  # bias_kalman: innovation (f_y, f_z), S 2x2
        assert r.nis == pytest.approx(r.innovation @ np.linalg.solve(r.S, r.innovation))
        assert r.P.shape == (4, 4) and len(r.accel_bias) == 2


def test_every_rejection_reason_counted(est):
    feed(est, 5)
    r = est.process(math.nan, 0.0, *f_of(0.1))
    assert isinstance(r, Rejection) and r.reason == 'nonfinite'
    assert est.process(0.05, math.inf, *f_of(0.1)).reason == 'nonfinite'
    assert est.process(0.05, 0.0, math.nan, G).reason == 'nonfinite'
    assert est.process(0.04, 0.0, *f_of(0.1)).reason == 'duplicate_stamp'
    r = est.process(0.05, 0.0, *f_of(0.1), saturated=True)
    assert isinstance(r, Result) and not r.updated and r.event == 'predict'
    r = est.process(0.06, 0.0, 0.0, 0.0)  # free fall
    assert isinstance(r, Result) and not r.updated and r.flags & TiltFlag.LOW_NORM
    r = est.process(1.0, 0.0, *f_of(0.1))  # gap 0.94 s > 0.1 s: held until confirmed
    assert isinstance(r, Rejection) and r.reason == 'stamp_jump'
    r = est.process(1.01, 0.0, *f_of(0.1))  # confirmed; policy predict
    assert isinstance(r, Result) and r.updated
    assert est.process(0.5, 0.0, *f_of(-0.2)).reason == 'stamp_jump'  # backwards
    r = est.process(0.51, 0.0, *f_of(-0.2))  # confirmed
    assert isinstance(r, Result) and r.event == 'reset' and r.theta == pytest.approx(-0.2)
    c = est.counters
    assert (
        c['nonfinite'],
        c['duplicate_stamp'],
        c['saturated'],
        c['low_norm'],
        c['stamp_jump'],
        c['gap'],
        c['time_backwards'],
        c['resets'],
    ) == (3, 1, 1, 1, 2, 1, 1, 1)


def test_backwards_time_resets_cleanly():
    est = TiltEstimator(kind='kalman', noise=NOISE)
    feed(est, 200, gyro=0.05, theta=0.3)  # gyro bias 0.05 learned a bit
    assert est.filter.bias != 0.0
    assert est.process(0.5, 0.05, *f_of(-0.4)).reason == 'stamp_jump'
    r = est.process(0.51, 0.05, *f_of(-0.4))  # a second sample on the new time line
    assert r.event == 'reset' and r.theta == pytest.approx(-0.4) and r.bias == 0.0
    # and continues normally from the new time base
    r = est.process(0.52, 0.05, *f_of(-0.4))
    assert r.updated and r.stamp == 0.52


@pytest.mark.parametrize('stray', [0.0, 1e5, 1.0])
def test_one_stray_stamp_keeps_the_state(stray):
    """A single valid-looking sample stamped 0, 1e5 s or a second early is an outlier:
    counted, the filter state (and its learned gyro bias) kept."""
    est = TiltEstimator(kind='kalman', noise=NOISE)
    out = feed(est, 200, gyro=0.05, theta=0.3)  # stamps 0 .. 1.99 s
    bias, P = est.filter.bias, est.filter.P.copy()
    assert bias != 0.0
    r = est.process(stray, 0.05, *f_of(0.3))
    assert isinstance(r, Rejection) and r.reason == 'stamp_jump'
    assert est.filter.bias == bias and np.array_equal(est.filter.P, P)
    r = est.process(out[-1].stamp + 0.01, 0.05, *f_of(0.3))  # back on the time line
    assert isinstance(r, Result) and r.event == 'update' and r.updated
    assert est.counters['resets'] == 0 and est.counters['stamp_jump'] == 1


def test_clock_reset_starts_over():
    est = TiltEstimator(kind='kalman', noise=NOISE)
    feed(est, 50)
    est.clock_reset()
    assert not est.filter.initialized and est.counters['time_backwards'] == 1
    assert est.process(0.0, 0.0, *f_of(0.2)).event == 'init'


def test_gap_policy_reset():
    est = TiltEstimator(kind='kalman', noise=NOISE, max_gap=0.1, gap_policy='reset')
    feed(est, 10)
    assert est.process(5.0, 0.0, *f_of(0.7)).reason == 'stamp_jump'
    r = est.process(5.01, 0.0, *f_of(0.7))
    assert r.event == 'reset' and r.theta == pytest.approx(0.7)
    assert est.counters['gap'] == 1


def test_gap_policy_predict_grows_covariance():
    est = TiltEstimator(kind='kalman', noise=NOISE, max_gap=0.1)
    out = feed(est, 100)
    P_before = out[-1].P[0, 0]
    est.process(0.99 + 5.0, 0.0, *f_of(0.1), saturated=True)  # held until confirmed
    est.process(1.0 + 5.0, 0.0, *f_of(0.1), saturated=True)
    assert est.filter.P[0, 0] > P_before


def test_saturated_first_sample_not_initialised(est):
    r = est.process(0.0, 0.0, *f_of(0.1), saturated=True)
    assert isinstance(r, Rejection) and r.reason == 'saturated'
    assert est.process(0.01, 0.0, *f_of(0.1)).event == 'init'


def test_asin_clip_counted():
    est = TiltEstimator(kind='kalman', noise=NOISE, measurement='asin')
    feed(est, 3)
    r = est.process(0.03, 0.0, 1.5 * G, 0.0)
    assert r.updated and r.flags & TiltFlag.CLIPPED and est.counters['clipped'] == 1


def test_no_nan_out_for_random_garbage(est):
    rng = np.random.default_rng(3)
    pool = [math.nan, math.inf, -math.inf, 0.0, 1e308, -1e308, 9.8, 1e-300]
    t = 0.0
    for _ in range(5000):
        t += rng.choice([0.01, 0.0, -0.02, 0.5])
        vals = [rng.choice(pool) if rng.random() < 0.2 else rng.normal(0, 5) for _ in range(3)]
        stamp = math.nan if rng.random() < 0.02 else t
        r = est.process(stamp, *vals, saturated=bool(rng.random() < 0.05))
        if isinstance(r, Result):
            fields = [
                r.theta,
                r.omega,
                r.bias,
                r.nis,
                *np.ravel(r.innovation),
                *np.ravel(r.S),
                *r.P.ravel(),
                *(r.accel_bias or ()),
            ]
            assert all(math.isfinite(v) for v in fields)
        else:
            assert r.reason in est.counters


def test_bias_estimated_and_rate_corrected():
    est = TiltEstimator(kind='kalman', noise=NOISE)
    b = 0.02
    for k in range(6000):  # 60 s static with a biased gyro
        r = est.process(k * 0.01, b, *f_of(0.1))
    assert r.bias == pytest.approx(b, rel=0.05)
    assert r.omega == pytest.approx(0.0, abs=1e-3)


def test_constructor_guards():
    with pytest.raises(ValueError):
        TiltEstimator(kind='ekf', noise=NOISE)
    with pytest.raises(ValueError):
        TiltEstimator(noise=None)
    with pytest.raises(ValueError):
        TiltEstimator(noise=NOISE, gap_policy='ignore')
    with pytest.raises(ValueError):
        TiltEstimator(kind='complementary', noise=FilterNoise(1e-3, 1e-5, 0.05))
