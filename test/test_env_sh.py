"""env.sh gives a shell what the ros2 CLI needs: the venv's ament index and our DDS defaults.

Run as a user would, from a clean environment: `ros2 interface show
sensor_msgs/msg/Imu` resolves packages through the ament index, which the
ROS wheels keep under .venv/share; the DDS variables come from the one
implementation in balancin_common.dds.
"""

import os
import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PROBE = (
    'import os, json; '
    'from ament_index_python.packages import get_package_share_directory as share, '
    'get_packages_with_prefixes as pkgs; '
    'print(json.dumps({"imu_msg": os.path.isfile(os.path.join(share("sensor_msgs"), "msg", '
    '"Imu.msg")), "balancin": sorted(p for p in pkgs() if p.startswith("balancin")), '
    '"env": {k: os.environ.get(k) for k in ("FASTRTPS_DEFAULT_PROFILES_FILE", '
    '"ROS_AUTOMATIC_DISCOVERY_RANGE", "RMW_IMPLEMENTATION")}}))'
)


def _run(extra_env=None):
    import json

    env = {'PATH': '/usr/bin:/bin', 'HOME': os.environ.get('HOME', '/root')}
    env.update(extra_env or {})
    r = subprocess.run(
        [str(ROOT / 'env.sh'), 'python', '-c', PROBE],
        env=env,
        capture_output=True,
        text=True,
        timeout=60,
        check=True,
    )
    return json.loads(r.stdout.strip().splitlines()[-1])


def test_clean_shell_finds_ros_interfaces_and_our_packages():
    got = _run()
    assert got['imu_msg'] is True
    assert got['balancin'] == [
        'balancin_analysis',
        'balancin_bringup',
        'balancin_common',
        'balancin_imu',
        'balancin_kf',
        'balancin_sim',
    ]


def test_dds_defaults_are_those_of_balancin_common_dds():
    from balancin_common import dds

    expected = {}
    dds.apply_defaults(expected)
    got = _run()['env']
    assert got['ROS_AUTOMATIC_DISCOVERY_RANGE'] == expected['ROS_AUTOMATIC_DISCOVERY_RANGE']
    assert Path(got['FASTRTPS_DEFAULT_PROFILES_FILE']).name == dds.PROFILE_NAME
    assert got['RMW_IMPLEMENTATION'] == 'rmw_fastrtps_cpp'


def test_users_own_dds_choice_is_kept():
    got = _run({'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST'})['env']
    assert got['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'LOCALHOST'
    assert got['FASTRTPS_DEFAULT_PROFILES_FILE'] is None
    off = _run({'BALANCIN_DDS_PROFILE': 'off'})['env']
    assert off['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'LOCALHOST'
