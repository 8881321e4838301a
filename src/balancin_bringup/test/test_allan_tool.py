"""The balancin_allan CLI: synthetic record and rosbag2 input, exit codes."""

import numpy as np
import pytest

from balancin_bringup.allan_tool import main
from balancin_imu.catalog import load_profile
from balancin_imu.error_model import ImuErrorModel


def _record(profile, rate, hours, seed):
    dt = 1.0 / rate
    n = int(round(hours * 3600 * rate))
    z = np.zeros((n, 3))
    g, a = ImuErrorModel(profile, dt, seed=seed).generate(z, z)
    return dt, np.hstack([g, a])


def test_cli_synthetic_run(tmp_path, capsys):
    rc = main(
        [
            '--profile',
            '3dm_gx1',
            '--hours',
            '0.1',
            '--rate',
            '100',
            '--seed',
            '1',
            '--out',
            str(tmp_path),
        ]
    )
    assert rc == 0
    out = capsys.readouterr().out
    assert 'gyro' in out and 'accel' in out and 'arw' in out and 'deg/sqrt(h)' in out
    assert (tmp_path / 'allan_3dm_gx1.png').stat().st_size > 10_000
    data = np.load(tmp_path / 'allan_3dm_gx1.npz')
    assert data['gyro_adev'].shape[1] == 3


def test_cli_errors_exit_2(tmp_path, capsys):
    assert main(['--profile', 'nope', '--out', str(tmp_path)]) == 2
    assert "unknown IMU profile 'nope'" in capsys.readouterr().err
    assert main(['--bag', str(tmp_path / 'missing_bag'), '--out', str(tmp_path)]) == 2
    assert 'bag not found' in capsys.readouterr().err


def _write_bag(path, gyro, acc, dt, topic='/imu/data_raw'):
    from rosbags.rosbag2 import Writer
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_JAZZY)
    T = ts.types
    Imu, Header, Time = (
        T['sensor_msgs/msg/Imu'],
        T['std_msgs/msg/Header'],
        T['builtin_interfaces/msg/Time'],
    )
    Quat, Vec = T['geometry_msgs/msg/Quaternion'], T['geometry_msgs/msg/Vector3']
    z9 = np.zeros(9)
    with Writer(path, version=9) as w:
        conn = w.add_connection(topic, Imu.__msgtype__, typestore=ts)
        for i in range(gyro.shape[0]):
            t_ns = 1_000_000_000 + int(round(i * dt * 1e9))
            msg = Imu(
                header=Header(
                    stamp=Time(sec=t_ns // 10**9, nanosec=t_ns % 10**9), frame_id='imu_link'
                ),
                orientation=Quat(x=0.0, y=0.0, z=0.0, w=1.0),
                orientation_covariance=z9,
                angular_velocity=Vec(x=gyro[i, 0], y=gyro[i, 1], z=gyro[i, 2]),
                angular_velocity_covariance=z9,
                linear_acceleration=Vec(x=acc[i, 0], y=acc[i, 1], z=acc[i, 2]),
                linear_acceleration_covariance=z9,
            )
            w.write(conn, t_ns, ts.serialize_cdr(msg, Imu.__msgtype__))


def test_cli_reads_rosbag2(tmp_path, capsys):
    pytest.importorskip('rosbags')
    p = load_profile('ideal', {'gyro.noise_density': 1e-3, 'accel.noise_density': 5e-3})
    dt, y = _record(p, 100.0, 3000 / 360000, seed=2)  # 3000 samples
    bag = tmp_path / 'bag'
    _write_bag(bag, y[:, :3], y[:, 3:], dt)
    out = tmp_path / 'out'
    assert (
        main(
            ['--bag', str(bag), '--topic', '/imu/data_raw', '--profile', 'ideal', '--out', str(out)]
        )
        == 0
    )
    text = capsys.readouterr().out
    assert '3000 samples at 100 Hz' in text
    assert (out / 'allan_bag.png').exists()
    assert main(['--bag', str(bag), '--topic', '/wrong', '--out', str(out)]) == 2
    assert "topic '/wrong' not in bag" in capsys.readouterr().err
