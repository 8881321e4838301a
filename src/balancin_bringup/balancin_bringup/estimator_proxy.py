"""balancin's side of an external estimator: readiness and lockstep on its behalf.

An estimator written only against the documented topics (it reads ``imu/data_raw``
and publishes ``sensor_msgs/Imu``) has never heard of ``/balancin/ready`` nor
``/balancin/lockstep``.  This node watches its output ``topic`` and

* reports ready on ``/balancin/ready`` once that output has a matched publisher
  (the estimator is up), so the simulator's clock waits for it;
* with ``lockstep``, reports the samples the estimator has taken on
  ``/balancin/lockstep``: the sample index of the newest stamp it published,
  k = round(stamp * rate) (the simulator stamps sample k at k / rate [s]), so a
  skipped or late output never holds the count back for good.

The launcher starts one per ``--estimator`` and chain.  ``python -m
balancin_bringup.estimator_proxy --ros-args -p topic:=external/imu/data``.
"""

from __future__ import annotations

from typing import NoReturn

from sensor_msgs.msg import Imu

from balancin_common.lockstep import ACK_SPEC, LockstepAcker
from balancin_common.params import ParameterError, ParameterTable, Spec
from balancin_common.readiness import READY_SPECS, ReadyReporter
from balancin_common.runtime import SENSOR_QOS, GraphNode, run_node
from balancin_common.stamps import header_seconds

NODE_NAME = 'balancin_estimator_proxy'
SPECS = [
    Spec('topic', 'external/imu/data', "the estimator's sensor_msgs/Imu output (relative)"),
    Spec(
        'rate',
        100.0,
        "the simulator's output rate: sample k has stamp k / rate",
        'Hz',
        0.0,
        1e6,
        low_open=True,
    ),
    *READY_SPECS,
    ACK_SPEC,
]


def node_name(topic: str) -> str:
    """The proxy's node name for an estimator ``topic``: ``balancin_proxy_<topic>``."""
    return 'balancin_proxy_' + ''.join(c if c.isalnum() else '_' for c in topic).strip('_')


class EstimatorProxy(GraphNode):
    """Watches an external estimator's output (module docstring)."""

    def __init__(self, name: str = NODE_NAME, **kwargs):
        super().__init__(name, **kwargs)
        try:
            self.params = ParameterTable(self, SPECS)
        except ParameterError:
            self.destroy_node()
            raise
        v = self.params.values
        if not v['topic'].strip():
            self.destroy_node()
            raise ParameterError("parameter 'topic' must name the estimator's output topic")
        self.rate = v['rate']
        self.received = self.taken = 0
        self.sub = self.create_subscription(
            Imu, v['topic'], self.guarded(self.on_output), SENSOR_QOS
        )
        self.ready = ReadyReporter(self, [self.sub]) if v['report_ready'] else None
        self.acker = LockstepAcker(self) if v['lockstep'] else None

    def on_output(self, msg: Imu) -> None:
        """Count one output; its stamp gives the sample the estimator has reached."""
        self.received += 1
        k = round(header_seconds(msg) * self.rate)
        if k > self.taken:
            self.taken = k
            if self.acker is not None:
                self.acker.taken(k)


def main(args=None) -> NoReturn:
    """Console entry (``python -m balancin_bringup.estimator_proxy``)."""
    run_node(EstimatorProxy, args)


if __name__ == '__main__':
    main()
