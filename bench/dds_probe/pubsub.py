"""One reliable std_msgs/String writer at 10 Hz (`pub SECONDS`) or its reader (`sub SECONDS`).
import sys, time, rclpy
from rclpy.qos import QoSProfile, ReliabilityPolicy
from std_msgs.msg import String
rclpy.init()
n = rclpy.create_node('hbprobe_' + sys.argv[1])
q = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
if sys.argv[1] == 'pub':
    p = n.create_publisher(String, 'hbprobe', q)
    end = time.monotonic() + float(sys.argv[2])
    while time.monotonic() < end:
        p.publish(String(data='x')); time.sleep(0.1)
else:
    n.create_subscription(String, 'hbprobe', lambda m: None, q)
    end = time.monotonic() + float(sys.argv[2])
    while time.monotonic() < end:
        rclpy.spin_once(n, timeout_sec=0.5)
n.destroy_node(); rclpy.shutdown()
