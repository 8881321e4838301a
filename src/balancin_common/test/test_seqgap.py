"""Loss counting from publication sequence numbers (pure)."""

import numpy as np

from balancin_common.seqgap import SeqGaps, count_gaps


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
    assert g.as_dict() == {'taken': 8, 'lost': 1, 'first': 1, 'last': 5, 'restarts': 1}


def test_a_repeated_number_is_a_restart_not_a_negative_loss():
    g = count_gaps([5, 5])
    assert (g.lost, g.restarts) == (0, 1)
