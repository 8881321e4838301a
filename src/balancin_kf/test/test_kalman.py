"""TiltKalmanFilter: model matrices, Q forms, Joseph update, API contracts."""

import math

import numpy as np
import pytest
import scipy.linalg as sl

from balancin_kf.kalman import (
    TiltKalmanFilter,
    input_matrix,
    noise_matrix,
    process_noise,
    transition,
)

SV, SU, DT = 1.02e-3, 4e-5, 0.01


def make(q_form='exact', P0=((1e-4, 0.0), (0.0, 1e-6)), theta0=0.1, bias0=0.02):
    kf = TiltKalmanFilter(SV, SU, q_form=q_form)
    kf.initialize(theta0, bias0, np.array(P0))
    return kf


def van_loan_q(sigma_v, sigma_u, dt):
    """Independent exact Q from the Van Loan block exponential."""
    A = np.array([[0.0, -1.0], [0.0, 0.0]])
    Lc = np.diag([-1.0, 1.0])
    Qc = Lc @ np.diag([sigma_v**2, sigma_u**2]) @ Lc.T
    M = np.block([[-A, Qc], [np.zeros((2, 2)), A.T]]) * dt
    E = sl.expm(M)
    return E[2:, 2:].T @ E[:2, 2:]


@pytest.mark.parametrize('dt', [1e-3, 0.01, 0.3])
def test_exact_q_matches_van_loan(dt):
    # Large sigma_u so the dt^3 and cross terms are not negligible.
    np.testing.assert_allclose(
        process_noise(0.05, 0.7, dt), van_loan_q(0.05, 0.7, dt), rtol=1e-12, atol=1e-300
    )


def test_matrices():
    np.testing.assert_array_equal(transition(DT), [[1, -DT], [0, 1]])
    np.testing.assert_array_equal(input_matrix(DT), [DT, 0])
    np.testing.assert_array_equal(noise_matrix(DT), [[-DT, 0], [0, DT]])
    # F is exp(A dt) for A = [[0, -1], [0, 0]].
    np.testing.assert_allclose(sl.expm(np.array([[0, -DT], [0, 0]])), transition(DT))


def test_q_forms_differ_as_expected():
    dt, sv, su = 0.05, 0.02, 0.5
    Qe = process_noise(sv, su, dt, 'exact')
    Qf = process_noise(sv, su, dt, 'first_order')
    L = noise_matrix(dt)
    np.testing.assert_allclose(Qf, L @ np.diag([sv**2 / dt, su**2 / dt]) @ L.T)
    np.testing.assert_allclose(Qf, np.diag([sv**2 * dt, su**2 * dt]))
    # The difference is the bias walk inside the step: dt^3/3 and -dt^2/2 terms.
    np.testing.assert_allclose(
        Qe - Qf,
        [[su**2 * dt**3 / 3, -(su**2) * dt**2 / 2], [-(su**2) * dt**2 / 2, 0.0]],
        atol=1e-18,
    )
    # And the filter actually uses the requested form.
    for form, Q in (('exact', Qe), ('first_order', Qf)):
        kf = TiltKalmanFilter(sv, su, q_form=form)
        kf.initialize(0.0, 0.0, np.diag([1e-3, 1e-3]))
        P0 = kf.P
        kf.predict(0.0, dt)
        F = transition(dt)
        np.testing.assert_allclose(kf.P, F @ P0 @ F.T + Q, rtol=1e-13)
    with pytest.raises(ValueError):
        TiltKalmanFilter(sv, su, q_form='euler')


def test_predict_mean():
    kf = make()
    kf.predict(0.5, DT)
    assert kf.theta == pytest.approx(0.1 + DT * (0.5 - 0.02), rel=1e-15)
    assert kf.bias == 0.02
    assert kf.rate_estimate(0.5) == pytest.approx(0.48)


def test_update_matches_matrix_reference():
    kf = make(P0=((2e-4, -3e-6), (-3e-6, 5e-6)))
    x0, P0 = kf.x, kf.P
    z, R = 0.13, 1.6e-5
    nu, S = kf.update(z, R)
    H = np.array([[1.0, 0.0]])
    S_ref = (H @ P0 @ H.T).item() + R
    K = (P0 @ H.T / S_ref).ravel()
    I_KH = np.eye(2) - np.outer(K, H)
    P_ref = I_KH @ P0 @ I_KH.T + R * np.outer(K, K)
    assert nu == pytest.approx(z - x0[0])
    assert S == pytest.approx(S_ref)
    np.testing.assert_allclose(kf.x, x0 + K * nu, rtol=1e-14)
    np.testing.assert_allclose(kf.P, P_ref, rtol=1e-12)
    # With the optimal gain, Joseph == (I - K H) P.
    np.testing.assert_allclose(kf.P, I_KH @ P0, rtol=1e-9)
    assert np.array_equal(kf.P, kf.P.T)


def test_joseph_keeps_p_spd_with_tiny_r_1e6_steps():
    # R tiny (1e-20 rad^2) makes K0 -> 1 and P_thth -> R; the simple form
    # (I - K H) P loses positivity in this regime, Joseph form must not.
    kf = TiltKalmanFilter(SV, SU)
    kf.initialize(0.0, 0.0, np.diag([1.0, 1.0]))
    rng = np.random.default_rng(1)
    zs = rng.normal(0.0, 1e-10, 1_000_000)
    min_det = math.inf
    for k in range(1_000_000):
        kf.predict(0.01, DT)
        kf.update(float(zs[k]), 1e-20)
        P = kf.P
        min_det = min(min_det, P[0, 0] * P[1, 1] - P[0, 1] ** 2)
        assert P[0, 0] > 0.0 and P[1, 1] > 0.0
    assert min_det > 0.0 and kf.is_spd()
    assert np.all(np.linalg.eigvalsh(kf.P) > 0)
    assert np.all(np.isfinite(kf.x))


def test_simple_form_would_fail_in_same_regime():
    """Shows the Joseph test above can discriminate (not just pass trivially)."""
    P = np.diag([1.0, 1.0])
    H = np.array([[1.0, 0.0]])
    F, Q, R = transition(DT), process_noise(SV, SU, DT), 1e-20
    bad = False
    for _ in range(2000):
        P = F @ P @ F.T + Q
        K = P @ H.T / ((H @ P @ H.T).item() + R)
        P = (np.eye(2) - K @ H) @ P
        if P[0, 0] <= 0 or np.linalg.det(P) <= 0:
            bad = True
            break
    assert bad


@pytest.mark.parametrize('dt', [0.0, -1e-3, math.nan, math.inf])
def test_bad_dt_raises(dt):
    with pytest.raises(ValueError):
        make().predict(0.0, dt)


@pytest.mark.parametrize('z,R', [(math.nan, 1e-4), (0.0, 0.0), (0.0, -1.0), (0.0, math.inf)])
def test_bad_measurement_raises(z, R):
    with pytest.raises(ValueError):
        make().update(z, R)


def test_bad_p0_and_uninitialised():
    kf = TiltKalmanFilter(SV, SU)
    with pytest.raises(RuntimeError):
        kf.predict(0.0, DT)
    for P0 in ([[1, 0], [0, -1]], [[1, 2], [2, 1]], [[1, 0.1], [0.2, 1]]):
        with pytest.raises(ValueError):
            kf.initialize(0.0, 0.0, np.array(P0, dtype=float))
    with pytest.raises(ValueError):
        TiltKalmanFilter(-1.0, SU)


def test_reset_and_copies():
    kf = make()
    P = kf.P
    P[0, 0] = 99.0
    assert kf.P[0, 0] != 99.0
    kf.reset()
    assert not kf.initialized
    with pytest.raises(RuntimeError):
        kf.update(0.0, 1e-4)
