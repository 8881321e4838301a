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

from balancin_bringup import estimator_proxy, report
from balancin_common import graph
from balancin_common.runtime import SENSOR_QOS, make_executor
from balancin_common.stamps import header_seconds
from balancin_imu.catalog import load_profile
from balancin_imu.node import ImuNode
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


class _Listener:
    """Keeps the ground truth and the estimate as (0, msg) pairs (the report's layout)."""

    def __init__(self, node, topic: str):
        self.truth, self.est = [], []
        node.create_subscription(JointState, graph.GROUND_TRUTH.name, self._t, SENSOR_QOS)
        self.sub = node.create_subscription(Imu, topic, self._e, SENSOR_QOS)

    def _t(self, m):
        self.truth.append((0, m))

    def _e(self, m):
        self.est.append((0, m))


def _context(truth, n_raw: int, rate: float, profile: str, settle: float) -> dict:
    """The chain context report.score_estimator needs, from the listener's truth."""
    tt = np.array([header_seconds(m) for _, m in truth])
    th = np.array([m.position[0] for _, m in truth])
    noise = filter_noise(load_profile(profile), 1.0 / rate)
    return dict(
        tt=tt,
        th=th,
        t0=tt[0],
        t1=tt[-1],
        dt=1.0 / rate,
        t_cut=tt[0] + settle,
        bound=report.farrenkopf_sigma(noise, 1.0 / rate),
        raw_n=n_raw,
        r_truth={},
        topics={},
    )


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
    proxy_name = estimator_proxy.node_name(topic)
    sim = SimulatorNode(
        parameter_overrides=[
            Parameter('duration', value=float(duration)),
            Parameter('seed', value=seed),
            Parameter('output_rate', value=float(rate)),
            Parameter('real_time_factor', value=0.0),
            Parameter('lockstep', value=True),
            Parameter('wait_for_nodes', value=f'/{graph.IMU_NODE},/{proxy_name}'),
        ]
    )
    imu = ImuNode(
        parameter_overrides=[
            Parameter('profile', value=profile),
            Parameter('seed', value=seed),
            Parameter('rate', value=float(rate)),
            Parameter('lockstep', value=True),
            Parameter('report_ready', value=True),
            Parameter('wait_for_readers', value=f'{graph.IMU_RAW.name}:1'),
        ]
    )
    proxy = estimator_proxy.EstimatorProxy(
        proxy_name,
        parameter_overrides=[
            Parameter('topic', value=topic),
            Parameter('rate', value=float(rate)),
            Parameter('lockstep', value=True),
            Parameter('report_ready', value=True),
        ],
    )
    listen_node = rclpy.create_node('balancin_score_listener')
    listener = _Listener(listen_node, topic)
    nodes = [sim, imu, proxy, listen_node, node]
    ex = make_executor()
    for n in nodes:
        ex.add_node(n)
    n_end = round(duration * rate)
    deadline = time.monotonic() + timeout
    try:
        while time.monotonic() < deadline:
            ex.spin_once(timeout_sec=0.05)
            if sim.done.done() and proxy.taken >= n_end and len(listener.truth) >= n_end:
                break
        else:
            raise TimeoutError(
                f'balancin_score: {proxy.taken} of {n_end} samples reached {topic} '
                f'in {timeout:g} wall s'
            )
    finally:
        for n in nodes:
            ex.remove_node(n)
        for n in (sim, imu, proxy, listen_node):
            n.destroy_node()
        ex.shutdown()
    ctx = _context(listener.truth, n_end, rate, profile, settle)
    row, _ = report.score_estimator(topic, listener.est, ctx, {})
    nees = (row.get('nees_theta') or {}).get('mean', math.nan)
    return Score(
        rms_deg=row.get('rms_error_rad', math.nan) * DEG,
        max_deg=row.get('max_abs_error_rad', math.nan) * DEG,
        within_3sigma=row.get('fraction_within_3sigma', math.nan),
        nees=nees,
        messages=row['messages'],
        row=row,
    )


@pytest.fixture
def balancin_score(ros):
    """``balancin_score(node, **kw) -> Score``: :func:`score_estimator` (module docstring)."""
    return score_estimator
