"""The pytest plugin: registered by entry point, inert at import, fixtures that work."""

import importlib.metadata
import os
import subprocess
import sys

from sensor_msgs.msg import Imu

from balancin_common.testing import DomainLock, spin_until


def test_registered_as_a_pytest11_entry_point():
    eps = importlib.metadata.entry_points(group='pytest11')
    assert any(e.value == 'balancin_common.testing' for e in eps)


def test_import_changes_no_environment_and_takes_no_lock(tmp_path):
    code = (
        'import os, glob, tempfile; before = dict(os.environ); '
        'import balancin_common.testing; '
        'assert dict(os.environ) == before, set(os.environ.items()) ^ set(before.items()); '
        'print("ok")'
    )
    env = {
        k: v
        for k, v in os.environ.items()
        if k
        not in ('ROS_DOMAIN_ID', 'FASTRTPS_DEFAULT_PROFILES_FILE', 'ROS_AUTOMATIC_DISCOVERY_RANGE')
    }
    env['TMPDIR'] = str(tmp_path)
    r = subprocess.run(
        [sys.executable, '-c', code], env=env, capture_output=True, text=True, timeout=60
    )
    assert r.returncode == 0 and 'ok' in r.stdout, r.stderr
    assert not list(tmp_path.glob('balancin-ros-domain-*.lock'))


def test_ros_domain_fixture_sets_a_private_domain_and_loopback_dds(ros_domain):
    assert os.environ['ROS_DOMAIN_ID'] == str(ros_domain) and 1 <= ros_domain <= 100
    assert os.environ['FASTRTPS_DEFAULT_PROFILES_FILE'].endswith(
        'fastdds_localhost.xml'
    ) or os.environ.get('ROS_AUTOMATIC_DISCOVERY_RANGE') in ('LOCALHOST', 'SYSTEM_DEFAULT')


def test_domain_locks_are_exclusive(tmp_path, monkeypatch):
    monkeypatch.setenv('TMPDIR', str(tmp_path))
    monkeypatch.delenv('BALANCIN_TEST_DOMAIN_ID', raising=False)
    import tempfile

    monkeypatch.setattr(tempfile, 'tempdir', str(tmp_path))
    locks = [DomainLock() for _ in range(3)]
    try:
        assert len({lk.domain_id for lk in locks}) == 3
    finally:
        for lk in locks:
            lk.release()


def test_collector_fixture_receives_in_process(ros, executor, collector):
    node = ros.create_node('plugin_probe')
    pub = node.create_publisher(Imu, 'plugin_test/imu', 10)
    got = collector(node, Imu, 'plugin_test/imu')
    executor.add_node(node)
    try:
        assert spin_until(executor, lambda: pub.get_subscription_count() > 0, 10.0)
        for _ in range(5):
            pub.publish(Imu())
        assert spin_until(executor, lambda: len(got) == 5, 10.0)
    finally:
        executor.remove_node(node)
        node.destroy_node()


def _sub_pytest(tmp_path, ini: str, tests: str, conftest: str = '', timeout: float = 120):
    """pytest in a subprocess on one test file of its own, rootdir ``tmp_path``, without
    the options of the run around it (colcon test passes its own in PYTEST_ADDOPTS)."""
    (tmp_path / 'pytest.ini').write_text('[pytest]\n' + ini)
    (tmp_path / 'test_sub.py').write_text(tests)
    if conftest:
        (tmp_path / 'conftest.py').write_text(conftest)
    return subprocess.run(
        [sys.executable, '-m', 'pytest', '-p', 'no:cacheprovider', 'test_sub.py'],
        cwd=tmp_path,
        env={k: v for k, v in os.environ.items() if k != 'PYTEST_ADDOPTS'},
        capture_output=True,
        text=True,
        timeout=timeout,
    )


def test_hang_limit_ends_a_test_stuck_in_c_holding_the_gil(tmp_path):
    # libc sleep() through ctypes.PyDLL keeps the GIL, as a Fast DDS deadlock inside
    # rmw_destroy_node does: no Python-level timeout could run
    tests = 'import ctypes\ndef test_stuck_in_c():\n    ctypes.PyDLL(None).sleep(90)\n'
    r = _sub_pytest(tmp_path, 'balancin_hang_limit = 2\n', tests)
    assert r.returncode == 1, (r.returncode, r.stdout[-2000:], r.stderr[-2000:])
    out = r.stdout + r.stderr
    assert 'Timeout (0:00:02)!' in out, out[-2000:]
    assert 'test_sub.py", line 3 in test_stuck_in_c' in out, out[-2000:]


def test_hang_limit_is_cancelled_after_each_test(tmp_path):
    # the session's own wrap-up outlasts the limit: nothing may fire once the tests ran
    conftest = 'import time\ndef pytest_sessionfinish(session):\n    time.sleep(3)\n'
    tests = 'def test_quick():\n    assert True\n'
    r = _sub_pytest(tmp_path, 'balancin_hang_limit = 1\n', tests, conftest)
    assert r.returncode == 0 and '1 passed' in r.stdout, (r.stdout[-2000:], r.stderr[-2000:])
    assert 'Timeout' not in r.stdout + r.stderr


def test_hang_limit_refuses_a_negative_value(tmp_path):
    r = _sub_pytest(tmp_path, 'balancin_hang_limit = -1\n', 'def test_x():\n    pass\n')
    assert r.returncode != 0
    assert 'balancin_hang_limit must be >= 0 s (0 = no limit), got -1.0' in r.stderr, r.stderr
