"""The filter's /diagnostics figures (diagnostics.py), without ROS."""

import math

import numpy as np
import pytest
from scipy.stats import chi2

from balancin_kf.diagnostics import COUNTED, NIS_ALPHA, FilterReport, chi2_ppf, nis_band
from balancin_kf.estimator import Result


def _result(nis, updated=True, theta=0.1, P=((4e-4, 0.0), (0.0, 1e-6))):
    return Result(1.0, theta, 0.0, 0.02, np.array(P), 0.0, 1.0, nis, updated, 'update')


@pytest.mark.parametrize('dof', [1, 2])
def test_the_band_holds_the_mean_nis_of_a_consistent_filter_1_minus_alpha_of_the_time(dof):
    """20000 windows of 50 chi2(dof) NIS values: the number outside the band is
    Binomial(20000, NIS_ALPHA), mean 20; five of its sigmas either side."""
    windows, n = 20000, 50
    rng = np.random.default_rng(4)
    means = rng.chisquare(dof, (windows, n)).mean(axis=1)
    lo, hi = nis_band(n, dof=dof)
    assert lo < dof < hi
    outside = int(np.count_nonzero((means < lo) | (means > hi)))
    mu = windows * NIS_ALPHA
    sd = math.sqrt(mu * (1 - NIS_ALPHA))
    assert abs(outside - mu) < 5 * sd, (outside, mu)


def test_a_window_reports_its_nis_state_and_counts_then_starts_afresh():
    counts = dict.fromkeys(COUNTED, 0)
    rep = FilterReport(1, counts)
    problems, fig = rep.close(counts)
    f = dict(fig)
    assert problems == [] and f['nis_samples'] == '0' and f['mean_nis'] == 'nan'
    assert f['theta_rad'] == f['sigma_theta_rad'] == 'nan' and f['nis_band'] == '0 inf'
    for nis in (0.5, 1.5, 1.0):
        rep.add(_result(nis))
    rep.add(_result(99.0, updated=False))  # a prediction: its NIS is not a measurement's
    counts = dict(counts, accepted=4, updates=3, gap=1)
    problems, fig = rep.close(counts)
    f = dict(fig)
    assert f['nis_samples'] == '3' and float(f['mean_nis']) == pytest.approx(1.0)
    assert f['sigma_theta_rad'] == '0.02' and f['sigma_b_rad_s'] == '0.001'
    assert (f['theta_rad'], f['bias_rad_s'], f['count.gap']) == ('0.1', '0.02', '1')
    assert [k for k, _ in fig if k.startswith('count.')] == [f'count.{k}' for k in COUNTED]
    # mean 1 of 3 samples is inside the band; the gap grew, accepted and updates do not count
    assert problems == ['inputs rejected/flagged: gap 1']
    for _ in range(3):
        rep.add(_result(30.0))
    problems, fig = rep.close(counts)  # nothing grew since the last window
    assert len(problems) == 1 and problems[0].startswith('mean NIS 30 outside [')


@pytest.mark.parametrize('dof', [1, 2, 7.3, 400, 1e5])
def test_chi2_quantiles_are_scipy_stats_ones(dof):
    """chi2_ppf (scipy.special, fast to import) against scipy.stats.chi2.ppf."""
    for q in (0.0005, 0.025, 0.5, 0.975, 0.9995):
        assert chi2_ppf(q, dof) == pytest.approx(chi2.ppf(q, dof), rel=1e-12)
