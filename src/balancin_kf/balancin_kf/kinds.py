"""The filter registry: one entry per filter kind, the only extension point.

Every place that runs or scores a filter takes what it needs from here: the
estimator its factory, the node its options and NIS degrees of freedom, the
launcher its name and topics, the offline pipeline, Monte Carlo, Q/R map and
report its NEES states and colour.  A new kind is one module that implements
protocol.TiltFilter, one ``Kind`` line below and its test file
(CONTRIBUTING.md, "A new filter").

Names follow one rule (balancin_common.graph): the main filter of a graph is
node ``balancin_kf`` on the root topics; any other runs as node
``balancin_<kind>`` with its outputs under ``<kind>/``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, NamedTuple

from . import mahony
from .bias_kalman import BiasAwareTiltFilter
from .complementary import BiasOffsets, ComplementaryFilter
from .consider import ConsiderTiltFilter
from .kalman import TiltKalmanFilter
from .noise import AccelBiasModel
from .protocol import FilterSetup, TiltFilter

#: the estimated states' names, in the order of P (theta first)
TILT_BIAS = ('theta', 'gyro_bias')


class Option(NamedTuple):
    """A kind's own parameter: name, default, meaning, unit, valid [low, high]."""

    name: str
    default: float
    description: str
    unit: str = ''
    low: float | None = None
    high: float | None = None


@dataclass(frozen=True)
class Kind:
    """One filter kind.

    make: the factory; summary: one line for --help and the docs; states: the
    names of the estimated states, the rows of P over which the NEES runs;
    nis_dof: dimension of the innovation; accel_bias: publishes imu/accel_bias;
    color: matplotlib colour in the report; options: the kind's own parameters.
    """

    name: str
    make: Callable[[FilterSetup], TiltFilter]
    summary: str
    states: tuple = TILT_BIAS
    nis_dof: int = 1
    accel_bias: bool = False
    color: str = 'tab:gray'
    options: tuple = ()

    @property
    def nees_dof(self) -> int:
        """Degrees of freedom of the NEES: the number of estimated states."""
        return len(self.states)


def _kalman(s: FilterSetup) -> TiltKalmanFilter:
    return TiltKalmanFilter(s.noise.sigma_v, s.noise.sigma_u, q_form=s.q_form, sensor=s.sensor)


def _accel_model(s: FilterSetup) -> AccelBiasModel:
    return s.noise.accel_bias if s.noise.accel_bias is not None else AccelBiasModel()


def _consider(s: FilterSetup) -> TiltFilter:
    if _accel_model(s).is_zero():  # nothing to consider: the course filter itself
        return _kalman(s)
    n = s.noise
    return ConsiderTiltFilter(n.sigma_v, n.sigma_u, n.accel_bias, q_form=s.q_form, sensor=s.sensor)


def _bias_kalman(s: FilterSetup) -> BiasAwareTiltFilter:
    n = s.noise
    sb, tau = n.gyro_gm
    gm = (sb, tau, n.gyro_bias_walk) if math.isfinite(tau) and sb > 0.0 else None
    return BiasAwareTiltFilter(
        n.sigma_v, n.sigma_u, _accel_model(s), q_form=s.q_form, sensor=s.sensor, gyro_gm=gm
    )


def _complementary(s: FilterSetup) -> ComplementaryFilter:
    n = s.noise
    tau = s.options.get('tau', 0.0) or None
    if tau is None and n.dt is None:
        raise ValueError('complementary filter needs tau or noise.dt')
    ab = _accel_model(s)
    offsets = BiasOffsets(
        gyro_var=n.gyro_bias_var,
        gyro_walk=n.gyro_bias_walk,
        accel_var=(ab.prior_var(0), ab.prior_var(1)),
        accel_walk=(ab.walk_rate(0), ab.walk_rate(1)),
        measurement=s.sensor.measurement,
        g=s.sensor.g,
    )
    dt = n.dt if n.dt is not None else 0.01
    sigma_n = n.sigma_theta_level(s.sensor.g)
    return ComplementaryFilter.from_noise(
        n.sigma_v, n.sigma_u, sigma_n, dt, tau, offsets=offsets, sensor=s.sensor
    )


KINDS: dict[str, Kind] = {
    k.name: k
    for k in (
        Kind(
            'bias_kalman',
            _bias_kalman,
            'EKF: tilt, gyro bias and the accelerometer biases (the main estimate)',
            states=(*TILT_BIAS, 'accel_bias_y', 'accel_bias_z'),
            nis_dof=2,
            accel_bias=True,
            color='tab:purple',
        ),
        Kind(
            'consider',
            _consider,
            'the course filter with the accelerometer bias as a Schmidt consider state',
            color='tab:blue',
        ),
        Kind('kalman', _kalman, 'the course filter as posed: tilt and gyro bias', color='tab:cyan'),
        Kind(
            'complementary',
            _complementary,
            'complementary filter: tilt only, its P with the biases it never removes',
            states=('theta',),
            color='tab:green',
            options=(
                Option('tau', 0.0, 'time constant (0 = the crossover of the noise)', 's', 0.0, 1e3),
            ),
        ),
        Kind(
            'mahony',
            mahony.make,
            "Mahony's nonlinear complementary filter: P and I gains, gyro bias integrated",
            color='tab:orange',
            options=tuple(Option(*o) for o in mahony.OPTIONS),
        ),
    )
}


def kind(name: str) -> Kind:
    """The registered kind ``name``; ValueError naming the valid ones otherwise."""
    try:
        return KINDS[name]
    except KeyError:
        raise ValueError(f'filter kind must be one of {", ".join(KINDS)}, got {name!r}') from None
