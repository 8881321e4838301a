"""DDS environment defaults that keep all ROS traffic on this machine.

The one implementation: processes call :func:`apply_defaults` before
``rclpy.init`` (Fast DDS reads ``FASTRTPS_DEFAULT_PROFILES_FILE`` when the first
participant is created); ``env.sh`` evaluates ``python -m balancin_common.dds``
(the same as ``export`` lines).  Policy:

* ``FASTRTPS_DEFAULT_PROFILES_FILE`` or ``ROS_AUTOMATIC_DISCOVERY_RANGE`` set by
  the user: nothing changes;
* ``BALANCIN_DDS_PROFILE=off``: ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` (rmw's
  own localhost mode; it still binds 0.0.0.0 sockets);
* otherwise the shipped loopback-only profile, with
  ``ROS_AUTOMATIC_DISCOVERY_RANGE=SYSTEM_DEFAULT`` so rmw_fastrtps adds no transports.
"""

import os
import shlex
from pathlib import Path

from ament_index_python.packages import PackageNotFoundError, get_package_share_directory

PROFILE_NAME = 'fastdds_localhost.xml'


def profile_path() -> Path:
    """Path of the shipped loopback-only Fast DDS profile."""
    try:
        share = Path(get_package_share_directory('balancin_common'))
        if (share / 'config' / PROFILE_NAME).is_file():
            return share / 'config' / PROFILE_NAME
    except PackageNotFoundError:  # not installed through colcon: use the source tree
        pass
    return Path(__file__).resolve().parent.parent / 'config' / PROFILE_NAME


def apply_defaults(environ=None) -> str:
    """Set the DDS variables in ``environ`` (default ``os.environ``); return the mode used."""
    env = os.environ if environ is None else environ
    env.setdefault('RMW_IMPLEMENTATION', 'rmw_fastrtps_cpp')
    if env.get('FASTRTPS_DEFAULT_PROFILES_FILE') or env.get('ROS_AUTOMATIC_DISCOVERY_RANGE'):
        return 'user'
    if env.get('BALANCIN_DDS_PROFILE', 'on').lower() == 'off':
        env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
        return 'localhost'
    env['FASTRTPS_DEFAULT_PROFILES_FILE'] = str(profile_path())
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'SYSTEM_DEFAULT'
    return 'profile'


def shell_exports(environ=None) -> str:
    """``export`` lines that :func:`apply_defaults` would add to ``environ`` (for env.sh)."""
    env = dict(os.environ if environ is None else environ)
    before = dict(env)
    apply_defaults(env)
    return '\n'.join(
        f'export {k}={shlex.quote(v)}' for k, v in sorted(env.items()) if before.get(k) != v
    )


if __name__ == '__main__':
    print(shell_exports())
