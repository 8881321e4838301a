"""Score your own estimator node in-process: the pytest helper ``balancin_score``.

``score_estimator(node, ...)`` spins, on one executor in this process, the simulator
and the IMU node (in lockstep, as fast as the CPU allows), the user's ``node`` (any
rclpy node that reads ``imu/data_raw`` and publishes sensor_msgs/Imu on ``topic``),
an :class:`~balancin_bringup.estimator_proxy.EstimatorProxy` that keeps it in step,
and a listener; then it scores the estimate against the ground truth exactly as
``balancin_report`` scores an external estimator (:func:`report.score_estimator`).
Lockstep makes the result the same on an idle and on a loaded machine: nothing is
dropped, and the seed fixes every draw.

In a test (the ``ros`` fixture of the balancin plugin gives the rclpy context)::

    def test_mine(balancin_score):
        score = balancin_score(MyNode(), duration=30.0)
        assert score.rms_deg < 0.2 and score.within_3sigma > 0.97
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np
import pytest
import rclpy
from rclpy.parameter import Parameter
from sensor_msgs.msg import Imu, JointState

from balancin_bringup import bagio, columns, estimator_proxy, report
from balancin_common import graph
from balancin_common.runtime import SENSOR_QOS, make_executor
from balancin_imu.catalog import load_profile
from balancin_imu.node import ImuNode
from balancin_kf.farrenkopf import steady_sigma
from balancin_kf.noise import filter_noise
from balancin_sim.node import SimulatorNode

DEG = 180.0 / math.pi


@dataclass
class Score:
    """An estimator's figures after the convergence cut [deg]; ``row``: the report's row
    (metrics.json ``external``), with every count and reason."""

    rms_deg: float
    max_deg: float
    within_3sigma: float  # nan without a published covariance
    nees: float  # mean tilt NEES, nan without a published covariance
    messages: int
    row: dict = field(repr=False)


def _params(**values) -> list[Parameter]:
    return [Parameter(k, value=v) for k, v in values.items()]


def _context(truth, n_raw: int, rate: float, profile: str, settle: float) -> dict:
    """The chain context report.score_estimator needs, from the listener's truth."""
    tt, th = truth.seconds(), np.array(truth['position[0]'], float)
    bound = steady_sigma(filter_noise(load_profile(profile), 1.0 / rate), 1.0 / rate)
    ctx = dict(tt=tt, th=th, t0=tt[0], t1=tt[-1], dt=1.0 / rate, t_cut=tt[0] + settle)
    return ctx | dict(bound=bound, pcrb=math.nan, raw_n=n_raw, r_truth={}, topics={})  # no raw IMU


def _graph(topic: str, duration: float, profile: str, seed: int, rate: float) -> list:
    """The simulator, the IMU node and the estimator proxy, in lockstep at ``rate`` [Hz]."""
    proxy_name = estimator_proxy.node_name(topic)
    wait = f'/{graph.IMU_NODE},/{proxy_name}'
    sim = SimulatorNode(
        parameter_overrides=_params(
            duration=float(duration), seed=seed, output_rate=float(rate), real_time_factor=0.0,
            lockstep=True, wait_for_nodes=wait,
        )
    )  # fmt: skip
    imu = ImuNode(
        parameter_overrides=_params(
            profile=profile, seed=seed, rate=float(rate), lockstep=True, report_ready=True,
            wait_for_readers=f'{graph.IMU_RAW.name}:1',
        )
    )  # fmt: skip
    proxy = estimator_proxy.EstimatorProxy(
        proxy_name,
        parameter_overrides=_params(
            topic=topic, rate=float(rate), lockstep=True, report_ready=True
        ),
    )
    return [sim, imu, proxy]


def score_estimator(
    node,
    topic: str = 'external/imu/data',
    duration: float = 30.0,
    profile: str = '3dm_gx1',
    seed: int = 0,
    rate: float = 100.0,
    settle: float = 10.0,
    timeout: float = 300.0,
) -> Score:
    """Run the graph for ``duration`` simulated s with ``node`` and score its ``topic``
    (module docstring).  ``settle`` [s]: the convergence cut; ``timeout`` [wall s]."""
    ours = _graph(topic, duration, profile, seed, rate)
    sim, _, proxy = ours
    truth, est = [], []  # CDR bytes, read as the report reads a bag (columns.table)
    listen = rclpy.create_node('balancin_score_listener')
    listen.create_subscription(
        JointState, graph.GROUND_TRUTH.name, truth.append, SENSOR_QOS, raw=True
    )
    listen.create_subscription(Imu, topic, est.append, SENSOR_QOS, raw=True)
    ours.append(listen)
    ex = make_executor()
    for n in [*ours, node]:
        ex.add_node(n)
    n_end = round(duration * rate)
    deadline = time.monotonic() + timeout
    try:
        while not (sim.done.done() and proxy.taken >= n_end and len(truth) >= n_end):
            if time.monotonic() >= deadline:
                raise TimeoutError(
                    f'balancin_score: {proxy.taken} of {n_end} samples reached {topic} '
                    f'in {timeout:g} wall s'
                )
            ex.spin_once(timeout_sec=0.05)
    finally:
        for n in [*ours, node]:
            ex.remove_node(n)
        for n in ours:
            n.destroy_node()
        ex.shutdown()
    types = (graph.GROUND_TRUTH.type_name, graph.IMU_RAW.type_name)
    tables = [columns.table(t, bagio.Payloads.of(m)) for t, m in zip(types, (truth, est))]
    ctx = _context(tables[0], n_end, rate, profile, settle)
    row, _ = report.score_estimator(topic, tables[1], ctx, {})
    return Score(
        rms_deg=row.get('rms_error_rad', math.nan) * DEG,
        max_deg=row.get('max_abs_error_rad', math.nan) * DEG,
        within_3sigma=row.get('fraction_within_3sigma', math.nan),
        nees=(row.get('nees_theta') or {}).get('mean', math.nan),
        messages=row['messages'],
        row=row,
    )


@pytest.fixture
def balancin_score(ros):
    """``balancin_score(node, **kw) -> Score``: :func:`score_estimator` (module docstring)."""
    return score_estimator
