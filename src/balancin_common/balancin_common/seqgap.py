"""Messages lost by a reader, counted from the writer's sequence numbers (pure, no rclpy).

Every DDS writer numbers its samples 1, 2, 3, ... (rclpy's
``publication_sequence_number``), so per writer, with s_k the k-th number taken:

    lost += s_k - s_(k-1) - 1        whenever s_k > s_(k-1)

whatever the cause (DDS SAMPLE_LOST, a lost best-effort datagram, an overflowing
KEEP_LAST history).  A number not greater than the previous one is a restarted
writer (``restarts``).  Samples before the first taken (``first - 1``) and after
the last are invisible here; the publisher's count against the reader's covers
those.  One counter per writer: a topic with several writers interleaves them.
"""

from __future__ import annotations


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

    def as_dict(self) -> dict:
        return {k: getattr(self, k) for k in ('taken', 'lost', 'first', 'last', 'restarts')}


def count_gaps(seqs) -> SeqGaps:
    """A :class:`SeqGaps` fed with every number of ``seqs`` in order."""
    g = SeqGaps()
    for s in seqs:
        g.update(int(s))
    return g
