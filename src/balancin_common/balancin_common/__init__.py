"""balancin_common: what every balancin package shares (the bottom layer).

Pure modules (no rclpy): :mod:`constants`, :mod:`validate`, :mod:`stamps`.
ROS layer: :mod:`params` (declarative parameters), :mod:`runtime` (guarded
callbacks, QoS, executor, ``main``), :mod:`dds` (loopback-only Fast DDS
defaults), :mod:`graph` (every topic, type and node name: the graph contract)
and :mod:`testing` (the pytest plugin for in-process node tests).
"""
