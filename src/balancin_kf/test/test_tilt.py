"""Accelerometer tilt: exactness, clipping, first-order sigma vs Monte Carlo."""

import math

import numpy as np
import pytest

from balancin_kf.tilt import STANDARD_GRAVITY as G
from balancin_kf.tilt import TiltFlag, measure_tilt

ANGLES = [-1.2, -0.5, -0.1, 0.0, 0.05, 0.4, 1.0, 1.5]


@pytest.mark.parametrize('th', ANGLES)
def test_atan2_exact_noiseless(th):
    m = measure_tilt('atan2', G * math.sin(th), G * math.cos(th), 0.05)
    assert m.theta == pytest.approx(th, abs=1e-15)
    assert m.R == pytest.approx((0.05 / G) ** 2, rel=1e-12)
    assert m.flags == TiltFlag.OK


@pytest.mark.parametrize('th', ANGLES)
def test_asin_exact_noiseless(th):
    m = measure_tilt('asin', G * math.sin(th), 0.0, 0.05, G)
    assert m.theta == pytest.approx(th, abs=1e-14)
    c = max(math.cos(th), 0.05)
    assert m.R == pytest.approx((0.05 / (G * c)) ** 2, rel=1e-9)
    assert m.flags == TiltFlag.OK


def test_atan2_full_circle():
    # atan2 distinguishes theta from pi - theta; asin cannot.
    th = 2.5
    assert measure_tilt('atan2', G * math.sin(th), G * math.cos(th), 0.05).theta == pytest.approx(
        th
    )
    assert measure_tilt('asin', G * math.sin(th), 0.0, 0.05).theta == pytest.approx(math.pi - th)


@pytest.mark.parametrize('fy', [G * 1.0000001, 1.3 * G, -2.0 * G, 1e300])
def test_asin_clip_no_nan_r_inflated(fy):
    m = measure_tilt('asin', fy, 0.0, 0.05, G)
    assert m.flags & TiltFlag.CLIPPED
    assert m.theta == pytest.approx(math.copysign(math.pi / 2, fy))
    assert math.isfinite(m.R) and m.R > 0
    # Inflated: larger than the R of any unclipped tilt below the cosine floor angle.
    assert m.R >= measure_tilt('asin', G * math.sin(1.5), 0.0, 0.05, G).R
    assert m.R == pytest.approx((0.05 / (G * 0.05)) ** 2)


def test_asin_exactly_g_is_not_clipped_and_finite():
    m = measure_tilt('asin', G, 0.0, 0.05, G)
    assert m.flags == TiltFlag.OK and math.isfinite(m.R)


@pytest.mark.parametrize('args', [(math.nan, 1.0), (1.0, math.inf), (-math.inf, math.nan)])
def test_nonfinite_is_flagged_not_raised(args):
    for m in (
        measure_tilt('atan2', args[0], args[1], 0.05),
        measure_tilt('asin', args[0], 0.0, 0.05),
        measure_tilt('asin', args[1], args[0], 0.05),
    ):
        if math.isfinite(m.theta):  # asin only looks at f_y
            continue
        assert m.flags & TiltFlag.NONFINITE
        assert math.isnan(m.R)
    assert measure_tilt('atan2', *args, 0.05).flags & TiltFlag.NONFINITE


def test_free_fall_low_norm_finite():
    m = measure_tilt('atan2', 0.0, 0.0, 0.05)
    assert m.flags & TiltFlag.LOW_NORM
    assert math.isfinite(m.theta) and math.isfinite(m.R)


def test_unknown_mode():
    with pytest.raises(ValueError):
        measure_tilt('acos', 0.0, G, 0.05)


# Monte Carlo: N = 1e5 samples per angle.  The sample std of N Gaussian draws
# has relative standard error 1/sqrt(2N) = 0.22 %; 5 of those is 1.1 %.  The
# first-order formula's own (second-order) error is O(sigma_theta^2) ~ 1e-5
# relative for sigma_a = 0.02 m/s^2, negligible.  Tolerance: 1.5 %.
N_MC = 100_000
MC_RTOL = 5.0 / math.sqrt(2 * N_MC) + 0.004


@pytest.mark.parametrize('th', [-0.8, 0.0, 0.3, 1.0])
@pytest.mark.parametrize('mode', ['atan2', 'asin'])
def test_sigma_propagation_vs_monte_carlo(th, mode):
    rng = np.random.default_rng(12345)
    sa = 0.02
    fy = G * math.sin(th) + rng.normal(0, sa, N_MC)
    fz = G * math.cos(th) + rng.normal(0, sa, N_MC)
    ms = [measure_tilt(mode, a, b, sa, G) for a, b in zip(fy, fz)]
    thetas = np.array([m.theta for m in ms])
    predicted = math.sqrt(measure_tilt(mode, G * math.sin(th), G * math.cos(th), sa, G).R)
    assert np.std(thetas, ddof=1) == pytest.approx(predicted, rel=MC_RTOL)
    assert np.mean(thetas) == pytest.approx(th, abs=5 * predicted / math.sqrt(N_MC) + 1e-6)
