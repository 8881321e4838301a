"""Missing-sample counting from the stamps of a fixed-rate stream (pure)."""

import numpy as np
import pytest

from balancin_common.stampgap import StampGaps

RATE = 1000.0
PERIOD_NS = 1_000_000


def _stamps(n, jitter_ns=0, seed=3):
    rng = np.random.default_rng(seed)
    t = np.arange(1, n + 1, dtype=np.int64) * PERIOD_NS + 5 * 10**9
    if jitter_ns:
        t += rng.integers(-jitter_ns, jitter_ns + 1, n)
    return t


def _count(stamps):
    g = StampGaps(RATE)
    for t in stamps:
        g.update(int(t))
    return g


def test_a_complete_stream_misses_nothing_even_with_stamp_jitter():
    # 0.4 T of jitter: every interval rounds to one period
    g = _count(_stamps(5000, jitter_ns=200_000))
    assert (g.missing, g.gaps) == (0, 0)


def test_every_removed_sample_is_counted_once_wherever_it_was():
    rng = np.random.default_rng(11)
    t = _stamps(20000, jitter_ns=100_000)
    keep = rng.random(t.size) > 0.3
    keep[[0, -1]] = True  # the ends are seen: all the holes between them are countable
    keep[100:4800] = False  # one 4.7 s hole, as a stalled reader leaves it
    g = _count(t[keep])
    assert g.missing == int(np.count_nonzero(~keep))


def test_update_returns_the_new_misses_and_gaps_counts_the_holes():
    g = StampGaps(100.0)
    ms = 10_000_000
    assert [g.update(k * ms) for k in (1, 2, 5, 6, 16)] == [0, 0, 2, 0, 9]
    assert (g.missing, g.gaps) == (11, 2)


def test_time_going_back_or_a_duplicate_is_not_a_loss_and_counting_goes_on():
    g = StampGaps(RATE)
    for k in (10, 11, 12, 12, 3, 4, 6):  # duplicate, then a restart at 3
        g.update(k * PERIOD_NS)
    assert g.missing == 1  # only the 5 of the new time line


def test_a_rate_change_applies_to_the_intervals_after_it():
    g = StampGaps(RATE)
    g.update(0)
    g.update(3 * PERIOD_NS)  # 2 missing at 1 kHz
    g.set_rate(RATE / 10)
    g.update(3 * PERIOD_NS + 30 * PERIOD_NS)  # 10 ms period: 3 periods, 2 missing
    assert g.missing == 4


@pytest.mark.parametrize('rate', [0.0, -1.0, float('nan')])
def test_a_rate_that_is_not_positive_is_refused_by_name(rate):
    with pytest.raises(ValueError, match='rate must be > 0 Hz'):
        StampGaps(rate)
