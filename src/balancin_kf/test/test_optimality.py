"""Statistical optimality of TiltKalmanFilter on its own (matched) model.

Truth, per step k -> k+1 (continuous model integrated exactly, gyro sample =
mean rate over the step, which is the filter's rate-hold convention):

    theta_{k+1} = theta_k + omega_T,k dt
    b_{k+1}     = b_k + I1                     I1 = int eta_alpha
    u_k         = omega_T,k + b_k + (I2 + V)/dt
                  I2 = int (dt - s) eta_alpha(s) ds,  V = int eta_omega
    z_k         = theta_k + N(0, sigma_n^2)

(I1, I2) are jointly Gaussian with Var I1 = q dt, Var I2 = q dt^3/3,
Cov = q dt^2/2 (q = sigma_u^2): exactly the process noise of q_form="exact".

The filter starts at its steady state: P = P+ (closed form) and an initial
error drawn from N(0, P+), so every sample is a steady-state sample.

Tolerances.  In steady state the error obeys e_{k+1} = A e_k + noise with
A = (I - K H) F, so Cov(e_{k+j}, e_k) = A^j P+ =: C_j.  For Gaussian vectors
Cov(x^T M x, y^T M y) = 2 tr(M C M C^T).  Hence, without any estimation:

  * theta MSE:  Var(mean e_th^2) = (1/N) sum_j 2 C_j[0,0]^2   (j from -inf..inf)
  * NEES q_k = e^T P^-1 e (chi^2_2, mean 2, var 4):
      Var(mean q) = (1/N) sum_j 2 tr(P^-1 C_j P^-1 C_j^T)
    -> effective N_eff = 4 N / (N Var(mean q)); the 95 % band of the mean NEES
       is chi2.ppf([0.025, 0.975], 2 N_eff) / N_eff.
  * innovations of the optimal filter are white: sample lag-1 autocorrelation
    has std 1/sqrt(N), band +-3/sqrt(N).

The RMS ratio band [0.95, 1.05] is fixed by the brief; the test asserts that
for the chosen N it is at least 4 standard deviations wide, so a pass is not
luck and a failure is not noise.
"""

import math

import numpy as np
import pytest
from scipy import stats

from balancin_kf.farrenkopf import steady_state
from balancin_kf.kalman import TiltKalmanFilter, transition

# 3DM-GX1 catalog figures at 100 Hz (sigma_n = 0.4/60/sqrt(0.01)/g), and a noisy 50 Hz case.
CASES = {
    '3dm_gx1_100Hz': dict(
        sigma_v=1.0181e-3, sigma_u=4.94e-5, sigma_n=6.8e-3, dt=0.01, n=400_000, seed=20240601
    ),
    'noisy_50Hz': dict(sigma_v=2e-2, sigma_u=1e-3, sigma_n=5e-2, dt=0.02, n=200_000, seed=77),
}


def simulate(sigma_v, sigma_u, sigma_n, dt, n, seed, assumed_sigma_n=None):
    """Run the filter on matched truth; return (errors (n,2), P+, innovations, S)."""
    rng = np.random.default_rng(seed)
    q = sigma_u**2
    cov_i = q * np.array([[dt, dt**2 / 2], [dt**2 / 2, dt**3 / 3]])
    I1, I2 = rng.multivariate_normal([0.0, 0.0], cov_i, n).T
    V = rng.normal(0.0, sigma_v * math.sqrt(dt), n)
    # "Random-ish" true rate: two sinusoids with random phases plus an AR(1) part.
    t = np.arange(n) * dt
    ph = rng.uniform(0, 2 * np.pi, 2)
    ar = np.empty(n)
    ar[0] = 0.0
    e_ar = rng.normal(0.0, 0.05, n)
    for k in range(1, n):
        ar[k] = 0.99 * ar[k - 1] + e_ar[k]
    omega = 0.3 * np.sin(0.7 * t + ph[0]) + 0.1 * np.sin(3.1 * t + ph[1]) + ar
    theta = np.concatenate([[0.2], 0.2 + np.cumsum(omega) * dt])  # theta_0..theta_n
    b = np.concatenate([[0.01], 0.01 + np.cumsum(I1)])  # b_0..b_n
    u = omega + b[:-1] + (I2 + V) / dt
    z = theta + rng.normal(0.0, sigma_n, n + 1)

    s_n = sigma_n if assumed_sigma_n is None else assumed_sigma_n
    ss = steady_state(sigma_v, sigma_u, s_n, dt)
    kf = TiltKalmanFilter(sigma_v, sigma_u)
    e0 = np.linalg.cholesky(ss.P_plus) @ rng.normal(size=2)
    kf.initialize(theta[0] + e0[0], b[0] + e0[1], ss.P_plus)
    R = s_n**2
    err = np.empty((n, 2))
    nus = np.empty(n)
    Ss = np.empty(n)
    for k in range(n):
        kf.predict(float(u[k]), dt)
        nus[k], Ss[k] = kf.update(float(z[k + 1]), R)
        err[k] = kf.theta - theta[k + 1], kf.bias - b[k + 1]
    return err, kf.P, nus, Ss, ss


def correlation_sums(ss, dt, tol=1e-13):
    """sum_j over all lags of 2 C_j[0,0]^2 and of 2 tr(P^-1 C_j P^-1 C_j^T)."""
    P = ss.P_plus
    Pi = np.linalg.inv(P)
    A = (np.eye(2) - np.outer(ss.gain, [1.0, 0.0])) @ transition(dt)
    s_th, s_q = 2 * P[0, 0] ** 2, 4.0
    C = P.copy()
    while True:
        C = A @ C
        add_th, add_q = 4 * C[0, 0] ** 2, 4 * np.trace(Pi @ C @ Pi @ C.T)
        s_th, s_q = s_th + add_th, s_q + add_q
        if add_q < tol * s_q and add_th < tol * s_th:
            return s_th, s_q


@pytest.fixture(scope='module', params=sorted(CASES))
def run(request):
    c = CASES[request.param]
    return c, simulate(**c)


def test_filter_stays_at_closed_form_steady_state(run):
    c, (err, P, nus, Ss, ss) = run
    np.testing.assert_allclose(P, ss.P_plus, rtol=1e-9)


def test_rms_error_matches_predicted_sigma(run):
    c, (err, P, nus, Ss, ss) = run
    n = c['n']
    s_th, _ = correlation_sums(ss, c['dt'])
    # sd of the ratio sqrt(MSE/P) ~ half the relative sd of the MSE.
    sd_ratio = 0.5 * math.sqrt(s_th / n) / ss.P_plus[0, 0]
    assert 0.05 >= 4 * sd_ratio, 'N too small for a meaningful [0.95, 1.05] band'
    ratio = math.sqrt(np.mean(err[:, 0] ** 2) / ss.P_plus[0, 0])
    assert 0.95 <= ratio <= 1.05, ratio


def test_mean_nees_in_chi2_band_with_effective_n(run):
    c, (err, P, nus, Ss, ss) = run
    n = c['n']
    _, s_q = correlation_sums(ss, c['dt'])
    n_eff = 4.0 * n / s_q
    assert 50 < n_eff < n
    lo, hi = stats.chi2.ppf([0.025, 0.975], 2 * n_eff) / n_eff
    Pi = np.linalg.inv(ss.P_plus)
    nees = np.einsum('ki,ij,kj->k', err, Pi, err)
    assert lo <= nees.mean() <= hi, (nees.mean(), lo, hi, n_eff)


def test_innovations_white_and_consistent(run):
    c, (err, P, nus, Ss, ss) = run
    n = c['n']
    x = nus - nus.mean()
    r1 = np.dot(x[1:], x[:-1]) / np.dot(x, x)
    assert abs(r1) <= 3.0 / math.sqrt(n), r1
    # NIS mean 1; the innovations are white so the iid band applies.
    nis = nus**2 / Ss
    lo, hi = stats.chi2.ppf([0.0005, 0.9995], n) / n
    assert lo <= nis.mean() <= hi


def test_same_statistics_reject_a_mistuned_filter():
    """The checks above can fail: assume sigma_n 3x too large (over-smoothing)."""
    c = dict(CASES['noisy_50Hz'], n=50_000)
    err, P, nus, Ss, ss = simulate(**c, assumed_sigma_n=3 * c['sigma_n'])
    x = nus - nus.mean()
    r1 = np.dot(x[1:], x[:-1]) / np.dot(x, x)
    nees = np.einsum('ki,ij,kj->k', err, np.linalg.inv(ss.P_plus), err)
    ratio = math.sqrt(np.mean(err[:, 0] ** 2) / ss.P_plus[0, 0])
    failures = [
        abs(r1) > 3.0 / math.sqrt(c['n']),
        not 0.95 <= ratio <= 1.05,
        nees.mean() > 2.5 or nees.mean() < 1.5,
    ]
    assert sum(failures) >= 2, (r1, ratio, nees.mean())
