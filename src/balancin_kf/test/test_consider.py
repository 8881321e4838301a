"""Schmidt-Kalman consider filter: equations against a brute-force augmented KF,
reduction to the course filter, and covariance honesty by Monte Carlo."""

import math

import numpy as np
import pytest
from scipy.linalg import expm
from scipy.stats import chi2

from balancin_kf.consider import ConsiderTiltFilter, consider_prior
from balancin_kf.kalman import TiltKalmanFilter
from balancin_kf.noise import AccelBiasModel

G = 9.80665
SV, SU = 1.0e-3, 5.0e-5
MODEL = AccelBiasModel(
    static=(0.098, 0.09), instability=(2e-3, 3e-3), corr_time=(100.0, 50.0), random_walk=(0.0, 1e-4)
)


# --------------------------------------------------------- brute-force reference
def van_loan(A, Qc, dt):
    """(Phi, Qd) of x' = A x + w, E[w w'] = Qc delta, by the Van Loan matrix exponential."""
    n = A.shape[0]
    M = np.zeros((2 * n, 2 * n))
    M[:n, :n] = -A
    M[:n, n:] = Qc
    M[n:, n:] = A.T
    E = expm(M * dt)
    Phi = E[n:, n:].T
    return Phi, Phi @ E[:n, n:]


def augmented_continuous(model):
    """Continuous 6-state model of [theta, b_g, s_y, s_z, m_y, m_z]."""
    A = np.zeros((6, 6))
    A[0, 1] = -1.0  # theta' = u - b_g - eta
    Qc = np.zeros((6, 6))
    Qc[0, 0], Qc[1, 1] = SV**2, SU**2
    for i in (0, 1):
        tau, sb, k = model.corr_time[i], model.instability[i], model.random_walk[i]
        A[4 + i, 4 + i] = -1.0 / tau
        Qc[4 + i, 4 + i] = 2.0 * sb**2 / tau + k**2
    return A, Qc


class BruteSchmidt:
    """Generic linear KF over the augmented state; the consider rows of K are zeroed."""

    def __init__(self, x0, P0, model):
        self.x, self.P = np.array(x0, float), np.array(P0, float)
        self.A, self.Qc = augmented_continuous(model)

    def predict(self, u, dt):
        Phi, Q = van_loan(self.A, self.Qc, dt)
        B = np.zeros(6)
        B[0] = dt
        self.x = Phi @ self.x + B * u
        self.P = Phi @ self.P @ Phi.T + Q

    def update(self, z, R, hc):
        H = np.array([[1.0, 0.0, hc[0], hc[1], hc[0], hc[1]]])
        S = (H @ self.P @ H.T)[0, 0] + R
        K = self.P @ H.T / S
        K[2:] = 0.0  # Schmidt: consider states not updated
        self.x = self.x + (K * (z - H @ self.x)).ravel()
        IKH = np.eye(6) - K @ H
        self.P = IKH @ self.P @ IKH.T + R * K @ K.T


def test_matches_brute_force_augmented_filter():
    """Random dt, u, z, R, h_c: x and the 6x6 covariance agree with the reference.

    The GM part uses exp(-dt/tau) and (K^2 dt) for the random walk; Van Loan
    gives K^2 (tau/2)(1 - exp(-2 dt/tau)) for the latter, equal to O(dt/tau).
    """
    rng = np.random.default_rng(3)
    P0 = np.diag([1e-4, 3e-4])
    f = ConsiderTiltFilter(SV, SU, MODEL)
    hc0 = np.array([math.cos(0.2), -math.sin(0.2)]) / G
    f.initialize(0.2, 0.01, P0, hc0)
    Pa0 = f.P_aug
    # the reference starts from the same documented prior, built independently
    ref_P0 = np.zeros((6, 6))
    ref_P0[:2, :2] = P0
    ref_P0[2:, 2:] = np.diag([0.098**2, 0.09**2, 2e-3**2, 3e-3**2])
    hp = np.tile(hc0, 2)
    ref_P0[0, 2:] = ref_P0[2:, 0] = -(ref_P0[2:, 2:] @ hp)
    ref_P0[0, 0] += hp @ ref_P0[2:, 2:] @ hp
    np.testing.assert_allclose(Pa0, ref_P0, rtol=1e-14, atol=0)
    ref = BruteSchmidt([0.2, 0.01, 0, 0, 0, 0], ref_P0, MODEL)
    for _ in range(300):
        dt = rng.uniform(0.002, 0.05)
        u = rng.normal(0.0, 0.5)
        f.predict(u, dt)
        ref.predict(u, dt)
        if rng.random() < 0.8:
            th = rng.normal(0.0, 0.3)
            hc = np.array([math.cos(th), -math.sin(th)]) / G
            z, R = ref.x[0] + rng.normal(0, 0.01), rng.uniform(1e-5, 1e-4)
            nu, S = f.update(z, R, hc)
            ref.update(z, R, hc)
    np.testing.assert_allclose(f.x, ref.x[:2], rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(f.P_aug, ref.P, rtol=2e-3, atol=1e-14)
    np.testing.assert_allclose(f.P, ref.P[:2, :2], rtol=2e-3, atol=1e-14)


def test_no_consider_variance_is_the_course_filter():
    """Ppp = 0 and Q_p = 0: the consider filter is TiltKalmanFilter, bit for bit up to rounding."""
    f = ConsiderTiltFilter(SV, SU, AccelBiasModel())
    k = TiltKalmanFilter(SV, SU)
    P0 = np.diag([2e-4, 1e-4])
    f.initialize(0.1, 0.0, P0, np.array([1.0, 0.0]) / G)
    k.initialize(0.1, 0.0, P0)
    rng = np.random.default_rng(1)
    for _ in range(200):
        u = rng.normal(0, 0.3)
        f.predict(u, 0.01)
        k.predict(u, 0.01)
        z = rng.normal(0.1, 0.05)
        assert f.update(z, 4e-5) == pytest.approx(k.update(z, 4e-5), rel=1e-10)
    np.testing.assert_allclose(f.x, k.x, rtol=1e-10, atol=1e-14)
    np.testing.assert_allclose(f.P, k.P, rtol=1e-9, atol=1e-16)
    assert np.all(f.P_aug[2:, :] == 0.0)


def test_consider_states_never_corrected_and_prior_kept():
    f = ConsiderTiltFilter(SV, SU, AccelBiasModel(static=(0.1, 0.1)))
    f.initialize(0.0, 0.0, np.diag([1e-4, 1e-4]), np.array([1.0, 0.0]) / G)
    for _ in range(100):
        f.predict(0.0, 0.01)
        f.update(0.0, 4.6e-5, np.array([1.0, 0.0]) / G)
    Pa = f.P_aug
    assert Pa[2, 2] == Pa[3, 3] == pytest.approx(0.01, rel=1e-12)  # static part: constant
    np.testing.assert_array_equal(Pa[2:, 2:], consider_prior(f.bias_model))


def test_published_sigma_contains_the_unremovable_bias_monte_carlo():
    """Linear truth with biases drawn from the prior: the sample variance of the
    tilt error over runs matches P_thth (chi2 band), and is far above the
    course filter's claim -- which a plain KF on the same data gets wrong."""
    rng = np.random.default_rng(42)
    model = AccelBiasModel(static=(0.098, 0.098))
    runs, steps, dt, R = 300, 400, 0.01, (0.0667 / G) ** 2
    e_cons, e_plain = np.empty(runs), np.empty(runs)
    for j in range(runs):
        b = rng.normal(0.0, 0.098, 2)
        bg = rng.normal(0.0, 0.01)
        th, bg_t = 0.15, bg
        z0 = th + (math.cos(th) * b[0] - math.sin(th) * b[1]) / G + rng.normal(0, math.sqrt(R))
        fc = ConsiderTiltFilter(SV, 0.0, model)
        fp = TiltKalmanFilter(SV, 0.0)
        P0 = np.diag([R, 0.01**2])
        fc.initialize(z0, 0.0, P0, np.array([math.cos(z0), -math.sin(z0)]) / G)
        fp.initialize(z0, 0.0, P0)
        for _ in range(steps):
            w = rng.normal(0.0, 0.2)
            th += w * dt
            u = w + bg_t + rng.normal(0, SV / math.sqrt(dt))
            fc.predict(u, dt)
            fp.predict(u, dt)
            z = th + (math.cos(th) * b[0] - math.sin(th) * b[1]) / G + rng.normal(0, math.sqrt(R))
            fc.update(z, R, np.array([math.cos(z), -math.sin(z)]) / G)
            fp.update(z, R)
        e_cons[j], e_plain[j] = fc.theta - th, fp.theta - th
    p_cons, p_plain = fc.P[0, 0], fp.P[0, 0]
    lo, hi = chi2.ppf([0.0005, 0.9995], runs) / runs
    assert lo <= np.mean(e_cons**2) / p_cons <= hi
    assert np.mean(e_plain**2) / p_plain > 10 * hi  # the course filter's P lies
