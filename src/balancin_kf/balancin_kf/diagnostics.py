"""The filter's figures for /diagnostics, one report window at a time (pure, no rclpy).

Per window (the time between two reports): the mean NIS of the window's updates
against the two-sided (1 - NIS_ALPHA) band of the mean of n chi2(dof) values, the
latest state and its standard deviations, every counter by reason, and the counters
other than ``accepted`` and ``updates`` that grew (inputs rejected or flagged).
The node turns them into KeyValues (docs/kalman-filter.md, "Tilt filter node").
"""

from __future__ import annotations

import math

# scipy.special, not scipy.stats (which takes ~0.9 s to import: start-up and report time)
from scipy.special import gammaincinv

from .estimator import REASONS

#: probability mass outside the NIS acceptance band (two-sided)
NIS_ALPHA = 1e-3
#: the counters reported, in this order: the estimator's and the node's own
COUNTED = REASONS + ('saturated_gyro', 'malformed', 'resets', 'accepted', 'updates')
_GOOD = ('accepted', 'updates')


def chi2_ppf(q: float, dof: float) -> float:
    """The q quantile of chi2(dof): 2 P^-1(dof / 2, q), P the regularised lower gamma."""
    return float(2.0 * gammaincinv(0.5 * dof, q))


def nis_band(n: int, alpha: float = NIS_ALPHA, dof: int = 1) -> tuple[float, float]:
    """Two-sided (1 - alpha) band of the mean of n chi2(dof) NIS values (expected dof)."""
    m = n * dof
    return chi2_ppf(alpha / 2.0, m) / n, chi2_ppf(1.0 - alpha / 2.0, m) / n


class FilterReport:
    """The NIS and counts of the current window, and the latest Result (module docstring)."""

    def __init__(self, dof: int, counts: dict):
        self.dof, self.last = dof, None  # NIS degrees of freedom; latest estimator.Result
        self._open(counts)

    def _open(self, counts: dict) -> None:
        self._counts0, self.nis_sum, self.nis_n = dict(counts), 0.0, 0

    def add(self, r) -> None:
        """One Result of the estimator."""
        self.last = r
        if r.updated:
            self.nis_sum += r.nis
            self.nis_n += 1

    def close(self, counts: dict) -> tuple[list, list]:
        """(problems, figures as (key, text) pairs) of the window since the previous call,
        given every counter now (COUNTED); a new window starts."""
        n, r, nan = self.nis_n, self.last, math.nan
        mean = self.nis_sum / n if n else nan
        lo, hi = nis_band(n, dof=self.dof) if n else (0.0, math.inf)
        inside = not n or lo <= mean <= hi
        problems = [] if inside else [f'mean NIS {mean:.3g} outside [{lo:.3g}, {hi:.3g}]']
        grew = {k: counts[k] - self._counts0.get(k, 0) for k in sorted(counts) if k not in _GOOD}
        if any(grew.values()):
            text = ', '.join(f'{k} {d}' for k, d in grew.items() if d)
            problems.append(f'inputs rejected/flagged: {text}')
        th, b, var_th, var_b = (r.theta, r.bias, r.P[0, 0], r.P[1, 1]) if r else (nan,) * 4
        figures = [
            ('mean_nis', f'{mean:.6g}'),
            ('nis_expected', str(self.dof)),
            ('nis_band', f'{lo:.6g} {hi:.6g}'),
            ('nis_samples', str(n)),
            ('sigma_theta_rad', f'{math.sqrt(max(var_th, 0.0)):.6g}'),
            ('sigma_b_rad_s', f'{math.sqrt(max(var_b, 0.0)):.6g}'),
            ('theta_rad', f'{th:.6g}'),
            ('bias_rad_s', f'{b:.6g}'),
            *((f'count.{k}', str(counts[k])) for k in COUNTED),
        ]
        self._open(counts)
        return problems, figures
