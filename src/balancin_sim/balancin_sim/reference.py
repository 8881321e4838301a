"""Reference angle profiles theta_ref(t) [rad] for the seesaw controller.

Every profile is an immutable callable: ``profile(t)`` takes a time [s] since the
profile started (float or numpy array) and returns the reference angle [rad] (float
or array of the same shape).  The demo default is ``square(radians(10), 8, 0)``:
+10 deg for 0 <= t < 4 s, -10 deg for 4 <= t < 8 s, repeating.  The lower-case
names (``square`` ...) are the profile classes, the factories of :data:`PROFILES`.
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


class _Profile:
    """Base: ``at(t)`` of each profile, applied to each element of an array unless
    ``at`` is element-wise numpy (``elementwise``); ``_ranges`` (field -> Range) are
    checked at construction."""

    elementwise = False
    _ranges: dict = {}

    def __post_init__(self):
        for name, rng in self._ranges.items():
            object.__setattr__(self, name, rng.check(name, getattr(self, name)))

    def at(self, t: float) -> float:  # pragma: no cover - abstract
        raise NotImplementedError

    def __call__(self, t):
        if np.ndim(t) == 0:
            return float(self.at(float(t)))
        arr = np.asarray(t, dtype=float)
        if self.elementwise:
            return np.asarray(self.at(arr), dtype=float)
        return np.vectorize(self.at, otypes=[float])(arr)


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

    value: float = 0.0
    elementwise = True
    _ranges = {'value': _FINITE}

    def at(self, t):
        return np.full(np.shape(t), self.value)


@dataclass(frozen=True)
class Step(_Profile):
    """``before`` [rad] for t < t0 [s], ``after`` [rad] for t >= t0."""

    t0: float = 1.0
    before: float = 0.0
    after: float = math.radians(10.0)
    elementwise = True
    _ranges = {'t0': _FINITE, 'before': _FINITE, 'after': _FINITE}

    def at(self, t):
        return np.where(t < self.t0, self.before, self.after)


@dataclass(frozen=True)
class Square(_Profile):
    """offset + amplitude on [0, P/2), offset - amplitude on [P/2, P), repeating with
    period P [s] (> 0); amplitude, offset [rad]."""

    amplitude: float = math.radians(10.0)
    period: float = 8.0
    offset: float = 0.0
    elementwise = True
    _ranges = {'amplitude': _FINITE, 'period': _POSITIVE, 'offset': _FINITE}

    def at(self, t):
        sign = np.where(np.mod(t, self.period) < 0.5 * self.period, 1.0, -1.0)
        return self.offset + sign * self.amplitude


@dataclass(frozen=True)
class Sine(_Profile):
    """offset + amplitude sin(2 pi frequency t); frequency [Hz] (>= 0)."""

    amplitude: float = math.radians(10.0)
    frequency: float = 0.2
    offset: float = 0.0
    _ranges = {'amplitude': _FINITE, 'frequency': _NON_NEGATIVE, 'offset': _FINITE}

    def at(self, t):
        return self.offset + self.amplitude * math.sin(2 * math.pi * self.frequency * t)


@dataclass(frozen=True)
class Chirp(_Profile):
    """Linear sweep from f0 to f1 [Hz] over ``duration`` [s]:

    ``offset + amplitude sin(2 pi (f0 tau + (f1 - f0) tau^2 / (2 duration)))`` for
    0 <= tau <= duration.  Afterwards ``after='repeat'`` restarts with tau = t mod
    duration (the value may jump), ``'hold'`` keeps the final value; ``offset`` for t < 0.
    """

    amplitude: float = math.radians(5.0)
    f0: float = 0.1
    f1: float = 2.0
    duration: float = 20.0
    offset: float = 0.0
    after: str = 'repeat'
    _ranges = {
        'amplitude': _FINITE, 'f0': _NON_NEGATIVE, 'f1': _NON_NEGATIVE,
        'duration': _POSITIVE, 'offset': _FINITE,
    }  # fmt: skip

    def __post_init__(self):
        super().__post_init__()
        if self.after not in ('repeat', 'hold'):
            raise ValueError(f"after must be in {{'repeat', 'hold'}}, got {self.after!r}")

    def _sweep(self, tau):
        rate = (self.f1 - self.f0) / self.duration
        phase = 2 * math.pi * (self.f0 * tau + 0.5 * rate * tau * tau)
        return self.offset + self.amplitude * math.sin(phase)

    def at(self, t):
        if t < 0:
            return self.offset
        if t <= self.duration:
            return self._sweep(t)
        return self._sweep(self.duration if self.after == 'hold' else t % self.duration)


@dataclass(frozen=True)
class Sequence(_Profile):
    """Piecewise-constant setpoints: values[i] [rad] on [times[i], times[i+1]) [s];
    values[0] before times[0], the last value after times[-1] (times strictly increasing)."""

    times: tuple = (0.0,)
    values: tuple = (0.0,)
    _t: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        times = tuple(_FINITE.check('times', v) for v in np.ravel(self.times))
        values = tuple(_FINITE.check('values', v) for v in np.ravel(self.values))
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

    def at(self, t):
        i = int(np.searchsorted(self._t, t, side='right')) - 1
        return self.values[max(i, 0)]


hold, step, square, sine, chirp, sequence = Hold, Step, Square, Sine, Chirp, Sequence
PROFILES = {
    'hold': Hold, 'step': Step, 'square': Square, 'sine': Sine, 'chirp': Chirp,
    'sequence': Sequence,
}  # fmt: skip


def default_reference() -> Square:
    """Demo profile: square wave +-10 deg, period 8 s, zero offset."""
    return Square(math.radians(10.0), 8.0, 0.0)


def make_reference(name: str, **params) -> _Profile:
    """The profile ``name`` built with keyword ``params``; ValueError for an unknown
    name or parameter, or a parameter out of its range (the message names it)."""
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
