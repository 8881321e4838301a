"""Catalog profile -> FilterNoise mapping."""

import math
import os
from dataclasses import dataclass

import pytest

from balancin_kf.equivalent_walk import equivalent_walk_density, expected_nees
from balancin_kf.noise import STANDARD_GRAVITY, FilterNoise, bias_walk_density, filter_noise


@dataclass(frozen=True)
class FakeAxis:
    noise_density: object = 0.0
    bias_instability: object = 0.0
    corr_time: object = math.inf
    random_walk: object = 0.0
    static_bias: object = 0.0


@dataclass(frozen=True)
class FakeProfile:
    gyro: FakeAxis
    accel: FakeAxis


def test_gauss_markov_mapping_per_axis():
    gyro = FakeAxis(
        noise_density=(1e-3, 2e-3, 3e-3),
        bias_instability=(3e-4, 1.0, 1.0),
        corr_time=(100.0, 1.0, 1.0),
        random_walk=(2e-5, 0.0, 0.0),
    )
    accel = FakeAxis(noise_density=(9.0, 6e-3, 8e-3))
    n = filter_noise(FakeProfile(gyro, accel), dt=0.01)
    assert n.sigma_v == 1e-3
    assert n.sigma_a == pytest.approx(7e-3 / math.sqrt(0.01), rel=1e-12)  # y, z only
    assert n.dt == 0.01
    # a Gauss-Markov bias: the equivalent walk of the axis's own K, sigma_b, tau
    sn = n.sigma_a / STANDARD_GRAVITY
    assert n.sigma_u == equivalent_walk_density(1e-3, sn, 0.01, 3e-4, 100.0, 2e-5)
    assert n.sigma_u < math.sqrt(2e-5**2 + 2 * 3e-4**2 / 100.0)
    n1 = filter_noise(FakeProfile(gyro, accel), dt=0.01, axis=1)
    assert n1.sigma_v == 2e-3
    assert n1.sigma_u == equivalent_walk_density(2e-3, sn, 0.01, 1.0, 1.0)


def test_scalar_fields_broadcast_and_random_walk_meaning():
    # corr_time = inf: bias_instability is a random-walk intensity per the catalog.
    n = filter_noise(FakeProfile(FakeAxis(1e-3, 5e-5, math.inf, 0.0), FakeAxis(0.02)), 0.005)
    assert n.sigma_u == pytest.approx(5e-5)
    assert n.sigma_a == pytest.approx(0.02 / math.sqrt(0.005))


def test_gyro_bias_prior_and_walk_rate_split_bounded_from_unbounded():
    # GM: stationary variance B^2 + sigma_b^2 at turn-on, only K grows without bound
    gm = FakeAxis(static_bias=0.01, bias_instability=3e-4, corr_time=100.0, random_walk=2e-5)
    n = filter_noise(FakeProfile(gm, FakeAxis(0.02)), 0.01)
    assert n.gyro_bias_var == pytest.approx(0.01**2 + 3e-4**2, rel=1e-12)
    assert n.gyro_bias_walk == pytest.approx(2e-5**2, rel=1e-12)
    # tau = inf: the instability is a random-walk intensity, nothing of it at turn-on
    rw = FakeAxis(static_bias=0.01, bias_instability=3e-4, corr_time=math.inf, random_walk=2e-5)
    n = filter_noise(FakeProfile(rw, FakeAxis(0.02)), 0.01)
    assert n.gyro_bias_var == pytest.approx(0.01**2, rel=1e-12)
    assert n.gyro_bias_walk == pytest.approx(2e-5**2 + 3e-4**2, rel=1e-12)


def test_gm_psd_gives_short_term_growth():
    # Var[b(t)-b(0)] of a GM process = 2 sigma_b^2 (1 - exp(-t/tau)) ~ (2 sigma_b^2/tau) t
    sb, tau, t = 3e-4, 100.0, 0.5
    exact = 2 * sb**2 * (1 - math.exp(-t / tau))
    assert bias_walk_density(0.0, sb, tau) ** 2 * t == pytest.approx(exact, rel=t / tau)


@pytest.mark.parametrize('tau', [0.0, -1.0, math.nan])
def test_bad_corr_time(tau):
    with pytest.raises(ValueError):
        bias_walk_density(0.0, 1e-4, tau)


def test_bad_dt():
    with pytest.raises(ValueError):
        filter_noise(FakeProfile(FakeAxis(), FakeAxis()), 0.0)


CATALOG = os.path.join(
    os.path.dirname(__file__), '..', '..', 'balancin_imu', 'balancin_imu', 'catalog.py'
)


@pytest.mark.skipif(not os.path.exists(CATALOG), reason='balancin_imu catalog not present')
def test_real_3dm_gx1_profile():
    catalog = pytest.importorskip('balancin_imu.catalog')
    n = filter_noise(catalog.load_profile('3dm_gx1'), dt=0.01)
    assert isinstance(n, FilterNoise)
    # 3.5 deg/sqrt(h) = 3.5 (pi/180) / 60 rad/s/sqrt(Hz)
    assert n.sigma_v == pytest.approx(math.radians(3.5) / 60.0, rel=1e-9)
    # bias instability 0.02 deg/s with tau = 100 s, no rate random walk: the
    # equivalent walk is honest in steady state and below the short-term PSD
    q0 = 2 * math.radians(0.02) ** 2 / 100.0
    sn = n.sigma_a / STANDARD_GRAVITY
    assert expected_nees(n.sigma_u, n.sigma_v, sn, 0.01, math.radians(0.02), 100.0) == (
        pytest.approx(2.0, abs=1e-8)
    )
    assert 0.5 * q0 < n.sigma_u**2 < q0
    # accel 0.4 m/s/sqrt(h) = 0.4/60 m/s^2/sqrt(Hz), per sample at 100 Hz
    assert n.sigma_a == pytest.approx(0.4 / 60.0 / math.sqrt(0.01), rel=1e-9)


def test_sigma_a_override_sets_the_equivalent_walk():
    gm = FakeAxis(noise_density=1e-3, bias_instability=3e-4, corr_time=100.0)
    prof = FakeProfile(gm, FakeAxis(0.02))
    n = filter_noise(prof, 0.01, sigma_a=0.5)
    assert n.sigma_a == 0.5
    assert n.sigma_u == equivalent_walk_density(1e-3, 0.5 / STANDARD_GRAVITY, 0.01, 3e-4, 100.0)
    assert n.sigma_u != filter_noise(prof, 0.01).sigma_u  # R moves the filter's memory
