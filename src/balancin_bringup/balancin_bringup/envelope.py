"""The points of a plotted series that a screen can show (numpy only).

A line of N points drawn across C pixel columns shows in each column the span from
its lowest to its highest point there, joined to the next column.  Keeping in each
column its first, last, lowest and highest point (in their order) draws the same
spans and the same joins, with at most 4 C points: :func:`line`.  Dots are not
joined, so :func:`dots` keeps one point per pixel cell (column, row) instead.
Columns are counted over ``lim`` (the axis' view, default the data's range), and
points outside it each get a column of their own side: a view zoomed on an event
keeps its full resolution.  A series of fewer than 2 C points, one whose x goes
back, and every non-finite point and its neighbours (where the line breaks) are
kept as they are.
"""

from __future__ import annotations

import numpy as np


def _bins(v: np.ndarray, n: int, lim=None) -> np.ndarray:
    """Bin of each finite ``v`` among ``n`` equal bins over ``lim`` (default the range
    of ``v``); -1 and ``n`` below and above it."""
    lo, hi = lim if lim is not None else (np.min(v), np.max(v))
    if not hi > lo:
        return np.zeros(len(v), np.int64)
    b = np.floor((v - lo) * (n / (hi - lo))).astype(np.int64)
    b[v == hi] = n - 1  # the top edge belongs to the last bin
    return np.clip(b, -1, n)


def _finite(x, y):
    """(x, y as float arrays, indices of their finite points, indices kept anyway: the
    non-finite points and their neighbours)."""
    x, y = np.asarray(x, float), np.asarray(y, float)
    ok = np.isfinite(x) & np.isfinite(y)
    bad = np.flatnonzero(~ok)
    near = np.unique(np.clip(np.concatenate([bad - 1, bad, bad + 1]), 0, max(len(x) - 1, 0)))
    return x, y, np.flatnonzero(ok), near


def line(x, y, columns: int, lim=None) -> np.ndarray:
    """Sorted indices of the points of line (x, y) to draw into ``columns`` pixel
    columns (module docstring)."""
    x, y, ok, near = _finite(x, y)
    if len(x) < 2 * columns or np.any(np.diff(x[ok]) < 0):
        return np.arange(len(x))
    col = _bins(x[ok], columns, lim)
    order = np.lexsort((y[ok], col))  # by column (contiguous: x increases), then y
    first = np.flatnonzero(np.diff(col, prepend=col[0] - 1))
    last = np.append(first[1:] - 1, len(col) - 1)
    keep = np.concatenate([first, last, order[first], order[last]])
    return np.union1d(ok[keep], near)


def dots(x, y, columns: int, rows: int, xlim=None, ylim=None) -> np.ndarray:
    """Sorted indices of the points of a dot series to draw into a ``columns`` x
    ``rows`` pixel grid: the first point of each cell."""
    x, y, ok, near = _finite(x, y)
    if len(x) < 2 * columns:
        return np.arange(len(x))
    cell = (_bins(x[ok], columns, xlim) + 1) * (rows + 2) + _bins(y[ok], rows, ylim) + 1
    return np.union1d(ok[np.unique(cell, return_index=True)[1]], near)
