"""The filter node's configuration: its parameter values to noise and estimator (pure).

The values are the node's parameters by name (node.SPECS, config/kf.yaml); UNSET
(-1) for an override means "take the profile's or the estimator's value".  The node
builds its estimator here, and so does every offline caller that must reproduce it.
"""

from __future__ import annotations

import dataclasses
import math

from balancin_imu.catalog import load_profile

from .estimator import TiltEstimator, bias_prior_std
from .kinds import KINDS
from .noise import FilterNoise, filter_noise

#: "use the profile / the estimator's default" for the optional overrides
UNSET = -1.0
#: parameters passed to TiltEstimator under their own names
_SAME_NAME = ('measurement', 'max_gap', 'gap_policy', 'bias0', 'q_form', 'imu_output', 'imu_offset')


def kind_options(v: dict, kind: str) -> dict:
    """The options of filter ``kind`` from the parameter values, by option name."""
    return {o.name: v[f'{kind}.{o.name}'] for o in KINDS[kind].options}


def build_noise(v: dict):
    """(FilterNoise, profile) from the parameter values (raises ValueError)."""
    profile = load_profile(v['profile'])
    # an overridden sigma_a also sets the equivalent walk of the gyro bias (noise.py)
    given = {k: v[k] for k in ('sigma_v', 'sigma_u', 'sigma_a') if v[k] != UNSET}
    base = filter_noise(profile, 1.0 / v['rate'], sigma_a=given.get('sigma_a'))
    noise = dataclasses.replace(base, **{k: x for k, x in given.items() if k != 'sigma_a'})
    if 'sigma_u' in given:  # the user's walk replaces the catalog's Gauss-Markov model
        noise = dataclasses.replace(noise, gyro_gm=(0.0, math.inf))
    if not noise.sigma_a > 0.0:
        raise ValueError(
            f'sigma_a must be > 0 (profile {v["profile"]!r} gives {noise.sigma_a!r}): '
            'a noiseless accelerometer makes R = 0'
        )
    return noise, profile


def build_estimator(v: dict, monitor=None) -> tuple[TiltEstimator, FilterNoise, object]:
    """(estimator, noise, profile) from validated parameter values (raises ValueError);
    ``monitor``: the input's InputMonitor the estimator keeps its time line in."""
    noise, profile = build_noise(v)
    P0 = None
    if v['P0_theta'] != UNSET or v['P0_bias'] != UNSET:
        s_th = noise.sigma_theta_level(v['gravity']) if v['P0_theta'] == UNSET else v['P0_theta']
        s_b = bias_prior_std(noise) if v['P0_bias'] == UNSET else v['P0_bias']
        P0 = [[s_th * s_th, 0.0], [0.0, s_b * s_b]]
    kind = v['filter_type']
    est = TiltEstimator(kind=kind, noise=noise, P0=P0, g=v['gravity'], monitor=monitor,
                        options=kind_options(v, kind), **{k: v[k] for k in _SAME_NAME})  # fmt: skip
    return est, noise, profile


def cross_check(v: dict) -> str | None:
    """Combinations the single parameter ranges cannot express (None: none)."""
    try:
        build_estimator(v)
    except ValueError as exc:
        return f'invalid filter configuration: {exc}'
    return None
