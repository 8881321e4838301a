"""Monte Carlo: the task function is plain and picklable, results do not depend on
how the seeds are spread over processes, and the summary follows its definitions."""

import json
import math
import pickle

import numpy as np
import pytest
from scipy.stats import chi2

from balancin_analysis import montecarlo as MC
from balancin_analysis.consistency import integrated_autocorr_time
from balancin_analysis.pipeline import MATCHED, Scenario
from balancin_kf.kinds import KINDS

SCEN = Scenario(duration=15.0, rate=100.0, cut=2.0).to_dict()


def test_task_function_is_plain_and_picklable():
    assert pickle.loads(pickle.dumps(MC.run_seed)) is MC.run_seed
    r = MC.run_seed(4, SCEN)
    assert r['scenario']['seed'] == 4
    json.dumps({k: v for k, v in r.items() if k not in ('nees_trace', 't_trace')})


def test_processes_equal_in_process_and_summary_definitions():
    seeds = [0, 1, 2]
    a = MC.run_many(seeds, SCEN, workers=1, progress=False)
    b = MC.run_many(seeds, SCEN, workers=2, progress=False)
    sa, sb = MC.summarise(a, SCEN), MC.summarise(b, SCEN)
    for k in sa['filters']:
        assert sa['filters'][k]['rms_deg'] == sb['filters'][k]['rms_deg']
        assert sa['filters'][k]['nees_mean'] == sb['filters'][k]['nees_mean']
    for k, f in sa['filters'].items():
        per_seed = [
            r['filters'][k]['rms'] * 180 / math.pi
            for r in sorted(a, key=lambda r: r['scenario']['seed'])
        ]
        assert f['rms_deg'] == pytest.approx(per_seed)
        assert f['rms_mean_deg'] == pytest.approx(np.mean(per_seed))
        M, dof = len(seeds), f['nees_dof']
        assert f['nees_ensemble_band'] == pytest.approx(
            [chi2.ppf(0.025, dof * M) / M, chi2.ppf(0.975, dof * M) / M]
        )
        lo, hi = f['nis_band']
        assert lo < f['nis_dof'] < hi
        n_eff = f['nees_n_eff']
        assert f['nees_band'] == pytest.approx(
            [chi2.ppf(0.025, dof * n_eff) / n_eff, chi2.ppf(0.975, dof * n_eff) / n_eff]
        )
        assert 0.0 <= f['in3sigma'] <= 1.0
        assert f['rms_over_bound'] == pytest.approx(np.array(f['rms_deg']) / sa['bound_deg'])
        assert ('accel_bias_in3sigma' in f) == KINDS[k].accel_bias
    assert {k: f['nees_dof'] for k, f in sa['filters'].items()} == {
        k: len(KINDS[k].states) for k in sa['filters']
    }
    assert sa['filters']['complementary']['nees_dof'] == 1
    assert sa['filters']['bias_kalman']['nis_dof'] == 2
    r = {k: np.array(f['rms_deg']) for k, f in sa['filters'].items()}
    for k, f in sa['filters'].items():
        for o, n in f['better_than'].items():
            assert n == np.sum(r[k] < r[o]) and n + sa['filters'][o]['better_than'][k] <= M


@pytest.mark.slow
def test_matched_model_every_kalman_filter_inside_its_nees_band():
    """The estimation issue's consistency target, seeds 0-19 of the demo scenario
    (3DM-GX1, 120 s, 100 Hz) on the matched model, cut 20 s.  The band comes
    from the N_eff of the NEES series itself (consistency.py); the course filter
    runs the equivalent walk of the Gauss-Markov gyro bias (equivalent_walk.py),
    without which it falls below its band (1.77 against [1.78, 2.23])."""
    sc = Scenario(overrides=dict(MATCHED), cut=20.0, filters=('consider', 'kalman', 'bias_kalman'))
    sc = sc.to_dict()
    s = MC.summarise(MC.run_many(range(20), sc, progress=False), sc)
    for name, f in s['filters'].items():
        lo, hi = f['nees_band']
        assert lo < f['nees_mean'] < hi, (name, f['nees_mean'], f['nees_band'])
        assert f['in3sigma'] >= 0.97, name


@pytest.mark.slow
def test_full_profile_bias_aware_filter_consistent_and_at_the_bound():
    """The estimation-at-the-limit targets that are ensemble statements, seeds 0-19 of
    the demo (full 3DM-GX1 profile, cut 20 s): the 4-state NEES inside its band and
    the ensemble NEES in its band >= 90 % of the time; tilt within +-3 sigma >= 97 %;
    the mean RMS within 10 % of the PCRB (the per-seed RMS spread is 17 %, so the
    mean of 20 is known to 4 %)."""
    sc = Scenario(cut=20.0, filters=('bias_kalman',)).to_dict()
    s = MC.summarise(MC.run_many(range(20), sc, progress=False), sc)
    f = s['filters']['bias_kalman']
    lo, hi = f['nees_band']
    assert lo < f['nees_mean'] < hi, (f['nees_mean'], f['nees_band'])
    assert f['nees_ensemble_fraction_inside'] >= 0.9
    assert f['in3sigma'] >= 0.97
    assert 0.9 <= f['rms_over_bound_mean'] <= 1.1, f['rms_over_bound_mean']
    assert len(f['accel_bias_in3sigma']) == 20


@pytest.mark.parametrize('phi', [0.0, 0.5, 0.9])
def test_integrated_autocorr_time_of_ar1(phi):
    """AR(1) x_k = phi x_{k-1} + w_k: tau_int = (1 + phi) / (1 - phi) exactly.
    40 rows of 20000 samples: the estimate's relative std is about
    sqrt(2 (2W + 1) / N) < 4 % here, so 15 % fails a wrong estimator."""
    rng = np.random.default_rng(5)
    w = rng.standard_normal((40, 20_000))
    x = np.empty_like(w)
    x[:, 0] = w[:, 0] / math.sqrt(1.0 - phi * phi)
    for k in range(1, w.shape[1]):
        x[:, k] = phi * x[:, k - 1] + w[:, k]
    tau = integrated_autocorr_time(x)
    assert tau == pytest.approx((1.0 + phi) / (1.0 - phi), rel=0.15)
