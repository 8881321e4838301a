"""The offline pipeline equals the streaming chain Simulation -> ImuErrorModel.step
-> TiltEstimator.process, sample for sample, across chunk boundaries."""

import math

import numpy as np
import pytest

from balancin_analysis import pipeline as P
from balancin_imu.catalog import as_axes, load_profile
from balancin_imu.error_model import ImuErrorModel
from balancin_kf.estimator import Result
from balancin_sim.seesaw import SeesawParams
from balancin_sim.simulation import Simulation


def streaming(sc):
    profile = load_profile(sc.profile, sc.overrides or None)
    params = SeesawParams(disturbance_std=sc.disturbance_std, disturbance_seed=sc.seed)
    sim = Simulation(params=params, output_rate=sc.rate, imu_offset=sc.imu_offset)
    s = sim.run(sc.duration)
    imu = ImuErrorModel(profile, 1.0 / sc.rate, seed=sc.seed)
    noise = P.filter_noise_for(sc, profile)
    rng = as_axes(profile.accel.range) * P.SATURATION_FRACTION
    out = {}
    for kind in sc.filters:
        out[kind] = dict(err=[], sig=[], nis=[])
    ests = {k: P.make_estimator(k, noise) for k in sc.filters}
    imu_out = [imu.step(s['imu_gyro'][i], s['imu_specific_force'][i]) for i in range(len(s['t']))]
    for kind, est in ests.items():
        for i, (w, f) in enumerate(imu_out):
            sat = abs(f[1]) >= rng[1] or abs(f[2]) >= rng[2]
            r = est.process(s['t'][i], w[0], f[1], f[2], sat)
            assert isinstance(r, Result)
            out[kind]['err'].append(r.theta - s['theta'][i])
            out[kind]['sig'].append(math.sqrt(r.P[0, 0]))
    return s, out


@pytest.mark.parametrize(
    'sc',
    [
        P.Scenario(duration=20.0, rate=100.0, seed=3, chunk=700, trace_every=1),
        P.Scenario(
            duration=6.0,
            rate=200.0,
            seed=5,
            chunk=333,
            trace_every=1,
            imu_offset=0.1,
            disturbance_std=0.01,
            overrides=P.MATCHED,
            cut=1.0,
        ),
    ],
    ids=['demo', 'matched_offset_disturbed'],
)
@pytest.mark.parametrize('overlap,threads', [(False, 1), (True, 1), (True, 2)])
def test_pipeline_equals_streaming_chain(sc, overlap, threads):
    res = P.run(sc, overlap=overlap, threads=threads)
    s, ref = streaming(sc)
    tr = res['traces']
    np.testing.assert_allclose(tr['theta'], s['theta'], rtol=0, atol=1e-12)
    keep = s['t'] >= sc.cut
    for kind in sc.filters:
        err = np.array(ref[kind]['err'])
        assert np.max(np.abs(tr[kind] - err)) < 1e-9
        np.testing.assert_allclose(tr[kind + '_sigma'], ref[kind]['sig'], rtol=1e-9)
        rms = math.sqrt(np.mean(err[keep] ** 2))
        assert res['filters'][kind]['rms'] == pytest.approx(rms, rel=1e-9)
        in3 = np.mean(np.abs(err[keep]) <= 3 * np.array(ref[kind]['sig'])[keep])
        assert res['filters'][kind]['in3sigma'] == pytest.approx(in3, abs=2.0 / keep.sum())


def test_overlap_mode_refuses_an_unknown_value():
    with pytest.raises(ValueError, match="overlap must be False, True, 'serial' or 'thread'"):
        P.overlap_mode('process')


def test_nees_of_bias_kalman_equals_the_linear_solve():
    rng = np.random.default_rng(11)
    n = 500
    A = rng.normal(size=(n, 4, 4))
    Pk = A @ A.transpose(0, 2, 1) + 1e-3 * np.eye(4)
    Pk[7] = -np.eye(4)  # not positive definite: NaN, not a number
    e = rng.normal(size=(n, 4))
    ok = np.ones(n, dtype=bool)
    ok[3] = False
    r = dict(theta=e[:, 0], bias=e[:, 1], accel_bias=e[:, 2:], P_full=Pk, accepted=ok)
    z = np.zeros(n)
    out = P.nees_of('bias_kalman', r, z, z, np.zeros((n, 2)))
    want = np.einsum('ij,ij->i', e, np.linalg.solve(Pk, e[:, :, None])[:, :, 0])
    good = ok.copy()
    good[7] = False
    np.testing.assert_allclose(out[good], want[good], rtol=1e-10)
    assert np.isnan(out[3]) and np.isnan(out[7])


def test_nees_of_kalman_equals_the_linear_solve():
    rng = np.random.default_rng(12)
    n = 400
    A = rng.normal(size=(n, 2, 2))
    Pk = A @ A.transpose(0, 2, 1) + 1e-3 * np.eye(2)
    e = rng.normal(size=(n, 2))
    e[5] = np.nan  # a rejected sample stays NaN
    r = dict(theta=e[:, 0], bias=e[:, 1], p00=Pk[:, 0, 0], p01=Pk[:, 0, 1], p11=Pk[:, 1, 1])
    z = np.zeros(n)
    out = P.nees_of('kalman', r, z, z, np.zeros((n, 2)))
    want = np.einsum('ij,ij->i', e, np.linalg.solve(Pk, e[:, :, None])[:, :, 0])
    ok = np.arange(n) != 5
    np.testing.assert_allclose(out[ok], want[ok], rtol=1e-9)
    assert np.isnan(out[5])
