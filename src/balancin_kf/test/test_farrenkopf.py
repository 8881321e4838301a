"""Closed-form Farrenkopf steady state vs. scipy's DARE and vs. the filter."""

import math

import numpy as np
import pytest
import scipy.linalg as sl

from balancin_kf.farrenkopf import steady_state
from balancin_kf.kalman import TiltKalmanFilter, process_noise, transition

# (sigma_v rad/s/sqrt(Hz), sigma_u rad/s^2/sqrt(Hz), sigma_n rad, dt s)
CASES = {
    'mems_100Hz': (1.02e-3, 4e-5, 4e-3, 0.01),  # 3DM-GX1-like
    'mems_1kHz': (1.02e-3, 4e-5, 4e-3, 0.001),
    'noisy_50Hz': (2e-2, 1e-3, 5e-2, 0.02),
    'large_Su': (1e-2, 2.0, 1e-2, 0.05),  # S_u = 2.24
}
RTOL = 1e-9


def dare_reference(sigma_v, sigma_u, sigma_n, dt):
    """Predicted steady covariance M from the DARE, then one update.

    The filter Riccati recursion M' = F M F^T - F M H^T (H M H^T + R)^-1 H M F^T + Q
    is scipy's DARE with a = F^T, b = H^T.
    """
    F = transition(dt)
    H = np.array([[1.0, 0.0]])
    Q = process_noise(sigma_v, sigma_u, dt, 'exact')
    M = sl.solve_discrete_are(F.T, H.T, Q, np.array([[sigma_n**2]]))
    S = M[0, 0] + sigma_n**2
    K = M[:, 0] / S
    P_plus = M - np.outer(K, M[0, :])
    return M, P_plus, K


@pytest.mark.parametrize('name', sorted(CASES))
def test_closed_form_equals_dare(name):
    args = CASES[name]
    ss = steady_state(*args)
    M, P_plus, K = dare_reference(*args)
    np.testing.assert_allclose(ss.P_minus_thth, M[0, 0], rtol=RTOL)
    np.testing.assert_allclose(ss.P_plus, P_plus, rtol=RTOL)
    np.testing.assert_allclose(ss.gain, K, rtol=RTOL)
    # Sign convention: bias too high -> tilt too low.
    assert ss.P_plus[0, 1] < 0 and ss.gain[1] < 0
    assert ss.xi >= 1.0 and ss.gamma >= 1.0


def test_large_su_case_really_is_large():
    assert steady_state(*CASES['large_Su']).S_u > 1.0


@pytest.mark.parametrize('name', sorted(CASES))
def test_filter_covariance_converges_to_closed_form(name):
    sigma_v, sigma_u, sigma_n, dt = args = CASES[name]
    ss = steady_state(*args)
    kf = TiltKalmanFilter(sigma_v, sigma_u)
    kf.initialize(0.0, 0.0, np.diag([1e-2, 1e-4]))
    # The covariance error contracts like rho^2 per step, rho = spectral radius
    # of the closed loop (I - K H) F.  Iterate long enough to shrink an O(1)
    # relative error to 1e-11 (then 1e-8 is a fair check of convergence).
    F = transition(dt)
    A_cl = (np.eye(2) - np.outer(ss.gain, [1.0, 0.0])) @ F
    rho = max(abs(np.linalg.eigvals(A_cl)))
    n_steps = int(math.ceil(math.log(1e-11) / (2.0 * math.log(rho)))) + 1000
    assert n_steps < 2_000_000
    for _ in range(n_steps):
        kf.predict(0.0, dt)
        kf.update(0.0, sigma_n**2)
    np.testing.assert_allclose(kf.P, ss.P_plus, rtol=1e-8)


def test_matches_textbook_limits():
    # No bias walk limit of gamma: sqrt(1 + S_v^2/4); check via tiny sigma_u.
    ss = steady_state(1e-2, 1e-12, 1e-2, 0.01)
    assert ss.gamma == pytest.approx(math.sqrt(1 + ss.S_v**2 / 4), rel=1e-9)


@pytest.mark.parametrize(
    'bad',
    [
        dict(sigma_n=0.0),
        dict(sigma_u=0.0),
        dict(dt=0.0),
        dict(dt=-0.01),
        dict(sigma_v=-1.0),
        dict(sigma_n=math.nan),
        dict(sigma_u=math.inf),
    ],
)
def test_guards(bad):
    kw = dict(sigma_v=1e-3, sigma_u=4e-5, sigma_n=4e-3, dt=0.01)
    kw.update(bad)
    with pytest.raises(ValueError):
        steady_state(**kw)


def test_sigma_u_zero_message_is_clear():
    with pytest.raises(ValueError, match='constant gyro bias'):
        steady_state(1e-3, 0.0, 4e-3, 0.01)
