"""envelope: the decimated series keep every pixel column's extremes (lines) and every
occupied pixel cell (dots); and a figure drawn from them looks like the full one."""

from __future__ import annotations

import io

import numpy as np
import pytest

from balancin_bringup import envelope

COLUMNS = 800


def _series(n: int, seed: int = 0):
    """A random walk with noise, spikes and a few NaNs, on increasing times."""
    rng = np.random.default_rng(seed)
    t = np.cumsum(rng.uniform(0.5, 1.5, n))
    y = np.cumsum(rng.normal(size=n)) + rng.normal(scale=5.0, size=n)
    y[rng.integers(0, n, 20)] *= 30.0
    y[rng.integers(0, n, 5)] = np.nan
    return t, y


def _per_column(t, y, columns, lo, hi):
    """{column: (first index, last index, min, max)} over the finite points."""
    col = np.clip(np.floor((t - lo) * (columns / (hi - lo))).astype(int), 0, columns - 1)
    out = {}
    for c in np.unique(col[np.isfinite(y)]):
        idx = np.flatnonzero((col == c) & np.isfinite(y))
        out[c] = (t[idx[0]], t[idx[-1]], np.min(y[idx]), np.max(y[idx]))
    return out


@pytest.mark.parametrize('n', [20_000, 200_000])
def test_line_keeps_each_columns_first_last_min_and_max(n):
    t, y = _series(n)
    keep = envelope.line(t, y, COLUMNS)
    assert np.all(np.diff(keep) > 0)
    assert len(keep) <= 4 * (COLUMNS + 2) + 3 * 5
    full = _per_column(t, y, COLUMNS, t.min(), t.max())
    kept = _per_column(t[keep], y[keep], COLUMNS, t.min(), t.max())
    assert kept == full
    bad = np.flatnonzero(~np.isfinite(y))
    assert set(bad) | set(bad - 1) | set(bad + 1) <= set(keep)  # the line breaks alike


def test_view_limits_and_short_or_unsorted_series():
    t, y = _series(50_000, seed=1)
    lim = (t[20_000], t[22_000])  # a view zoomed on 2000 points: its own 800 columns
    keep = envelope.line(t, y, COLUMNS, lim)
    inside = keep[(t[keep] >= lim[0]) & (t[keep] <= lim[1])]
    window = np.arange(20_000, 22_001)
    assert _per_column(t[inside], y[inside], COLUMNS, *lim) == _per_column(
        t[window], y[window], COLUMNS, *lim
    )
    unzoomed = envelope.line(t, y, COLUMNS)
    assert len(inside) > 1000 > 5 * np.sum((t[unzoomed] >= lim[0]) & (t[unzoomed] <= lim[1]))
    assert len(keep) <= len(inside) + 8 + 15  # outside the view: two columns of its own
    assert list(envelope.line(t[:1500], y[:1500], COLUMNS)) == list(range(1500))
    assert len(envelope.line(t[::-1], y, COLUMNS)) == len(t)  # x going back: all kept


def test_dots_keep_one_point_in_every_occupied_cell():
    t, y = _series(100_000, seed=2)
    rows = 300
    keep = envelope.dots(t, y, COLUMNS, rows)
    ok = np.isfinite(y)
    lo, hi = np.nanmin(y), np.nanmax(y)

    def cells(i):
        c = np.clip(np.floor((t[i] - t.min()) * (COLUMNS / np.ptp(t))), 0, COLUMNS - 1)
        r = np.clip(np.floor((y[i] - lo) * (rows / (hi - lo))), 0, rows - 1)
        return set(zip(c.tolist(), r.tolist()))

    finite_kept = keep[ok[keep]]
    assert cells(finite_kept) == cells(np.flatnonzero(ok))
    bad = np.flatnonzero(~ok)
    kept_anyway = len(set(bad - 1) | set(bad + 1))  # where the series breaks
    assert len(cells(finite_kept)) <= len(finite_kept) <= len(cells(finite_kept)) + kept_anyway
    assert len(keep) < len(t) / 2


def test_a_decimated_line_draws_the_pixels_of_the_full_one():
    """Agg renders of a noisy thin line, full and decimated at the report's four bins
    per pixel column: at most 0.5 % of the pixels differ by more than 1/8 of full scale."""
    from matplotlib.figure import Figure
    from PIL import Image

    t, y = _series(30_000, seed=3)
    y = np.nan_to_num(y)
    images = []
    for keep in (np.arange(len(t)), envelope.line(t, y, 4 * 900)):
        fig = Figure(figsize=(10, 4))
        ax = fig.subplots()
        ax.plot(t[keep], y[keep], lw=0.5)
        buf = io.BytesIO()
        fig.savefig(buf, dpi=90, format='png')
        images.append(np.asarray(Image.open(buf).convert('L'), dtype=int))
    diff = np.abs(images[0] - images[1])
    assert np.mean(diff > 32) < 0.005, np.mean(diff > 32)
