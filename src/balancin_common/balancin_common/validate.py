"""One range check for every number a balancin core or node validates.

A :class:`Range` is an interval with open or closed, finite or infinite ends.
``Range(0, None, low_open=True).text()`` is ``(0, inf)``; :meth:`Range.check`
returns the value as a float or raises ``ValueError`` naming the quantity and
the interval.  Non-finite values are refused unless an infinite end admits
them explicitly (``allow_inf``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class Range:
    """The interval [low, high] (None = unbounded); ``*_open`` makes an end strict."""

    low: float | None = None
    high: float | None = None
    low_open: bool = False
    high_open: bool = False
    allow_inf: bool = False

    def text(self) -> str:
        """The interval in words, e.g. ``[0, 10]`` or ``(0, inf)``."""
        lo = '-inf' if self.low is None else f'{self.low:g}'
        hi = 'inf' if self.high is None else f'{self.high:g}'
        left = '(' if self.low_open or self.low is None else '['
        right = ')' if self.high_open or self.high is None else ']'
        return f'{left}{lo}, {hi}{right}'

    def contains(self, v: float) -> bool:
        """True when the real number ``v`` lies in the interval."""
        if math.isnan(v) or (math.isinf(v) and not self.allow_inf):
            return False
        if self.low is not None and (v < self.low or (self.low_open and v == self.low)):
            return False
        if self.high is not None and (v > self.high or (self.high_open and v == self.high)):
            return False
        return True

    def check(self, name: str, value, unit: str = '') -> float:
        """``float(value)`` if it lies in the interval, else ValueError naming ``name``."""
        try:
            if isinstance(value, (bool, str, bytes)):
                raise TypeError
            v = float(value)
        except (TypeError, ValueError):
            v = math.nan
        if not self.contains(v):
            unit = f' {unit}' if unit else ''
            raise ValueError(f'{name} must be in {self.text()}{unit}, got {value!r}')
        return v


def check_range(
    name: str,
    value,
    low: float | None = None,
    high: float | None = None,
    low_open: bool = False,
    high_open: bool = False,
) -> float:
    """Shorthand for ``Range(low, high, low_open, high_open).check(name, value)``.

    Infinite bounds mean unbounded (``high=math.inf`` is ``high=None``).
    """
    low = None if low is not None and low == -math.inf else low
    high = None if high is not None and high == math.inf else high
    return Range(low, high, low_open, high_open).check(name, value)
