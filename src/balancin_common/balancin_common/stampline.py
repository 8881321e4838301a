"""The time line of a stamped sample stream, and its stamp-jump rule (pure, no rclpy).

With t_last the stamp of the last sample a reader accepted, max_step the
largest step between two consecutive samples of one time line, and
max_forward >= max_step (default max_step) the largest step forward still
taken as the line's own hole, a new stamp t is:

* ``FIRST``      no sample accepted yet;
* ``DUPLICATE``  t == t_last;
* ``STEP``       0 < t - t_last <= max_forward: the next sample of the line;
* ``HELD``       any other t, the first time: a jump backwards or far ahead.
  One stray stamp (0, 1e5 s, a glitch) must not move the line, so the
  sample is held as a possible jump, not accepted;
* ``BACK`` / ``GAP`` the sample after a held one, within max_step after it:
  two consecutive samples on the new line confirm the jump, backwards (a
  looping bag, a restarted simulator) or forward (a real gap);
  ``released`` is then the held stamp (a sample of the new line that was
  received and not taken).

A ``STEP`` clears a held stamp: it was an isolated outlier.  The caller
accepts what it takes with :meth:`StampLine.accept` (the line then moves to
t), so a sample refused for another reason leaves the line where it was.
Units are the caller's: ns integers or s floats, max_step in the same unit.
Used by the filters' estimator (balancin_kf/estimator.py) and the IMU node.
"""

from __future__ import annotations

FIRST, DUPLICATE, STEP, HELD, BACK, GAP = 'first', 'duplicate', 'step', 'held', 'back', 'gap'


class StampLine:
    """One stream's time line (module docstring)."""

    __slots__ = ('max_step', 'max_forward', 'last', 'held', 'released')

    def __init__(self, max_step, max_forward=None):
        max_forward = max_step if max_forward is None else max_forward
        if not 0 < max_step <= max_forward:
            raise ValueError(
                f'need 0 < max_step <= max_forward, got {max_step!r} and {max_forward!r}'
            )
        self.max_step, self.max_forward = max_step, max_forward
        self.last = None  # stamp of the last accepted sample
        self.held = None  # stamp of a jump not yet confirmed
        self.released = None  # after BACK/GAP: the held stamp the jump confirmed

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
        self.held, self.released = None, held  # confirmed by two consecutive samples
        return BACK if dt < 0 else GAP

    def accept(self, t) -> None:
        """The caller took the sample stamped ``t``: the line moves there."""
        self.last = t

    def reset(self) -> None:
        """Forget the line (a new stream)."""
        self.last = self.held = self.released = None
