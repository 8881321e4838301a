"""One input's monitor (time line, missing samples, rejects, rate, staleness) and the
sequence-number loss count, from balancin_common/stamps.py, without ROS."""

import math

import numpy as np
import pytest

from balancin_common.stamps import (
    BACK,
    DUPLICATE,
    FIRST,
    GAP,
    HELD,
    STEP,
    InputMonitor,
    SeqGaps,
)

RATE = 1000.0
PERIOD_NS = 1_000_000
NS = 1_000_000_000


def feed(line, stamps):
    """Classify each stamp; accept it when the rule takes it (what a node does)."""
    out = []
    for t in stamps:
        v = line.check(t)
        out.append(v)
        if v in (FIRST, STEP, BACK, GAP):
            line.accept(t)
    return out


# ------------------------------------------------------------------ the time line
def test_a_steady_stream_is_steps():
    assert feed(InputMonitor(3), [1, 2, 3, 4]) == [FIRST, STEP, STEP, STEP]


def test_duplicates_are_refused_and_the_line_stays():
    line = InputMonitor(3)
    assert feed(line, [1, 2, 2, 3]) == [FIRST, STEP, DUPLICATE, STEP] and line.last == 3


@pytest.mark.parametrize('stray', [0, -50, 10**6, 100])
def test_an_isolated_stray_is_held_and_forgotten(stray):
    line = InputMonitor(3)
    assert feed(line, [10, 11, stray, 12, 13]) == [FIRST, STEP, HELD, STEP, STEP]
    assert line.last == 13 and line.held is None


def test_a_jump_back_is_confirmed_by_the_next_sample():
    line = InputMonitor(3)
    assert feed(line, [10, 11, 1, 2, 3]) == [FIRST, STEP, HELD, BACK, STEP]
    assert line.last == 3


def test_a_jump_ahead_beyond_max_forward_is_confirmed_too():
    line = InputMonitor(3, max_forward=10)
    assert feed(line, [1, 9, 30, 31]) == [FIRST, STEP, HELD, GAP]  # 8 ahead: a hole
    assert line.last == 31


def test_two_strays_in_a_row_far_apart_confirm_nothing():
    line = InputMonitor(3)
    assert feed(line, [10, 11, 100, 500, 12]) == [FIRST, STEP, HELD, HELD, STEP]


def test_reset_forgets_the_line_but_not_the_counts():
    line = InputMonitor(3, rate=1.0)
    feed(line, [10, 11, 14, 100])
    line.reset()
    assert line.last is None and line.held is None and line.check(5) == FIRST
    assert line.missing == 2


@pytest.mark.parametrize('bad', [(0, None), (-1, None), (5, 4)])
def test_bad_windows_are_refused(bad):
    with pytest.raises(ValueError, match='max_step'):
        InputMonitor(*bad)


# ------------------------------------------------------------------ missing samples
def _stamps(n, jitter_ns=0, seed=3):
    rng = np.random.default_rng(seed)
    t = np.arange(1, n + 1, dtype=np.int64) * PERIOD_NS + 5 * NS
    if jitter_ns:
        t += rng.integers(-jitter_ns, jitter_ns + 1, n)
    return t


def _count(stamps, rate=RATE):
    """A monitor (ns stamps) that took every stamp on its line."""
    m = InputMonitor(NS // 4, 10 * NS, rate, NS)
    feed(m, [int(t) for t in stamps])
    return m


def test_a_complete_stream_misses_nothing_even_with_stamp_jitter():
    # 0.4 T of jitter: every interval rounds to one period
    m = _count(_stamps(5000, jitter_ns=200_000))
    assert m.missing == 0


def test_every_removed_sample_is_counted_once_wherever_it_was():
    rng = np.random.default_rng(11)
    t = _stamps(20000, jitter_ns=100_000)
    keep = rng.random(t.size) > 0.3
    keep[[0, -1]] = True  # the ends are seen: all the holes between them are countable
    keep[100:4800] = False  # one 4.7 s hole, as a stalled reader leaves it
    m = _count(t[keep])
    assert m.missing == int(np.count_nonzero(~keep))


def test_each_accept_adds_the_samples_it_shows_missing():
    m = InputMonitor(100, rate=100.0, unit=1000.0)  # ms stamps, 10 ms period
    seen = []
    for k in (1, 2, 5, 6, 16):
        before = m.missing
        m.check(10 * k)
        m.accept(10 * k)
        seen.append(m.missing - before)
    assert seen == [0, 0, 2, 0, 9] and m.missing == 11


def test_time_going_back_or_a_duplicate_is_not_a_loss_and_counting_goes_on():
    m = _count(k * PERIOD_NS for k in (10, 11, 12, 12, 3, 4, 6))  # a duplicate, then 3 back
    assert m.missing == 1  # only the 5 of the new time line


def test_a_rate_change_applies_to_the_intervals_after_it():
    m = InputMonitor(NS, rate=RATE, unit=NS)
    m.accept(0)
    m.accept(3 * PERIOD_NS)  # 2 missing at 1 kHz
    m.set_rate(RATE / 10)
    m.accept(3 * PERIOD_NS + 30 * PERIOD_NS)  # 10 ms period: 3 periods, 2 missing
    assert m.missing == 4


@pytest.mark.parametrize('rate', [0.0, -1.0, float('nan')])
def test_a_rate_that_is_not_positive_is_refused_by_name(rate):
    with pytest.raises(ValueError, match='rate must be > 0 Hz'):
        InputMonitor(1, rate=rate)


def test_without_a_rate_nothing_is_counted_missing():
    m = InputMonitor(100)
    feed(m, [1, 50, 99])
    assert (m.missing, m.ref) == (0, None)


def test_a_confirmed_jump_counts_the_held_sample_as_received():
    """1, 2, then a forward jump held at 30 and confirmed at 31: the samples between 2
    and 30 are missing (27), the held one is not (without it the count would be 28)."""
    m = InputMonitor(3, max_forward=10, rate=1.0)
    assert feed(m, [1, 2, 30, 31]) == [FIRST, STEP, HELD, GAP] and m.missing == 27


def test_a_refused_sample_on_the_line_is_received_a_stray_one_opens_no_hole():
    m = InputMonitor(3, rate=1.0, reasons=('nonfinite',))
    feed(m, [1, 2])
    m.reject('nonfinite', 3)  # on the line: received, so 3 is not missing
    feed(m, [4])
    m.reject('nonfinite', 500)  # far off the line: ignored, opens no hole
    m.reject('nonfinite', math.nan)
    feed(m, [5, 7])
    assert m.missing == 1 and m.rejected == {'nonfinite': 3}  # only 6
    assert InputMonitor(3, rate=1.0).ref is None
    first = InputMonitor(3, rate=1.0)
    first.refuse(math.nan)  # a NaN stamp never becomes the reference
    assert first.ref is None


# ------------------------------------------------------------------ the wall side
class FakeClock:
    def __init__(self):
        self.t = 100.0

    def __call__(self):
        return self.t


def test_receive_age_stale_and_window_rate():
    clock = FakeClock()
    m = InputMonitor(10, rate=10.0, unit=10.0, clock=clock)  # stamps in 0.1 s
    assert m.age() == math.inf and not m.update_stale(0.5) and not m.stale  # none yet
    for k in range(20):
        clock.t += 0.1
        m.receive()
        feed(m, [k if k < 10 else k + 5])  # 5 stamps missing after the tenth
    assert m.received == 20 and m.age() == 0.0
    rate, missing = m.close_window()
    assert rate == pytest.approx(20 / 2.0) and missing == 5  # 20 in 2 s; stamps 10..14
    clock.t += 0.6
    assert m.update_stale(0.5) and m.stale and m.age() == pytest.approx(0.6)
    assert not m.update_stale(0.5)  # no change
    m.receive()
    assert m.update_stale(0.5) and not m.stale
    clock.t += 1.0
    assert m.close_window() == (pytest.approx(1 / 1.6), 0)


# ------------------------------------------------------------------ sequence numbers
def count_gaps(seqs) -> SeqGaps:
    """A SeqGaps fed with every number of ``seqs`` in order (what the recorder does)."""
    g = SeqGaps()
    for s in seqs:
        g.update(int(s))
    return g


def test_consecutive_numbers_lose_nothing():
    g = count_gaps(range(1, 1001))
    assert (g.taken, g.lost, g.first, g.last, g.restarts) == (1000, 0, 1, 1000, 0)


def test_every_removed_number_is_counted_once_wherever_it_was():
    # remove a random subset (single holes, runs, the second sample) from 1..5000
    rng = np.random.default_rng(7)
    seqs = np.arange(1, 5001)
    keep = rng.random(seqs.size) > 0.2
    keep[[0, -1]] = True  # the ends are seen: gaps between them are all countable
    keep[1:40] = False  # one long run as a history overflow leaves it
    g = count_gaps(seqs[keep])
    assert g.lost == int(np.count_nonzero(~keep))
    assert g.taken == int(np.count_nonzero(keep))


def test_update_returns_the_new_losses():
    g = SeqGaps()
    assert [g.update(s) for s in (3, 4, 7, 8, 20)] == [0, 0, 2, 0, 11]
    assert g.lost == 13 and g.first == 3  # 1, 2 came before the reader: not a gap


def test_a_restarted_writer_is_not_a_loss_and_counting_goes_on():
    g = count_gaps([1, 2, 3, 4, 1, 2, 4, 5])
    assert g.restarts == 1
    assert g.lost == 1  # only the 3 of the second writer
    assert (g.taken, g.lost, g.first, g.last, g.restarts) == (8, 1, 1, 5, 1)


def test_a_repeated_number_is_a_restart_not_a_negative_loss():
    g = count_gaps([5, 5])
    assert (g.lost, g.restarts) == (0, 1)
