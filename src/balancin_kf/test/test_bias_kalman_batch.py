"""bias_span against the streaming BiasAwareTiltFilter.

Each case runs ``predict(u_k, dt_k); update(fy_k, fz_k, var, var)`` per sample
on one filter and ``bias_span`` on a deep copy, and compares every published
output and the final internal state.  Tolerances are the brief's: theta and
the biases 1e-9 absolute (rad, rad/s, m/s^2), P 1e-9 of sqrt(P_ii P_jj)
(relative to the scale of the entry), NIS 1e-9 relative; the F, Q cache is
compared bit for bit (both come from the same ``_matrices`` call).
"""

import copy
import math

import numpy as np
import pytest

from balancin_imu.catalog import load_profile
from balancin_kf import bias_kalman_batch as bkb
from balancin_kf.bias_kalman import DT_REUSE, BiasAwareTiltFilter, initial_covariance
from balancin_kf.estimator import TiltEstimator
from balancin_kf.noise import AccelBiasModel, filter_noise
from balancin_kf.tilt import TiltSensor

G = 9.80665
DT = 1e-3
SIGMA_A = 0.02  # per-sample accelerometer noise [m/s^2]
VAR = SIGMA_A**2
TOL = 1e-9
GM_MODEL = AccelBiasModel(
    static=(0.05, 0.05), instability=(2e-3, 3e-3), corr_time=(60.0, 150.0), random_walk=(1e-4, 2e-4)
)


def motion(n, seed, dt=DT):
    """Seeded synthetic run: theta(t) two sines [rad], u = gyro rate + bias +
    noise [rad/s], (fy, fz) = g (sin, cos) theta + biases + noise [m/s^2]."""
    rng = np.random.default_rng(seed)
    t = np.cumsum(np.broadcast_to(dt, (n,)))
    w1, w2 = 2 * np.pi * 0.2, 2 * np.pi * 1.3
    theta = 0.25 * np.sin(w1 * t) + 0.1 * np.sin(w2 * t + 0.4)
    omega = 0.25 * w1 * np.cos(w1 * t) + 0.1 * w2 * np.cos(w2 * t + 0.4)
    u = omega + 0.01 + rng.normal(0.0, 3e-3, n)
    fy = G * np.sin(theta) + 0.04 + rng.normal(0.0, SIGMA_A, n)
    fz = G * np.cos(theta) - 0.03 + rng.normal(0.0, SIGMA_A, n)
    return u, fy, fz


def ready(f, theta0=0.0):
    """f initialised as TiltEstimator._initialise does (P0 = initial_covariance)."""
    hc0 = (math.cos(theta0) / G, -math.sin(theta0) / G)  # d atan2(fy, fz) / d(fy, fz)
    f.initialize(theta0, 0.0, initial_covariance(VAR / G**2, 1e-4, f.bias_model, hc0))
    return f


def estimator_filter(**kw):
    """The filter TiltEstimator(kind='bias_kalman') builds for the 3DM-GX1 profile."""
    return TiltEstimator(
        kind='bias_kalman', noise=filter_noise(load_profile('3dm_gx1'), DT), **kw
    ).filter


def stream(f, u, fy, fz, dt, vy=VAR, vz=VAR):
    """The streaming calls, collecting what bias_span returns."""
    n = len(u)
    out = dict(
        theta=np.empty(n),
        bias=np.empty(n),
        accel_bias=np.empty((n, 2)),
        P=np.empty((n, 4, 4)),
        nis=np.empty(n),
    )
    for k in range(n):
        f.predict(u[k], dt[k])
        f.update(fy[k], fz[k], vy, vz)
        out['theta'][k] = f.theta
        out['bias'][k] = f.bias
        out['accel_bias'][k] = f.accel_bias
        out['P'][k] = f.P
        out['nis'][k] = f.nis
    return out


def assert_outputs(ref, got, n):
    for name in ('theta', 'bias', 'accel_bias'):
        np.testing.assert_allclose(got[name][:n], ref[name][:n], rtol=0, atol=TOL, err_msg=name)
    np.testing.assert_allclose(got['nis'][:n], ref['nis'][:n], rtol=TOL, atol=TOL, err_msg='nis')
    P, Pr = got['P'][:n], ref['P'][:n]
    d = np.sqrt(np.einsum('kii->ki', Pr))
    assert np.all(np.abs(P - Pr) <= TOL * d[:, :, None] * d[:, None, :]), 'P'


def assert_same_state(fs, fb):
    np.testing.assert_allclose(fb._x, fs._x, rtol=0, atol=TOL)
    d = np.sqrt(np.diagonal(fs._P))
    assert np.all(np.abs(fb._P - fs._P) <= TOL * np.outer(d, d))
    assert np.array_equal(fb._P, fb._P.T)
    assert fb._half_rate == pytest.approx(fs._half_rate, rel=0, abs=TOL)
    assert fb._half_dt == fs._half_dt
    assert fb.nis == pytest.approx(fs.nis, rel=TOL, abs=TOL)
    (cs, Fs, Qs), (cb, Fb, Qb) = fs._cache, fb._cache
    assert cs == cb
    if cs is not None:
        assert np.array_equal(Fs, Fb) and np.array_equal(Qs, Qb)


def run_both(f, u, fy, fz, dt, vy=VAR, vz=VAR):
    fb = copy.deepcopy(f)
    ref = stream(f, u, fy, fz, dt, vy, vz)
    got = bkb.bias_span(fb, u, fy, fz, dt, vy, vz)
    return ref, got, fb


# -------------------------------------------------------------- long run
def test_estimator_filter_long_run():
    """The pipeline's filter (3DM-GX1, every GM state: n = 7) over 120 000 samples."""
    f = ready(estimator_filter(), 0.1)
    assert f.n == 7 and f.midpoint
    n = 120_000
    u, fy, fz = motion(n, seed=11)
    ref, got, fb = run_both(f, u, fy, fz, np.full(n, DT))
    assert got['done'] == n
    assert_outputs(ref, got, n)
    assert_same_state(f, fb)


# ------------------------------------------------------- configurations
CONFIGS = {
    'no_gm_states': dict(bias_model=GM_MODEL, gyro_gm=(2e-4, 300.0, 1e-10), gauss_markov=False),
    'accel_y_gm_only': dict(
        bias_model=AccelBiasModel(
            static=(0.05, 0.05), instability=(2e-3, 1e-4), corr_time=(60.0, math.inf)
        )
    ),
    'gyro_and_z_gm': dict(
        bias_model=AccelBiasModel(
            static=(0.05, 0.05), instability=(0.0, 3e-3), corr_time=(60.0, 150.0)
        ),
        gyro_gm=(2e-4, 300.0, 1e-10),
    ),
    'all_walks_instantaneous': dict(
        bias_model=AccelBiasModel(random_walk=(1e-4, 1e-4)), sensor=TiltSensor(midpoint=False)
    ),
    'all_gm_first_order': dict(
        bias_model=GM_MODEL, gyro_gm=(2e-4, 300.0, 1e-10), q_form='first_order'
    ),
    'all_gm_instantaneous': dict(
        bias_model=GM_MODEL, gyro_gm=(2e-4, 300.0, 0.0), sensor=TiltSensor(midpoint=False)
    ),
}
N_STATES = {
    'no_gm_states': 4,
    'accel_y_gm_only': 5,
    'gyro_and_z_gm': 6,
    'all_walks_instantaneous': 4,
    'all_gm_first_order': 7,
    'all_gm_instantaneous': 7,
}


@pytest.mark.parametrize('name', sorted(CONFIGS))
def test_configurations(name):
    f = ready(BiasAwareTiltFilter(1e-3, 5e-5, **CONFIGS[name]), -0.05)
    assert f.n == N_STATES[name]
    n = 20_000
    u, fy, fz = motion(n, seed=sorted(CONFIGS).index(name))
    ref, got, fb = run_both(f, u, fy, fz, np.full(n, DT), VAR, 1.5 * VAR)
    assert got['done'] == n
    assert_outputs(ref, got, n)
    assert_same_state(f, fb)


def test_estimator_filter_instantaneous_and_chunked():
    """imu_output='instantaneous' (midpoint off); the span split in three calls
    continues the stream (state carried through f, cache included)."""
    f = ready(estimator_filter(imu_output='instantaneous'))
    assert not f.midpoint
    n = 9_000
    u, fy, fz = motion(n, seed=5)
    dt = np.full(n, DT)
    fb = copy.deepcopy(f)
    ref = stream(f, u, fy, fz, dt)
    parts = [
        bkb.bias_span(fb, u[s:e], fy[s:e], fz[s:e], dt[s:e], VAR, VAR)
        for s, e in ((0, 1), (1, 4000), (4000, n))
    ]
    assert [p['done'] for p in parts] == [1, 3999, 5000]
    got = {
        k: np.concatenate([p[k] for p in parts])
        for k in ('theta', 'bias', 'accel_bias', 'P', 'nis')
    }
    assert_outputs(ref, got, n)
    assert_same_state(f, fb)


# ------------------------------------------------------------ dt and cache
def test_dt_jitter_recomputes_as_streaming(monkeypatch):
    """Steps that change by more than DT_REUSE recompute F, Q (as streaming
    does, from the new step on); jitter below it reuses the cached ones."""
    n = 30_000
    rng = np.random.default_rng(3)
    level = DT * (1.0 + 0.05 * rng.standard_normal(n // 1000)).repeat(1000)  # a new step every 1000
    level[5000:5003] = [2e-3, 5e-4, 2e-3]  # and single odd steps
    dt = level * (1.0 + 0.2 * DT_REUSE * rng.uniform(-1.0, 1.0, n))  # within the reuse band
    f = ready(estimator_filter())
    u, fy, fz = motion(n, seed=4, dt=dt)
    calls = []
    orig = BiasAwareTiltFilter._matrices

    def counted(self, h):
        calls.append(h)
        return orig(self, h)

    monkeypatch.setattr(BiasAwareTiltFilter, '_matrices', counted)
    ref, got, fb = run_both(f, u, fy, fz, dt)
    assert got['done'] == n
    assert_outputs(ref, got, n)
    assert_same_state(f, fb)
    assert f._cache[0] != dt[0]  # the cache really moved
    # bias_span consults _matrices only where the cached step may not be reused
    assert len(calls) < n + 40 and len(calls) - n > 30


# ---------------------------------------------------------------- failures
def test_bad_sample_stops_before_it():
    """A non-finite f_y at k = 777 (or dt <= 0 at 1500): done = k, f as after
    k streaming samples (cache included), and the streaming call on sample k raises."""
    n = 2_000
    u, fy, fz = motion(n, seed=8)
    dt = np.full(n, DT)
    dt[777:] *= 1.5  # F, Q recomputed at 777, then restored: 777's predict never completed
    for k, arr, bad in ((777, fy, math.nan), (1500, dt, 0.0)):
        a = arr.copy()
        arr[k] = bad
        f = ready(estimator_filter())
        fb = copy.deepcopy(f)
        got = bkb.bias_span(fb, u, fy, fz, dt, VAR, VAR)
        ref = stream(f, u[:k], fy[:k], fz[:k], dt[:k])
        assert got['done'] == k
        assert_outputs(ref, got, k)
        assert_same_state(f, fb)
        with pytest.raises(ValueError):
            fb.predict(u[k], dt[k])
            fb.update(fy[k], fz[k], VAR, VAR)
        arr[:] = a


def test_bad_variance_does_nothing():
    f = ready(estimator_filter())
    u, fy, fz = motion(10, seed=1)
    fb = copy.deepcopy(f)
    got = bkb.bias_span(fb, u, fy, fz, np.full(10, DT), 0.0, VAR)
    assert got['done'] == 0
    assert_same_state(f, fb)


def crafted(kind):
    """(filter, var): an initialised 4-state filter whose first update raises:
    'det' (S not PD: a negative theta variance) or 'diag' (S PD, but P is
    indefinite, |corr(b_ay, b_az)| = 5, and the updated b_ay variance turns
    negative when the measurement is precise)."""
    f = ready(BiasAwareTiltFilter(1e-3, 5e-5, AccelBiasModel(static=(0.05, 0.05))))
    assert f.n == 4
    P = np.diag([1e-6, 1e-6, 1e-6, 1e-6])
    if kind == 'det':
        P[0, 0] = -1.0
    else:
        P[2, 3] = P[3, 2] = 5e-6
    f._P = P
    return f, (VAR if kind == 'det' else 1e-8)


@pytest.mark.parametrize('kind,match', [('det', 'innovation'), ('diag', 'lost positive')])
def test_update_failure_leaves_sample_undone(kind, match):
    f, var = crafted(kind)
    u, fy, fz = (np.zeros(5), np.zeros(5), np.full(5, G))
    dt = np.full(5, DT)
    fb = copy.deepcopy(f)
    got = bkb.bias_span(fb, u, fy, fz, dt, var, var)
    assert got['done'] == 0
    # nothing done: the state is exactly the initial one, the cache still
    # empty (sample 0's predict never completed)
    assert np.array_equal(fb._x, f._x) and np.array_equal(fb._P, f._P)
    assert (fb._half_rate, fb._half_dt, fb.nis) == (f._half_rate, f._half_dt, f.nis)
    assert fb._cache[0] is None
    with pytest.raises(np.linalg.LinAlgError, match=match):
        f.predict(u[0], dt[0])
        f.update(fy[0], fz[0], var, var)


# ------------------------------------------------------------------- no JIT
def test_python_kernel_matches_compiled(monkeypatch):
    """The kernel source run as Python (what BALANCIN_NO_JIT=1 runs) gives the
    compiled results to rounding."""
    f = ready(BiasAwareTiltFilter(1e-3, 5e-5, GM_MODEL, gyro_gm=(2e-4, 300.0, 1e-10)))
    n = 1_500
    u, fy, fz = motion(n, seed=9)
    dt = np.full(n, DT)
    dt[700:] *= 1.01
    fj, fp = copy.deepcopy(f), copy.deepcopy(f)
    got_jit = bkb.bias_span(fj, u, fy, fz, dt, VAR, VAR)
    for name in ('_span', '_publish'):
        monkeypatch.setattr(bkb, name, getattr(getattr(bkb, name), 'py_func', getattr(bkb, name)))
    got_py = bkb.bias_span(fp, u, fy, fz, dt, VAR, VAR)
    assert got_py['done'] == got_jit['done'] == n
    for name in ('theta', 'bias', 'accel_bias', 'P', 'nis'):
        np.testing.assert_allclose(
            got_py[name], got_jit[name], rtol=1e-12, atol=1e-15, err_msg=name
        )
    assert_same_state(fj, fp)


def test_out_arrays_written_in_place():
    """``out``: slices of the caller's arrays get exactly the fresh-array
    results; the rest of those arrays is untouched."""
    f = ready(estimator_filter())
    n = 3_000
    u, fy, fz = motion(n, seed=12)
    dt = np.full(n, DT)
    fresh = bkb.bias_span(copy.deepcopy(f), u, fy, fz, dt, VAR, VAR)
    big = dict(
        theta=np.full(n + 20, np.nan),
        bias=np.full(n + 20, np.nan),
        accel_bias=np.full((n + 20, 2), np.nan),
        P=np.full((n + 20, 4, 4), np.nan),
        nis=np.full(n + 20, np.nan),
    )
    got = bkb.bias_span(f, u, fy, fz, dt, VAR, VAR, out={k: v[10 : 10 + n] for k, v in big.items()})
    assert got['done'] == n
    for name, arr in big.items():
        assert np.array_equal(arr[10 : 10 + n], fresh[name]), name
        assert np.all(np.isnan(arr[:10])) and np.all(np.isnan(arr[10 + n :])), name
    with pytest.raises(ValueError, match='shape'):
        bkb.bias_span(f, u, fy, fz, dt, VAR, VAR, out={**big})
