"""The simulator node's configuration: its parameter values to plant, controller and
reference (pure).

The values are the node's parameters by name (node.SPECS, config/sim.yaml).
"""

from __future__ import annotations

import inspect

from . import reference as refmod
from .controller import PidGains
from .seesaw import SeesawParams

#: parameters passed by name to SeesawParams and PidGains
PLANT_KEYS = ('inertia', 'arm_length', 'motor_time_constant', 'thrust_min', 'thrust_max')
PLANT_KEYS += ('damping', 'pendulum_mgd', 'disturbance_std', 'physics_rate')
PID_KEYS = ('kp', 'ki', 'kd', 'derivative_filter', 'anti_windup', 'base_thrust')
#: a profile argument is parameter reference.<argument>, but for these two
_REF_RENAMED = {('chirp', 'duration'): 'sweep_duration', ('chirp', 'after'): 'chirp_after'}


def seesaw_params(v: dict) -> SeesawParams:
    """Physical parameters from validated parameter values (raises ValueError)."""
    plant = {k: v[k] for k in PLANT_KEYS}
    return SeesawParams(**plant, disturbance_seed=v['seed'], g=v['gravity'])


def pid_gains(v: dict) -> PidGains:
    """Controller gains from validated parameter values (raises ValueError)."""
    gains = {k: v[k] for k in PID_KEYS}
    gains['base_thrust'] = None if gains['base_thrust'] < 0 else gains['base_thrust']  # -1: mid
    return PidGains(**gains)


def reference_profile(v: dict):
    """The reference profile object from validated parameter values."""
    name = v['reference.profile']
    args = inspect.signature(refmod.PROFILES[name]).parameters
    return refmod.make_reference(
        name, **{a: v['reference.' + _REF_RENAMED.get((name, a), a)] for a in args}
    )


def cross_check(v: dict) -> str | None:
    """Combinations the single-parameter ranges cannot express."""
    try:
        seesaw_params(v)
        pid_gains(v).validate()
        reference_profile(v)
    except ValueError as exc:
        return str(exc)
    ratio = v['physics_rate'] / v['output_rate']
    if abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
        return (
            f"parameter 'output_rate' must divide physics_rate={v['physics_rate']:g} Hz "
            f'into a whole number of steps (<= physics_rate), got {v["output_rate"]:g}'
        )
    return None
