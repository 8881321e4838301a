"""The stamp-jump rule of a stream's time line (stampline.py), without ROS."""

import pytest

from balancin_common.stampline import BACK, DUPLICATE, FIRST, GAP, HELD, STEP, StampLine


def feed(line, stamps):
    """Classify each stamp; accept it when the rule takes it (what a node does)."""
    out = []
    for t in stamps:
        v = line.check(t)
        out.append(v)
        if v in (FIRST, STEP, BACK, GAP):
            line.accept(t)
    return out


def test_a_steady_stream_is_steps():
    assert feed(StampLine(3), [1, 2, 3, 4]) == [FIRST, STEP, STEP, STEP]


def test_duplicates_are_refused_and_the_line_stays():
    line = StampLine(3)
    assert feed(line, [1, 2, 2, 3]) == [FIRST, STEP, DUPLICATE, STEP] and line.last == 3


@pytest.mark.parametrize('stray', [0, -50, 10**6, 100])
def test_an_isolated_stray_is_held_and_forgotten(stray):
    line = StampLine(3)
    assert feed(line, [10, 11, stray, 12, 13]) == [FIRST, STEP, HELD, STEP, STEP]
    assert line.last == 13 and line.held is None


def test_a_jump_back_is_confirmed_by_the_next_sample():
    line = StampLine(3)
    assert feed(line, [10, 11, 1, 2, 3]) == [FIRST, STEP, HELD, BACK, STEP]
    assert line.last == 3


def test_the_confirmation_releases_the_held_stamp():
    line = StampLine(3)
    feed(line, [10, 11, 1])
    assert line.check(2) == BACK and line.released == 1


def test_a_jump_ahead_beyond_max_forward_is_confirmed_too():
    line = StampLine(3, max_forward=10)
    assert feed(line, [1, 9, 30, 31]) == [FIRST, STEP, HELD, GAP]  # 8 ahead: a hole
    assert line.last == 31


def test_two_strays_in_a_row_far_apart_confirm_nothing():
    line = StampLine(3)
    assert feed(line, [10, 11, 100, 500, 12]) == [FIRST, STEP, HELD, HELD, STEP]


def test_reset_forgets_the_line():
    line = StampLine(3)
    feed(line, [10, 11, 100])
    line.reset()
    assert line.last is None and line.held is None and line.check(5) == FIRST


@pytest.mark.parametrize('bad', [(0, None), (-1, None), (5, 4)])
def test_bad_windows_are_refused(bad):
    with pytest.raises(ValueError, match='max_step'):
        StampLine(*bad)
