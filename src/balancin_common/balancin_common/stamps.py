"""Conversions between ROS time stamps and numbers (no rclpy).

A stamp is anything with integer ``sec`` and ``nanosec`` fields
(``builtin_interfaces/msg/Time``, rosbags' Time).  Nanoseconds since the
epoch of the time base are the exact representation; seconds as a float are
exact to about 0.2 us at 1e9 s, ample for simulation time.
"""

from __future__ import annotations

import math

NS_PER_S = 1_000_000_000


def to_ns(stamp) -> int:
    """Integer nanoseconds of a stamp."""
    return stamp.sec * NS_PER_S + stamp.nanosec


def to_seconds(stamp) -> float:
    """Seconds of a stamp as a float."""
    return stamp.sec + 1e-9 * stamp.nanosec


def split_ns(t_ns: int) -> tuple[int, int]:
    """(sec, nanosec) of integer nanoseconds (nanosec in [0, 1e9))."""
    return divmod(int(t_ns), NS_PER_S)


def split_seconds(t: float) -> tuple[int, int]:
    """(sec, nanosec) of t [s], nanosec rounded to the nearest and kept in [0, 1e9)."""
    sec = int(math.floor(t))
    nsec = int(round((t - sec) * 1e9))
    if nsec >= NS_PER_S:
        sec, nsec = sec + 1, nsec - NS_PER_S
    return sec, nsec


def header_seconds(msg) -> float:
    """``msg.header.stamp`` in seconds."""
    return to_seconds(msg.header.stamp)
