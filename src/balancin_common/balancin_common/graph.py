"""The graph contract: every topic, message type, node name and frame, defined once.

Topic names are *relative* (``imu/data``) so that a node's namespace
(``-r __ns:=/gx1``) moves them; ``/clock`` and ``/diagnostics`` are absolute,
as ROS tools expect.  Filters follow one rule (``filter_places``): the main
filter is node ``balancin_kf`` on the root names; every other one of kind K is
node ``balancin_K`` with its outputs under ``K/`` (the kinds: balancin_kf.kinds).

``TOPICS`` lists every topic with its type, publisher and content; the topic table
of docs/interfaces.md is rendered from it (``python -m balancin_common.graph --write
docs/interfaces.md``), and test/test_topic_table.py keeps the two equal.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass

from diagnostic_msgs.msg import DiagnosticArray, KeyValue
from geometry_msgs.msg import Vector3Stamped
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import Imu, JointState
from std_msgs.msg import String


@dataclass(frozen=True)
class Topic:
    """A topic of the graph: its (relative or absolute) name, its message class,
    and whether it carries one message per simulation sample (False: /clock at
    its own clock_rate, the 1 Hz /diagnostics, the control topics)."""

    name: str
    type: type
    per_sample: bool = True
    #: who publishes it and what it carries (Markdown, links relative to docs/)
    source: str = ''
    doc: str = ''

    @property
    def type_name(self) -> str:
        """The ROS type name, e.g. ``sensor_msgs/msg/Imu``."""
        module = self.type.__module__.split('.')[0]
        return f'{module}/msg/{self.type.__name__}'

    def under(self, prefix: str) -> str:
        """The name below ``prefix`` (a namespace ``/gx1/`` or a remap ``complementary/``)."""
        if self.name.startswith('/') or not prefix:
            return self.name
        return prefix.rstrip('/') + '/' + self.name


# --- simulator (ground truth) ------------------------------------------------
# fmt: off
SIM, IMU, FILTER = 'simulator', 'IMU node', 'filter node'
GROUND_TRUTH = Topic('balancin/ground_truth', JointState, True, SIM,
                     '`seesaw_joint`: position θ [rad], velocity ω [rad/s], effort = rotor torque l(T1−T2) [N m]')
GROUND_TRUTH_IMU = Topic('balancin/ground_truth/imu', Imu, True, SIM,
                         'perfect IMU at `imu_offset` (frame `imu_link`): true orientation; body rate and '
                         'specific force (gravity and lever-arm terms) as means over the output interval; '
                         'covariances 0')
REFERENCE = Topic('balancin/reference', JointState, True, SIM, '`seesaw_joint` position = setpoint θ_ref [rad]')
CLOCK = Topic('/clock', Clock, False, SIM, 'simulation time (`publish_clock`), at most `clock_rate` (100 Hz)')
# --- IMU error model -----------------------------------------------------------
IMU_RAW = Topic('imu/data_raw', Imu, True, IMU, 'the corrupted measurement ([fields](imu-error-model.md#topics))')
GYRO_BIAS_TRUE = Topic('imu/gyro_bias_true', Vector3Stamped, True, IMU, "x = the sensor's true gyro bias [rad/s]")
ACCEL_BIAS_TRUE = Topic('imu/accel_bias_true', Vector3Stamped, True, IMU,
                        "y, z = the sensor's true additive accelerometer biases [m/s²] (static + "
                        'instability + random walk; not the scale factor or nonlinearity)')
# --- tilt filters ----------------------------------------------------------------
IMU_FILTERED = Topic('imu/data', Imu, True, FILTER,
                     'orientation of θ̂, bias-corrected rate ([fields](kalman-filter.md#topics))')
ESTIMATE = Topic('balancin/estimate', JointState, True, FILTER, '`seesaw_joint`: θ̂, ω̂')
GYRO_BIAS = Topic('imu/gyro_bias', Vector3Stamped, True, FILTER, 'x = estimated gyro bias [rad/s]')
ACCEL_BIAS = Topic('imu/accel_bias', Vector3Stamped, True, FILTER,
                   'y, z = estimated additive accelerometer biases [m/s²], like `accel_bias_true` (the '
                   "catalog's transfer curve is in the filter's h); only kinds that estimate them (`bias_kalman`)")
FILTER_OUTPUTS = (IMU_FILTERED, ESTIMATE, GYRO_BIAS, ACCEL_BIAS)
# --- every node -------------------------------------------------------------------
DIAGNOSTICS = Topic('/diagnostics', DiagnosticArray, False, 'every node',
                    '1 Hz health: `published.<topic>` counts, rates, `input_missing`, rejects by reason, '
                    'NIS, σ; the recorder: `recorded.<topic>`, `lost.<topic>`; `final: true` on the last report')
#: key/value ``final: true`` on a node's last /diagnostics (the counts are complete); a
#: bag whose last report of a node lacks it closed before that node stopped
FINAL_REPORT_KEY = 'final'
#: start-up handshake of a launched graph (balancin_common.readiness)
READY = Topic('/balancin/ready', String, False, 'IMU and filter nodes, recorder',
              "once, latched: the node's name when its matches are complete "
              '([readiness](dds-and-executors.md#start-up-readiness))')
#: samples taken per consumer in lockstep mode (balancin_common.lockstep)
LOCKSTEP = Topic('/balancin/lockstep', KeyValue, False, 'consumers, with `--lockstep`',
                 'samples taken per consumer ([lockstep](dds-and-executors.md#lockstep))')
# fmt: on

TOPICS = (
    GROUND_TRUTH, GROUND_TRUTH_IMU, REFERENCE, CLOCK, IMU_RAW, GYRO_BIAS_TRUE,
    ACCEL_BIAS_TRUE, IMU_FILTERED, ESTIMATE, GYRO_BIAS, ACCEL_BIAS, DIAGNOSTICS, READY,
    LOCKSTEP,
)  # fmt: skip

#: the graph's own control topics: not data, never recorded
CONTROL = (READY, LOCKSTEP)

#: the graph's default filters, main first: the bias-aware filter is the most
#: accurate with an honest covariance on the real sensor (docs/estimation.md)
DEFAULT_FILTERS = ('bias_kalman', 'consider', 'complementary')


def filter_node(kind: str) -> str:
    """Node name of a filter of ``kind`` beside the main one: ``balancin_<kind>``."""
    return f'balancin_{kind}'


def filter_prefix(kind: str) -> str:
    """Remap prefix of the outputs of a filter of ``kind`` beside the main one."""
    return f'{kind}/'


def filter_places(filters) -> list[tuple[str, str, str]]:
    """(filter_type, node name, output prefix) of each filter, the first the main one
    (node balancin_kf on the root names)."""
    return [
        (kind, KF_NODE, '') if i == 0 else (kind, filter_node(kind), filter_prefix(kind))
        for i, kind in enumerate(filters)
    ]


# --- node names ---------------------------------------------------------------------
SIM_NODE = 'balancin_sim'
IMU_NODE = 'balancin_imu'
KF_NODE = 'balancin_kf'
RECORDER_NODE = 'balancin_recorder'
PLAYER_NODE = 'balancin_player'

# --- frames and joints ----------------------------------------------------------------
#: the seesaw's one joint (rotation about the pivot axis x)
JOINT = 'seesaw_joint'
#: the IMU's frame: x along the pivot axis, y along the bar, z up at theta = 0 (REP-103)
IMU_FRAME = 'imu_link'


def recorded_topics(kinds) -> dict[str, str]:
    """Relative or absolute name -> type name of every topic a recorder takes, with
    the outputs of a filter of each of ``kinds`` beside the main one."""
    names = {t.name: t.type_name for t in TOPICS if t not in CONTROL}
    for kind in kinds:
        names.update({t.under(filter_prefix(kind)): t.type_name for t in FILTER_OUTPUTS})
    return names


def per_sample(name: str) -> bool:
    """True when the resolved topic ``name`` (under any namespace or remap prefix,
    e.g. ``/gx1/complementary/imu/data``) is a graph topic that carries one
    message per simulation sample; False for /clock, /diagnostics, the control
    topics and any topic that is not the graph's."""
    return any(t.per_sample and name.endswith('/' + t.name) for t in TOPICS)


TABLE_BEGIN, TABLE_END = '<!-- topics:begin -->', '<!-- topics:end -->'


def topic_table() -> str:
    """The Markdown table of ``TOPICS`` (root namespace) with the filters beside the main one."""
    rows = ['| topic | type | from | content |', '|---|---|---|---|']
    for t in TOPICS:
        name = t.name if t.name.startswith('/') else '/' + t.name
        rows.append(f'| `{name}` | {t.type_name.replace("/msg/", "/")} | {t.source} | {t.doc} |')
    outs = ', '.join(f'`{t.name}`' for t in FILTER_OUTPUTS)
    rows.append(
        f'| `/<kind>/...` | as above | filter node `{filter_node("<kind>")}` | {outs} of each '
        f'filter beside the main one, e.g. `/consider/imu/data` |'
    )
    return '\n'.join(rows)


def splice(text: str) -> str:
    """``text`` with the table between ``TABLE_BEGIN`` and ``TABLE_END`` rendered anew."""
    head, _, rest = text.partition(TABLE_BEGIN + '\n')
    _, _, tail = rest.partition(TABLE_END)
    if TABLE_END not in rest:
        raise ValueError(f'no {TABLE_BEGIN} ... {TABLE_END} markers')
    return f'{head}{TABLE_BEGIN}\n{topic_table()}\n{TABLE_END}{tail}'


if __name__ == '__main__':  # print the table, or --write FILE: render it in place
    if sys.argv[1:2] == ['--write']:
        with open(sys.argv[2], encoding='utf-8') as f:
            text = splice(f.read())
        with open(sys.argv[2], 'w', encoding='utf-8') as f:
            f.write(text)
    else:
        print(topic_table())
