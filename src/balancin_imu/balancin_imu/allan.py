"""Overlapping Allan deviation, noise-term fits, and the model's theoretical ADEV.

Overlapping Allan variance of rate samples y[0..N-1] taken every dt, at
tau = m dt, from the integrated phase x[k] = dt * sum_{j<k} y[j] (x[0] = 0):

    AVAR(tau) = sum_{k=0}^{N-2m} (x[k+2m] - 2 x[k+m] + x[k])^2 / (2 tau^2 (N + 1 - 2m))

(the estimator of ``allantools.oadev``), with one cumsum and one vectorised pass per tau.

Fits (IEEE Std 952 style, on log-log axes):
  * ARW / noise density N: a -1/2 slope line fitted over the white-dominated
    region (points before the minimum whose local slope is -1/2 +- tol),
    read at tau = 1 s.
  * bias instability B = min(ADEV) / 0.664 (flicker-floor convention), the
    minimum being the first one (where the curve first turns up).
  * rate random walk K: a +1/2 slope line fitted after the minimum, read at
    tau = 3 s.

Theory: ``avar_*`` give the AVAR (squared ADEV) of each model term, in continuous
time or the exact sampled form for a given dt; independent terms add (:func:`model_adev`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .error_model import ErrorOptions


def log_spaced_m(n: int, n_per_decade: int = 10, max_fraction: float = 0.25) -> np.ndarray:
    """Averaging factors m (tau = m dt), log-spaced from 1 to ``max_fraction*n``."""
    m_max = max(1, min(int(max_fraction * n), (n - 1) // 2))
    num = int(math.ceil(n_per_decade * math.log10(m_max))) + 1 if m_max > 1 else 1
    return np.unique(np.floor(np.logspace(0, math.log10(m_max), num)).astype(np.int64))


@dataclass(frozen=True)
class AllanCurve:
    """``tau`` [s] (M,), ``adev`` (M,) or (M, k) in the unit of the data,
    ``terms`` (M,) number of overlapping second differences per tau."""

    tau: np.ndarray
    adev: np.ndarray
    terms: np.ndarray


def overlapping_adev(
    y, dt: float, taus=None, *, n_per_decade: int = 10, max_fraction: float = 0.25
) -> AllanCurve:
    """Overlapping Allan deviation of rate data ``y`` (N,) or (N, k) sampled at ``dt``.

    ``taus`` (seconds) are rounded to multiples of dt; by default log-spaced
    (``n_per_decade`` points per decade up to ``max_fraction`` of the record).
    The mean is removed first (ADEV is offset invariant) to keep the phase
    small and the float64 second differences accurate on long records.
    """
    y = np.asarray(y, dtype=float)
    single = y.ndim == 1
    y = y[:, None] if single else y
    n = y.shape[0]
    if n < 3:
        raise ValueError('need at least 3 samples')
    if taus is None:
        m = log_spaced_m(n, n_per_decade, max_fraction)
    else:
        m = np.unique(np.maximum(1, np.rint(np.asarray(taus, dtype=float) / dt)).astype(np.int64))
        m = m[m <= (n - 1) // 2]
    out = np.empty((m.size, y.shape[1]))
    for c in range(y.shape[1]):
        x = dt * np.concatenate([[0.0], np.cumsum(y[:, c] - y[:, c].mean())])
        buf = np.empty(n + 1)
        for i, mi in enumerate(m):
            size = n + 1 - 2 * mi
            d = buf[:size]  # in place: no per-tau allocation
            np.subtract(x[2 * mi :], x[mi : n + 1 - mi], out=d)
            d -= x[mi : n + 1 - mi]
            d += x[:size]
            out[i, c] = math.sqrt(np.dot(d, d) / (2.0 * (mi * dt) ** 2 * size))
    adev = out[:, 0] if single else out
    return AllanCurve(tau=m * dt, adev=adev, terms=n + 1 - 2 * m)


@dataclass(frozen=True)
class AllanFit:
    """Noise coefficients read from one ADEV curve (units of the data)."""

    arw: float  # N: -1/2 line read at tau = 1 s (rate unit * sqrt(s))
    bias_instability: float  # first-minimum ADEV / 0.664 (rate unit)
    tau_min: float  # tau of that minimum [s]
    rrw: float  # K: +1/2 line read at tau = 3 s (rate unit / sqrt(s)); nan: no +1/2 region
    arw_taus: tuple  # (first, last) tau of the -1/2 line fit (nan if none)
    rrw_taus: tuple  # (first, last) tau of the +1/2 line fit (nan if none)
    min_at_end: bool  # the minimum is the last point: B is an upper bound


def _local_slopes(tau, adev):
    lt, la = np.log(tau), np.log(adev)
    return np.gradient(la, lt) if tau.size > 2 else np.full(tau.size, np.nan)


def _line(tau, adev, sel, slope, tau_read):
    """Fixed-slope line through the selected points (weights 1/tau ~ their
    degrees of freedom), evaluated at tau_read."""
    if not np.any(sel):
        return math.nan, (math.nan, math.nan)
    t, a = tau[sel], adev[sel]
    w = 1.0 / t
    c = np.sum(w * (np.log(a) - slope * np.log(t / tau_read))) / np.sum(w)
    return float(math.exp(c)), (float(t[0]), float(t[-1]))


def fit_allan(tau, adev, slope_tol: float = 0.1) -> AllanFit:
    """Fit ARW, bias instability and RRW to one ADEV curve (see module doc)."""
    tau, adev = np.asarray(tau, dtype=float), np.asarray(adev, dtype=float)
    ok = np.isfinite(adev) & (adev > 0)
    tau, adev = tau[ok], adev[ok]
    if tau.size < 2:
        raise ValueError('need at least 2 positive ADEV points to fit')
    slope = _local_slopes(tau, adev)
    # The bias-instability floor is the FIRST minimum (where the falling
    # white/quantisation part turns up), not the global one: a Gauss-Markov
    # bump falls again for tau >> Tc and would push the global minimum to
    # the end of the record.
    rising = np.flatnonzero(slope >= 0.0)
    stop = min(tau.size, int(rising[0]) + 2) if rising.size else tau.size
    imin = int(np.argmin(adev[:stop]))
    idx = np.arange(tau.size)
    white = (idx <= imin) & (np.abs(slope + 0.5) < slope_tol)
    if not white.any() and imin > 0:  # fallback: the point closest to -1/2
        white = idx == int(np.argmin(np.abs(slope[: imin + 1] + 0.5)))
    rrw = (idx >= imin) & (np.abs(slope - 0.5) < slope_tol)
    n, arw_t = _line(tau, adev, white, -0.5, 1.0)
    k, rrw_t = _line(tau, adev, rrw, 0.5, 3.0)
    bias, tau_min = float(adev[imin] / 0.664), float(tau[imin])
    return AllanFit(n, bias, tau_min, k, arw_t, rrw_t, min_at_end=imin == tau.size - 1)


# theory (Allan VARIANCES; add independent terms, then sqrt)
def avar_white(tau, n):
    """White rate noise of density N: ``N^2 / tau``."""
    return n * n / np.asarray(tau, dtype=float)


def avar_rrw(tau, k, dt=None):
    """Rate random walk K: ``K^2 tau/3``; with ``dt`` the exact sampled form
    ``K^2 dt (2 m^2 + 1)/(6 m)``, m = tau/dt."""
    tau = np.asarray(tau, dtype=float)
    if dt is None:
        return k * k * tau / 3.0
    m = tau / dt
    return k * k * dt * (2.0 * m * m + 1.0) / (6.0 * m)


def avar_gauss_markov(tau, sigma, tc, dt=None):
    """First-order Gauss-Markov of stationary std sigma and correlation time tc.

    Continuous: ``sigma^2 (tc/tau)^2 (2u - 3 + 4 e^{-u} - e^{-2u})``, u = tau/tc.
    With ``dt`` (exact for the sampled AR(1) a = e^{-dt/tc}, m = tau/dt):
    ``sigma^2/m^2 [m(1+a)/(1-a) - 2a(1-a^m)/(1-a)^2 - a(1-a^m)^2/(1-a)^2]``.
    ``tc = inf`` is the random walk of intensity sigma: same as :func:`avar_rrw`.
    """
    tau = np.asarray(tau, dtype=float)
    if math.isinf(tc):
        return avar_rrw(tau, sigma, dt)
    s2 = sigma * sigma
    if dt is None:
        u = tau / tc
        return s2 * (2.0 * u - 3.0 + 4.0 * np.exp(-u) - np.exp(-2.0 * u)) / (u * u)
    m = tau / dt
    a = math.exp(-dt / tc)
    oma = -math.expm1(-dt / tc)  # 1 - a, accurate for dt << tc
    omam = -np.expm1(-m * dt / tc)  # 1 - a^m
    var_sum = m * (1.0 + a) / oma - 2.0 * a * omam / oma**2
    cov = a * omam**2 / oma**2
    return s2 * (var_sum - cov) / (m * m)


def avar_rate_quantisation(tau, lsb, dt):
    """Rounding of rate samples to step LSB (noise >> LSB): white of variance
    LSB^2/12 per sample -> ``LSB^2 dt / (12 tau)``."""
    return lsb * lsb * dt / (12.0 * np.asarray(tau, dtype=float))


def avar_angle_quantisation(tau, q):
    """Quantisation of the integrated angle with coefficient Q: ``3 Q^2 / tau^2``."""
    return 3.0 * q * q / np.asarray(tau, dtype=float) ** 2


def model_adev(profile, sensor: str, tau, dt: float, options=None) -> np.ndarray:
    """Theoretical ADEV (M, 3) of ``profile``'s ``sensor`` ('gyro' | 'accel')
    at rest, for the terms enabled in ``options`` (ErrorOptions/dict/None),
    using the exact sampled forms for sample period ``dt``."""
    opt = ErrorOptions.coerce(options)
    e = getattr(profile, sensor)
    tau = np.asarray(tau, dtype=float)
    out = np.zeros((tau.size, 3))
    nd, bi, tc = e.axis('noise_density'), e.axis('bias_instability'), e.axis('corr_time')
    k, rng = e.axis('random_walk'), e.axis('range')
    bits = e.axis('bits')
    for i in range(3):
        v = np.zeros(tau.size)
        if opt.white:
            v += avar_white(tau, nd[i])
        if opt.bias_instability and bi[i] > 0:
            v += avar_gauss_markov(tau, bi[i], tc[i], dt)
        if opt.rate_random_walk and k[i] > 0:
            v += avar_rrw(tau, k[i], dt)
        if opt.quantisation and bits[i] > 0 and math.isfinite(rng[i]):
            v += avar_rate_quantisation(tau, 2.0 * rng[i] / 2.0 ** int(bits[i]), dt)
        out[:, i] = np.sqrt(v)
    return out
