"""Reference angle profiles theta_ref(t) [rad] for the seesaw controller.

Every profile is an immutable callable: ``profile(t)`` takes a time [s]
(float or numpy array) and returns the reference angle [rad] (float or
array of the same shape).  Time 0 is the moment the profile starts.
Angles are radians; use ``math.radians`` for degree figures.

The demo default is ``square(amplitude=radians(10), period=8, offset=0)``:
+10 deg for 0 <= t < 4 s, -10 deg for 4 <= t < 8 s, repeating.
"""

from __future__ import annotations

import inspect
import math
from dataclasses import dataclass, field

import numpy as np

from balancin_common.validate import Range

_FINITE = Range()
_POSITIVE = Range(0.0, None, low_open=True)
_NON_NEGATIVE = Range(0.0, None)


def _finite(name, value):
    """Return ``value`` as float or raise ValueError naming it."""
    return _FINITE.check(name, value)


def _positive(name, value):
    """Return ``value`` as float or raise unless finite and > 0."""
    return _POSITIVE.check(name, value)


def _non_negative(name, value):
    """Return ``value`` as float or raise unless finite and >= 0."""
    return _NON_NEGATIVE.check(name, value)


class _Profile:
    """Base: ``value(t)`` of each profile, applied to each element of an array
    unless the profile's ``value`` is element-wise numpy (``elementwise``)."""

    elementwise = False

    def value(self, t: float) -> float:  # pragma: no cover - abstract
        raise NotImplementedError

    def __call__(self, t):
        if np.ndim(t) == 0:
            return float(self.value(float(t)))
        arr = np.asarray(t, dtype=float)
        if self.elementwise:
            return np.asarray(self.value(arr), dtype=float)
        return np.vectorize(self.value, otypes=[float])(arr)


def evaluate(reference, t: np.ndarray) -> np.ndarray:
    """theta_ref [rad] at an array of times ``t`` [s] of a profile, or of any
    callable theta_ref(t) of a scalar time (called once per element)."""
    if isinstance(reference, _Profile):  # finite by construction
        return reference(t)
    out = np.array([float(reference(x)) for x in t.tolist()], dtype=float)
    if not np.all(np.isfinite(out)):
        raise ValueError(f'reference must be finite, got {out[~np.isfinite(out)][0]!r}')
    return out


@dataclass(frozen=True)
class Hold(_Profile):
    """Constant reference ``value`` [rad]."""

    value_rad: float = 0.0
    elementwise = True

    def __post_init__(self):
        object.__setattr__(self, 'value_rad', _finite('value', self.value_rad))

    def value(self, t):
        return np.full(np.shape(t), self.value_rad)


@dataclass(frozen=True)
class Step(_Profile):
    """``before`` [rad] for t < t0 [s], ``after`` [rad] for t >= t0."""

    t0: float = 1.0
    before: float = 0.0
    after: float = math.radians(10.0)
    elementwise = True

    def __post_init__(self):
        for name in ('t0', 'before', 'after'):
            object.__setattr__(self, name, _finite(name, getattr(self, name)))

    def value(self, t):
        return np.where(t < self.t0, self.before, self.after)


@dataclass(frozen=True)
class Square(_Profile):
    """Square wave: offset + amplitude on [0, P/2), offset - amplitude on
    [P/2, P), repeating with period P [s]; amplitude, offset in rad."""

    amplitude: float = math.radians(10.0)
    period: float = 8.0
    offset: float = 0.0
    elementwise = True

    def __post_init__(self):
        object.__setattr__(self, 'amplitude', _finite('amplitude', self.amplitude))
        object.__setattr__(self, 'period', _positive('period', self.period))
        object.__setattr__(self, 'offset', _finite('offset', self.offset))

    def value(self, t):
        sign = np.where(np.mod(t, self.period) < 0.5 * self.period, 1.0, -1.0)
        return self.offset + sign * self.amplitude


@dataclass(frozen=True)
class Sine(_Profile):
    """offset + amplitude sin(2 pi frequency t); frequency in Hz."""

    amplitude: float = math.radians(10.0)
    frequency: float = 0.2
    offset: float = 0.0

    def __post_init__(self):
        object.__setattr__(self, 'amplitude', _finite('amplitude', self.amplitude))
        object.__setattr__(self, 'frequency', _non_negative('frequency', self.frequency))
        object.__setattr__(self, 'offset', _finite('offset', self.offset))

    def value(self, t):
        return self.offset + self.amplitude * math.sin(2 * math.pi * self.frequency * t)


@dataclass(frozen=True)
class Chirp(_Profile):
    """Linear frequency sweep from f0 to f1 [Hz] over ``duration`` [s].

    For 0 <= tau <= duration the value is
    ``offset + amplitude sin(2 pi (f0 tau + (f1 - f0) tau^2 / (2 duration)))``
    (instantaneous frequency f0 + (f1 - f0) tau / duration).  Afterwards,
    ``after='repeat'`` restarts the sweep with tau = t mod duration (the
    value may jump at the restart unless the end phase is a multiple of
    2 pi), and ``after='hold'`` keeps the final value of the sweep.  For
    t < 0 the value is ``offset``.
    """

    amplitude: float = math.radians(5.0)
    f0: float = 0.1
    f1: float = 2.0
    duration: float = 20.0
    offset: float = 0.0
    after: str = 'repeat'

    def __post_init__(self):
        object.__setattr__(self, 'amplitude', _finite('amplitude', self.amplitude))
        object.__setattr__(self, 'f0', _non_negative('f0', self.f0))
        object.__setattr__(self, 'f1', _non_negative('f1', self.f1))
        object.__setattr__(self, 'duration', _positive('duration', self.duration))
        object.__setattr__(self, 'offset', _finite('offset', self.offset))
        if self.after not in ('repeat', 'hold'):
            raise ValueError(f"after must be in {{'repeat', 'hold'}}, got {self.after!r}")

    def _sweep(self, tau):
        """Sweep value at time tau in [0, duration]."""
        rate = (self.f1 - self.f0) / self.duration
        phase = 2 * math.pi * (self.f0 * tau + 0.5 * rate * tau * tau)
        return self.offset + self.amplitude * math.sin(phase)

    def value(self, t):
        if t < 0:
            return self.offset
        if t <= self.duration:
            return self._sweep(t)
        if self.after == 'hold':
            return self._sweep(self.duration)
        return self._sweep(t % self.duration)


@dataclass(frozen=True)
class Sequence(_Profile):
    """Piecewise-constant setpoints: values[i] [rad] on
    [times[i], times[i+1]) [s]; values[0] before times[0], the last value
    after times[-1].  ``times`` must be strictly increasing."""

    times: tuple = (0.0,)
    values: tuple = (0.0,)
    _t: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        times = tuple(_finite('times', v) for v in np.ravel(self.times))
        values = tuple(_finite('values', v) for v in np.ravel(self.values))
        if not times:
            raise ValueError('times must be a non-empty sequence, got []')
        if len(times) != len(values):
            raise ValueError(
                f'values must have the same length as times ({len(times)}), got {len(values)}'
            )
        if any(b <= a for a, b in zip(times, times[1:])):
            raise ValueError(f'times must be strictly increasing, got {times}')
        object.__setattr__(self, 'times', times)
        object.__setattr__(self, 'values', values)
        object.__setattr__(self, '_t', np.array(times))

    def value(self, t):
        i = int(np.searchsorted(self._t, t, side='right')) - 1
        return self.values[max(i, 0)]


def hold(value: float = 0.0) -> Hold:
    """Constant reference ``value`` [rad]."""
    return Hold(value)


def step(t0: float = 1.0, before: float = 0.0, after: float = math.radians(10.0)) -> Step:
    """Step from ``before`` to ``after`` [rad] at time ``t0`` [s]."""
    return Step(t0, before, after)


def square(
    amplitude: float = math.radians(10.0), period: float = 8.0, offset: float = 0.0
) -> Square:
    """Square wave of ``amplitude`` [rad] and ``period`` [s] (> 0)."""
    return Square(amplitude, period, offset)


def sine(
    amplitude: float = math.radians(10.0), frequency: float = 0.2, offset: float = 0.0
) -> Sine:
    """Sine of ``amplitude`` [rad] and ``frequency`` [Hz] (>= 0)."""
    return Sine(amplitude, frequency, offset)


def chirp(
    amplitude: float = math.radians(5.0),
    f0: float = 0.1,
    f1: float = 2.0,
    duration: float = 20.0,
    offset: float = 0.0,
    after: str = 'repeat',
) -> Chirp:
    """Linear sweep f0 -> f1 [Hz] over ``duration`` [s]; see ``Chirp``."""
    return Chirp(amplitude, f0, f1, duration, offset, after)


def sequence(times=(0.0,), values=(0.0,)) -> Sequence:
    """Piecewise-constant setpoints ``values`` [rad] from ``times`` [s]."""
    return Sequence(tuple(np.ravel(times)), tuple(np.ravel(values)))


PROFILES = {
    'hold': hold,
    'step': step,
    'square': square,
    'sine': sine,
    'chirp': chirp,
    'sequence': sequence,
}


def default_reference() -> Square:
    """Demo profile: square wave +-10 deg, period 8 s, zero offset."""
    return square(math.radians(10.0), 8.0, 0.0)


def make_reference(name: str, **params) -> _Profile:
    """Build the profile ``name`` with keyword ``params``.

    Raises ValueError for an unknown name, an unknown parameter name, or a
    parameter out of its range (the message names the parameter).
    """
    if name not in PROFILES:
        valid = ', '.join(sorted(PROFILES))
        raise ValueError(f'unknown reference profile {name!r}; valid: {valid}')
    factory = PROFILES[name]
    accepted = list(inspect.signature(factory).parameters)
    for key in params:
        if key not in accepted:
            raise ValueError(
                f'unknown parameter {key!r} for reference '
                f"profile '{name}'; valid: {', '.join(accepted)}"
            )
    return factory(**params)
