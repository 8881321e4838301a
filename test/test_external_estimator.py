"""An outside estimator (examples/external_estimator.py, no balancin import) scored.

In-process through the ``balancin_score`` fixture, and as a process beside the
launched graph (``balancin_launch --estimator``, lockstep, recorded) through
``balancin_report``.

Bounds.  The example is a complementary filter with tau = 1 s and a published
sigma of 0.9 deg (its docstring: gyro bias x tau and accelerometer bias / g of the
3DM-GX1, 0.7 and 0.57 deg at 1 sigma).  Its error is those two offsets (fixed by
the seed) plus noise, so |error| <= 3 sigma = 2.7 deg everywhere and its RMS is
below the sum of the offsets' 3-sigma values, (0.7 + 0.57) x 3 deg.  In lockstep
no output is lost: one per raw sample.
"""

from __future__ import annotations

import importlib.util
import json
import math
import os
import subprocess
import sys
from pathlib import Path

import pytest

from balancin_bringup import launcher

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / 'examples' / 'external_estimator.py'
SIGMA_DEG = 0.9  # the example's theta_sigma_deg default
RMS_BOUND_DEG = 3.0 * (0.7 + 0.57)
TOPIC = 'external/imu/data'
pytestmark = pytest.mark.ros


def _example():
    spec = importlib.util.spec_from_file_location('external_estimator', EXAMPLE)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_example_imports_nothing_of_balancin():
    text = EXAMPLE.read_text()
    assert 'balancin_' not in text.replace("balancin's", '')


def test_balancin_score_fixture_scores_the_example(balancin_score):
    duration, rate = 30.0, 100.0
    node = _example().ExternalEstimator()
    try:
        score = balancin_score(node, TOPIC, duration=duration, seed=3)
    finally:
        node.destroy_node()
    assert score.messages == round(duration * rate)  # lockstep: none lost
    assert score.row['rejected'] == {}
    assert 0.0 < score.rms_deg < RMS_BOUND_DEG
    assert score.max_deg <= 3 * SIGMA_DEG
    assert score.within_3sigma == 1.0
    # one seed: the error is mostly the two fixed offsets, so NEES is no chi^2 draw here;
    # with a constant published sigma it is (RMS / sigma)^2 by definition
    assert score.nees == pytest.approx((score.rms_deg / SIGMA_DEG) ** 2, rel=1e-9)


@pytest.mark.slow
def test_launched_example_gets_a_full_report_row(tmp_path):
    bag, out = tmp_path / 'bag', tmp_path / 'report'
    cmd = f'{TOPIC}={sys.executable} {EXAMPLE}'
    run = subprocess.run(
        [sys.executable, '-m', 'balancin_bringup.launcher', '--duration', '20', '--lockstep']
        + ['--real-time-factor', '0', '--filters', 'bias_kalman', '--estimator', cmd]
        + ['--record', str(bag)],
        env=os.environ,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-3000:]
    assert json.loads((bag / 'run.json').read_text())['estimators'] == ['/' + TOPIC]
    rep = subprocess.run(
        [sys.executable, '-m', 'balancin_bringup.report', str(bag), '--out', str(out)],
        env=os.environ,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert rep.returncode == 0, rep.stderr
    m = json.loads((out / 'metrics.json').read_text())
    ch = m['chains']['/']
    row = ch['external']['/' + TOPIC]
    assert row['named'] is True
    assert row['messages'] == row['raw_messages'] == 2000
    assert row['lost'] == 0 and row['rejected'] == {}
    assert 0.0 < row['rms_error_rad'] < math.radians(RMS_BOUND_DEG)
    assert row['fraction_within_3sigma'] == 1.0
    assert 'nees_theta' in row and 'latency_ms' in row
    assert 'bias_kalman' in ch and math.isfinite(ch['bias_kalman']['rms_error_rad'])
    assert f'`/{TOPIC}` (external)' in (out / 'report.md').read_text()


@pytest.mark.parametrize(
    'value, words',
    [
        ('/abs/topic', 'relative ROS name'),
        ('bad topic!', 'relative ROS name'),
        ('external/imu/data=', 'is empty'),
    ],
)
def test_bad_estimator_option_is_refused(value, words, capsys):
    with pytest.raises(SystemExit) as e:
        launcher.parse_args(['--estimator', value])
    assert e.value.code == 2
    assert words in capsys.readouterr().err


def test_estimator_with_a_command_needs_processes(capsys):
    with pytest.raises(SystemExit):
        launcher.parse_args(['--single-process', '--estimator', 'x/imu/data=run_me'])
    assert 'single-process' in capsys.readouterr().err


def test_each_chain_gets_the_estimator_and_its_proxy():
    a = launcher.parse_args(
        ['--chain', 'a:3dm_gx1', '--chain', 'b:adis16405', '--estimator', f'{TOPIC}=run me']
        + ['--lockstep', '--record', '/nonexistent/never/bag']
    )
    specs = launcher.build_graph(a)
    outside = [s for s in specs if s.command is not None]
    assert [(s.namespace, s.argv(None)) for s in outside] == [
        ('/a', ['run', 'me', '--ros-args', '-r', '__ns:=/a']),
        ('/b', ['run', 'me', '--ros-args', '-r', '__ns:=/b']),
    ]
    proxies = [s for s in specs if s.cls == 'EstimatorProxy']
    assert [s.label for s in proxies] == ['/a/balancin_proxy_external_imu_data'] + [
        '/b/balancin_proxy_external_imu_data'
    ]
    sim = specs[-1]
    waited = sim.params['wait_for_nodes'].split(',')
    assert all(p.label in waited for p in proxies)
    assert not any(s.label in waited for s in outside)
    rec = next(s for s in specs if s.cls == 'RecorderNode')
    est = rec.extra_args[rec.extra_args.index('--estimators') + 1 :][:2]
    assert est == ['/a/' + TOPIC, '/b/' + TOPIC]
    imu = [s for s in specs if s.cls == 'ImuNode']
    # every imu/data_raw reader: the filters, the estimator and the recorder
    assert all(f'imu/data_raw:{len(a.filters) + 2}' in s.params['wait_for_readers'] for s in imu)
