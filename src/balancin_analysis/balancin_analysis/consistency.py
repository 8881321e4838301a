"""Consistency statistics of an estimator: chi2 bands for time-averaged NEES/NIS.

A consistent filter's NEES e^T P^-1 e is chi2(n) per sample.  Its mean over
N *independent* samples lies in the 95 % band

    [chi2.ppf(0.025, n N), chi2.ppf(0.975, n N)] / N.

NEES samples of one run are not independent: the error decorrelates only over
the filter's memory.  The band then uses N_eff = N / tau_int, with tau_int the
integrated autocorrelation time of the NEES series [samples]

    tau_int = 1 + 2 sum_{k=1}^{W} rho_k,

rho the autocorrelation, W the smallest window with W >= c tau_int(W)
(Sokal's automatic window, c = 5).  Innovations of a consistent filter are
white, so the NIS band uses the sample count itself.
"""

from __future__ import annotations

import numpy as np

from balancin_kf.diagnostics import chi2_ppf


def chi2_band(dof_total: float, count: float) -> list:
    """95 % band of a mean of ``count`` values whose sum is chi2(dof_total)."""
    return [chi2_ppf(0.025, dof_total) / count, chi2_ppf(0.975, dof_total) / count]


def integrated_autocorr_time(series: np.ndarray, c: float = 5.0) -> float:
    """tau_int [samples] of the rows of ``series`` (M, K), one realisation per
    row (a 1-D array is one row).  rho is the autocorrelation averaged over the
    rows after removing the ensemble mean (so an offset per row counts as
    correlation).  Non-finite values are not allowed."""
    x = np.atleast_2d(np.asarray(series, dtype=float))
    x = x - x.mean()
    M, K = x.shape
    n = 1 << (2 * K - 1).bit_length()
    f = np.fft.rfft(x, n=n, axis=1)
    acov = np.fft.irfft(f * np.conj(f), n=n, axis=1)[:, :K].sum(axis=0)
    acov /= M * np.arange(K, 0, -1)  # unbiased lag estimate
    if not acov[0] > 0.0:
        return 1.0
    rho = acov / acov[0]
    taus = 1.0 + 2.0 * np.cumsum(rho[1:])  # taus[i]: window W = i + 1
    w = np.flatnonzero(np.arange(1, K) >= c * taus)
    return float(max(1.0, taus[w[0]] if len(w) else taus[-1]))


def nees_band(series: np.ndarray, dof: int) -> dict:
    """Mean NEES of ``series`` (M, K) or (K,) with its 95 % band for N_eff
    samples: {'mean', 'band', 'n_eff', 'tau_int' [samples]}.  Non-finite
    columns are dropped."""
    x = np.atleast_2d(np.asarray(series, dtype=float))
    x = x[:, np.all(np.isfinite(x), axis=0)]
    if x.size == 0:
        return dict(mean=float('nan'), band=[float('nan')] * 2, n_eff=0.0, tau_int=float('nan'))
    tau = integrated_autocorr_time(x)
    n_eff = max(x.size / tau, 1.0)
    return dict(mean=float(x.mean()), band=chi2_band(dof * n_eff, n_eff), n_eff=n_eff, tau_int=tau)
