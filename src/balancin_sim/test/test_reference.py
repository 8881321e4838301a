"""Reference profiles at hand-computed instants, and factory errors."""

import math

import numpy as np
import pytest

from balancin_sim.reference import (
    chirp,
    default_reference,
    hold,
    make_reference,
    sequence,
    sine,
    square,
    step,
)

D10 = math.radians(10.0)


def test_hold():
    """A hold is the same value at every time, scalar or array."""
    r = hold(0.3)
    assert r(0.0) == 0.3 and r(123.4) == 0.3
    assert np.array_equal(r(np.array([0.0, 1.0])), [0.3, 0.3])


def test_step_switches_at_t0_inclusive():
    """before for t < t0, after from t0 on."""
    r = step(t0=2.0, before=-0.1, after=0.2)
    assert r(1.999) == -0.1
    assert r(2.0) == 0.2
    assert r(10.0) == 0.2


def test_square_values():
    """+A on [0, P/2), -A on [P/2, P), plus offset; periodic."""
    r = square(amplitude=0.2, period=4.0, offset=0.05)
    assert r(0.0) == pytest.approx(0.25)
    assert r(1.999) == pytest.approx(0.25)
    assert r(2.0) == pytest.approx(-0.15)
    assert r(3.999) == pytest.approx(-0.15)
    assert r(4.0) == pytest.approx(0.25)
    assert r(6.5) == pytest.approx(-0.15)


def test_default_reference_is_10deg_square_8s():
    """Demo default: +10 deg for 0..4 s, -10 deg for 4..8 s."""
    r = default_reference()
    assert r(1.0) == pytest.approx(D10)
    assert r(5.0) == pytest.approx(-D10)
    assert r(9.0) == pytest.approx(D10)


def test_sine_values():
    """A sin(2 pi f t) + offset at quarter periods (f = 0.5 Hz)."""
    r = sine(amplitude=0.1, frequency=0.5, offset=0.02)
    assert r(0.0) == pytest.approx(0.02)
    assert r(0.5) == pytest.approx(0.12)
    assert r(1.0) == pytest.approx(0.02, abs=1e-15)
    assert r(1.5) == pytest.approx(-0.08)


def test_chirp_phase_and_after_modes():
    """Phase 2 pi (f0 t + (f1 - f0) t^2 / (2 D)); repeat and hold.

    f0 = 0, f1 = 1 Hz, D = 2 s: phase(t) = pi t^2 / 2, so
    t = 1 -> pi/2 (sin = 1); t = sqrt(3) -> 3 pi/2 (sin = -1);
    t = 2 -> 2 pi (sin = 0).
    """
    r = chirp(amplitude=0.1, f0=0.0, f1=1.0, duration=2.0)
    assert r(0.0) == pytest.approx(0.0)
    assert r(1.0) == pytest.approx(0.1)
    assert r(math.sqrt(3.0)) == pytest.approx(-0.1)
    assert r(2.0) == pytest.approx(0.0, abs=1e-15)
    assert r(3.0) == pytest.approx(r(1.0))  # repeats with period D
    assert r(-1.0) == 0.0
    # f1 = 0.5 Hz, D = 1 s: end phase 2 pi (0.5 / 2) = pi/2, value 0.1.
    held = chirp(amplitude=0.1, f0=0.0, f1=0.5, duration=1.0, after='hold')
    assert held(1.0) == pytest.approx(0.1)
    assert held(5.0) == held(1.0)


def test_sequence_values():
    """Piecewise constant, first value before the first time."""
    r = sequence(times=[1.0, 2.0, 4.0], values=[0.1, -0.2, 0.3])
    assert r(0.0) == 0.1
    assert r(1.0) == 0.1
    assert r(1.999) == 0.1
    assert r(2.0) == -0.2
    assert r(4.0) == 0.3
    assert r(100.0) == 0.3
    assert np.array_equal(r(np.array([0.5, 2.5, 5.0])), [0.1, -0.2, 0.3])


def test_factory_builds_each_profile():
    """make_reference(name, **params) matches the direct constructors."""
    assert make_reference('square', period=2.0)(1.5) == pytest.approx(-D10)
    assert make_reference('hold', value=0.4)(3.0) == 0.4
    assert make_reference('step', t0=0.5, after=0.2)(0.6) == 0.2
    assert make_reference('sine', amplitude=1.0, frequency=0.25)(1.0) == pytest.approx(1.0)
    assert make_reference('chirp', after='hold')(100.0) == make_reference('chirp', after='hold')(
        20.0
    )
    assert make_reference('sequence', times=[0, 1], values=[1, 2])(1.5) == 2


def test_factory_rejects_unknown_name():
    """The message lists the valid names."""
    with pytest.raises(
        ValueError, match="unknown reference profile 'x'; valid: chirp, hold, sequence"
    ):
        make_reference('x')


@pytest.mark.parametrize(
    'name, params, bad',
    [
        ('square', dict(period=-1.0), 'period'),
        ('square', dict(period=0.0), 'period'),
        ('sine', dict(frequency=-0.1), 'frequency'),
        ('chirp', dict(duration=0.0), 'duration'),
        ('chirp', dict(f1=-1.0), 'f1'),
        ('chirp', dict(after='loop'), 'after'),
        ('step', dict(t0=float('nan')), 't0'),
        ('sequence', dict(times=[0, 2, 1], values=[0, 0, 0]), 'times'),
        ('sequence', dict(times=[0, 1], values=[0]), 'values'),
        ('sine', dict(phase=1.0), 'phase'),
    ],
)
def test_factory_rejects_bad_params(name, params, bad):
    """Out-of-range or unknown parameters raise ValueError naming them."""
    with pytest.raises(ValueError, match=bad):
        make_reference(name, **params)


def test_range_is_in_message():
    """The message states the valid range."""
    with pytest.raises(ValueError, match=r'period must be in \(0, inf\)'):
        square(period=-2.0)
