"""Messages lost by a reader, counted from the writer's sequence numbers (pure, no rclpy).

Every DDS writer numbers its samples 1, 2, 3, ... (the RTPS SequenceNumber;
rclpy hands it to a take as ``publication_sequence_number``).  A reader that
takes one writer's samples in order sees consecutive numbers unless a sample
was lost between the writer and the take, whatever the cause: DDS
SAMPLE_LOST (the writer overwrote it before a repair), a best-effort datagram
that never arrived, or a KEEP_LAST reader history that overflowed (evictions
raise no DDS status).  So, per writer, with s_k the number of the k-th sample
taken:

    lost += s_k - s_(k-1) - 1        whenever s_k > s_(k-1)

A number not greater than the previous one is a new writer (a restarted node
numbers from 1 again): ``restarts`` counts those and the count goes on from
it.  Samples before the first one taken (``first - 1``: published before the
reader matched) and after the last one (the tail a stopped reader never took)
cannot be seen this way; the publisher's own count against the reader's
covers those.  One counter per writer: the numbers of several writers on one
topic interleave, so a caller must keep topics with more than one writer out
(rclpy's message info does not name the writer).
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
        return {
            'taken': self.taken,
            'lost': self.lost,
            'first': self.first,
            'last': self.last,
            'restarts': self.restarts,
        }


def count_gaps(seqs) -> SeqGaps:
    """A :class:`SeqGaps` fed with every number of ``seqs`` in order."""
    g = SeqGaps()
    for s in seqs:
        g.update(int(s))
    return g
