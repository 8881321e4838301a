"""A tilt estimator written only against balancin's documented topics (no balancin import).

Reads ``imu/data_raw`` (sensor_msgs/Imu, frame imu_link: x the pivot axis, y along the
bar, z up) and runs a complementary filter, a = tau / (tau + dt):

    theta = a (theta + w_x dt) + (1 - a) atan2(f_y, f_z)        [rad]

It publishes sensor_msgs/Imu on ``external/imu/data`` with the input's header (stamp and
frame), the orientation as the rotation theta about x, q = (sin(theta/2), 0, 0,
cos(theta/2)), and REP-145 covariances: roll variance theta_sigma^2, pitch and yaw 1e6
(not estimated), the rate passed through, no acceleration (covariance[0] = -1).

theta_sigma: the filter's error is mostly two constant offsets, gyro bias x tau and
accelerometer bias / g; for the 3DM-GX1 (0.7 deg/s, 10 mg, 1 sigma) at tau = 1 s they
are 0.7 and 0.57 deg, so 0.9 deg.  ``python examples/external_estimator.py`` in the
balancin environment (``./env.sh``); ``--ros-args -p tau:=0.5`` etc.  How to score it:
examples/README.md.
"""

import math

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import Imu


class ExternalEstimator(Node):
    """imu/data_raw -> complementary tilt -> external/imu/data."""

    def __init__(self):
        super().__init__('external_estimator')
        self.tau = self.declare_parameter('tau', 1.0).value  # [s]
        sigma = math.radians(self.declare_parameter('theta_sigma_deg', 0.9).value)
        self.cov = [sigma**2, 0.0, 0.0, 0.0, 1e6, 0.0, 0.0, 0.0, 1e6]
        qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
        self.pub = self.create_publisher(Imu, 'external/imu/data', qos)
        self.create_subscription(Imu, 'imu/data_raw', self.on_imu, qos)
        self.theta = self.last = None

    def on_imu(self, m: Imu) -> None:
        t = m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec  # [s], the input's time base
        acc = math.atan2(m.linear_acceleration.y, m.linear_acceleration.z)
        dt = t - self.last if self.last is not None else 0.0
        if not 0.0 < dt < 1.0:  # first sample, or a gap / stamp jump: restart on the accel
            self.theta = acc
        else:
            a = self.tau / (self.tau + dt)
            self.theta = a * (self.theta + m.angular_velocity.x * dt) + (1.0 - a) * acc
        self.last = t
        out = Imu(header=m.header, orientation_covariance=self.cov)
        out.orientation.x, out.orientation.w = math.sin(self.theta / 2), math.cos(self.theta / 2)
        out.angular_velocity = m.angular_velocity
        out.angular_velocity_covariance = m.angular_velocity_covariance
        out.linear_acceleration_covariance[0] = -1.0
        self.pub.publish(out)


def main() -> None:
    rclpy.init()
    node = ExternalEstimator()
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == '__main__':
    main()
