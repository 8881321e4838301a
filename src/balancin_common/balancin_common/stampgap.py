"""Samples missing from a fixed-rate stream, counted from its stamps (pure, no rclpy).

A reader in the graph cannot count losses from the writer's sequence numbers as
the recorder does (rclpy's EventsExecutor fails on a callback that asks for
message info), but the sample streams are stamped on the simulation time base at
a fixed period T = 1/rate.  With t_(k-1), t_k the stamps of two consecutive
samples the reader kept:

    missing += round((t_k - t_(k-1)) / T) - 1        whenever that is > 0

whatever removed them (DDS, an overflowing KEEP_LAST history, a node upstream
rejecting its input).  A stamp not after the previous one (a duplicate, a looping
bag) counts nothing and becomes the reference.  A sample received but rejected
(counted by reason) is fed too when its stamp lies on the time line
(:meth:`StampGaps.on_line`).  Samples before the first or after the last one seen
are invisible here; the publisher's count against the reader's covers those.
"""

from __future__ import annotations

from balancin_common.stamps import NS_PER_S


class StampGaps:
    """Missing-sample count of one fixed-rate stream (module docstring)."""

    __slots__ = ('period_ns', 'last_ns', 'missing', 'gaps')

    def __init__(self, rate: float):
        self.period_ns = 0.0
        self.set_rate(rate)
        self.last_ns = None  # stamp of the latest sample kept [ns]
        self.missing = 0  # samples missing between kept ones
        self.gaps = 0  # intervals with at least one sample missing

    def set_rate(self, rate: float) -> None:
        """Nominal sample rate [Hz] (> 0)."""
        if not rate > 0.0:
            raise ValueError(f'rate must be > 0 Hz, got {rate!r}')
        self.period_ns = NS_PER_S / float(rate)

    def on_line(self, t_ns: int, window_ns: float) -> bool:
        """Whether ``t_ns`` follows the latest stamp by at most ``window_ns`` (or is the first)."""
        return self.last_ns is None or 0 < t_ns - self.last_ns <= window_ns

    def update(self, t_ns: int) -> int:
        """Account for one kept sample stamped ``t_ns`` [ns]; return how many it shows missing."""
        last, self.last_ns = self.last_ns, t_ns
        if last is None or t_ns <= last:
            return 0
        k = round((t_ns - last) / self.period_ns) - 1
        if k <= 0:
            return 0
        self.missing += k
        self.gaps += 1
        return k
