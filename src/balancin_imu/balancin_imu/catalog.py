"""IMU error catalog: datasheet YAML -> validated SI dataclasses.

The packaged ``sensors.yaml`` holds the profiles in datasheet units; every
field is converted with :func:`balancin_imu.units.to_si` and its SI dimension
is checked against what the field needs (a gyro noise density given in ``mg``
is refused).  Adding a sensor = adding a YAML entry (in the packaged file or
in an extra file passed as ``extra_paths``).

The dataclasses below are read by the Kalman-filter package too; their shape
is a contract.  Each field may be a scalar (same value on the three axes) or
a per-axis 3-tuple of floats (x, y, z of ``imu_link``).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Iterable, Mapping, Union

import numpy as np
import yaml

from . import units

Vec = Union[float, tuple]

SENSORS = ('gyro', 'accel')


@dataclass(frozen=True)
class AxisErrors:
    """Error parameters of one triad (gyro or accel), SI units.

    noise_density    white-noise density N: rad/s/sqrt(Hz) | m/s^2/sqrt(Hz)
    static_bias      turn-on bias magnitude (1-sigma in "gaussian" mode): rad/s | m/s^2
    bias_instability Gauss-Markov stationary sigma: rad/s | m/s^2.  With
                     corr_time = inf it is a random-walk intensity instead
                     (bias std grows as sigma*sqrt(t)), units per sqrt(s).
    corr_time        Gauss-Markov correlation time tau [s]; math.inf = random walk
    random_walk      rate random walk K: rad/s^2/sqrt(Hz) | m/s^3/sqrt(Hz)
    scale_factor     scale-factor error s (output = (1+s) input), fraction
    nonlinearity     k, fraction of full scale: adds k*x^2/range
    misalignment     rms of the off-diagonal small angles of the axis row [rad]
    range            full scale +-range, same unit as the quantity; inf = none
    bits             A/D word length; 0 = no quantisation
    """

    noise_density: Vec = 0.0
    static_bias: Vec = 0.0
    bias_instability: Vec = 0.0
    corr_time: Vec = math.inf
    random_walk: Vec = 0.0
    scale_factor: Vec = 0.0
    nonlinearity: Vec = 0.0
    misalignment: Vec = 0.0
    range: Vec = math.inf
    bits: Union[int, tuple] = 0

    def axis(self, name: str) -> np.ndarray:
        """Field ``name`` broadcast to a float array of shape (3,)."""
        return as_axes(getattr(self, name))


@dataclass(frozen=True)
class SensorProfile:
    """A named IMU: gyro and accel error triads (SI), description, sources.

    ``sources`` maps reference keys to citations and, for every field read
    from YAML, ``"<sensor>.<field>"`` to ``"<source key>"`` with
    ``" (estimate)"`` appended when the YAML marks it ``estimate: true``.
    """

    name: str
    gyro: AxisErrors
    accel: AxisErrors
    description: str = ''
    sources: Mapping[str, str] = field(default_factory=dict, compare=False)


FIELDS = tuple(f.name for f in dataclasses.fields(AxisErrors))

_COMMON_DIM = dict(
    corr_time='s', scale_factor='1', nonlinearity='1', misalignment='rad', bits='bit'
)
#: SI dimension every field must convert to
_SI_DIM = {
    'gyro': dict(
        noise_density='rad/s/sqrt(Hz)', static_bias='rad/s', bias_instability='rad/s',
        random_walk='rad/s^2/sqrt(Hz)', range='rad/s', **_COMMON_DIM,
    ),
    'accel': dict(
        noise_density='m/s^2/sqrt(Hz)', static_bias='m/s^2', bias_instability='m/s^2',
        random_walk='m/s^3/sqrt(Hz)', range='m/s^2', **_COMMON_DIM,
    ),
}  # fmt: skip


def as_axes(value) -> np.ndarray:
    """Scalar or 3-sequence -> float ndarray of shape (3,)."""
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 0:
        return np.full(3, float(arr))
    if arr.shape != (3,):
        raise ValueError(f'expected a scalar or 3 values, got shape {arr.shape}')
    return arr.copy()


def _normalise(key: str, value):
    """Store a field value as float or tuple of 3 floats (ints for bits)."""
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 0:
        vals = [float(arr)]
    elif arr.shape == (3,):
        vals = [float(v) for v in arr]
    else:
        raise ValueError(f'{key} must be a scalar or a list of 3 values (got {value!r})')
    if key.endswith('.bits'):
        for v in vals:
            if not math.isfinite(v) or v != int(v):
                raise ValueError(f'{key} must be an integer: 0 (off) or >= 2 (got {value!r})')
        vals = [int(v) for v in vals]
    return vals[0] if len(vals) == 1 else tuple(vals)


def _nonneg(v):
    return (v >= 0) & np.isfinite(v)


#: field -> (valid per axis, the rule in words)
_RULES = {
    **{
        n: (_nonneg, 'must be >= 0 (finite)')
        for n in (
            'noise_density', 'static_bias', 'bias_instability', 'random_walk', 'nonlinearity',
            'misalignment',
        )
    },
    'corr_time': (lambda v: v > 0, 'must be > 0 (inf for random walk)'),
    'scale_factor': (lambda v: (v > -1) & np.isfinite(v), 'must be > -1 (finite fraction)'),
    'range': (lambda v: v > 0, 'must be > 0 (inf for none)'),
    'bits': (
        lambda v: ((v == 0) | ((v >= 2) & (v <= 64))) & (v == np.round(v)),
        'must be 0 (off) or >= 2 (integer, <= 64)',
    ),
}  # fmt: skip
#: fields that need a finite range when not 0 -> the rule in words
_NEED_RANGE = {
    'bits': 'must be 0 (off) when range is inf (quantisation needs a finite range)',
    'nonlinearity': 'must be 0 when range is inf (it is a fraction of full scale)',
}


def _check(cond, key, rule, value):
    if not cond:
        raise ValueError(f'{key} {rule} (got {value!r})')


def validate(profile: SensorProfile) -> SensorProfile:
    """Refuse physically meaningless parameters (per axis, ``_RULES``; bits > 0 and
    nonlinearity > 0 need a finite range); return ``profile`` unchanged.  ValueError
    names the field (``gyro.noise_density``) and its valid range."""
    if not isinstance(profile, SensorProfile):
        raise TypeError(f'expected SensorProfile, got {type(profile).__name__}')
    for sensor in SENSORS:
        errs = getattr(profile, sensor)
        if not isinstance(errs, AxisErrors):
            raise TypeError(f'{sensor} must be AxisErrors, got {type(errs).__name__}')
        for name in FIELDS:
            key, raw = f'{sensor}.{name}', getattr(errs, name)
            try:
                v = as_axes(raw)
            except (ValueError, TypeError):
                raise ValueError(
                    f'{key} must be a scalar or a list of 3 values (got {raw!r})'
                ) from None
            _check(not np.isnan(v).any(), key, 'must not be NaN', raw)
            ok, rule = _RULES[name]
            _check(np.all(ok(v)), key, rule, raw)
        unbounded = ~np.isfinite(errs.axis('range'))
        for name, rule in _NEED_RANGE.items():
            bad = (unbounded & (errs.axis(name) > 0)).any()
            _check(not bad, f'{sensor}.{name}', rule, getattr(errs, name))
    return profile


def apply_overrides(profile: SensorProfile, overrides: Mapping | None) -> SensorProfile:
    """Return a copy of ``profile`` with flat SI overrides applied and validated.

    ``overrides`` looks like ``{"gyro.noise_density": 1e-3, "accel.bits": 12,
    "gyro.corr_time": [100, 100, math.inf]}``; values are SI (no unit
    conversion).  Unknown keys raise ValueError listing the valid ones.
    """
    if not overrides:
        return validate(profile)
    changes: dict[str, dict] = {s: {} for s in SENSORS}
    valid = [f'{s}.{f}' for s in SENSORS for f in FIELDS]
    for key, value in overrides.items():
        sensor, _, name = str(key).partition('.')
        if sensor not in SENSORS or name not in FIELDS:
            raise ValueError(f'unknown override {key!r}; valid keys: {", ".join(valid)}')
        changes[sensor][name] = _normalise(key, value)
    new = dataclasses.replace(
        profile,
        gyro=dataclasses.replace(profile.gyro, **changes['gyro']),
        accel=dataclasses.replace(profile.accel, **changes['accel']),
    )
    return validate(new)


def default_catalog_path() -> Path:
    """Path of the packaged ``sensors.yaml``."""
    try:
        p = Path(str(resources.files('balancin_imu').joinpath('sensors.yaml')))
        if p.is_file():
            return p
    except (ModuleNotFoundError, TypeError):
        pass
    return Path(__file__).with_name('sensors.yaml')


def _parse_axis(name: str, sensor: str, block, sources: dict) -> AxisErrors:
    block = {} if block is None else block
    if not isinstance(block, Mapping):
        raise ValueError(f'profile {name!r}: {sensor} must be a mapping of fields')
    kwargs = {}
    for fname, entry in block.items():
        key = f'{sensor}.{fname}'
        if fname not in FIELDS:
            raise ValueError(
                f'profile {name!r}: unknown field {key!r}; valid fields: {", ".join(FIELDS)}'
            )
        if not isinstance(entry, Mapping) or 'value' not in entry or 'unit' not in entry:
            raise ValueError(
                f"profile {name!r}: {key} needs 'value' and 'unit' (and 'source', 'estimate')"
            )
        unit = str(entry['unit'])
        try:
            dim = units.si_unit(unit)
        except ValueError as exc:
            raise ValueError(f'profile {name!r}: {key}: {exc}') from None
        want = _SI_DIM[sensor][fname]
        if dim != want:
            raise ValueError(
                f'profile {name!r}: {key} unit {unit!r} converts to {dim}, '
                f'but the field needs {want}'
            )
        kwargs[fname] = _normalise(key, units.to_si(entry['value'], unit))
        src = str(entry.get('source', 'unspecified'))
        if bool(entry.get('estimate', False)):
            src += ' (estimate)'
        sources[key] = src
    return AxisErrors(**kwargs)


#: libyaml's parser when PyYAML has it (10x faster: every node process parses the catalog)
_LOADER = getattr(yaml, 'CSafeLoader', yaml.SafeLoader)


def _parse_file(path: Path) -> dict[str, SensorProfile]:
    with open(path, encoding='utf-8') as fh:
        doc = yaml.load(fh, Loader=_LOADER) or {}
    profiles = doc.get('profiles') if isinstance(doc, Mapping) else None
    if not isinstance(profiles, Mapping):
        raise ValueError(f"{path}: expected a top-level 'profiles' mapping")
    out = {}
    for name, body in profiles.items():
        name = str(name)
        if not isinstance(body, Mapping):
            raise ValueError(f'{path}: profile {name!r} must be a mapping')
        sources = {str(k): str(v) for k, v in (body.get('sources') or {}).items()}
        prof = SensorProfile(
            name=name,
            gyro=_parse_axis(name, 'gyro', body.get('gyro'), sources),
            accel=_parse_axis(name, 'accel', body.get('accel'), sources),
            description=' '.join(str(body.get('description', '')).split()),
            sources=sources,
        )
        out[name] = validate(prof)
    return out


def load_catalog(path=None, extra_paths: Iterable = ()) -> dict[str, SensorProfile]:
    """Load every profile: ``path`` (default: packaged sensors.yaml) then
    each of ``extra_paths``.  A profile name defined twice raises ValueError."""
    catalog: dict[str, SensorProfile] = {}
    paths = [Path(path) if path is not None else default_catalog_path()]
    if isinstance(extra_paths, (str, Path)):
        extra_paths = [extra_paths]
    paths += [Path(p) for p in extra_paths]
    for p in paths:
        for name, prof in _parse_file(p).items():
            if name in catalog:
                raise ValueError(f'{p}: profile {name!r} is already defined; pick another name')
            catalog[name] = prof
    return catalog


def profile_names(path=None, extra_paths: Iterable = ()) -> list[str]:
    """Names of the available profiles, sorted."""
    return sorted(load_catalog(path, extra_paths))


def load_profile(
    name: str, overrides: Mapping | None = None, *, path=None, extra_paths: Iterable = ()
) -> SensorProfile:
    """Profile ``name`` with optional flat SI ``overrides``, validated.

    Unknown name -> ValueError("unknown IMU profile 'x'; valid profiles: ...").
    """
    catalog = load_catalog(path, extra_paths)
    if name not in catalog:
        raise ValueError(
            f'unknown IMU profile {name!r}; valid profiles: {", ".join(sorted(catalog))}'
        )
    return apply_overrides(catalog[name], overrides)
