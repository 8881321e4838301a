"""Stamps of sample streams: conversions, one input's monitor, sequence gaps (no rclpy).

A stamp is anything with integer ``sec`` and ``nanosec`` fields
(``builtin_interfaces/msg/Time``, rosbags' Time).  Nanoseconds since the epoch of
the time base are the exact representation; seconds as a float are exact to about
0.2 us at 1e9 s, ample for simulation time.

**Time line** (:class:`InputMonitor`, units the caller's: ns integers or s floats).
With t_last the stamp of the last sample taken, max_step the largest step between
two consecutive samples of one line and max_forward >= max_step (default max_step)
the largest step forward still taken as the line's own hole, a new stamp t is:

* ``FIRST``      no sample taken yet;
* ``DUPLICATE``  t == t_last;
* ``STEP``       0 < t - t_last <= max_forward: the next sample of the line;
* ``HELD``       any other t, the first time: a jump backwards or far ahead.  One
  stray stamp (0, 1e5 s, a glitch) must not move the line: the sample is held as a
  possible jump, not taken;
* ``BACK`` / ``GAP`` the sample after a held one, within max_step after it: two
  consecutive samples on the new line confirm the jump, backwards (a looping bag, a
  restarted simulator) or forward (a real gap).

A ``STEP`` clears a held stamp (an isolated outlier).  The caller takes a sample
with :meth:`InputMonitor.accept`, so a sample refused for another reason leaves the
line where it was.

**Missing samples.**  A reader cannot count losses from the writer's sequence
numbers (rclpy's EventsExecutor fails on a callback that asks for message info),
but the sample streams are stamped at a fixed period T = 1/rate.  With t_(k-1), t_k
the stamps of two consecutive samples received,

    missing += round((t_k - t_(k-1)) / T) - 1        whenever that is > 0

whatever removed them (DDS, an overflowing KEEP_LAST history, a node upstream
rejecting its input).  A stamp not after the previous one (a duplicate, a looping
bag) counts nothing and becomes the reference.  A sample received and refused
counts as received when its stamp lies on the line (at most max_step after the
reference), a held one once a jump confirms it, so an isolated stray opens no hole.
Samples before the first or after the last one seen are invisible here; the
publisher's count against the reader's covers those.

**Sequence numbers** (:class:`SeqGaps`).  Every DDS writer numbers its samples 1, 2,
3, ... (rclpy's ``publication_sequence_number``), so per writer, with s_k the k-th
number taken, ``lost += s_k - s_(k-1) - 1`` whenever s_k > s_(k-1); a number not
greater than the previous one is a restarted writer (``restarts``).  One counter per
writer: a topic with several writers interleaves them.
"""

from __future__ import annotations

import math
import time

NS_PER_S = 1_000_000_000
#: the verdicts of a time line; those of a sample not taken or of a confirmed jump are
#: named as the readers count them
FIRST, STEP = 'first', 'step'
DUPLICATE, HELD, BACK, GAP = 'duplicate_stamp', 'stamp_jump', 'time_backwards', 'gap'


def to_ns(stamp) -> int:
    """Integer nanoseconds of a stamp."""
    return stamp.sec * NS_PER_S + stamp.nanosec


def to_seconds(stamp) -> float:
    """Seconds of a stamp as a float."""
    return stamp.sec + 1e-9 * stamp.nanosec


def split_ns(t_ns: int) -> tuple[int, int]:
    """(sec, nanosec) of integer nanoseconds (nanosec in [0, 1e9))."""
    return divmod(int(t_ns), NS_PER_S)


def split_seconds(t: float) -> tuple[int, int]:
    """(sec, nanosec) of t [s], nanosec rounded to the nearest and kept in [0, 1e9)."""
    sec = int(math.floor(t))
    nsec = int(round((t - sec) * 1e9))
    if nsec >= NS_PER_S:
        sec, nsec = sec + 1, nsec - NS_PER_S
    return sec, nsec


def header_seconds(msg) -> float:
    """``msg.header.stamp`` in seconds."""
    return to_seconds(msg.header.stamp)


class InputMonitor:
    """One input stream (module docstring): its time line, the samples missing from its
    stamps, rejects by reason, and the samples received with the wall time of the latest.

    ``rate`` [Hz] with ``unit`` stamp units per second (NS_PER_S for ns stamps) gives
    the period of the missing-sample count (None: not counted); ``clock`` the wall
    seconds of :meth:`receive` and the stale check."""

    def __init__(self, max_step, max_forward=None, rate=None, unit=1.0, reasons=(),
                 clock=time.monotonic):  # fmt: skip
        self.set_window(max_step, max_forward)
        self.unit, self.clock = unit, clock
        self.set_rate(rate)
        self.last = self.held = None  # stamps: the last sample taken, a jump not confirmed
        self.ref = None  # stamp of the latest sample counted as received
        self.missing = 0  # samples missing between received ones
        self.rejected = dict.fromkeys(reasons, 0)
        self.received = 0
        self.last_input = None  # clock() of the latest sample received
        self.stale = False
        self._window = (clock(), 0, 0)  # clock(), received, missing at the window's start

    def set_window(self, max_step, max_forward=None) -> None:
        """The line's largest step and largest hole (0 < max_step <= max_forward)."""
        max_forward = max_step if max_forward is None else max_forward
        if not 0 < max_step <= max_forward:
            raise ValueError(
                f'need 0 < max_step <= max_forward, got {max_step!r} and {max_forward!r}'
            )
        self.max_step, self.max_forward = max_step, max_forward

    def set_rate(self, rate) -> None:
        """Nominal sample rate [Hz] (> 0) of the missing-sample count; None: no count."""
        if rate is not None and not rate > 0.0:
            raise ValueError(f'rate must be > 0 Hz, got {rate!r}')
        self.period = None if rate is None else self.unit / float(rate)

    # -- the time line and the missing samples ----------------------------------
    def check(self, t) -> str:
        """Classify stamp ``t`` (FIRST, DUPLICATE, STEP, HELD, BACK or GAP)."""
        last = self.last
        if last is None:
            return FIRST
        dt = t - last
        if dt == 0:
            return DUPLICATE
        if 0 < dt <= self.max_forward:
            self.held = None  # back on the line: a held stamp was an outlier
            return STEP
        held, self.held = self.held, t
        if held is None or not 0 < t - held <= self.max_step:
            return HELD
        self.held = None  # confirmed by two consecutive samples: the held one came
        if self.period is not None:
            self._count(held)
        return BACK if dt < 0 else GAP

    def accept(self, t) -> None:
        """The caller took the sample stamped ``t``: the line moves there."""
        self.last = t
        if self.period is not None:  # (the common offline case: no count, no call)
            self._count(t)

    def refuse(self, t) -> None:
        """A sample stamped ``t`` came and was not taken: received, not missing, when it
        lies on the line (a held stamp counts once a jump confirms it)."""
        ref = self.ref
        on_line = math.isfinite(t) if ref is None else 0 < t - ref <= self.max_step
        if on_line and t != self.held and self.period is not None:
            self._count(t)

    def reject(self, reason: str, t=None) -> None:
        """Count a sample refused for ``reason``; ``t``: its stamp (:meth:`refuse`)."""
        self.rejected[reason] += 1
        if t is not None:
            self.refuse(t)

    def reset(self) -> None:
        """Forget the time line (a new stream); the counts and their reference stay."""
        self.last = self.held = None

    def _count(self, t) -> None:
        """A sample stamped ``t`` was received: count the ones missing before it."""
        ref, self.ref = self.ref, t
        if ref is not None and t > ref:
            self.missing += max(round((t - ref) / self.period) - 1, 0)

    # -- the wall side: received, rate, staleness -------------------------------
    def receive(self) -> None:
        """One sample came (taken or not), now."""
        self.received += 1
        self.last_input = self.clock()

    def age(self) -> float:
        """Wall seconds since the latest sample (inf before the first)."""
        return math.inf if self.last_input is None else self.clock() - self.last_input

    def update_stale(self, after: float) -> bool:
        """``stale``: more than ``after`` wall seconds without a sample, never before
        the first; True when that changed."""
        stale = self.last_input is not None and self.age() > after
        changed, self.stale = stale != self.stale, stale
        return changed

    def close_window(self) -> tuple[float, int]:
        """(rate received [Hz], samples missing) since the previous call (or the start)."""
        t0, n0, m0 = self._window
        now = self.clock()
        self._window = (now, self.received, self.missing)
        return (self.received - n0) / max(now - t0, 1e-9), self.missing - m0


class SeqGaps:
    """Loss count of one writer's stream from its sequence numbers (module docstring)."""

    __slots__ = ('first', 'last', 'taken', 'lost', 'restarts')

    def __init__(self):
        self.first = None  # number of the first sample taken (1 = nothing missed before)
        self.last = None  # number of the latest sample taken
        self.taken = 0
        self.lost = 0  # samples missing between taken ones
        self.restarts = 0

    def update(self, seq: int) -> int:
        """Account for one taken sample numbered ``seq``; return how many it shows lost."""
        self.taken += 1
        last = self.last
        self.last = seq
        if last is None:
            self.first = seq
            return 0
        if seq <= last:  # a new writer numbering from the start
            self.restarts += 1
            return 0
        gap = seq - last - 1
        self.lost += gap
        return gap
